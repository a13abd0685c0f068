"""IQ-Learn's updates per second beside SAC's, for one population, on replay and expert data.

IQ-Learn replaces SAC's losses by its own (``transfer.learners.iq_learn``), with gradients written
out in torch; SAC's own update runs the C++ kernel on a CPU. Both at the pipelines' settings
(obs 111 / act 8 as Custom-Ant, (64, 64), batch 256), a population of ``--members`` learners, one
torch thread, a replay buffer filled with random transitions, only the update timed.

Run: ``python bench/iq_learn.py [--seconds S] [--members N]``. The last line is one JSON object.
"""

from __future__ import annotations

import argparse
import json
import platform

import numpy as np
import torch
from sac import rate  # bench/sac.py: this script's folder is on sys.path

from transfer.common.rollouts import collect
from transfer.learners import IQLearn
from transfer.learners.config import LearnerConfig
from transfer.rl.sac import SACConfig


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seconds", type=float, default=10.0, help="timing window per figure")
    parser.add_argument("--members", type=int, default=3, help="learners in the population")
    args = parser.parse_args()
    torch.set_num_threads(1)
    rng = np.random.default_rng(0)
    demos = collect(lambda obs: rng.uniform(-1, 1, 8), "custom_ant", episodes=1, seed=0)
    learner = IQLearn(
        "custom_ant",
        demos,
        list(range(args.members)),
        LearnerConfig(sac=SACConfig(buffer_size=20_000)),
    )
    agent, buf = learner.agent, learner.agent.buffer
    buf.observations[:] = rng.standard_normal(buf.observations.shape)
    buf.next_observations[:] = rng.standard_normal(buf.next_observations.shape)
    buf.actions[:] = rng.uniform(-1, 1, buf.actions.shape)
    buf.size = buf.capacity
    result = {
        "members": args.members,
        "sac_kernel_learner_updates_per_s": args.members * rate(agent.update, args.seconds),
        "iq_learn_learner_updates_per_s": args.members
        * rate(lambda: agent.update(gradients=learner.gradients), args.seconds),
        "machine": platform.processor() or platform.machine(),
        "torch": torch.__version__,
    }
    result["iq_learn_over_sac_kernel"] = (
        result["iq_learn_learner_updates_per_s"] / result["sac_kernel_learner_updates_per_s"]
    )
    print(json.dumps(result))


if __name__ == "__main__":
    main()
