"""Soft actor-critic for Box action spaces, for one learner or a batched population of seeds.

Haarnoja et al. 2018, with a tanh-Gaussian actor, twin critics with Polyak-averaged targets and a
fixed or learned entropy temperature. N learners (one per seed), each with its own environment,
replay buffer, networks and random streams, are trained in one process with every tensor batched
along a leading dimension; N = 1 is the ordinary case of the same code.

One update, for every learner at once (``SAC.update``):

    y      = r + gamma (1 - done) (min_k Qtarg_k(s', a') - alpha log pi(a'|s')),  a' ~ pi(.|s')
    L_Q    = 1/2 sum_k mean (Q_k(s, a) - y)^2
    L_pi   = mean (alpha log pi(a~|s) - min_k Q_k(s, a~)),                        a~ ~ pi(.|s)
    L_alpha = -mean log_alpha (log pi(a~|s) + target_entropy)

The three gradients are computed together by hand (``transfer.rl.sac_gradients``; the actor
sees the critic before this step's critic update, and L_pi does not move the critics), then one Adam step
moves every parameter of every learner, which all live in one flat buffer. The reward ``r`` of
each sampled minibatch comes from ``reward_fn`` when one is given (e.g. a learned reward that
ML-IRL changes between calls; each stored transition is relabelled once per call), else from
the environment.

With ``SACConfig.compile`` on a CPU the whole update (minibatch gather, gradients, Adam, target
step) is one call into ``sac_native.cpp``, the same computation in C++ around MKL's products:
at these sizes torch's per-op overhead costs more than the arithmetic. ``compute_gradients``
stays the reference (tests hold the two together) and the path for other devices.
"""

from __future__ import annotations

import math
import time
import warnings
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from tqdm import tqdm

import envs
from rewards import storage
from rewards.nets import mlp
from transfer.errors import ConfigError, check_settings
from transfer.rl.buffers import Batch, ReplayBuffer
from transfer.rl.networks import FlatMLP, MLPSpec
from transfer.rl.optim import FlatAdam
from transfer.rl.policy import (
    LOG_STD_MAX,
    LOG_STD_MIN,
    Policy,
    TanhGaussianSample,
    log_prob,
    squash,
)
from transfer.rl.sac_gradients import sac_gradients
from transfer.rl.sac_kernel import NativeUpdate

RewardFn = Callable[[Batch], torch.Tensor]
"""Maps a minibatch to rewards of shape (N, batch)."""


Gradients = Callable[[Batch, torch.Tensor], dict[str, torch.Tensor]]
"""A replacement for SAC's losses in an update (``SAC.learn(gradients=...)``): given the agent
minibatch (N, B, .) and its rewards (N, B), writes d(loss)/d parameters of every learner into
``SAC.grad``, laid out as ``SAC.params``, and returns per-learner metrics (N,)."""
RELABEL_BLOCK = 64
"""env steps whose new transitions one learned-reward call relabels (a torch call per step cost
more than the reward's arithmetic); they are drawn for updates from then on"""


