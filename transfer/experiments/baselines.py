"""The ground-truth baseline (SAC on the true reward in the destination), cached and shared.

It is deterministic given the destination, seeds, the destination SAC's settings, the schedule
and the thread count, so the runs of one parent folder share it (``baselines/KEY/``, KEY a hash
of ``baseline_inputs``), and a run of some seeds slices a cached baseline of more seeds. Runs that reach the same baseline
at once take turns on ``baselines/KEY.lock``: the first computes it, the others wait and reuse it.
"""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import json
import os
import shutil
import tempfile
from collections.abc import Iterator
from dataclasses import asdict
from pathlib import Path
from typing import Any

import envs
from rewards import storage
from transfer.experiments.config import PipelineConfig
from transfer.experiments.folders import Run
from transfer.experiments.stages import train_and_evaluate

#: Raised whenever the ground truth's training or evaluation changes, so that no cache made
#: by other code is reused (2: stochastic evaluations on the named ``Stream.EVAL_NOISE``).
BASELINE_FORMAT = 2


#: SAC settings added after baselines were first keyed, left out of the key at their default
#: (what every earlier baseline ran), so that the committed baselines are still found.
LATER_SAC_SETTINGS = {"update_every": 1}


def baseline_inputs(cfg: PipelineConfig, env: str) -> dict[str, Any]:
    """What the ground-truth baseline depends on: the destination, seeds, the destination
    SAC's settings, threads, the steps and evaluations of the schedule, ``BASELINE_FORMAT``;
    nothing the learner does."""
    schedule = cfg.schedule
    return {
        "env": envs.resolve_env_id(env),
        "seeds": cfg.seeds,
        "sac": {
            k: v
            for k, v in asdict(cfg.sac).items()
            if k not in LATER_SAC_SETTINGS or v != LATER_SAC_SETTINGS[k]
        },
        "threads": cfg.threads,
        "steps": schedule.transfer_steps,
        "eval_every": schedule.eval_every,
        "eval_episodes": schedule.eval_episodes,
        "curve_episodes": schedule.curve_episodes,
        "format": BASELINE_FORMAT,
    }


def baseline_key(cfg: PipelineConfig, env: str) -> str:
    """``baseline_inputs``, hashed: the folder name of a reusable baseline."""
    inputs = json.dumps(baseline_inputs(cfg, env), sort_keys=True)
    return hashlib.sha256(inputs.encode()).hexdigest()[:16]


def publish_policies(files: list[Path], target: Path) -> None:
    """Copy policy ``files`` into the folder ``target`` with one rename, so that a run reusing
    a baseline never reads half-copied files; if another run got there first (with the same,
    deterministic policies), keep its copy."""
    target.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(dir=target.parent, prefix=".policies-"))
    for file in files:
        shutil.copy2(file, staging / file.name)
    try:
        os.rename(staging, target)
    except OSError:
        shutil.rmtree(staging, ignore_errors=True)


def baseline_from_superset(folder: Path, inputs: dict[str, Any]) -> bool:
    """Make the baseline ``folder`` (for ``inputs``) from a cached one of the same settings for
    more seeds, if one is there: its members' curves and policies, sliced. A population member
    trains as it would beside any other seeds, bit for bit, and as it would alone up to float
    rounding (the batched products' shapes), so a six-seed baseline serves a run of three of
    its seeds, and the rows of both share one ground truth. Returns whether it made one."""
    inputs = json.loads(json.dumps(inputs))  # as a cache stores them (lists, not tuples)
    wanted = {key: value for key, value in inputs.items() if key != "seeds"}
    for done in sorted(folder.parent.glob("*/done.json")):
        cached = storage.read_json(done)
        key = cached.get("key", {})
        seeds = key.get("seeds", [])
        same = {k: v for k, v in key.items() if k != "seeds"} == wanted
        if not same or not set(inputs["seeds"]) <= set(seeds):
            continue
        rows = [seeds.index(seed) for seed in inputs["seeds"]]

        def pick(entry: dict[str, Any], rows: list[int] = rows) -> dict[str, Any]:
            return {k: [v[i] for i in rows] if isinstance(v, list) else v for k, v in entry.items()}

        if (done.parent / "policies").is_dir():
            files = [
                file
                for seed in inputs["seeds"]
                for file in (done.parent / "policies").glob(f"seed-{seed}.*")
            ]
            publish_policies(files, folder / "policies")
        storage.atomic_write_json(
            folder / "done.json",
            {
                "curve": [pick(entry) for entry in cached["curve"]],
                "final": pick(cached["final"]),
                "key": inputs,
                "sliced_from": done.parent.name,
            },
        )
        return True
    return False


