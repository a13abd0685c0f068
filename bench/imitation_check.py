"""Cross-check BC and GAIL against the maintained ``imitation`` library on Pendulum-v1.

One SAC expert (this project's) gives the demonstrations; this project's BC and GAIL and
``imitation``'s BC and GAIL (its SB3 PPO generator, rl-zoo's Pendulum settings) learn from the
same episodes, and every policy is scored on the true reward over the same number of episodes.
``imitation`` 1.0.1 pins ``gymnasium~=0.29`` and ``stable-baselines3~=2.2.1`` (and pulls
datasets, sacred, tensorboard...), so it never enters the project's environment: the script
builds ``.venv-imitation`` for it (once) and passes demonstrations and results as plain files
(``.npz`` in, JSON out). Pendulum-v1 is the same task in both gymnasium versions.

    python bench/imitation_check.py [--gail-steps 200000] [--out runs/imitation-check]

The last line is one JSON object with every method's mean return and the expert's.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
VENV = ROOT / ".venv-imitation"
ENV = "Pendulum-v1"

# Runs inside .venv-imitation: reads demos.npz, writes imitation.json.
IMITATION_SIDE = r"""
import json, sys
import numpy as np
from imitation.algorithms import bc
from imitation.algorithms.adversarial.gail import GAIL
from imitation.data.types import Trajectory
from imitation.rewards.reward_nets import BasicRewardNet
from imitation.util.networks import RunningNorm
from imitation.util.util import make_vec_env
from stable_baselines3 import PPO
from stable_baselines3.common.evaluation import evaluate_policy

folder, gail_steps, episodes, seed = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4])
data = np.load(f"{folder}/demos.npz")
trajectories = [Trajectory(obs=np.concatenate([o, n[-1:]]), acts=a, infos=None, terminal=True)
                for o, a, n in zip(data["observations"], data["actions"], data["next_observations"])]
rng = np.random.default_rng(seed)
venv = make_vec_env("Pendulum-v1", rng=rng, n_envs=4)
results = {}
cloner = bc.BC(observation_space=venv.observation_space, action_space=venv.action_space,
               demonstrations=trajectories, rng=rng)
cloner.train(n_epochs=200)
results["bc"] = evaluate_policy(cloner.policy, venv, episodes)[0]
generator = PPO("MlpPolicy", venv, n_steps=1024, gae_lambda=0.95, gamma=0.9, n_epochs=10, ent_coef=0.0,
                learning_rate=1e-3, clip_range=0.2, use_sde=True, sde_sample_freq=4, seed=seed)
reward_net = BasicRewardNet(venv.observation_space, venv.action_space, normalize_input_layer=RunningNorm)
trainer = GAIL(demonstrations=trajectories, demo_batch_size=500, gen_replay_buffer_capacity=4096,
               n_disc_updates_per_round=4, venv=venv, gen_algo=generator, reward_net=reward_net)
trainer.train(gail_steps)
results["gail"] = evaluate_policy(generator, venv, episodes)[0]
json.dump({k: float(v) for k, v in results.items()}, open(f"{folder}/imitation.json", "w"))
"""


def imitation_venv() -> Path:
    """``.venv-imitation`` with imitation 1.0.1 and the CPU torch of this machine (built once)."""
    python = VENV / "bin" / "python"
    if not python.exists():
        subprocess.run([sys.executable, "-m", "venv", str(VENV)], check=True)
        subprocess.run(
            [str(python), "-m", "pip", "install", "-q", "torch==2.13.0", "imitation==1.0.1"],
            check=True,
        )
    return python


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--expert-steps", type=int, default=20_000, help="SAC steps of the expert")
    parser.add_argument("--demo-episodes", type=int, default=5)
    parser.add_argument("--gail-steps", type=int, default=200_000, help="env steps of each GAIL")
    parser.add_argument("--episodes", type=int, default=20, help="evaluation episodes per policy")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=Path("runs/imitation-check"))
    args = parser.parse_args()
    torch.set_num_threads(1)
    from transfer.common.rollouts import collect, evaluate
    from transfer.learners import BC, GAIL
    from transfer.learners.base import LearnerConfig
    from transfer.rl.sac import SAC, SACConfig

    args.out.mkdir(parents=True, exist_ok=True)
    started = time.time()
    ours_file = args.out / "ours.json"
    settings = {k: v for k, v in vars(args).items() if k != "out"}
    cached = json.loads(ours_file.read_text()) if ours_file.exists() else {}
    if cached.get("settings") == settings:  # this project's half is done: only imitation's is left
        results = cached["results"]
    else:
        expert = SAC(ENV, [args.seed], SACConfig(learning_starts=1_000)).learn(args.expert_steps)
        demos = collect(expert.policy(0), ENV, args.demo_episodes, seed=10_000 + args.seed)
        np.savez(
            args.out / "demos.npz",
            observations=demos.observations,
            actions=demos.actions,
            next_observations=demos.next_observations,
        )
        results = {
            "expert": float(evaluate(expert.policy(0), ENV, args.episodes, seed=20_000).mean())
        }

        sac = SACConfig(learning_starts=1_000)
        cloner = BC(ENV, demos, [args.seed], LearnerConfig(bc_steps=100, sac=sac)).learn(200)
        results["bc (this project)"] = float(
            evaluate(cloner.policy(0), ENV, args.episodes, seed=20_000).mean()
        )
        iterations = args.gail_steps // 1_000
        gail = GAIL(
            ENV,
            demos,
            [args.seed],
            LearnerConfig(
                iterations=iterations, sac_steps=1_000, agent_episodes=5, reward_lr=3e-4, sac=sac
            ),
        )
        gail.learn(iterations)
        results["gail (this project)"] = float(
            evaluate(gail.policy(0), ENV, args.episodes, seed=20_000).mean()
        )
        ours_file.write_text(json.dumps({"settings": settings, "results": results}))

    python = imitation_venv()
    subprocess.run(
        [
            str(python),
            "-c",
            IMITATION_SIDE,
            str(args.out),
            str(args.gail_steps),
            str(args.episodes),
            str(args.seed),
        ],
        check=True,
        env={**os.environ, "OMP_NUM_THREADS": "1"},
    )
    theirs = json.loads((args.out / "imitation.json").read_text())
    results |= {"bc (imitation 1.0.1)": theirs["bc"], "gail (imitation 1.0.1, PPO)": theirs["gail"]}
    summary = {
        "env": ENV,
        "demo_episodes": args.demo_episodes,
        "gail_env_steps": args.gail_steps,
        "evaluation_episodes": args.episodes,
        "mean_return": results,
        "wall_time_min": round((time.time() - started) / 60, 1),
        "date": time.strftime("%Y-%m-%d"),
        "machine": f"{os.cpu_count()} cores, {platform.machine()}, CPU, 1 thread",
    }
    for name, value in results.items():
        print(f"{name:32s} {value:9.1f}")
    (args.out / "summary.json").write_text(json.dumps(summary, indent=2))
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