@dataclass
class SACConfig:
    """SAC settings. Defaults follow the paper's App. B.1 networks with the reference code's rates."""

    hidden: tuple[int, ...] = (64, 64)
    """hidden layer sizes of the actor and of each critic (ReLU)"""
    batch_size: int = 256
    """minibatch size of each gradient update"""
    actor_lr: float = 1e-3
    """Adam step size of the actor (the paper's text says 3e-3, its code 1e-3)"""
    critic_lr: float = 1e-3
    """Adam step size of the critics"""
    alpha_lr: float = 1e-3
    """Adam step size of log(alpha) when the temperature is learned"""
    gamma: float = 0.99
    """discount factor"""
    tau: float = 0.005
    """Polyak step of the target critics (polyak 0.995 in the reference code)"""
    alpha: float = 0.2
    """entropy temperature; the initial value when ``learn_alpha``"""
    learn_alpha: bool = True
    """tune alpha towards ``target_entropy`` (the reference code fixes alpha = 0.2)"""
    target_entropy: float | None = None
    """entropy target when alpha is learned; default -action_dim"""
    buffer_size: int = 1_000_000
    """replay capacity per learner"""
    learning_starts: int = 5_000
    """uniform random actions (and no updates) for this many env steps per learner"""
    updates_per_step: int = 1
    """gradient updates per env step"""
    update_every: int = 1
    """env steps between updates: every ``update_every`` steps (counted from the first),
    ``update_every x updates_per_step`` updates in one block (Stable-Baselines3's
    ``train_freq``); 1 updates after every step"""
    device: str = "cpu"
    """torch device of the networks ('cuda' for a GPU)"""
    flush_denormals: bool = True
    """treat denormal floats as zero on the CPU, for the whole process: second moments of
    units that stopped learning decay into denormals, and each Adam step then gets 3x slower"""
    compile: bool = True
    """compile the gradient computation: on a CPU the C++ kernel ``sac_native.cpp`` (bound by
    ``transfer.rl.sac_kernel``; built with g++ on first use, 2 s, then cached), on a GPU torch.compile (5-30 s on the first
    update); falls back to eager torch ops if that fails. Turn it off for short runs such as tests"""

    def check(self, prefix: str = "") -> None:
        """Raise ``ConfigError`` for a setting out of its range, before anything is built;
        ``prefix`` names where the config sits (``learner.sac.``)."""
        check_settings(
            prefix,
            {
                "hidden: at least one layer, each of at least one unit": not self.hidden
                or min(self.hidden) < 1,
                "batch_size: at least 1": self.batch_size < 1,
                "actor_lr: positive": not self.actor_lr > 0,
                "critic_lr: positive": not self.critic_lr > 0,
                "alpha_lr: positive": not self.alpha_lr > 0,
                "gamma: in (0, 1]": not 0 < self.gamma <= 1,
                "tau: in (0, 1]": not 0 < self.tau <= 1,
                "alpha: positive": not self.alpha > 0,
                "buffer_size: at least batch_size": self.buffer_size < max(self.batch_size, 1),
                "learning_starts: at least 0": self.learning_starts < 0,
                "updates_per_step: at least 1": self.updates_per_step < 1,
                "update_every: at least 1": self.update_every < 1,
            },
            self,
        )
        try:
            device = torch.device(self.device)
        except RuntimeError:
            raise ConfigError(f"{prefix}device={self.device!r}: not a torch device") from None
        if device.type == "cuda" and not torch.cuda.is_available():
            raise ConfigError(f"{prefix}device={self.device!r}: torch sees no CUDA device here")


@dataclass
class EpisodeStats:
    """Returns of recently finished episodes, per learner."""

    recent: list[deque] = field(default_factory=list)
    finished: int = 0

    def mean_recent(self) -> float:
        values = [v for member in self.recent for v in member]
        return float(np.mean(values)) if values else float("nan")


