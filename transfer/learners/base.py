"""What every method that learns a reward around SAC shares, and the protocol every learner keeps.

Each iteration k, for every member (seed) of the population at once:

    Policy update:  pi_{k+1} <- ``sac_steps`` warm-started SAC steps on the method's SAC reward
                    under theta_k (every stored transition relabelled once per phase, buffer kept).
    Agent samples:  trajectories tau_A of pi_{k+1}: the last episodes SAC collected, or fresh
                    rollouts (``agent_samples``).
    Expert samples: trajectories tau_E drawn from the demonstrations.
    Reward update:  one Adam step on the method's loss L(theta; tau_E, tau_A) (``RewardLearner.loss``),
                    plus an optional gradient penalty lambda mean_s ||grad_s r(s)||^2 over the
                    states of tau_E and tau_A (``reward_grad_penalty``) and an optional level
                    penalty mu (mean_s r(s))^2 over the same states (``reward_level_penalty``).
                    ML-IRL's loss E_A[sum_t r] - E_E[sum_t r] does not change when a constant
                    is added to r (both sums run over T steps), so the reward's level is free and
                    drifts; the level penalty pins it near 0, away from the output clamp, and
                    spares SAC's critic the chase of a moving level (it changes no ranking).

A method is its loss (and, for the adversarial ones, the reward SAC trains on and the extra
networks its loss needs); everything else lives here: the population of reward networks
r_theta(s) (or r_theta(s, a)), the optional input normalization, the read-outs, checkpoints and
the registry.

Read-outs (``READOUTS``): one training run keeps every candidate reward a user might export, so
that they are compared on the very same run (a paired comparison, at the cost of one run):

    last          theta_K, the final iteration's reward;
    average       the mean of theta_k over the last ``average_window`` of the ``iterations``
                  (until the window starts, theta_k itself);
    standardized  theta_K's r' = (r - m) / s, m and s over the last gradient's expert and agent
                  states: a learned reward has no scale of its own, and the learner that reuses
                  it is not scale-invariant;
    closest       theta_k of the iteration whose SAC phase brought the agent's states closest
                  to the expert's: the energy distance between the two (``state_distance``) on
                  the reward's inputs, each scaled by the expert's spread. It needs no true
                  reward and no expert action (in data transfer the expert's actions are the
                  other robot's). The agent pi_{k+1} of that iteration is kept too: a data
                  transfer's second agent read-out;
    oracle        theta_k of the iteration whose SAC phase reached the best true return (the
                  reference code's pick). Selecting by the true return is what a user without
                  the true reward cannot do: a labelled comparison, never a headline.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any, ClassVar, Protocol

import numpy as np
import torch
from tqdm import tqdm

from rewards import nets, storage
from rewards.nets import RewardNet, RewardSpec
from rewards.registry import Artifact, Registry, project_commit
from transfer.analysis.agreement import step_correlation
from transfer.common.rollouts import Demonstrations, collect
from transfer.common.structs import from_dict
from transfer.errors import ConfigError, check_settings
from transfer.rl.buffers import Batch
from transfer.rl.policy import Policy
from transfer.rl.sac import SAC, SACConfig

#: Second words of the ``np.random.default_rng([seed, STREAM])`` streams of a member.
EXPERT_STREAM, FRESH_STREAM = 1, 2
#: What a learner can export (see the module docstring); ``last`` is the default.
READOUTS = ("last", "average", "standardized", "closest", "oracle")
#: Where a reward gradient's agent samples come from (``LearnerConfig.agent_samples``).
AGENT_SAMPLES = ("replay", "fresh")
#: Reward and extra networks are initialized from ``seed * NET_SEED_STRIDE + k``, k = 1, 2, ...
NET_SEED_STRIDE = 7919


@dataclass
class LearnerConfig:
    """Settings of a learner around SAC; defaults follow ML-IRL's reference configuration."""

    iterations: int = 500
    """reward updates K"""
    sac_steps: int = 2_500
    """env steps (each with ``sac.updates_per_step`` SAC updates) per iteration and learner"""
    agent_episodes: int = 5
    """agent trajectories per reward gradient"""
    agent_samples: str = "replay"
    """where they come from: 'replay', the last ``agent_episodes`` episodes SAC collected;
    'fresh', that many new episodes of the updated stochastic policy, kept out of the replay
    buffer (the ML-IRL reference code draws 10)"""
    expert_episodes: int = 1
    """expert trajectories per reward gradient, sampled from the demonstrations"""
    reward_inputs: str = "state"
    """'state' for r(s), 'state_action' for r(s, a)"""
    reward_hidden: tuple[int, ...] = (128, 128)
    """hidden layers of the reward network (and of a method's extra networks)"""
    reward_lr: float = 1e-4
    """Adam step size of the reward (and of a method's extra networks)"""
    reward_weight_decay: float = 1e-3
    """L2 penalty of the reward's Adam"""
    reward_clamp: float | None = 10.0
    """reward outputs are clamped to [-clamp, clamp]"""
    reward_grad_penalty: float = 0.0
    """lambda of the gradient penalty lambda mean_s ||grad_s r(s)||^2 over each gradient's expert
    and agent states, per member (0: none)"""
    reward_level_penalty: float = 0.0
    """mu of the level penalty mu (mean_s r(s))^2 over each gradient's expert and agent states,
    per member (0: none): the one direction ML-IRL's loss leaves free"""
    reward_input_norm: bool = False
    """feed the reward (x - mean) / std of its entries over the expert's states (entries that the
    expert holds constant are only shifted)"""
    average_window: int = 10
    """the ``average`` read-out: the mean of the reward's parameters over this many last
    iterations (at most ``iterations``)"""
    obs_indices: tuple[int, ...] | None = None
    """observation entries the reward reads (None: all)"""
    estimator_discount: float | None = None
    """ML-IRL: None, the undiscounted estimator (the reference code); a gamma, the paper's eq. (7)"""
    divergence: str = "fkl"
    """f-IRL: the f-divergence between state marginals, 'fkl' (the paper's row), 'rkl' or 'js'"""
    shaping_gamma: float = 0.99
    """AIRL: gamma of the shaping term gamma h(s') - h(s)"""
    chi2_alpha: float = 0.5
    """IQ-Learn: alpha of the chi^2 regularizer 1/(4 alpha) E[(Q(s, a) - gamma V(s'))^2]"""
    bc_steps: int = 100
    """BC: Adam steps per iteration"""
    bc_batch_size: int = 256
    """BC: expert (s, a) pairs per step"""
    sac: SACConfig = field(default_factory=lambda: SACConfig(learning_starts=500))
    """the inner SAC (one random episode first, as in the ML-IRL reference)"""

    def check(self, obs_dim: int | None = None, prefix: str = "learner.") -> None:
        """Raise ``ConfigError`` for a setting out of its range (``obs_indices`` against
        ``obs_dim`` when given), before anything is built."""
        indices = self.obs_indices
        check_settings(
            prefix,
            {
                "iterations: at least 1": self.iterations < 1,
                "sac_steps: at least 1": self.sac_steps < 1,
                "agent_episodes: at least 1": self.agent_episodes < 1,
                "agent_samples: 'replay' or 'fresh'": self.agent_samples not in AGENT_SAMPLES,
                "expert_episodes: at least 1": self.expert_episodes < 1,
                "reward_inputs: 'state' or 'state_action'": self.reward_inputs
                not in ("state", "state_action"),
                "reward_hidden: at least one layer, each of at least one unit": not self.reward_hidden
                or min(self.reward_hidden) < 1,
                "reward_lr: positive": not self.reward_lr > 0,
                "reward_weight_decay: at least 0": not self.reward_weight_decay >= 0,
                "reward_clamp: positive, or null for none": self.reward_clamp is not None
                and not self.reward_clamp > 0,
                "reward_grad_penalty: at least 0": not self.reward_grad_penalty >= 0,
                "reward_level_penalty: at least 0": not self.reward_level_penalty >= 0,
                "average_window: at least 1": self.average_window < 1,
                "obs_indices: distinct entries of the observation": indices is not None
                and (
                    not indices
                    or len(set(indices)) != len(indices)
                    or min(indices) < 0
                    or (obs_dim is not None and max(indices) >= obs_dim)
                ),
                "estimator_discount: in (0, 1], or null for none": self.estimator_discount
                is not None
                and not 0 < self.estimator_discount <= 1,
                "shaping_gamma: in (0, 1]": not 0 < self.shaping_gamma <= 1,
                "chi2_alpha: positive": not self.chi2_alpha > 0,
                "bc_steps: at least 1": self.bc_steps < 1,
                "bc_batch_size: at least 1": self.bc_batch_size < 1,
            },
            self,
        )
        self.sac.check(prefix + "sac.")