@contextlib.contextmanager
def computing(lock: Path, run: Run, stage: str) -> Iterator[None]:
    """Hold the baseline's ``lock`` (an exclusive ``flock``, released if the process dies),
    saying so when another run holds it and this one waits."""
    lock.parent.mkdir(parents=True, exist_ok=True)
    with open(lock, "w") as handle:
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            run.say(f"{stage}: waiting for the run computing the ground-truth baseline {lock.stem}")
            fcntl.flock(handle, fcntl.LOCK_EX)
        yield


def ground_truth(run: Run, stage: str, env: str) -> dict[str, Any]:
    """The baseline: SAC on the true reward. It is deterministic given the destination, seeds,
    SAC settings, schedule and thread count, so a run reuses the result of an earlier run in the
    same parent folder (``baselines/KEY/``: its curve and final policies), or the part of a
    baseline for more seeds (``baseline_from_superset``), instead of computing it again; a run
    that finds another computing it waits for that result. A run killed between finishing the
    stage and publishing it publishes it when resumed."""
    cache = run.dir.parent / "baselines" / baseline_key(run.config, env) / "done.json"
    done = run.done(stage)
    if done is not None and (cache.exists() or "reused_from" in done):
        return train_and_evaluate(run, stage, env, rewards=None)  # says it is done
    with computing(cache.parent.with_suffix(".lock"), run, stage):
        if done is None and not cache.exists():
            baseline_from_superset(cache.parent, baseline_inputs(run.config, env))
        if done is None and cache.exists():
            run.say(f"{stage}: reusing the ground-truth baseline of {cache.parent}")
            return run.finish(stage, {**storage.read_json(cache), "reused_from": str(cache.parent)})
        result = train_and_evaluate(run, stage, env, rewards=None)  # or resumes it, or is done
        if not cache.exists():
            policies = run.stage_dir(stage) / "policies"
            if policies.is_dir() and not (cache.parent / "policies").exists():
                publish_policies(sorted(policies.iterdir()), cache.parent / "policies")
            storage.atomic_write_json(
                cache,
                {
                    "curve": result["curve"],
                    "final": result["final"],
                    "key": baseline_inputs(run.config, env),
                },
            )
        return result


def build_parser():
    from transfer.cli import ArgumentParser, add_set_option, env_name, non_negative

    parser = ArgumentParser(
        prog="python -m transfer.experiments.baselines",
        description="A transfer matrix's ground-truth cell: SAC on the true reward in one "
        "destination, cached for the sweep's cells beside it (baselines/KEY).",
    )
    parser.add_argument("--dst", type=env_name, default="disabled_ant", help="destination")
    parser.add_argument("--seeds", type=non_negative, nargs="+", default=[0], help="seeds")
    parser.add_argument("--budget", default="quick", help="smoke, quick or paper")
    parser.add_argument("--out", type=Path, default=None, help="the cell's folder")
    parser.add_argument("--resume", type=Path, default=None, help="continue the cell's folder")
    add_set_option(parser, "sac.batch_size=128 (only sac.*, schedule.* and threads matter)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bars")
    return parser


def main(args) -> int:
    """The ground truth of ``--dst`` in a run folder of its own, whose ``results.json`` marks the
    cell done; the reward cells of the same destination, seeds and SAC settings reuse it."""
    from transfer.cli import UsageError, apply_settings, check_output_folder
    from transfer.experiments.config import (
        BUDGETS,
        REFUSED,
        complete_config,
        config_from_json,
        default_config,
    )

    if args.resume is not None:
        if not (args.resume / "config.json").is_file():
            raise UsageError(f"--resume {args.resume}: not a cell folder (no config.json)")
        run_dir = args.resume.resolve()
        config = config_from_json(storage.read_json(run_dir / "config.json"))
    else:
        if args.out is None:
            raise UsageError("--out: the cell's folder is needed")
        if args.budget not in BUDGETS:
            raise UsageError(f"--budget {args.budget}: one of {', '.join(BUDGETS)}")
        check_output_folder(args.out, "--out")
        run_dir = args.out.resolve()
        config = default_config(
            "reward_transfer", args.budget, dst=args.dst, seeds=list(args.seeds)
        )
        apply_settings(config, args.set, REFUSED)
        complete_config(config)
        run_dir.mkdir(parents=True, exist_ok=True)
        storage.atomic_write_json(run_dir / "config.json", asdict(config))
    run = Run(config, run_dir, progress=not args.no_progress, prog=args.prog)
    result = ground_truth(run, "1_sac_true_reward", config.dst)
    storage.atomic_write_json(
        run_dir / "results.json",
        {
            "kind": "ground_truth",
            "dst": envs.resolve_env_id(config.dst),
            "seeds": config.seeds,
            "budget": config.budget,
            "final": result["final"],
        },
    )
    run.say(f"ground truth in {config.dst}: {run_dir}")
    return 0


if __name__ == "__main__":
    import sys

    from transfer.cli import run as run_command

    sys.exit(run_command(main, build_parser()))
