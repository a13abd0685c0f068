"""Learn a reward (ML-IRL by default) in one environment and export it to the reward registry.

``python -m transfer.irl --env custom_ant --iterations 40 --out DIR`` runs the method on the
demonstrations (the shipped Custom-Ant expert by default), exports each seed's reward to the
registry, and measures it on held-out episodes of the final agent policy (deterministic, never
used for training): the Pearson correlation of learned and true per-step reward, and the
policy's true return as a fraction of the expert's (the demonstrations' mean return; Table 1's
measure). Writes ``DIR/result.json`` and ``DIR/metrics.jsonl``; resumes from
``DIR`` when it holds a checkpoint (the same command again, or with more ``--iterations``; other
settings are refused), and exports nothing again once ``DIR/result.json`` is there.

``--method bc`` learns a policy and no reward: it is measured by its return alone (Table 1's
BC), and nothing is exported.

``--env custom_ant,ant_long_legs --demos A.safetensors,B.safetensors`` learns one reward from
several sources at once (ML-IRL, GAIL: each source with its own demonstrations and SAC agents,
every source weighted equally; ``transfer.learners.sources``), and measures it on each source's
final agent in its own environment.
"""

from __future__ import annotations

import json
import os
import platform
import shlex
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

import envs
from rewards import storage
from rewards.registry import Registry, check_name
from transfer.analysis.agreement import score, step_correlation
from transfer.cli import (
    ArgumentParser,
    UsageError,
    add_method_option,
    add_set_option,
    apply_settings,
    check_output_folder,
    non_negative,
    positive,
    run,
    say,
)
from transfer.common.checkpoint import latest_checkpoint, mark_log, rewind_log, write_checkpoint
from transfer.common.metrics import write_jsonl
from transfer.common.rollouts import HELD_OUT_SEED, Demonstrations
from transfer.experiments.config import DEFAULT_DEMOS, env_shape
from transfer.experiments.folders import load_demos
from transfer.experiments.sources import check_recorded_in, source_names, split_sources
from transfer.learners import RewardLearner
from transfer.learners.config import LearnerConfig
from transfer.learners.registry import env_family
from transfer.learners.registry import learner as method_class

#: Iterations between checkpoints (and the last iteration).
CHECKPOINT_EVERY = 10


@dataclass
class Settings:
    """What ``--set`` reaches in this command (keys ``learner.*``, as in the pipelines)."""

    learner: LearnerConfig = field(default_factory=LearnerConfig)
    """the reward learner's settings"""


