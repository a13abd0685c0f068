"""ML-IRL (Zeng et al. 2022, Alg. 2): maximum-likelihood IRL as one loop over SAC and the reward.

Each iteration k, for every learner of the population at once:

    Policy update:    pi_{k+1} <- a few warm-started SAC steps under r(.; theta_k); every replayed
                      minibatch is relabelled with the current reward, the buffer is kept.
    Data sampling I:  expert trajectories tau_E from the demonstrations.
    Data sampling II: agent trajectories tau_A of pi_{k+1} (the episodes SAC just collected, or
                      fresh rollouts of pi_{k+1}: ``agent_samples``).
    Gradient:         g_k = h(theta_k; tau_E) - h(theta_k; tau_A),  h = sum_t w_t grad r(s_t)
    Reward update:    one Adam step along g_k (ascent on the likelihood), optionally with a
                      gradient penalty lambda mean_s ||grad_s r(s)||^2 over the states of tau_E
                      and tau_A (``reward_grad_penalty``).

The weights w_t are 1 by default, as in the authors' code (loss = T (mean r(agent) - mean
r(expert))): with the paper's discounted estimator (eq. 7, w_t = gamma^t, ``estimator_discount``)
and gamma = 0.99 the last 400 of 500 steps get under 2% of the weight, so the reward would hardly
see the states where the expert runs at full speed. The reward is r(s) (``reward_inputs="state"``,
the transferable variant) or r(s, a).

What is exported: the last iteration's reward, or the mean of its parameters over the last K
iterations (``export_average``), optionally standardized, r' = (r - m) / s with m and s the mean
and std of r over the last gradient's expert and agent states (``export_standardized``): a
learned reward has no scale of its own, and the learner that reuses it is not scale-invariant.

For comparison only, each member also keeps its *oracle* reward: the reward theta_k of the
iteration whose SAC phase reached the best true return (the stochastic return of the episodes
SAC collected). Selecting by the true return is what a user without the true reward cannot do;
the reference code's published transfer used such a pick, and ``exported_net(oracle=True)``
lets a pipeline report it as its own, labelled read-out.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tqdm import tqdm

from rewards import nets, storage
from rewards.nets import RewardNet, RewardSpec
from rewards.registry import Artifact, Registry, project_commit
from transfer.analysis.agreement import step_correlation
from transfer.common.rollouts import Demonstrations, collect, evaluate
from transfer.rl.buffers import Batch
from transfer.rl.sac import SAC, SACConfig


@dataclass
class MLIRLConfig:
    """ML-IRL settings; defaults follow the reference configuration (see README)."""

    iterations: int = 500
    """reward updates K"""
    sac_steps: int = 2_500
    """env steps (each with ``sac.updates_per_step`` SAC updates) per iteration and learner"""
    agent_episodes: int = 5
    """agent trajectories per reward gradient"""
    agent_samples: str = "replay"
    """where they come from: 'replay', the last ``agent_episodes`` episodes SAC collected;
    'fresh', that many new episodes of the updated stochastic policy, kept out of the replay
    buffer (the reference code draws 10)"""
    expert_episodes: int = 1
    """expert trajectories per reward gradient, sampled from the demonstrations"""
    reward_inputs: str = "state"
    """'state' for r(s), 'state_action' for r(s, a)"""
    reward_hidden: tuple[int, ...] = (128, 128)
    """hidden layers of the reward network (the paper's text says (64, 64))"""
    reward_lr: float = 1e-4
    """Adam step size of the reward"""
    reward_weight_decay: float = 1e-3
    """L2 penalty of the reward's Adam"""
    reward_clamp: float | None = 10.0
    """reward outputs are clamped to [-clamp, clamp]"""
    reward_grad_penalty: float = 0.0
    """lambda of the gradient penalty lambda mean_s ||grad_s r(s)||^2 over each gradient's expert
    and agent states, per member (0: none; the likelihood term is a sum over 500 steps)"""
    reward_input_norm: bool = False
    """feed the reward (x - mean) / std of its entries over the expert's states (entries that the
    expert holds constant are only shifted)"""
    export_average: int = 0
    """export the mean of the reward's parameters over the last K iterations (0: the last one)"""
    export_standardized: bool = False
    """export (r - mean) / std, both over the last gradient's expert and agent states"""
    estimator_discount: float | None = None
    """None: undiscounted estimator (the reference code); a gamma: the paper's eq. (7)"""
    obs_indices: tuple[int, ...] | None = None
    """observation entries the reward reads (None: all)"""
    deterministic_eval_episodes: int = 0
    """episodes of the deterministic policy per iteration, for the log (0: none; one episode per
    member costs a fifth of an iteration's env steps, and the pipelines evaluate on their own)"""
    sac: SACConfig = field(default_factory=lambda: SACConfig(learning_starts=500))
    """the inner SAC (one random episode first, as in the reference)"""


class MLIRL:
    """ML-IRL on one environment for a population of seeds, each with its own reward."""

    def __init__(
        self,
        env_id: str,
        demos: Demonstrations,
        seeds: list[int],
        config: MLIRLConfig | None = None,
    ) -> None:
        self.config = cfg = config or MLIRLConfig()
        self.agent = SAC(env_id, seeds, cfg.sac)
        self.n = self.agent.n
        self.horizon = demos.rewards.shape[1]
        limit = self.agent.envs[0].spec.max_episode_steps
        if limit != self.horizon:
            raise ValueError(
                f"demonstrations have {self.horizon}-step episodes, {self.agent.env_id} has {limit}"
            )
        if demos.observations.shape[2] != self.agent.obs_dim:
            raise ValueError(f"demonstrations have {demos.observations.shape[2]}-dim observations, "
                             f"{self.agent.env_id} has {self.agent.obs_dim}")  # fmt: skip
        if cfg.reward_inputs == "state_action" and demos.actions.shape[2] != self.agent.act_dim:
            raise ValueError(
                "a state-action reward needs demonstrations with this environment's actions"
            )
        if cfg.agent_samples not in ("replay", "fresh"):
            raise ValueError(
                f"agent_samples must be 'replay' or 'fresh', not {cfg.agent_samples!r}"
            )
        replayed = cfg.agent_episodes if cfg.agent_samples == "replay" else 1
        if cfg.sac_steps % self.horizon or cfg.sac_steps < replayed * self.horizon:
            raise ValueError(
                f"sac_steps must be a multiple of the episode length {self.horizon} covering agent_episodes"
            )
        if not 0 <= cfg.export_average <= cfg.iterations:
            raise ValueError(
                f"export_average must lie in [0, iterations], not {cfg.export_average}"
            )
        self.demos = demos
        self.spec = RewardSpec(
            inputs=cfg.reward_inputs,
            obs_dim=self.agent.obs_dim,
            act_dim=self.agent.act_dim,
            obs_indices=cfg.obs_indices,
            hidden=tuple(cfg.reward_hidden),
            clamp=cfg.reward_clamp,
            **(expert_normalization(demos, cfg.obs_indices) if cfg.reward_input_norm else {}),
        )
        self.rngs = [np.random.default_rng([seed, 1]) for seed in seeds]  # expert sampling
        self.sample_rngs = [np.random.default_rng([seed, 2]) for seed in seeds]  # fresh rollouts
        per_member = [
            nets.init_parameters(self.spec, torch.Generator().manual_seed(s * 7919 + 1))
            for s in seeds
        ]
        self.weights = [
            torch.stack([m[0][i] for m in per_member]).requires_grad_(True)
            for i in range(len(per_member[0][0]))
        ]
        self.biases = [
            torch.stack([m[1][i] for m in per_member])[:, None].requires_grad_(True)
            for i in range(len(per_member[0][1]))
        ]
        self.optimizer = torch.optim.Adam(
            [*self.weights, *self.biases], lr=cfg.reward_lr, weight_decay=cfg.reward_weight_decay
        )
        discount = cfg.estimator_discount
        self.time_weights = (
            torch.ones(self.horizon)
            if discount is None
            else discount ** torch.arange(self.horizon, dtype=torch.float32)
        )
        # Running sums of the parameters over the last ``export_average`` iterations.
        self.parameter_sums = [torch.zeros_like(p) for p in (*self.weights, *self.biases)]
        self.averaged = 0
        # Per member: mean and std of the exported reward over the last gradient's states.
        self.export_stats = [(0.0, 1.0)] * self.n
        # The oracle pick: parameters, true return, iteration and standardization of each member.
        self.oracle_parameters = [p.detach().clone() for p in (*self.weights, *self.biases)]
        self.oracle_return = torch.full((self.n,), -math.inf)
        self.oracle_iteration = [0] * self.n
        self.oracle_stats = [(0.0, 1.0)] * self.n
        self.iteration = 0
        self.env_steps_per_s = float("nan")
        # The code that trains the reward: the commit it started from, and any it was resumed on.
        self.project_commits = [project_commit()]

    # ----------------------------------------------------------------------------- the reward
    def reward(self, obs: torch.Tensor, actions: torch.Tensor | None = None) -> torch.Tensor:
        """Learned rewards of every member: obs (N, ..., obs_dim) -> (N, ...)."""
        shape = obs.shape[:-1]
        flat_obs = obs.reshape(self.n, -1, obs.shape[-1])
        flat_act = None if actions is None else actions.reshape(self.n, -1, actions.shape[-1])
        return nets.forward(self.spec, self.weights, self.biases, flat_obs, flat_act).reshape(shape)

    def relabel(self, batch: Batch) -> torch.Tensor:
        """SAC's reward_fn: r(s) of the state each action was taken in (or r(s, a))."""
        with torch.no_grad():
            return self.reward(
                batch.observations, batch.actions if self.spec.inputs == "state_action" else None
            )

    def reward_net(self, member: int = 0) -> RewardNet:
        """Member's current reward."""
        return RewardNet(
            self.spec, [w[member] for w in self.weights], [b[member, 0] for b in self.biases]
        )

    def _export_parameters(self) -> tuple[list[torch.Tensor], list[torch.Tensor]]:
        """Population parameters of the reward to export: current, or averaged."""
        params = [*self.weights, *self.biases]
        if self.averaged:
            params = [total / self.averaged for total in self.parameter_sums]
        return params[: len(self.weights)], params[len(self.weights) :]

    def exported_net(self, member: int = 0, oracle: bool = False) -> RewardNet:
        """Member's reward as ``export`` writes it (``export_average``, ``export_standardized``),
        or its oracle pick (see the module docstring)."""
        if oracle:
            cut = len(self.weights)
            weights, biases = self.oracle_parameters[:cut], self.oracle_parameters[cut:]
        else:
            weights, biases = self._export_parameters()
        spec = self.spec
        if self.config.export_standardized:
            shift, scale = (self.oracle_stats if oracle else self.export_stats)[member]
            spec = replace(spec, out_shift=shift, out_scale=scale)
        return RewardNet(
            spec, [w[member].detach() for w in weights], [b[member, 0].detach() for b in biases]
        )

    # ----------------------------------------------------------------------------- one iteration
    def _agent_trajectories(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The last ``agent_episodes`` whole episodes in each member's buffer: obs, actions, true rewards."""
        buffer, length = self.agent.buffer, self.config.agent_episodes * self.horizon
        index = (buffer.position - length + np.arange(length)) % buffer.capacity
        shape = (self.n, self.config.agent_episodes, self.horizon)
        return (buffer.observations[:, index].reshape(*shape, -1), buffer.actions[:, index].reshape(*shape, -1),
                buffer.rewards[:, index].reshape(shape))  # fmt: skip

    def _expert_trajectories(self) -> tuple[np.ndarray, np.ndarray]:
        picks = np.stack(
            [rng.choice(self.demos.episodes, self.config.expert_episodes) for rng in self.rngs]
        )
        return self.demos.observations[picks], self.demos.actions[picks]

    def _fresh_trajectories(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``agent_episodes`` new episodes of each member's stochastic policy, from its own stream."""
        episodes = []
        for member, rng in enumerate(self.sample_rngs):
            seed, policy = int(rng.integers(2**31)), self.agent.policy(member)
            noise = np.random.default_rng(seed)
            episodes.append(collect(lambda o, p=policy, r=noise: p(o, deterministic=False, rng=r),
                                    self.agent.env_id, self.config.agent_episodes, seed=seed))  # fmt: skip
        return tuple(
            np.stack([getattr(e, k) for e in episodes])
            for k in ("observations", "actions", "rewards")
        )

    def _gradient_penalty(self, obs: torch.Tensor, actions: torch.Tensor | None) -> torch.Tensor:
        """mean_s ||grad_s r(s)||^2 per member, obs (N, S, obs_dim) -> (N,), differentiable."""
        obs = obs.detach().requires_grad_(True)
        (grad,) = torch.autograd.grad(self.reward(obs, actions).sum(), obs, create_graph=True)
        return grad.pow(2).sum(-1).mean(-1)

    def _deterministic_returns(self) -> list[float] | None:
        """True return of one deterministic episode per member (``deterministic_eval_episodes``)."""
        episodes = self.config.deterministic_eval_episodes
        if not episodes:
            return None
        return [float(evaluate(self.agent.policy(i), self.agent.env_id, episodes, seed=3_000_000 + self.iteration).mean())
                for i in range(self.n)]  # fmt: skip

    def step(self) -> dict[str, Any]:
        """One ML-IRL iteration for every member; returns its metrics."""
        cfg = self.config
        started = time.perf_counter()
        self.agent.learn(cfg.sac_steps, reward_fn=self.relabel)
        sac_time = time.perf_counter() - started
        trajectories = (
            self._fresh_trajectories()
            if cfg.agent_samples == "fresh"
            else self._agent_trajectories()
        )
        agent_obs, agent_act, agent_true = (torch.from_numpy(a) for a in trajectories)
        expert_obs, expert_act = (torch.from_numpy(a) for a in self._expert_trajectories())
        state_action = self.spec.inputs == "state_action"
        r_agent = self.reward(agent_obs, agent_act if state_action else None)  # (N, E_a, T)
        r_expert = self.reward(expert_obs, expert_act if state_action else None)  # (N, E_e, T)
        # loss = -(h(expert) - h(agent)): Adam descends it, i.e. ascends the likelihood estimate.
        h_agent = (r_agent * self.time_weights).sum(-1).mean(-1)
        h_expert = (r_expert * self.time_weights).sum(-1).mean(-1)
        loss = h_agent - h_expert  # (N,)
        states = torch.cat((agent_obs.flatten(1, 2), expert_obs.flatten(1, 2)), 1)  # (N, S, obs)
        actions = (
            torch.cat((agent_act.flatten(1, 2), expert_act.flatten(1, 2)), 1)
            if state_action
            else None
        )
        penalty = (
            self._gradient_penalty(states, actions)
            if cfg.reward_grad_penalty
            else torch.zeros(self.n)
        )
        with torch.no_grad():  # the oracle pick: theta_k, under which SAC just reached this return
            returns = agent_true.sum(-1).mean(-1)
            for i in np.flatnonzero((returns > self.oracle_return).numpy()):
                for snapshot, p in zip(
                    self.oracle_parameters, (*self.weights, *self.biases), strict=True
                ):
                    snapshot[i] = p[i]
                values = torch.cat((r_agent[i].flatten(), r_expert[i].flatten()))
                self.oracle_stats[i] = (float(values.mean()), float(values.std().clamp_min(1e-6)))
                self.oracle_return[i], self.oracle_iteration[i] = returns[i], self.iteration
        self.optimizer.zero_grad(set_to_none=True)
        (loss + cfg.reward_grad_penalty * penalty).sum().backward()
        self.optimizer.step()
        self.iteration += 1
        if self.iteration > cfg.iterations - cfg.export_average:
            with torch.no_grad():
                for total, p in zip(
                    self.parameter_sums, (*self.weights, *self.biases), strict=True
                ):
                    total += p
            self.averaged += 1
        with torch.no_grad():
            weights, biases = self._export_parameters()
            exported = nets.forward(self.spec, weights, biases, states, actions)  # (N, S)
            self.export_stats = [
                (float(m), float(s))
                for m, s in zip(exported.mean(1), exported.std(1).clamp_min(1e-6), strict=True)
            ]
        with torch.no_grad():
            learned, true = r_agent.detach().flatten(1), agent_true.flatten(1)
            correlation = [
                step_correlation(true[i].numpy(), learned[i].numpy()) for i in range(self.n)
            ]
        self.env_steps_per_s = cfg.sac_steps / sac_time
        return {
            "iteration": self.iteration,
            "env_steps": self.agent.steps,
            "reward_loss": loss.detach().tolist(),
            "reward_grad_penalty": penalty.detach().tolist(),
            "exported_reward_std": [s for _, s in self.export_stats],
            "reward_expert": r_expert.detach().mean((1, 2)).tolist(),
            "reward_agent": r_agent.detach().mean((1, 2)).tolist(),
            "agent_true_return": agent_true.sum(-1)
            .mean(-1)
            .tolist(),  # stochastic policy, as SAC collected
            "agent_true_return_deterministic": self._deterministic_returns(),
            "learned_true_correlation": correlation,
            "env_steps_per_s": self.env_steps_per_s,
        }

    def learn(
        self, iterations: int, *, log=None, progress: bool = False, on_iteration=None
    ) -> MLIRL:
        """Run ``iterations`` more iterations (continuing from the last call)."""
        bar = tqdm(
            total=iterations,
            disable=not progress,
            unit="iter",
            desc=f"ML-IRL {self.agent.env_id}",
            dynamic_ncols=True,
        )
        for _ in range(iterations):
            metrics = self.step()
            if log:
                log({"event": "ml_irl", **metrics})
            if on_iteration:
                on_iteration(self, metrics)
            bar.update(1)
            bar.set_postfix(ret=f"{np.mean(metrics['agent_true_return']):.0f}",
                            corr=f"{np.nanmean(metrics['learned_true_correlation']):.2f}",
                            sps=f"{self.env_steps_per_s:.0f}")  # fmt: skip
        bar.close()
        return self

    # ----------------------------------------------------------------------------- export, save, load
    def export(
        self,
        registry: Registry,
        name: str,
        member: int = 0,
        metrics: dict[str, Any] | None = None,
        oracle: bool = False,
    ) -> Artifact:
        """Save member's reward (its oracle pick with ``oracle``) to the registry as ``name``."""
        env = self.agent.envs[0]
        source_env = {"id": self.agent.env_id, "observation_shape": list(env.observation_space.shape),
                      "action_shape": list(env.action_space.shape), "seed": self.agent.seeds[member]}  # fmt: skip
        config = asdict(self.config)
        config["demonstrations"] = {
            "env_id": self.demos.env_id,
            "episodes": self.demos.episodes,
            **self.demos.meta,
        }
        # The commit training started from, or the first known one (None: not known).
        commits = self.project_commits
        provenance = {
            "project_commit": next((c for c in commits if c), None),
            "project_commits": commits,
        }
        if oracle:
            metrics = {**(metrics or {}), "oracle_selected_by": "best true return of the agent's episodes",
                       "oracle_iteration": self.oracle_iteration[member],
                       "oracle_true_return": float(self.oracle_return[member])}  # fmt: skip
        return registry.save(name, self.exported_net(member, oracle), algorithm="ml_irl", config=config, source_env=source_env,
                             iteration=self.iteration, metrics=metrics, provenance=provenance)  # fmt: skip

    def save(self, directory: Path, with_buffer: bool = True) -> None:
        directory = Path(directory)
        self.agent.save(directory / "sac", with_buffer=with_buffer)
        tensors = {f"weight_{i}": w for i, w in enumerate(self.weights)} | {
            f"bias_{i}": b for i, b in enumerate(self.biases)
        }
        if self.averaged:
            tensors |= {f"sum_{i}": t for i, t in enumerate(self.parameter_sums)}
        tensors |= {f"oracle_{i}": t for i, t in enumerate(self.oracle_parameters)}
        tensors["oracle_return"] = self.oracle_return
        for key, state in self.optimizer.state_dict()["state"].items():
            tensors |= {f"adam_{key}_{k}": torch.as_tensor(v) for k, v in state.items()}
        meta = {
            "iteration": self.iteration,
            "config": asdict(self.config),
            "rngs": [r.bit_generator.state for r in self.rngs],
            "sample_rngs": [r.bit_generator.state for r in self.sample_rngs],
            "averaged": self.averaged,
            "export_stats": self.export_stats,
            "oracle_iteration": self.oracle_iteration,
            "oracle_stats": self.oracle_stats,
            "project_commits": self.project_commits,
        }
        meta["tensors_sha256"] = storage.save_tensors(directory / "reward.safetensors", tensors)
        storage.atomic_write_json(directory / "ml_irl.json", meta)

    @classmethod
    def load(cls, directory: Path, demos: Demonstrations) -> MLIRL:
        directory = Path(directory)
        meta = storage.read_json(directory / "ml_irl.json")
        tensors, _ = storage.load_tensors(directory / "reward.safetensors", meta["tensors_sha256"])
        config = meta["config"]
        config["sac"] = SACConfig(**{**config["sac"], "hidden": tuple(config["sac"]["hidden"])})
        for key in ("reward_hidden", "obs_indices"):
            config[key] = tuple(config[key]) if config[key] is not None else None
        agent = SAC.load(directory / "sac")
        learner = cls(agent.env_id, demos, agent.seeds, MLIRLConfig(**config))
        learner.agent = agent
        with torch.no_grad():
            for i, w in enumerate(learner.weights):
                w.copy_(tensors[f"weight_{i}"])
            for i, b in enumerate(learner.biases):
                b.copy_(tensors[f"bias_{i}"])
        state = learner.optimizer.state_dict()
        params = [p for group in state["param_groups"] for p in group["params"]]
        state["state"] = {p: {k: tensors[f"adam_{p}_{k}"] for k in ("step", "exp_avg", "exp_avg_sq")}
                          for p in params if f"adam_{p}_step" in tensors}  # fmt: skip
        learner.optimizer.load_state_dict(state)
        for rng, s in zip(learner.rngs, meta["rngs"], strict=True):
            rng.bit_generator.state = s
        for rng, s in zip(learner.sample_rngs, meta["sample_rngs"], strict=True):
            rng.bit_generator.state = s
        learner.averaged = meta["averaged"]
        if learner.averaged:
            for i, total in enumerate(learner.parameter_sums):
                total.copy_(tensors[f"sum_{i}"])
        learner.export_stats = [tuple(s) for s in meta["export_stats"]]
        for i, snapshot in enumerate(learner.oracle_parameters):
            snapshot.copy_(tensors[f"oracle_{i}"])
        learner.oracle_return = tensors["oracle_return"].clone()
        learner.oracle_iteration = meta["oracle_iteration"]
        learner.oracle_stats = [tuple(s) for s in meta["oracle_stats"]]
        learner.iteration = meta["iteration"]
        # None: unknown (checkpoints from before the commit was recorded, or no git checkout)
        learner.project_commits = meta.get("project_commits", [None])
        if (current := project_commit()) != learner.project_commits[-1]:
            learner.project_commits.append(current)
        return learner


def expert_normalization(
    demos: Demonstrations, indices: tuple[int, ...] | None
) -> dict[str, tuple[float, ...]]:
    """RewardSpec's obs_mean and obs_std from the expert's states; std 1 where the expert holds
    an entry constant (e.g. contact forces of bodies that never touch the floor), so that an
    agent's value there is not blown up by a near-zero std."""
    states = demos.observations.reshape(-1, demos.observations.shape[-1]).astype(np.float64)
    if indices is not None:
        states = states[:, list(indices)]
    mean, std = states.mean(0), states.std(0)
    std = np.where(std < 1e-6, 1.0, std)
    return {"obs_mean": tuple(map(float, mean)), "obs_std": tuple(map(float, std))}
