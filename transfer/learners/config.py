"""The settings of a learner around SAC, one dataclass for every method (each reads its own)."""

from __future__ import annotations

from dataclasses import dataclass, field

from transfer.errors import check_settings
from transfer.rl.sac import SACConfig

#: Where a reward gradient's agent samples come from (``LearnerConfig.agent_samples``).
AGENT_SAMPLES = ("replay", "fresh")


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
    """hidden layers of the reward network (and of a method's extra networks); none, ``()``,
    for a reward linear in its inputs, which can pay for an entry's mean but not for how far
    it swings about it"""
    reward_steps: int = 1
    """Adam steps of the reward (and of a method's extra networks) per iteration, all on the
    iteration's samples, the loss re-evaluated before each: ML-IRL's reference takes one; the
    adversarial methods' own implementations train their discriminators for several"""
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
                "reward_hidden: layers of at least one unit each": any(
                    size < 1 for size in self.reward_hidden
                ),
                "reward_steps: at least 1": self.reward_steps < 1,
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
