"""IQ-Learn's critics, iteration by iteration, on Custom-Ant: where the implied reward comes from.

IQ-Learn's reward is what its critics imply, r(s, a) = Q(s, a) - gamma V'(s'). This script
trains one IQ-Learn member (the quick budget's iterations, the torso's 11 reward entries) and
after every iteration prints, over all the expert's transitions (E) and 1,000 of the agent's
replayed ones (A):

    Qe, Qpi_e     min_k Q_k(s_E, a_E) and min_k Q_k(s_E, a~), a~ ~ pi(.|s_E): the critics' level
                  at the expert's states, and whether they rank the expert's action above the
                  policy's;
    Vn_e          V'(s'_E) = min_k Qtarg_k(s'_E, a~') - alpha log pi(a~'|s'_E), one sample;
    y_e, y_a      Q - gamma V' on E and on A: the implied reward, which the loss's expert and
                  chi^2 terms pull to about 2 alpha_chi2 on E and towards 0 on A;
    logpi_e       log pi(a~|s_E); ret, the iteration's true return of the agent.

Its own draws (the replay sample, the policy's samples) come from the agent's generators, so a
run's learner differs from the same settings' ``transfer.irl`` run after the first iteration.

    python bench/iq_learn_critic.py [--iterations 20] [--set learner.sac.alpha=0.001 ...]

One JSON line per iteration.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import torch

from rewards.nets import mlp
from transfer.common.rollouts import Demonstrations
from transfer.experiments.config import FEATURE_SETS, apply_override
from transfer.learners import IQLearn
from transfer.learners.config import LearnerConfig

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--iterations", type=int, default=20)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="a learner setting, as transfer.irl takes it (learner.sac.alpha=0.001)",
    )
    args = parser.parse_args()
    torch.set_num_threads(1)
    demos = Demonstrations.load(ROOT / "assets/experts/custom_ant/demos.safetensors").first(1)
    config = LearnerConfig(iterations=args.iterations, obs_indices=FEATURE_SETS["torso"])
    for item in args.set:
        key, _, value = item.partition("=")
        apply_override(config, key.removeprefix("learner."), value)
    learner = IQLearn("transfer/CustomAnt-v0", demos, [args.seed], config)
    agent, gamma = learner.agent, learner.agent.config.gamma
    obs, act, next_obs = (t[None] for t in learner._expert_transitions)

    def twins(views, s: torch.Tensor, a: torch.Tensor) -> torch.Tensor:
        x = torch.cat((s, a), -1)
        return mlp(views, torch.cat((x, x))).view(2, 1, -1)

    start = time.time()
    for k in range(args.iterations):
        metrics = learner.step()
        with torch.no_grad():
            alpha = float(agent.log_alpha.exp())
            q_e = twins(agent.critic.views, obs, act)
            pi = agent.policy_sample(obs)
            q_pi = twins(agent.critic.views, obs, pi.action)
            pi_next = agent.policy_sample(next_obs)
            v_next = twins(agent.critic_target.views, next_obs, pi_next.action).amin(0)
            v_next = v_next - alpha * pi_next.log_prob
            batch = agent.buffer.sample(1000, agent.torch_gens)
            q_a = twins(agent.critic.views, batch.observations, batch.actions)
            pi_a = agent.policy_sample(batch.next_observations)
            v_a = twins(agent.critic_target.views, batch.next_observations, pi_a.action).amin(0)
            v_a = (v_a - alpha * pi_a.log_prob) * (1 - batch.terminated)
        row = {
            "it": k + 1,
            "t": round(time.time() - start),
            "ret": round(metrics["agent_true_return"][0], 1),
            "alpha": round(alpha, 4),
            "Qe": round(float(q_e.mean()), 1),
            "Qpi_e": round(float(q_pi.amin(0).mean()), 1),
            "logpi_e": round(float(pi.log_prob.mean()), 1),
            "Vn_e": round(float(v_next.mean()), 1),
            "y_e": round(float((q_e - gamma * v_next).mean()), 2),
            "Qa": round(float(q_a.mean()), 1),
            "y_a": round(float((q_a - gamma * v_a).mean()), 2),
        }
        print(json.dumps(row), flush=True)


if __name__ == "__main__":
    main()