def build_parser() -> ArgumentParser:
    parser = ArgumentParser(prog="python -m transfer.irl", description=__doc__.split("\n")[0])
    parser.add_argument(
        "--env",
        type=source_names,
        default="custom_ant",
        help="environment the learner runs in; several, comma-separated: one reward learned "
        "from all of them, each with its own --demos file (ml_irl, gail)",
    )
    parser.add_argument(
        "--demos",
        type=Path,
        default=DEFAULT_DEMOS,
        help="expert demonstrations (.safetensors or .mcap); with several --env, one file per "
        "environment, comma-separated in the same order (default: each one's shipped expert)",
    )
    parser.add_argument(
        "--demo-episodes",
        type=positive,
        default=None,
        help="expert trajectories the learner sees: the first K episodes of --demos (default 1; "
        "a resumed run keeps the dataset it started with)",
    )
    parser.add_argument(
        "--seeds",
        type=non_negative,
        nargs="+",
        default=[0],
        help="seeds, trained together as one population",
    )
    parser.add_argument(
        "--iterations", type=positive, default=40, help="iterations (reward updates)"
    )
    add_method_option(parser, reward_only=False)
    parser.add_argument("--name", default=None, help="registry name (default: METHOD-ENV-seedS)")
    parser.add_argument(
        "--held-out-episodes",
        type=positive,
        default=5,
        help="fresh agent episodes for the correlation and the return",
    )
    parser.add_argument(
        "--out", type=Path, required=True, help="output folder (resumed if it holds a checkpoint)"
    )
    add_set_option(
        parser,
        "learner.sac_steps=500, learner.reward_inputs=state_action, learner.obs_indices=torso "
        "(the learner's settings: transfer.learners.config.LearnerConfig)",
    )
    parser.add_argument("--threads", type=positive, default=1, help="torch threads")
    parser.add_argument(
        "--eager",
        action="store_true",
        help="torch ops instead of the compiled update (SACConfig.compile)",
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    return parser


def expert_dataset(
    args, resuming: bool
) -> tuple[Demonstrations | list[Demonstrations], dict[str, Any]]:
    """The run's demonstrations and their record for ``OUT/demos.json``: on resume, those the
    run started with. Several environments: a list, one set per environment (the record's
    ``demos`` a list of files)."""
    names = args.env.split(",")
    if len(names) > 1:
        given = "demos" in getattr(args, "given", {"demos"})
        _, files = split_sources(args.env, args.demos, given, "--env")
        record = {
            "demos": files,
            "episodes": 1 if args.demo_episodes is None else args.demo_episodes,
        }
        if resuming and (args.out / "demos.json").exists():
            saved = storage.read_json(args.out / "demos.json")
            if args.demo_episodes not in (None, saved["episodes"]):
                raise UsageError(f"{args.out} was started with --demo-episodes {saved['episodes']}")
            record = saved
        demo_sets = [load_demos(f, record["episodes"]) for f in record["demos"]]
        check_recorded_in(names, record["demos"], demo_sets)
        return demo_sets, record
    if resuming:  # runs from before the record drew from every episode
        record = args.out / "demos.json"
        saved = (
            storage.read_json(record)
            if record.exists()
            else {"demos": str(args.demos), "episodes": None}
        )
        if args.demo_episodes not in (None, saved["episodes"]):
            raise UsageError(
                f"{args.out} was started with --demo-episodes {saved['episodes'] or 'all'}"
            )
        return load_demos(saved["demos"], saved["episodes"]), saved
    episodes = 1 if args.demo_episodes is None else args.demo_episodes
    return load_demos(str(args.demos), episodes), {"demos": str(args.demos), "episodes": episodes}


def learner_config(args) -> LearnerConfig:
    """The learner's settings from the command line, checked against the environment: the
    method's own defaults for the environment's family (``Method.defaults``, as the pipelines
    build them), then ``--set``."""
    settings = Settings(
        learner=method_class(args.method).defaults(env_family(*args.env.split(",")))
    )
    chosen = apply_settings(settings, args.set, {"learner.iterations": "set it with --iterations"})
    config = settings.learner
    config.iterations = args.iterations
    first = args.env.split(",")[0]  # several environments: the learner checks they match it
    if "learner.agent_episodes" not in chosen:  # at most the episodes one SAC phase holds
        horizon = env_shape(first)[1]
        config.agent_episodes = max(1, min(config.agent_episodes, config.sac_steps // horizon))
    config.sac.compile = not args.eager
    method_class(args.method).check_config(config, *env_shape(first))
    return config


def check_resume(args, learner: RewardLearner, config: LearnerConfig) -> None:
    """A checkpoint resumes only with the options it was started with (more ``--iterations``
    and ``--eager`` aside): anything else would silently run the old settings."""
    out, agent = args.out, learner.agent
    ran = [source.agent.env_id for source in getattr(learner, "sources", [learner])]  # BC: one
    asked = [envs.resolve_env_id(name) for name in args.env.split(",")]
    if ran != asked or agent.seeds != list(args.seeds):
        raise UsageError(
            f"{out} holds a run of {','.join(ran)} seeds {' '.join(map(str, agent.seeds))}; "
            "resume it with those, or use another --out"
        )

    def comparable(settings: LearnerConfig) -> dict[str, Any]:
        document = json.loads(json.dumps(asdict(settings)))
        document.pop("iterations")
        document["sac"].pop("compile")
        return document

    started, now = comparable(learner.config), comparable(config)
    if changed := sorted(k for k in started if started[k] != now.get(k)):
        raise UsageError(
            f"{out} was started with other settings of learner.{', learner.'.join(changed)}; "
            "resume it with the same --set, or use another --out"
        )


def held_out(
    args, learner: RewardLearner, member: int, agent, demos: Demonstrations
) -> dict[str, Any]:
    """Member's final agent (``agent``: its source's) on fresh episodes of its environment:
    the correlation of its learned reward with the true one (None for a method that learns
    none), its return and its fraction of the demonstrations' (each episode's) mean return."""
    expert_return = float(demos.rewards.sum(-1).mean())  # the dataset's, per episode
    scores = score(
        agent.policy(member),
        [learner.reward_net(member)] if learner.learns_reward else [],
        agent.env_id,
        episodes=args.held_out_episodes,
        seed=HELD_OUT_SEED,
    )
    held_out_return = float(scores.true_rewards.sum() / args.held_out_episodes)
    return {
        "held_out_correlation": (
            step_correlation(scores.true_rewards, scores.learned_rewards[0])
            if learner.learns_reward
            else None
        ),
        "held_out_states": len(scores.true_rewards),
        "held_out_return": held_out_return,
        "fraction_of_expert": held_out_return / expert_return,
        "expert_return": expert_return,
    }


def main(args) -> int:
    out: Path = args.out
    check_output_folder(out, "--out")
    if len(set(args.seeds)) != len(args.seeds):
        raise UsageError(f"--seeds {' '.join(map(str, args.seeds))}: each seed once")
    if args.name is not None:
        check_name(args.name)
    torch.set_num_threads(args.threads)
    latest = latest_checkpoint(out / "checkpoints")
    method = method_class(args.method)
    config = learner_config(args)
    demos, record = expert_dataset(args, resuming=latest is not None)
    log_path = out / "metrics.jsonl"
    if latest is not None:
        try:
            learner = method.load(latest, demos)
        except ValueError as error:  # a checkpoint of another method
            raise UsageError(str(error)) from None
        check_resume(args, learner, config)
        if (out / "result.json").exists() and learner.iteration >= args.iterations:
            print(f"{out}: already done at iteration {learner.iteration}", file=sys.stderr)
            return 0
        rewind_log(latest, log_path)
        print(f"resuming at iteration {learner.iteration}", file=sys.stderr)
    else:
        names = args.env.split(",")
        if len(names) > 1 and not getattr(method, "multi_source", False):
            raise UsageError(f"--method {method.method} learns from one --env at a time")
        try:  # checks the demonstrations against the env before anything is written
            learner = method(names if len(names) > 1 else args.env, demos, args.seeds, config)
        except ValueError as error:
            raise UsageError(str(error)) from None
        out.mkdir(parents=True, exist_ok=True)
        storage.atomic_write_json(out / "demos.json", record)
    log = write_jsonl(log_path)
    started = time.time()

    def checkpoint(folder: Path) -> None:
        learner.save(folder)  # with its buffer: more --iterations continue it exactly
        mark_log(folder, log_path)

    def after(learner: RewardLearner, metrics) -> None:
        log({"event": "learner", "method": method.method, **metrics})
        if learner.iteration % CHECKPOINT_EVERY == 0 or learner.iteration == args.iterations:
            write_checkpoint(out / "checkpoints", f"iteration-{learner.iteration}", checkpoint, say)

    learner.learn(
        max(0, args.iterations - learner.iteration),
        progress=not args.no_progress,
        on_iteration=after,
    )
    registry, results = Registry(), []
    demo_sets = demos if isinstance(demos, list) else [demos]
    sources = learner.sources if method.learns_reward else [learner]  # BC: its own agent
    where = "_and_".join(source.agent.env_id.split("/")[-1] for source in sources)
    for member, seed in enumerate(learner.agent.seeds):
        # each source's final agent in its own environment (one source: the learner's agent)
        measured = [
            held_out(args, learner, member, source.agent, d)
            for source, d in zip(sources, demo_sets, strict=True)
        ]
        reward = None
        if method.learns_reward:
            name = args.name or f"{method.method}-{where}-seed{seed}"
            correlation = float(np.mean([m["held_out_correlation"] for m in measured]))
            reward = learner.export(
                registry, name, member=member, metrics={"held_out_correlation": correlation}
            ).ref
        if len(measured) == 1:
            entry = {"seed": seed, "reward": reward, **measured[0]}
            del entry["expert_return"]  # the run's, below
        else:  # the means over the sources, and each source's
            entry = {
                "seed": seed,
                "reward": reward,
                **{
                    key: float(np.mean([m[key] for m in measured]))
                    for key in ("held_out_correlation", "held_out_return", "fraction_of_expert")
                },
                "sources": [
                    {"env_id": source.agent.env_id, **m}
                    for source, m in zip(sources, measured, strict=True)
                ],
            }
        results.append(entry)
        for source, m in zip(sources, measured, strict=True):
            agreement = (
                f"{reward}, correlation with the true reward on {m['held_out_states']} held-out "
                f"agent states: {m['held_out_correlation']:.3f}; "
                if reward
                else ""
            )
            print(
                f"seed {seed}"
                + (f" in {source.agent.env_id}" if len(measured) > 1 else "")
                + f": {agreement}return {m['held_out_return']:.1f}, "
                f"{m['fraction_of_expert']:.2f} of the expert's {m['expert_return']:.1f}"
            )
    expert_return = float(np.mean([d.rewards.sum(-1).mean() for d in demo_sets]))
    storage.atomic_write_json(
        out / "result.json",
        {
            "command": shlex.join(["python", "-m", "transfer.irl", *sys.argv[1:]]),
            "env_id": learner.agent.env_id,
            **(
                {"sources": [source.agent.env_id for source in sources]} if len(sources) > 1 else {}
            ),
            "iterations": learner.iteration,
            "inputs": learner.spec.inputs if method.learns_reward else None,
            "results": results,
            "mean_held_out_correlation": (
                float(np.mean([r["held_out_correlation"] for r in results]))
                if method.learns_reward
                else None
            ),
            "expert_return": expert_return,  # several sources: the mean of theirs
            "mean_fraction_of_expert": float(np.mean([r["fraction_of_expert"] for r in results])),
            "wall_time_s_this_process": round(time.time() - started, 1),
            "date": time.strftime("%Y-%m-%d"),
            "machine": f"{os.cpu_count()} cores, {platform.machine()}, CPU, torch {torch.__version__}, {args.threads} thread(s)",
        },
    )
    return 0


if __name__ == "__main__":
    sys.exit(run(main, build_parser()))
