"""IQ-Learn (Garg et al. 2021), online, with SAC's actor: inverse soft-Q learning.

The critic is the learner. SAC's soft Bellman loss is replaced by IQ-Learn's (chi^2 divergence,
the "value" form, over expert transitions E and SAC's replay transitions A), for each twin Q_k:

    y(s, a, s') = Q_k(s, a) - gamma V'(s'),   V'(s) = min_j Qtarg_j(s, a~) - alpha log pi(a~|s)
    L_Q = -mean_E y  +  mean_{E u A} (V(s) - gamma V'(s'))  +  1/(4 alpha_chi2) mean_{E u A} y^2

with V(s) = min_j Q_j(s, a~) - alpha log pi(a~|s), a~ ~ pi(.|s), differentiable in the critics,
and an expert minibatch of SAC's batch size drawn per update. The actor and the temperature
train as in SAC, against these critics. The reward that Q implies is r(s, a) = Q(s, a) -
gamma V'(s'); the registry holds MLPs of s (or (s, a)), so each iteration's reward step
distils it: the reward network regresses on r(s_t, a_t) over the transitions of the iteration's
expert and agent episodes,

    L_r = mean_{E u A} (r_theta(s_t) - (min_k Q_k(s_t, a_t) - gamma V'(s_{t+1})))^2,

and r_theta is what is exported (a state-only r_theta learns E[Q - gamma V' | s]); the
targets' V' averages ``VALUE_SAMPLES`` policy samples per state.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from rewards.nets import mlp
from transfer.learners.base import RewardLearner, Samples
from transfer.rl.buffers import Batch
from transfer.rl.sac import CriticView

VALUE_SAMPLES = 16
"""policy samples a~ per state in the reward targets' V'(s') (one sample is too noisy to fit)"""


class IQLearn(RewardLearner):
    method = "iq_learn"

    def sac_phase(self) -> None:
        self.agent.learn(self.config.sac_steps, critic_loss=self.critic_loss)

    def _expert_minibatch(self, size: int) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(s, a, s') of ``size`` expert transitions per member, (N, size, .), actions in
        [-1, 1]; member i's from its own sample stream."""
        flat = self.demos.observations.shape[0] * self.demos.observations.shape[1]
        picks = np.stack([rng.integers(flat, size=size) for rng in self.sample_rngs])

        def take(array: np.ndarray) -> torch.Tensor:
            return torch.from_numpy(array.reshape(flat, -1)[picks])

        obs, next_obs = take(self.demos.observations), take(self.demos.next_observations)
        actions = torch.from_numpy(
            self.agent.unit_actions(self.demos.actions.reshape(flat, -1)[picks])
        )
        return obs, actions, next_obs

    def critic_loss(self, view: CriticView, batch: Batch) -> torch.Tensor:
        """IQ-Learn's L_Q per member (N,), summed over the twin critics."""
        obs_e, act_e, next_e = (
            t.to(batch.observations.device)
            for t in self._expert_minibatch(batch.observations.shape[1])
        )
        gamma = view.gamma
        next_value_e = view.target_value(next_e)
        next_value_a = view.target_value(batch.next_observations) * (1.0 - batch.terminated)
        y_e = view.q(obs_e, act_e) - gamma * next_value_e  # (2, N, B)
        y_a = view.q(batch.observations, batch.actions) - gamma * next_value_a
        value_gap = torch.cat(
            (
                view.value(obs_e) - gamma * next_value_e,
                view.value(batch.observations) - gamma * next_value_a,
            ),
            dim=-1,
        ).mean(-1)
        chi2 = torch.cat((y_e, y_a), dim=-1).square().mean(-1) / (4 * self.config.chi2_alpha)
        return (-y_e.mean(-1) + chi2).sum(0) + value_gap

    def _implied_rewards(self, obs: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """min_k Q_k(s_t, a_t) - gamma V'(s_{t+1}) along episodes: obs (N, E, T, obs_dim),
        actions (N, E, T, act_dim) -> (N, E, T - 1), without gradient."""
        agent, (n, e, t) = self.agent, obs.shape[:3]
        with torch.no_grad():
            s = obs[:, :, :-1].reshape(n, -1, obs.shape[-1])
            a = actions[:, :, :-1].reshape(n, -1, actions.shape[-1])
            x = torch.cat((s, a), -1)
            q = mlp(agent.critic.views, torch.cat((x, x))).view(2, n, -1).amin(0)
            s_next = obs[:, :, 1:].reshape(n, -1, obs.shape[-1]).repeat(1, VALUE_SAMPLES, 1)
            pi = agent._policy_sample(s_next)
            x_next = torch.cat((s_next, pi.action), -1)
            q_next = mlp(agent.critic_target.views, torch.cat((x_next, x_next))).view(2, n, -1)
            alpha = agent.log_alpha.exp()[:, None]
            value = (q_next.amin(0) - alpha * pi.log_prob).view(n, VALUE_SAMPLES, -1).mean(1)
            return (q - agent.config.gamma * value).view(n, e, t - 1)

    def loss(self, samples: Samples) -> tuple[torch.Tensor, dict[str, Any]]:
        target_e = self._implied_rewards(samples.expert_obs, samples.expert_actions)
        target_a = self._implied_rewards(samples.agent_obs, samples.agent_actions)
        error = torch.cat(
            (
                (samples.r_expert[:, :, :-1] - target_e).flatten(1),
                (samples.r_agent[:, :, :-1] - target_a).flatten(1),
            ),
            dim=1,
        )
        return error.square().mean(1), {
            "implied_reward_expert": target_e.mean((1, 2)).tolist(),
            "implied_reward_agent": target_a.mean((1, 2)).tolist(),
        }