@dataclass(frozen=True)
class Samples:
    """One reward gradient's data, per member: E_a agent and E_e expert episodes of T steps.

    ``r_agent`` and ``r_expert`` are the current reward on them, differentiable in theta."""

    agent_obs: torch.Tensor  # (N, E_a, T, obs_dim)
    agent_actions: torch.Tensor  # (N, E_a, T, act_dim), in [-1, 1]
    agent_true: torch.Tensor  # (N, E_a, T): the true reward
    expert_obs: torch.Tensor  # (N, E_e, T, obs_dim)
    expert_actions: torch.Tensor  # (N, E_e, T, act_dim)
    r_agent: torch.Tensor  # (N, E_a, T)
    r_expert: torch.Tensor  # (N, E_e, T)


class Learner(Protocol):
    """What the pipelines need of a method: built from an env id, demonstrations, seeds and a
    config; ``step`` runs one iteration for every member; ``agent`` holds the member policies."""

    method: ClassVar[str]
    learns_reward: ClassVar[bool]
    agent: SAC
    iteration: int

    @classmethod
    def check_config(
        cls, config: LearnerConfig, obs_dim: int | None = None, horizon: int | None = None
    ) -> None: ...

    def step(self) -> dict[str, Any]: ...

    def learn(
        self, iterations: int, *, log=None, progress: bool = False, on_iteration=None
    ) -> Learner: ...

    def policy(self, member: int = 0) -> Policy: ...

    def save(self, directory: Path, with_buffer: bool = True) -> None: ...


