"""Does a run go at the speed of its parts? Env steps per second per learner, in one run.

For one learner and a population of 4, at one torch thread, on Custom-Ant with the default SAC
and ML-IRL settings (C++ kernel, (64, 64) SAC, (128, 128) reward on all 111 entries):

  (a) the environment alone: ``SAC.step_envs`` with random actions (every member's env);
  (b) the SAC update alone, the replay buffer pre-filled with 125,000 transitions per member
      (the mean buffer of a ``quick`` ML-IRL run);
  (c) the same update on a learned reward: the relabelling of new transitions (one reward call
      per ``RELABEL_BLOCK`` steps, as ``SAC.learn`` does) and of the whole buffer that each ML-IRL
      iteration (2,500 steps) begins with, amortized over its steps;
  (d) ML-IRL iterations as a ``quick`` data-transfer run makes them in Disabled-Ant:
      ``MLIRL.step`` (SAC phase, reward gradient, metrics), with one evaluation and one
      checkpoint amortized over the 10 iterations between two of them;

all in learner-steps/s (a population's step serves all its members), and the component bound
1 / (1/a + 1/c): a run cannot step faster than the env and the update it needs, one after the
other. ``pipeline_vs_bound`` = d / bound; ``relabel_cost`` = b / c - 1 (what the learned reward
adds to an update).

Run: ``python bench/pipeline.py [--seconds S]``. The last line is one JSON object.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import tempfile
import time
from pathlib import Path

import numpy as np
import torch
from sac import rate  # bench/sac.py: calls per second, after a warm-up

FILLED = 125_000


def filled_agent(members: int):
    from transfer.rl.sac import SAC, SACConfig

    agent = SAC("custom_ant", list(range(members)), SACConfig(buffer_size=FILLED + 10_000))
    rng = np.random.default_rng(0)
    buf = agent.buffer
    for name in ("observations", "next_observations"):
        getattr(buf, name)[:, :FILLED] = rng.standard_normal((members, FILLED, agent.obs_dim))
    buf.actions[:, :FILLED] = rng.uniform(-1, 1, (members, FILLED, agent.act_dim))
    buf.position = buf.size = FILLED
    return agent


def learned_reward(members: int):
    from rewards import nets
    from transfer.learners.config import LearnerConfig

    cfg = LearnerConfig()
    spec = nets.RewardSpec(
        inputs="state", obs_dim=111, act_dim=8, hidden=cfg.reward_hidden, clamp=cfg.reward_clamp
    )
    weights, biases = nets.init_parameters(spec, torch.Generator().manual_seed(0), members)

    def reward_fn(batch):
        return nets.forward(spec, weights, biases, batch.observations)

    return reward_fn


ROUNDS = 8
"""(b) and (c) are timed in alternating short windows and each is the median of its windows, so
that a load elsewhere on the machine falls on both alike"""


def components(members: int, seconds: float) -> dict[str, float]:
    from transfer.rl.sac import RELABEL_BLOCK

    agent = filled_agent(members)
    env = rate(lambda: agent.step_envs(random=True), seconds)
    reward_fn = learned_reward(members)

    pending = 0

    def relabelled_update():  # as SAC.learn does it: new transitions in blocks
        nonlocal pending
        pending += 1
        if pending == RELABEL_BLOCK:
            agent.buffer.relabel_newest(reward_fn, pending)
            pending = 0
        agent.update(learned=True, newest_left_out=pending)

    windows = [
        (rate(agent.update, seconds / ROUNDS), rate(relabelled_update, seconds / ROUNDS))
        for _ in range(ROUNDS)
    ]
    update, per_step = (float(np.median(column)) for column in zip(*windows, strict=True))
    start = time.perf_counter()
    agent.buffer.relabel(reward_fn, 0, FILLED)
    full = time.perf_counter() - start
    with_reward = 1 / (1 / per_step + full / 2_500)
    return {
        "env": env,
        "update": update,
        "update_learned_reward": with_reward,
        "full_relabel_s": full,
    }


def pipeline(members: int) -> dict[str, float]:
    """Learner-steps/s of ML-IRL iterations as a ``quick`` data-transfer run makes them: the
    second and third iterations of ``MLIRL.step`` (SAC phase, reward gradient, metrics), plus
    one evaluation (5 episodes per member and policy mode) and one checkpoint with its replay
    buffer, each amortized over the 10 iterations between two of them."""
    from transfer.common.rollouts import EVAL_SEED
    from transfer.experiments.config import BUDGETS, DEFAULT_DEMOS
    from transfer.experiments.folders import load_demos
    from transfer.experiments.stages import evaluate_members
    from transfer.learners.ml_irl import MLIRL

    budget = BUDGETS["quick"]
    learner = MLIRL("disabled_ant", load_demos(str(DEFAULT_DEMOS), 1), list(range(members)))
    learner.step()
    start = time.perf_counter()
    learner.step()
    learner.step()
    iterations = time.perf_counter() - start
    start = time.perf_counter()
    evaluate_members(learner.agent, "disabled_ant", budget.curve_episodes, seed=EVAL_SEED)
    evaluation = time.perf_counter() - start
    with tempfile.TemporaryDirectory() as folder:
        start = time.perf_counter()
        learner.save(Path(folder) / "checkpoint")
        checkpoint = time.perf_counter() - start
    per_iteration = (
        iterations / 2
        + evaluation / budget.irl_eval_every
        + checkpoint / budget.irl_checkpoint_every
    )
    return {
        "pipeline": budget.sac_steps * members / per_iteration,
        "evaluation_s": evaluation,
        "checkpoint_s": checkpoint,
        "iteration_s": iterations / 2,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seconds", type=float, default=8.0, help="per component measurement")
    args = parser.parse_args()
    torch.set_num_threads(1)
    torch.set_flush_denormal(True)
    results = {}
    for members in (1, 4):
        parts = components(members, args.seconds)
        # learner-steps/s: a population's env step and update serve every member at once
        a, b, c = (parts[k] * members for k in ("env", "update", "update_learned_reward"))
        bound = 1 / (1 / a + 1 / c)
        run = pipeline(members)
        d = run["pipeline"]
        row = {
            "env_steps_per_s": a,
            "update_per_s": b,
            "update_learned_reward_per_s": c,
            "component_bound": bound,
            "pipeline_per_s": d,
            "pipeline_vs_bound": d / bound,
            "relabel_cost": b / c - 1,
            "full_relabel_s": parts["full_relabel_s"],
            **{k: v for k, v in run.items() if k != "pipeline"},
        }
        results[f"members_{members}"] = row
        print(
            f"{members} learner(s), learner-steps/s: env {a:,.0f}, update {b:,.0f}, with learned reward "
            f"{c:,.0f} (+{row['relabel_cost']:.0%}), bound {bound:,.0f}, ML-IRL as the pipeline runs it "
            f"{d:,.0f} = {row['pipeline_vs_bound']:.2f} of the bound",
            flush=True,
        )
    results["machine"] = (
        f"{os.cpu_count()} cores, {platform.processor() or platform.machine()}, torch {torch.__version__}, 1 thread"
    )
    print(json.dumps(results))


if __name__ == "__main__":
    main()
