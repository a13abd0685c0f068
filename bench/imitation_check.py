"""Cross-check BC, GAIL and AIRL against the maintained ``imitation`` library on Pendulum-v1.

One SAC expert (this project's) gives the demonstrations; this project's BC, GAIL and AIRL and
``imitation``'s (its SB3 PPO generator, rl-zoo's Pendulum settings; AIRL's reward state-only as
ours) learn from the same episodes, and every policy is scored on the true reward over the same
number of episodes. Each method's result is kept in the output folder, so a rerun computes only
what is missing (for the same settings).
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
DEMO_SEED = 10_000
"""the demonstrations' first reset seed (plus --seed), as in the committed results"""

# Runs inside .venv-imitation: reads demos.npz, writes imitation.json.
IMITATION_SIDE = r"""
import json, os, sys
import numpy as np
from imitation.algorithms import bc
from imitation.algorithms.adversarial.airl import AIRL
from imitation.algorithms.adversarial.gail import GAIL
from imitation.data.types import Trajectory
from imitation.rewards.reward_nets import BasicRewardNet, BasicShapedRewardNet
from imitation.util.networks import RunningNorm
from imitation.util.util import make_vec_env
from stable_baselines3 import PPO
from stable_baselines3.common.evaluation import evaluate_policy

folder, steps, episodes, seed = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4])
path = f"{folder}/imitation.json"
results = json.load(open(path)) if os.path.exists(path) else {}
data = np.load(f"{folder}/demos.npz")
trajectories = [Trajectory(obs=np.concatenate([o, n[-1:]]), acts=a, infos=None, terminal=True)
                for o, a, n in zip(data["observations"], data["actions"], data["next_observations"])]
rng = np.random.default_rng(seed)
venv = make_vec_env("Pendulum-v1", rng=rng, n_envs=4)

def generator():
    return PPO("MlpPolicy", venv, n_steps=1024, gae_lambda=0.95, gamma=0.9, n_epochs=10, ent_coef=0.0,
               learning_rate=1e-3, clip_range=0.2, use_sde=True, sde_sample_freq=4, seed=seed)

def save():
    json.dump({k: float(v) for k, v in results.items()}, open(path, "w"))

if "bc" not in results:
    cloner = bc.BC(observation_space=venv.observation_space, action_space=venv.action_space,
                   demonstrations=trajectories, rng=rng)
    cloner.train(n_epochs=200)
    results["bc"] = evaluate_policy(cloner.policy, venv, episodes)[0]
    save()
for name, trainer_class, net in (
    ("gail", GAIL, lambda: BasicRewardNet(venv.observation_space, venv.action_space,
                                          normalize_input_layer=RunningNorm)),
    ("airl", AIRL, lambda: BasicShapedRewardNet(venv.observation_space, venv.action_space,
                                                use_action=False, normalize_input_layer=RunningNorm)),
):
    if name in results:
        continue
    algo = generator()
    trainer = trainer_class(demonstrations=trajectories, demo_batch_size=500,
                            gen_replay_buffer_capacity=4096, n_disc_updates_per_round=4, venv=venv,
                            gen_algo=algo, reward_net=net())
    trainer.train(steps)
    results[name] = evaluate_policy(algo, venv, episodes)[0]
    save()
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
    parser.add_argument(
        "--gail-steps", type=int, default=200_000, help="env steps of each GAIL and AIRL"
    )
    parser.add_argument("--episodes", type=int, default=20, help="evaluation episodes per policy")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=Path("runs/imitation-check"))
    args = parser.parse_args()
    torch.set_num_threads(1)
    from transfer.common.rollouts import (
        DEMO_FIELDS,
        EXPERT_FINAL_SEED,
        Demonstrations,
        collect,
        evaluate,
    )
    from transfer.learners import AIRL, BC, GAIL
    from transfer.learners.config import LearnerConfig
    from transfer.rl.sac import SAC, SACConfig

    args.out.mkdir(parents=True, exist_ok=True)
    started = time.time()
    ours_file = args.out / "ours.json"
    settings = {k: v for k, v in vars(args).items() if k != "out"}
    cached = json.loads(ours_file.read_text()) if ours_file.exists() else {}
    results = cached["results"] if cached.get("settings") == settings else {}

    def keep(name: str, policy) -> None:
        results[name] = float(evaluate(policy, ENV, args.episodes, seed=EXPERT_FINAL_SEED).mean())
        ours_file.write_text(json.dumps({"settings": settings, "results": results}))

    if "expert" not in results:
        expert = SAC(ENV, [args.seed], SACConfig(learning_starts=1_000)).learn(args.expert_steps)
        demos = collect(expert.policy(0), ENV, args.demo_episodes, seed=DEMO_SEED + args.seed)
        np.savez(
            args.out / "demos.npz",
            **{name: getattr(demos, name) for name in DEMO_FIELDS},
        )
        keep("expert", expert.policy(0))
    data = np.load(args.out / "demos.npz")
    demos = Demonstrations(*(data[name] for name in DEMO_FIELDS), env_id=ENV, meta={})
    sac = SACConfig(learning_starts=1_000)
    if "bc (this project)" not in results:
        cloner = BC(ENV, demos, [args.seed], LearnerConfig(bc_steps=100, sac=sac)).learn(200)
        keep("bc (this project)", cloner.policy(0))
    iterations = args.gail_steps // 1_000
    adversarial = LearnerConfig(
        iterations=iterations, sac_steps=1_000, agent_episodes=5, reward_lr=3e-4, sac=sac
    )
    for name, method in (("gail", GAIL), ("airl", AIRL)):
        if f"{name} (this project)" not in results:
            learner = method(ENV, demos, [args.seed], adversarial).learn(iterations)
            keep(f"{name} (this project)", learner.policy(0))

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
    results |= {
        "bc (imitation 1.0.1)": theirs["bc"],
        "gail (imitation 1.0.1, PPO)": theirs["gail"],
        "airl (imitation 1.0.1, PPO)": theirs["airl"],
    }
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