class PopulationNet:
    """N independent MLPs of one ``RewardSpec`` (one per member), parameters stacked on dim 0."""

    def __init__(self, spec: RewardSpec, seeds: list[int], offset: int) -> None:
        self.spec = spec
        per_member = [
            nets.init_parameters(spec, torch.Generator().manual_seed(s * NET_SEED_STRIDE + offset))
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

    @property
    def parameters(self) -> list[torch.Tensor]:
        return [*self.weights, *self.biases]

    def __call__(self, obs: torch.Tensor, actions: torch.Tensor | None = None) -> torch.Tensor:
        """obs (N, ..., obs_dim) [, actions (N, ..., act_dim)] -> (N, ...)."""
        n, shape = obs.shape[0], obs.shape[:-1]
        flat_obs = obs.reshape(n, -1, obs.shape[-1])
        flat_act = None if actions is None else actions.reshape(n, -1, actions.shape[-1])
        return nets.forward(self.spec, self.weights, self.biases, flat_obs, flat_act).reshape(shape)

    def tensors(self, prefix: str) -> dict[str, torch.Tensor]:
        return {f"{prefix}{i}": p for i, p in enumerate(self.parameters)}

    def load_tensors(self, prefix: str, tensors: dict[str, torch.Tensor]) -> None:
        with torch.no_grad():
            for i, p in enumerate(self.parameters):
                p.copy_(tensors[f"{prefix}{i}"])


class BestSnapshot:
    """Per member, a copy of some parameter tensors (each (N, ...)) as they were at the
    iteration that scored highest so far by one measure (the true return, closeness to the
    expert's states), with that score and iteration."""

    def __init__(self, tensors: list[torch.Tensor]) -> None:
        self.tensors = [t.detach().clone() for t in tensors]
        self.score = torch.full((len(tensors[0]),), -math.inf)
        self.iteration = [0] * len(tensors[0])

    @torch.no_grad()
    def offer(self, scores: torch.Tensor, tensors: list[torch.Tensor], iteration: int) -> None:
        """Keep member i's ``tensors`` if ``scores[i]`` (N,) beats its best so far."""
        for i in np.flatnonzero((scores > self.score).numpy()):
            for snapshot, t in zip(self.tensors, tensors, strict=True):
                snapshot[i] = t[i]
            self.score[i], self.iteration[i] = scores[i], iteration

    def state(self, prefix: str) -> tuple[dict[str, torch.Tensor], dict[str, Any]]:
        tensors = {f"{prefix}_{i}": t for i, t in enumerate(self.tensors)}
        return tensors | {f"{prefix}_score": self.score}, {f"{prefix}_iteration": self.iteration}

    def load_state(self, prefix: str, tensors: dict[str, torch.Tensor], meta: dict) -> None:
        for i, snapshot in enumerate(self.tensors):
            snapshot.copy_(tensors[f"{prefix}_{i}"])
        self.score = tensors[f"{prefix}_score"].clone()
        self.iteration = list(meta[f"{prefix}_iteration"])


def state_distance(agent: torch.Tensor, expert: torch.Tensor, most: int = 1000) -> torch.Tensor:
    """Energy distance 2 E|X - Y| - E|X - X'| - E|Y - Y'| between each member's agent states X
    (N, A, D) and expert states Y (N, E, D), every entry scaled by the expert's spread (its std,
    at least 1e-3), on at most ``most`` evenly strided states of each: (N,). Zero when the
    two samples are the same; it grows as the agent's states drift from the expert's."""
    scale = expert.std(1, keepdim=True).clamp_min(1e-3)
    x, y = (t[:, :: max(1, t.shape[1] // most)] / scale for t in (agent, expert))
    return (
        2 * torch.cdist(x, y).mean((1, 2))
        - torch.cdist(x, x).mean((1, 2))
        - torch.cdist(y, y).mean((1, 2))
    )


def on_clamp(rewards: torch.Tensor, clamp: float | None) -> list[float]:
    """Per member, the share of (clamped) rewards (N, ...) that sit on either bound."""
    if clamp is None:
        return [0.0] * rewards.shape[0]
    return (rewards.detach().abs() >= clamp).flatten(1).float().mean(1).tolist()


class RewardLearner:
    """A method that learns a reward around SAC, for a population of seeds (see the module
    docstring). Subclasses set ``method``, implement ``loss`` and, where SAC trains on
    something else than the reward itself, ``sac_reward``; extra networks go in ``self.extra``."""

    method: ClassVar[str] = ""
    learns_reward: ClassVar[bool] = True
    #: Extra networks' names (AIRL's shaping, a discriminator), each a ``PopulationNet``.
    extra_nets: ClassVar[tuple[str, ...]] = ()

    def __init__(
        self,
        env_id: str,
        demos: Demonstrations,
        seeds: list[int],
        config: LearnerConfig | None = None,
    ) -> None:
        self.config = cfg = config or LearnerConfig()
        self.agent = SAC(env_id, seeds, cfg.sac)
        self.n = self.agent.n
        self.horizon = demos.rewards.shape[1]
        self._check(demos)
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
        self.rngs = [np.random.default_rng([seed, EXPERT_STREAM]) for seed in seeds]
        self.sample_rngs = [np.random.default_rng([seed, FRESH_STREAM]) for seed in seeds]
        self.net = PopulationNet(self.spec, list(seeds), offset=1)
        self.weights, self.biases = self.net.weights, self.net.biases
        self.optimizer = torch.optim.Adam(
            self.net.parameters, lr=cfg.reward_lr, weight_decay=cfg.reward_weight_decay
        )
        unclamped = replace(self.spec, clamp=None, inputs="state")  # extra nets read states
        self.extra = {
            name: PopulationNet(unclamped, list(seeds), offset=2 + k)
            for k, name in enumerate(self.extra_nets)
        }
        self.extra_optimizer = (
            torch.optim.Adam(
                [p for net in self.extra.values() for p in net.parameters], lr=cfg.reward_lr
            )
            if self.extra
            else None
        )
        # Running sums of the parameters over the last ``average_window`` iterations.
        self.parameter_sums = [torch.zeros_like(p) for p in self.net.parameters]
        self.averaged = 0
        # Per member: mean and std of the last reward over the last gradient's states.
        self.last_stats = [(0.0, 1.0)] * self.n
        # The picks: theta_k of the best true return (the oracle); theta_k and pi_{k+1} (the
        # actor, the last tensor) of the agent's states closest to the expert's.
        self.oracle = BestSnapshot(self.net.parameters)
        self.closest = BestSnapshot([*self.net.parameters, self.agent.actor.flat])
        self.iteration = 0
        self.env_steps_per_s = float("nan")
        # The code that trains the reward: the commit it started from, and any it was resumed on.
        self.project_commits = [project_commit()]

    @classmethod
    def check_config(
        cls, config: LearnerConfig, obs_dim: int | None = None, horizon: int | None = None
    ) -> None:
        """Raise ``ConfigError`` for settings this method cannot run with (before any work);
        with the episode length ``horizon``, each SAC phase must be whole episodes that hold
        the agent episodes a reward gradient replays."""
        config.check(obs_dim)
        replayed = config.agent_episodes if config.agent_samples == "replay" else 1
        if horizon and (config.sac_steps % horizon or config.sac_steps < replayed * horizon):
            raise ConfigError(
                f"learner.sac_steps={config.sac_steps} (schedule.sac_steps in the pipelines): a "
                f"multiple of the episode length {horizon}, holding the {replayed} agent "
                "episode(s) of each reward gradient"
            )

    def _check(self, demos: Demonstrations) -> None:
        cfg, agent = self.config, self.agent
        limit = agent.envs[0].spec.max_episode_steps
        if limit != self.horizon:
            raise ValueError(
                f"demonstrations have {self.horizon}-step episodes, {agent.env_id} has {limit}"
            )
        if demos.observations.shape[2] != agent.obs_dim:
            raise ValueError(
                f"demonstrations have {demos.observations.shape[2]}-dim observations, "
                f"{agent.env_id} has {agent.obs_dim}"
            )
        if cfg.reward_inputs == "state_action" and demos.actions.shape[2] != agent.act_dim:
            raise ValueError(
                "a state-action reward needs demonstrations with this environment's actions"
            )
        self.check_config(cfg, agent.obs_dim, self.horizon)

    # ----------------------------------------------------------------------------- the method
    def loss(self, samples: Samples) -> tuple[torch.Tensor, dict[str, Any]]:
        """The method's loss per member, (N,), differentiable in the reward (and extra networks);
        and metrics to log (lists of N floats)."""
        raise NotImplementedError

    def sac_reward(self, batch: Batch) -> torch.Tensor:
        """What SAC maximizes, (N, B): by default the reward itself."""
        return self.reward(batch.observations, self._actions(batch.actions))

    # ----------------------------------------------------------------------------- the reward
    def _actions(self, actions: torch.Tensor) -> torch.Tensor | None:
        return actions if self.spec.inputs == "state_action" else None

    def reward(self, obs: torch.Tensor, actions: torch.Tensor | None = None) -> torch.Tensor:
        """Learned rewards of every member: obs (N, ..., obs_dim) -> (N, ...)."""
        return self.net(obs, actions)

    def _inputs(self, obs: torch.Tensor) -> torch.Tensor:
        """The entries of obs (N, E, T, obs_dim) that the reward reads, as (N, E * T, D)."""
        indices = self.spec.obs_indices
        return (obs if indices is None else obs[..., list(indices)]).flatten(1, 2)

    def sac_phase(self) -> None:
        """The policy update of one iteration: ``sac_steps`` SAC steps on ``sac_reward``."""
        self.agent.learn(self.config.sac_steps, reward_fn=self.relabel)

    def relabel(self, batch: Batch) -> torch.Tensor:
        """SAC's reward_fn."""
        with torch.no_grad():
            return self.sac_reward(batch)

    def reward_net(self, member: int = 0) -> RewardNet:
        """Member's current reward."""
        return RewardNet(
            self.spec, [w[member] for w in self.weights], [b[member, 0] for b in self.biases]
        )

    def policy(self, member: int = 0) -> Policy:
        return self.agent.policy(member)

    def closest_policy(self, member: int = 0) -> Policy:
        """The agent of the iteration whose states came closest to the expert's (``READOUTS``)."""
        return self.agent.policy(member, self.closest.tensors[-1])

    def exported_net(self, member: int = 0, readout: str = "last") -> RewardNet:
        """Member's reward as read out by ``readout``, one of ``READOUTS`` (module docstring)."""
        if readout not in READOUTS:
            raise ValueError(f"readout must be one of {', '.join(READOUTS)}, not {readout!r}")
        params = self.net.parameters
        if readout == "average" and self.averaged:
            params = [total / self.averaged for total in self.parameter_sums]
        elif readout == "oracle":
            params = self.oracle.tensors
        elif readout == "closest":
            params = self.closest.tensors[:-1]
        weights, biases = params[: len(self.weights)], params[len(self.weights) :]
        spec = self.spec
        if readout == "standardized":
            shift, scale = self.last_stats[member]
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
        return (
            buffer.observations[:, index].reshape(*shape, -1),
            buffer.actions[:, index].reshape(*shape, -1),
            buffer.rewards[:, index].reshape(shape),
        )

    def _expert_trajectories(self) -> tuple[np.ndarray, np.ndarray]:
        """Expert observations and actions, the actions in SAC's [-1, 1] as the buffer's are."""
        picks = np.stack(
            [rng.choice(self.demos.episodes, self.config.expert_episodes) for rng in self.rngs]
        )
        return self.demos.observations[picks], self.agent.unit_actions(self.demos.actions[picks])

    def _fresh_trajectories(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``agent_episodes`` new episodes of each member's stochastic policy, from its own stream."""
        episodes = []
        for member, rng in enumerate(self.sample_rngs):
            seed, policy = int(rng.integers(2**31)), self.agent.policy(member)
            noise = np.random.default_rng(seed)
            episodes.append(
                collect(
                    lambda o, p=policy, r=noise: p(o, deterministic=False, rng=r),
                    self.agent.env_id,
                    self.config.agent_episodes,
                    seed=seed,
                )
            )
        return tuple(
            np.stack([getattr(e, k) for e in episodes])
            for k in ("observations", "actions", "rewards")
        )

    def _gradient_penalty(self, obs: torch.Tensor, actions: torch.Tensor | None) -> torch.Tensor:
        """mean_s ||grad_s r(s)||^2 per member, obs (N, S, obs_dim) -> (N,), differentiable."""
        obs = obs.detach().requires_grad_(True)
        (grad,) = torch.autograd.grad(self.reward(obs, actions).sum(), obs, create_graph=True)
        return grad.pow(2).sum(-1).mean(-1)

    def _add_penalties_and_pull(
        self, penalties: dict[str, tuple[float, torch.Tensor]]
    ) -> dict[str, list[float]]:
        """Add grad_theta of each weighted penalty, ``name: (weight, penalty (N,))``, to the loss's
        gradients (already in ``.grad``) and return, per member, how hard each term pulls the
        reward's weights: the norms of grad_theta of the loss, of each weight * penalty and of
        Adam's L2 term wd * theta (coupled: it joins the gradient).

        A regularizer acts only as far as its pull compares with the loss's: ML-IRL's loss sums T
        steps, so a lambda or a weight decay that would be strong against a per-state loss can be
        negligible against it."""
        params = self.net.parameters
        loss_grads = [torch.zeros_like(p) if p.grad is None else p.grad.clone() for p in params]

        def norms(tensors: list[torch.Tensor]) -> list[float]:
            squares = sum(t.detach().pow(2).flatten(1).sum(1) for t in tensors)
            return squares.sqrt().tolist()

        pull = {"loss": norms(loss_grads)}
        for name, (weight, penalty) in penalties.items():
            penalty_grads = [torch.zeros_like(p) for p in params]
            if weight:
                grads = torch.autograd.grad((weight * penalty).sum(), params, allow_unused=True)
                for p, total, g in zip(params, penalty_grads, grads, strict=True):
                    if g is not None:
                        total += g
                        p.grad = g if p.grad is None else p.grad + g
            pull[name] = norms(penalty_grads)
        pull["weight_decay"] = norms([self.config.reward_weight_decay * p for p in params])
        return pull

    def step(self) -> dict[str, Any]:
        """One iteration for every member; returns its metrics."""
        cfg = self.config
        started = time.perf_counter()
        self.sac_phase()
        sac_time = time.perf_counter() - started
        trajectories = (
            self._fresh_trajectories()
            if cfg.agent_samples == "fresh"
            else self._agent_trajectories()
        )
        agent_obs, agent_act, agent_true = (torch.from_numpy(a) for a in trajectories)
        expert_obs, expert_act = (torch.from_numpy(a) for a in self._expert_trajectories())
        # the likelihood term of ML-IRL's objective, under the agent SAC just trained: a measure
        # of the iteration that does not look at the true reward
        log_likelihood = self.agent.log_prob(expert_obs.flatten(1, 2), expert_act.flatten(1, 2))
        r_agent = self.reward(agent_obs, self._actions(agent_act))  # (N, E_a, T)
        r_expert = self.reward(expert_obs, self._actions(expert_act))  # (N, E_e, T)
        samples = Samples(
            agent_obs, agent_act, agent_true, expert_obs, expert_act, r_agent, r_expert
        )
        loss, info = self.loss(samples)  # (N,)
        states = torch.cat((agent_obs.flatten(1, 2), expert_obs.flatten(1, 2)), 1)  # (N, S, obs)
        actions = self._actions(torch.cat((agent_act.flatten(1, 2), expert_act.flatten(1, 2)), 1))
        penalty = (
            self._gradient_penalty(states, actions)
            if cfg.reward_grad_penalty
            else torch.zeros(self.n)
        )
        level = (
            self.reward(states, actions).mean(-1)  # (N,): its own graph, the loss's is freed
            if cfg.reward_level_penalty
            else torch.zeros(self.n)
        )
        # the picks: theta_k, under which SAC just reached this return / came this close
        distance = state_distance(self._inputs(agent_obs), self._inputs(expert_obs))  # (N,)
        self.oracle.offer(agent_true.sum(-1).mean(-1), self.net.parameters, self.iteration)
        self.closest.offer(-distance, [*self.net.parameters, self.agent.actor.flat], self.iteration)
        self.optimizer.zero_grad(set_to_none=True)
        if self.extra_optimizer:
            self.extra_optimizer.zero_grad(set_to_none=True)
        loss.sum().backward()
        pull = self._add_penalties_and_pull(
            {
                "grad_penalty": (cfg.reward_grad_penalty, penalty),
                "level_penalty": (cfg.reward_level_penalty, level.pow(2)),
            }
        )
        self.optimizer.step()
        if self.extra_optimizer:
            self.extra_optimizer.step()
        self.iteration += 1
        if self.iteration > cfg.iterations - cfg.average_window:
            with torch.no_grad():
                for total, p in zip(self.parameter_sums, self.net.parameters, strict=True):
                    total += p
            self.averaged += 1
        with torch.no_grad():
            last = self.net(states, actions)  # (N, S)
            self.last_stats = [
                (float(m), float(s))
                for m, s in zip(last.mean(1), last.std(1).clamp_min(1e-6), strict=True)
            ]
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
            "reward_pull": pull,
            "expert_log_likelihood": log_likelihood.mean(1).tolist(),
            # robust to the few expert steps a narrow policy finds very unlikely
            "expert_log_likelihood_median": log_likelihood.median(1).values.tolist(),
            "state_distance": distance.tolist(),
            # where the reward's gradient is zero: its outputs on the clamp (0 without one)
            "expert_on_clamp": on_clamp(r_expert, self.spec.clamp),
            "agent_on_clamp": on_clamp(r_agent, self.spec.clamp),
            "reward_std": [s for _, s in self.last_stats],
            "reward_expert": r_expert.detach().mean((1, 2)).tolist(),
            "reward_agent": r_agent.detach().mean((1, 2)).tolist(),
            # the stochastic policy, as SAC collected (or sampled) them
            "agent_true_return": agent_true.sum(-1).mean(-1).tolist(),
            "learned_true_correlation": correlation,
            "env_steps_per_s": self.env_steps_per_s,
            **info,
        }

    def learn(
        self, iterations: int, *, log=None, progress: bool = False, on_iteration=None
    ) -> RewardLearner:
        """Run ``iterations`` more iterations (continuing from the last call)."""
        return run_iterations(
            self, iterations, log=log, progress=progress, on_iteration=on_iteration
        )

    # ----------------------------------------------------------------------------- export, save, load
    def export(
        self,
        registry: Registry,
        name: str,
        member: int = 0,
        metrics: dict[str, Any] | None = None,
        readout: str = "last",
    ) -> Artifact:
        """Save member's reward, as read out by ``readout``, to the registry as ``name``."""
        env = self.agent.envs[0]
        source_env = {
            "id": self.agent.env_id,
            "observation_shape": list(env.observation_space.shape),
            "action_shape": list(env.action_space.shape),
            "seed": self.agent.seeds[member],
        }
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
        metrics = {**(metrics or {}), "readout": readout}
        if readout == "average":
            metrics["averaged_iterations"] = self.averaged
        if readout == "oracle":
            metrics |= {
                "oracle_selected_by": "best true return of the agent's episodes",
                "oracle_iteration": self.oracle.iteration[member],
                "oracle_true_return": float(self.oracle.score[member]),
            }
        if readout == "closest":
            metrics |= {
                "closest_selected_by": "the agent's states closest to the expert's (energy distance)",
                "closest_iteration": self.closest.iteration[member],
                "state_distance": -float(self.closest.score[member]),
            }
        return registry.save(
            name,
            self.exported_net(member, readout),
            algorithm=self.method,
            config=config,
            source_env=source_env,
            iteration=self.iteration,
            metrics=metrics,
            provenance=provenance,
        )

    def save(self, directory: Path, with_buffer: bool = True) -> None:
        tensors = {f"weight_{i}": w for i, w in enumerate(self.weights)} | {
            f"bias_{i}": b for i, b in enumerate(self.biases)
        }
        for name, net in self.extra.items():
            tensors |= net.tensors(f"{name}_")
        if self.averaged:
            tensors |= {f"sum_{i}": t for i, t in enumerate(self.parameter_sums)}
        oracle, oracle_meta = self.oracle.state("oracle")
        closest, closest_meta = self.closest.state("closest")
        tensors |= oracle | closest
        tensors |= optimizer_tensors("adam", self.optimizer)
        if self.extra_optimizer:
            tensors |= optimizer_tensors("extra_adam", self.extra_optimizer)
        meta = {
            "iteration": self.iteration,
            "config": asdict(self.config),
            "rngs": [r.bit_generator.state for r in self.rngs],
            "sample_rngs": [r.bit_generator.state for r in self.sample_rngs],
            "averaged": self.averaged,
            "last_stats": self.last_stats,
            **oracle_meta,
            **closest_meta,
            "project_commits": self.project_commits,
        }
        save_learner(self, directory, tensors, meta, with_buffer)

    @classmethod
    def load(cls, directory: Path, demos: Demonstrations) -> RewardLearner:
        learner, meta, tensors = open_learner(cls, directory, demos)
        with torch.no_grad():
            for i, w in enumerate(learner.weights):
                w.copy_(tensors[f"weight_{i}"])
            for i, b in enumerate(learner.biases):
                b.copy_(tensors[f"bias_{i}"])
        for name, net in learner.extra.items():
            net.load_tensors(f"{name}_", tensors)
        load_optimizer("adam", learner.optimizer, tensors)
        if learner.extra_optimizer:
            load_optimizer("extra_adam", learner.extra_optimizer, tensors)
        for rng, s in zip(learner.rngs, meta["rngs"], strict=True):
            rng.bit_generator.state = s
        for rng, s in zip(learner.sample_rngs, meta["sample_rngs"], strict=True):
            rng.bit_generator.state = s
        learner.averaged = meta["averaged"]
        if learner.averaged:
            for i, total in enumerate(learner.parameter_sums):
                total.copy_(tensors[f"sum_{i}"])
        learner.last_stats = [tuple(s) for s in meta["last_stats"]]
        learner.oracle.load_state("oracle", tensors, meta)
        learner.closest.load_state("closest", tensors, meta)
        learner.iteration = meta["iteration"]
        learner.project_commits = meta["project_commits"]
        if (current := project_commit()) != learner.project_commits[-1]:
            learner.project_commits.append(current)
        return learner


def optimizer_tensors(prefix: str, optimizer: torch.optim.Adam) -> dict[str, torch.Tensor]:
    """An Adam's state as named tensors (for a safetensors checkpoint)."""
    return {
        f"{prefix}_{key}_{k}": torch.as_tensor(v)
        for key, state in optimizer.state_dict()["state"].items()
        for k, v in state.items()
    }


def load_optimizer(
    prefix: str, optimizer: torch.optim.Adam, tensors: dict[str, torch.Tensor]
) -> None:
    state = optimizer.state_dict()
    params = [p for group in state["param_groups"] for p in group["params"]]
    state["state"] = {
        p: {k: tensors[f"{prefix}_{p}_{k}"] for k in ("step", "exp_avg", "exp_avg_sq")}
        for p in params
        if f"{prefix}_{p}_step" in tensors
    }
    optimizer.load_state_dict(state)


def save_learner(
    learner: Learner,
    directory: Path,
    tensors: dict[str, torch.Tensor],
    meta: dict[str, Any],
    with_buffer: bool,
) -> None:
    """A learner's checkpoint: its SAC in ``sac/``, ``learner.safetensors`` and ``learner.json``
    (written last, with the method's name and the tensors' hash)."""
    directory = Path(directory)
    learner.agent.save(directory / "sac", with_buffer=with_buffer)
    meta = {
        "method": learner.method,
        **meta,
        "tensors_sha256": storage.save_tensors(directory / "learner.safetensors", tensors),
    }
    storage.atomic_write_json(directory / "learner.json", meta)


def open_learner(
    cls: type, directory: Path, demos: Demonstrations
) -> tuple[Any, dict[str, Any], dict[str, torch.Tensor]]:
    """A fresh ``cls`` learner around the checkpoint's SAC, with the checkpoint's meta and tensors
    for the caller to restore the rest from; ``ValueError`` for another method's checkpoint."""
    directory = Path(directory)
    meta = storage.read_json(directory / "learner.json")
    if meta["method"] != cls.method:
        raise ValueError(f"{directory}: a checkpoint of {meta['method']}, not of {cls.method}")
    tensors, _ = storage.load_tensors(directory / "learner.safetensors", meta["tensors_sha256"])
    agent = SAC.load(directory / "sac")
    learner = cls(agent.env_id, demos, agent.seeds, from_dict(LearnerConfig, meta["config"]))
    learner.agent = agent
    return learner, meta, tensors


def run_iterations(
    learner: Learner, iterations: int, *, log=None, progress: bool = False, on_iteration=None
) -> Learner:
    """``iterations`` more ``learner.step()`` calls, each logged and passed to ``on_iteration``."""
    bar = tqdm(
        total=iterations,
        disable=not progress,
        unit="iter",
        dynamic_ncols=True,
        desc=f"{learner.method} {learner.agent.env_id}",
    )
    for _ in range(iterations):
        metrics = learner.step()
        if log:
            log({"event": "learner", "method": learner.method, **metrics})
        if on_iteration:
            on_iteration(learner, metrics)
        bar.update(1)
        postfix = {"loss": f"{np.mean(metrics['loss']):.3g}"} if "loss" in metrics else {}
        if "agent_true_return" in metrics:
            postfix["ret"] = f"{np.mean(metrics['agent_true_return']):.0f}"
        bar.set_postfix(postfix)
    bar.close()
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