class SAC:
    """A population of SAC learners on one environment id, one per seed."""

    def __init__(self, env_id: str, seeds: Sequence[int], config: SACConfig | None = None) -> None:
        self.config = config = config or SACConfig()
        config.check()
        self.env_id = envs.resolve_env_id(env_id)
        self.seeds = [int(s) for s in seeds]
        self.n = n = len(self.seeds)
        self.device = torch.device(config.device)
        if config.flush_denormals:
            torch.set_flush_denormal(True)
        self.envs = [envs.make(self.env_id) for _ in self.seeds]
        space = self.envs[0].action_space
        if not isinstance(space, gym.spaces.Box):
            raise ValueError(f"{self.env_id}: SAC needs a Box action space, got {space}")
        self.obs_dim = int(np.prod(self.envs[0].observation_space.shape))
        self.act_dim = int(np.prod(space.shape))
        self.action_scale = ((space.high - space.low) / 2).astype(np.float32)
        self.action_bias = ((space.high + space.low) / 2).astype(np.float32)
        self.target_entropy = (
            -float(self.act_dim) if config.target_entropy is None else config.target_entropy
        )

        # Random streams, one set per learner: member i depends on seeds[i] alone.
        self.rngs = [np.random.default_rng(seed) for seed in self.seeds]
        self.torch_gens = [torch.Generator().manual_seed(seed) for seed in self.seeds]

        # Every trained parameter of every learner in one buffer: [actors | critics | log_alpha].
        hidden = tuple(config.hidden)
        actor_spec = MLPSpec((self.obs_dim, *hidden, 2 * self.act_dim))
        critic_spec = MLPSpec((self.obs_dim + self.act_dim, *hidden, 1))
        sizes = [n * actor_spec.numel, 2 * n * critic_spec.numel, n]
        self.params = torch.zeros(sum(sizes), device=self.device)
        self.grad = torch.zeros_like(self.params)  # written whole by compute_gradients
        actor_p, critic_p, self.log_alpha = self.params.split(sizes)
        self._critic_grad = self.grad.split(sizes)[1]  # a view: compute_gradients writes in place
        self.actor = FlatMLP(actor_spec, actor_p.view(n, -1)).init_(self.torch_gens)
        # critic rows: [critic 1 of each learner | critic 2 of each learner]
        self.critic = FlatMLP(critic_spec, critic_p.view(2 * n, -1)).init_(
            [*self.torch_gens, *self.torch_gens]
        )
        self.critic_target = FlatMLP(critic_spec, self.critic.flat.clone())
        self.log_alpha.fill_(math.log(config.alpha))
        rates = (config.actor_lr, config.critic_lr, config.alpha_lr if config.learn_alpha else 0.0)
        self.optimizer = FlatAdam(self.params, list(zip(sizes, rates, strict=True)))
        # How update() steps: the C++ kernel on a CPU, else torch ops.
        native = config.compile and self.device.type == "cpu"
        self._step = self._native_step if native else self._torch_step
        self._compute = self._compiled_gradients if config.compile else self.compute_gradients

        self.buffer = ReplayBuffer(n, config.buffer_size, self.obs_dim, self.act_dim)
        self.steps = 0  # env steps taken by each learner
        self.updates = 0
        self.stats = EpisodeStats(recent=[deque(maxlen=10) for _ in range(n)])
        self._episode_seeds = [int(rng.integers(2**31)) for rng in self.rngs]
        self._obs = np.stack(
            [env.reset(seed=s)[0] for env, s in zip(self.envs, self._episode_seeds, strict=True)]
        )
        self._episode_return = np.zeros(n)
        self._episode_length = np.zeros(n, dtype=np.int64)

    # ----------------------------------------------------------------------------- acting
    def noise(self, batch: int) -> torch.Tensor:
        """Standard normal noise on the CPU, (2, N, batch, act): [0] draws a' ~ pi(.|s'), [1]
        draws a~ ~ pi(.|s); member i's from its own generator."""
        if self.n == 1:
            return torch.randn(2, 1, batch, self.act_dim, generator=self.torch_gens[0])
        draws = [torch.randn(2, batch, self.act_dim, generator=g) for g in self.torch_gens]
        return torch.stack(draws, dim=1)

    @torch.inference_mode()
    def act(self, obs: np.ndarray, deterministic: bool = False) -> np.ndarray:
        """Actions in [-1, 1] (before rescaling to the env's bounds) for obs of shape (N, obs_dim)."""
        x = torch.as_tensor(obs, dtype=torch.float32, device=self.device).view(
            self.n, 1, self.obs_dim
        )
        mean, log_std = mlp(self.actor.views, x).chunk(2, dim=-1)
        if deterministic:
            return torch.tanh(mean).view(self.n, self.act_dim).cpu().numpy()
        std = torch.exp(LOG_STD_MIN + 0.5 * (LOG_STD_MAX - LOG_STD_MIN) * (torch.tanh(log_std) + 1))
        noise = np.stack([rng.standard_normal(self.act_dim) for rng in self.rngs]).astype(
            np.float32
        )
        u = mean.view(self.n, self.act_dim) + std.view(self.n, self.act_dim) * torch.from_numpy(
            noise
        ).to(self.device)
        return torch.tanh(u).cpu().numpy()

    def unit_actions(self, env_actions: np.ndarray) -> np.ndarray:
        """Env-unit actions (e.g. demonstrations') in SAC's [-1, 1], as the buffer stores them."""
        return ((env_actions - self.action_bias) / self.action_scale).astype(np.float32)

    @torch.no_grad()
    def log_prob(self, obs: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """log pi_i(a|s) of every member's current actor: obs (N, B, obs_dim) and actions
        (N, B, act_dim) in [-1, 1] (as the buffer stores them) -> (N, B)."""
        mean, raw_log_std = mlp(self.actor.views, obs.to(self.device)).chunk(2, dim=-1)
        return log_prob(mean, raw_log_std, actions.to(self.device)).cpu()

    # ----------------------------------------------------------------------------- learning
    def update(
        self,
        learned: bool = False,
        newest_left_out: int = 0,
        gradients: Gradients | None = None,
        count: int = 1,
    ) -> dict[str, torch.Tensor]:
        """``count`` gradient steps of every learner, on the env's rewards or, with ``learned``,
        on the buffer's relabelled ones (``learn`` keeps them current; the ``newest_left_out``
        latest transitions, not relabelled yet, are not drawn); with ``gradients`` the steps
        follow that instead of SAC's own losses (on the torch path). The kernel takes all
        ``count`` in one call; each step's minibatch and noise are drawn as by ``count`` calls
        of one, in the same order, so the result is the same. Returns the last step's
        per-learner losses."""
        cfg = self.config
        draws = []
        for _ in range(count):
            index = self.buffer.sample_index(cfg.batch_size, self.torch_gens, newest_left_out)
            rewards = self.buffer.learned_rewards(index) if learned else None
            draws.append((index, rewards, self.noise(cfg.batch_size)))
        if gradients is None:
            index, rewards, noise = zip(*draws, strict=True)
            rewards = None if rewards[0] is None else torch.stack(rewards)
            metrics = self._step(torch.stack(index), rewards, torch.stack(noise))
        else:
            for index, rewards, _ in draws:
                batch = self.buffer.batch(index, self.device)
                given = batch.rewards if rewards is None else rewards.to(self.device)
                metrics = gradients(batch, given)
                self.optimizer.step(self.grad)
                self.critic_target.flat.lerp_(self.critic.flat, self.config.tau)
        self.updates += count
        return metrics

    def policy_sample(self, obs: torch.Tensor) -> TanhGaussianSample:
        """a~ ~ pi(.|s) for obs (N, B, obs_dim), each member's noise from its own generator."""
        b = obs.shape[1]
        noise = torch.stack(
            [torch.randn(b, self.act_dim, generator=g) for g in self.torch_gens]
        ).to(self.device)
        return squash(*mlp(self.actor.views, obs).chunk(2, dim=-1), noise)

    def _torch_step(
        self, index: torch.Tensor, rewards: torch.Tensor | None, noise: torch.Tensor
    ) -> dict[str, torch.Tensor]:
        """Updates on the minibatches at ``index`` (U, N, B) with the noise ``noise``
        (U, 2, N, B, act), one after another, by torch ops; ``rewards`` (U, N, B), None for
        the stored ones. Returns the last update's losses."""
        for u in range(len(index)):
            batch = self.buffer.batch(index[u], self.device)
            given = batch.rewards if rewards is None else rewards[u].to(self.device)
            next_noise, noise_u = noise[u].to(self.device, non_blocking=True)
            metrics = self._compute(batch, given, next_noise, noise_u)
            self.optimizer.step(self.grad)
            self.critic_target.flat.lerp_(self.critic.flat, self.config.tau)
        return metrics

    def _native_step(
        self, index: torch.Tensor, rewards: torch.Tensor | None, noise: torch.Tensor
    ) -> dict[str, torch.Tensor]:
        """``_torch_step`` by the C++ kernel, which gathers the minibatches itself, all in one
        call; built on first use, and replaced by the eager torch version if it cannot be (e.g.
        no compiler)."""
        if not hasattr(self, "_native_update"):
            try:
                self._native_update = NativeUpdate(self)
            except RuntimeError as error:
                warnings.warn(f"{error}; SAC continues without the C++ kernel", stacklevel=2)
                self._step, self._compute = self._torch_step, self.compute_gradients
                return self._step(index, rewards, noise)
        return self._native_update(index, rewards, noise)

    def _compiled_gradients(self, *args: torch.Tensor) -> dict[str, torch.Tensor]:
        """``compute_gradients`` through torch.compile (fused elementwise kernels); compiled on
        first use, and replaced by the eager version if compilation fails (e.g. no C++ compiler)."""
        try:
            if not hasattr(self, "_compiled"):
                self._compiled = torch.compile(self.compute_gradients, dynamic=False)
            return self._compiled(*args)
        except Exception as error:  # torch raises many kinds of errors when it cannot compile
            warnings.warn(
                f"torch.compile failed ({type(error).__name__}); SAC continues without it",
                stacklevel=2,
            )
            self._compute = self.compute_gradients
            return self.compute_gradients(*args)

    def compute_gradients(
        self, batch: Batch, rewards: torch.Tensor, next_noise: torch.Tensor, noise: torch.Tensor
    ) -> dict[str, torch.Tensor]:
        """Write d(L_Q + L_pi + L_alpha)/d params into ``self.grad``; return the losses (N,).
        ``next_noise`` draws a' ~ pi(.|s'), ``noise`` draws a~ ~ pi(.|s); both (N, B, act).
        The reference computation (``transfer.rl.sac_gradients``) that the kernel reproduces."""
        return sac_gradients(self, batch, rewards, next_noise, noise)

    def step_envs(self, random: bool) -> list[tuple[int, float, int]]:
        """One env step of every learner; returns (member, return, length) of finished episodes."""
        if random:
            actions = np.stack([rng.uniform(-1, 1, self.act_dim) for rng in self.rngs]).astype(
                np.float32
            )
        else:
            actions = self.act(self._obs)
        env_actions = actions * self.action_scale + self.action_bias
        next_obs = np.empty_like(self._obs)
        rewards = np.empty(self.n)
        terminated = np.zeros(self.n)
        done = np.zeros(self.n, dtype=bool)
        finished = []
        for i, env in enumerate(self.envs):
            obs, reward, term, trunc, _ = env.step(env_actions[i])
            next_obs[i], rewards[i], terminated[i], done[i] = obs, reward, term, term or trunc
            self._episode_return[i] += reward
            self._episode_length[i] += 1
        self.buffer.add(self._obs, actions, rewards, next_obs, terminated)
        self._obs = next_obs
        for i, env in enumerate(self.envs):
            if done[i]:
                finished.append((i, float(self._episode_return[i]), int(self._episode_length[i])))
                self.stats.recent[i].append(float(self._episode_return[i]))
                self.stats.finished += 1
                self._episode_seeds[i] = int(self.rngs[i].integers(2**31))
                self._obs[i] = env.reset(seed=self._episode_seeds[i])[0]
                self._episode_return[i], self._episode_length[i] = 0.0, 0
        self.steps += 1
        return finished

    def learn(
        self,
        steps: int,
        reward_fn: RewardFn | None = None,
        *,
        gradients: Gradients | None = None,
        progress: bool = False,
        log: Callable[[dict[str, Any]], None] | None = None,
        log_every: int = 1_000,
        on_step: Callable[[SAC], None] | None = None,
    ) -> SAC:
        """Take ``steps`` more env steps per learner, with ``updates_per_step`` updates after each
        once ``learning_starts`` steps have passed (in blocks, with ``update_every``). Continues
        from where the last call stopped.

        With ``reward_fn`` the updates use its rewards instead of the env's: it is fixed for the
        call, so every stored transition is relabelled once now, and new ones in blocks of
        ``RELABEL_BLOCK`` steps (one reward call per block, not per step); until its block is
        relabelled a new transition is not drawn. Blocks count from the call's start, so a run
        resumed at a call boundary relabels the same blocks. With ``gradients`` every update
        follows it instead of SAC's own losses (see ``update``)."""
        cfg = self.config
        pending = 0
        if reward_fn is not None:
            self.buffer.relabel(reward_fn, 0, self.buffer.size)
        bar = tqdm(
            total=steps, disable=not progress, unit="step", dynamic_ncols=True, desc=self.env_id
        )
        start, start_updates, last = time.perf_counter(), self.updates, {}
        for _ in range(steps):
            warm_up = self.steps < cfg.learning_starts
            finished = self.step_envs(random=warm_up)
            if reward_fn is not None:
                pending += 1
                if pending == RELABEL_BLOCK or pending >= self.buffer.size:
                    self.buffer.relabel_newest(reward_fn, pending)
                    pending = 0
            for member, ret, length in finished:
                if log:
                    log(
                        {
                            "event": "episode",
                            "step": self.steps,
                            "member": member,
                            "return": ret,
                            "length": length,
                        }
                    )
            if not warm_up and self.steps % cfg.update_every == 0:
                last = self.update(
                    learned=reward_fn is not None,
                    newest_left_out=pending,
                    gradients=gradients,
                    count=cfg.update_every * cfg.updates_per_step,
                )
            if log and self.steps % log_every == 0 and last:
                elapsed = time.perf_counter() - start
                log(
                    {
                        "event": "train",
                        "step": self.steps,
                        "updates": self.updates,
                        "updates_per_s": (self.updates - start_updates) / elapsed,
                        "recent_return": [
                            float(np.mean(r)) if r else None for r in self.stats.recent
                        ],
                        **{k: v.cpu().tolist() for k, v in last.items()},
                    }
                )
            if on_step:
                on_step(self)
            bar.update(1)
            if progress and self.steps % 100 == 0:
                elapsed = time.perf_counter() - start
                bar.set_postfix(
                    updates_s=f"{(self.updates - start_updates) / elapsed:.0f}",
                    ret=f"{self.stats.mean_recent():.1f}",
                )
        if reward_fn is not None and pending:
            self.buffer.relabel_newest(reward_fn, pending)
        bar.close()
        return self

    # ----------------------------------------------------------------------------- export, save, load
    def policy(self, member: int = 0, actor: torch.Tensor | None = None) -> Policy:
        """The actor of one learner as a stand-alone policy; ``actor``: other (N, numel) actor
        parameters of the same shape (a snapshot) instead of the current ones."""
        views = self.actor.views if actor is None else self.actor.layers(actor)
        weights = [tensor[member].detach().cpu().clone() for layer in views for tensor in layer]
        return Policy(weights, self.actor.spec.sizes, self.action_scale, self.action_bias)

    def state(self) -> tuple[dict[str, torch.Tensor], dict[str, Any]]:
        tensors = {"params": self.params, "critic_target": self.critic_target.flat}
        tensors |= {f"adam_{k}": v for k, v in self.optimizer.state_dict().items()}
        tensors |= {f"torch_rng_{i}": gen.get_state() for i, gen in enumerate(self.torch_gens)}
        meta = {
            "env_id": self.env_id,
            "seeds": self.seeds,
            "config": asdict(self.config),
            "steps": self.steps,
            "updates": self.updates,
            "numpy_rng": [rng.bit_generator.state for rng in self.rngs],
            "episode_seeds": self._episode_seeds,
            "episodes_finished": self.stats.finished,
            "recent_returns": [list(r) for r in self.stats.recent],
        }
        return tensors, meta

    def save(self, directory: Path, with_buffer: bool = True) -> None:
        """Write ``sac.safetensors`` (weights, optimizer, random states), ``sac.json`` (the rest,
        with the hashes) and optionally ``replay_buffer.safetensors``; ``sac.json`` comes last.
        Use ``transfer.common.checkpoint`` to make a series of them safe against kill -9.

        Resuming restarts the episodes that were in progress from their initial state, so a
        checkpoint taken at an episode boundary continues exactly as if training never stopped.
        """
        directory = Path(directory)
        tensors, meta = self.state()
        meta["buffer_sha256"] = (
            self.buffer.save(directory / "replay_buffer.safetensors") if with_buffer else None
        )
        meta["tensors_sha256"] = storage.save_tensors(directory / "sac.safetensors", tensors)
        storage.atomic_write_json(directory / "sac.json", meta)

    @classmethod
    def load(cls, directory: Path, buffer: bool = True) -> SAC:
        """The learner ``save`` wrote, with its replay buffer where it saved one. A buffer it
        saved that is gone is a ``CorruptFileError``: training on would not be a resume. With
        ``buffer=False`` (only the policies or critics are wanted) the buffer is not read."""
        directory = Path(directory)
        meta = storage.read_json(directory / "sac.json")
        tensors, _ = storage.load_tensors(directory / "sac.safetensors", meta["tensors_sha256"])
        config = meta["config"]
        config["hidden"] = tuple(config["hidden"])
        agent = cls(meta["env_id"], meta["seeds"], SACConfig(**config))
        agent.params.copy_(tensors["params"])
        agent.critic_target.flat.copy_(tensors["critic_target"])
        agent.optimizer.load_state_dict(
            {k: tensors[f"adam_{k}"] for k in agent.optimizer.state_dict()}
        )
        for i, gen in enumerate(agent.torch_gens):
            gen.set_state(tensors[f"torch_rng_{i}"])
        for rng, state in zip(agent.rngs, meta["numpy_rng"], strict=True):
            rng.bit_generator.state = state
        agent.steps, agent.updates = meta["steps"], meta["updates"]
        agent.stats.finished = meta["episodes_finished"]
        for recent, values in zip(agent.stats.recent, meta["recent_returns"], strict=True):
            recent.extend(values)
        agent._episode_seeds = list(meta["episode_seeds"])
        agent._obs = np.stack(
            [env.reset(seed=s)[0] for env, s in zip(agent.envs, agent._episode_seeds, strict=True)]
        )
        if buffer and meta["buffer_sha256"]:
            path = directory / "replay_buffer.safetensors"
            if not path.exists():
                raise storage.CorruptFileError(
                    f"{path}: missing, though {directory / 'sac.json'} records it"
                )
            agent.buffer.load(path, meta["buffer_sha256"])
        return agent
