"""Sweeps as a library: a spec expanded to cells (one pipeline command each), a sweep folder,
its cells run as Ray tasks, their state, and the sweep's tables (``transfer.sweep`` is the
command line over it; see its docstring for the spec's format).

Every cell is a run folder ``DIR/cells/NAME`` made by the pipelines' own command (recorded in
``DIR/sweep.json``), so the cells share the ground-truth baselines in ``DIR/cells/baselines``.
A finished cell keeps what its tables and agreement need (configuration, results, report, final
policies, the rewards it used) and drops its checkpoints and recordings. Cells run as Ray tasks
of one CPU each, on a local instance or a cluster; a cell's process dies with the Ray worker
that runs it, so a kill -9 of the driver or of a worker loses at most the work since that cell's
last checkpoint.
"""

from __future__ import annotations

import ctypes
import fcntl
import fnmatch
import itertools
import json
import os
import re
import signal
import subprocess
import sys
from collections import deque
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from rewards import storage
from transfer.common.metrics import read_jsonl
from transfer.common.structs import type_error
from transfer.errors import TransferError

if TYPE_CHECKING:
    from transfer.experiments.config import PipelineConfig

EXPERIMENTS = {"reward": "transfer.reward", "data": "transfer.data"}
EXPERIMENT_KINDS = {"reward": "reward_transfer", "data": "data_transfer"}
ETA_WINDOW = 20  # learner iterations whose SAC rates the time left is estimated from
CELL_BUSY = 75  # EX_TEMPFAIL: another driver's worker holds the cell's lock and is running it
SPEC_KEYS = {"experiments", "budget", "seeds", "population", "set", "grid", "variants"}


class SweepError(TransferError):
    """A spec or a sweep folder that cannot be run."""


@dataclass(frozen=True)
class Cell:
    """One run of a sweep."""

    name: str
    experiment: str
    variant: str
    seeds: tuple[int, ...]
    overrides: dict[str, Any]

    def command(self, folder: Path, budget: str) -> list[str]:
        """The pipeline command that starts this cell's run in ``folder``."""
        sets = [
            arg
            for key, value in self.overrides.items()
            if key != "method"
            for arg in ("--set", f"{key}={encode(value)}")
        ]
        method = ["--method", self.overrides["method"]] if "method" in self.overrides else []
        return [
            sys.executable,
            "-m",
            EXPERIMENTS[self.experiment],
            "--seeds",
            *map(str, self.seeds),
            "--budget",
            budget,
            *method,
            *sets,
            "--out",
            str(folder),
            "--no-progress",
        ]


@dataclass(frozen=True)
class Sweep:
    """A parsed spec: what to run."""

    experiments: list[str]
    budget: str
    seeds: list[int]
    population: bool | int = False
    """all seeds of a setting in one run (one process) instead of a run per seed; a number:
    runs of that many seeds each (in the order given), so that a setting's seeds fit in
    processes that finish in the time one has, their rows merged in the report"""
    common: dict[str, Any] = field(default_factory=dict)
    grid: dict[str, list[Any]] = field(default_factory=dict)
    variants: list[dict[str, Any]] = field(default_factory=list)

    def settings(self) -> list[tuple[str, dict[str, Any], list[str]]]:
        """(name, overrides, experiments) of every setting: each variant (or none) with each grid
        point, run in the sweep's experiments or in those its variant names."""
        keys = list(self.grid)
        points = [
            dict(zip(keys, values, strict=True))
            for values in itertools.product(*self.grid.values())
        ]
        variants = self.variants or [{"name": "", "set": {}}]
        settings = []
        for variant in variants:
            experiments = [
                e for e in self.experiments if e in variant.get("experiments", self.experiments)
            ]
            for point in points:
                parts = [variant["name"]] if variant["name"] else []
                parts += [f"{key.split('.')[-1]}={encode(value)}" for key, value in point.items()]
                name = safe("_".join(parts) or "defaults")
                settings.append((name, {**self.common, **variant["set"], **point}, experiments))
        return settings

    def seed_groups(self) -> list[tuple[int, ...]]:
        """The seeds of each run of a setting."""
        size = len(self.seeds) if self.population is True else int(self.population) or 1
        return [tuple(self.seeds[i : i + size]) for i in range(0, len(self.seeds), size)]

    def cells(self) -> list[Cell]:
        """Every run, a group of seeds at a time: the first seeds of all settings run (and can
        be compared) before the next ones start."""
        cells = [
            Cell(f"{experiment}-{name}-{seed_label(seeds)}", experiment, name, seeds, overrides)
            for seeds in self.seed_groups()
            for name, overrides, experiments in self.settings()
            for experiment in experiments
        ]
        names = [c.name for c in cells]
        if len(set(names)) != len(names):
            raise SweepError("two settings of the sweep get the same name: name its variants apart")
        return cells


def seed_label(seeds: tuple[int, ...]) -> str:
    return f"seed{seeds[0]}" if len(seeds) == 1 else "seeds" + "+".join(map(str, seeds))


def encode(value: Any) -> str:
    """A setting's value as ``--set`` reads it (JSON, bare strings as they are)."""
    return value if isinstance(value, str) else json.dumps(value, separators=(",", ":"))


def safe(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.=,+-]", "_", name)[:120]


def parse_spec(document: dict[str, Any]) -> Sweep:
    """A ``Sweep`` from a spec document, every setting checked against the pipelines' config."""
    from transfer.experiments.config import TUNING_SEEDS

    if unknown := set(document) - SPEC_KEYS:
        raise SweepError(f"unknown spec keys {sorted(unknown)}; a spec has {sorted(SPEC_KEYS)}")
    sweep = Sweep(
        experiments=document.get("experiments", ["reward"]),
        budget=document.get("budget", "quick"),
        seeds=document.get("seeds", list(TUNING_SEEDS)),
        population=document.get("population", False),
        common=document.get("set", {}),
        grid=document.get("grid", {}),
        variants=document.get("variants", []),
    )
    if error := shape_error(sweep):
        raise SweepError(error)
    for name, overrides, kinds in sweep.settings():
        for experiment in kinds:
            check_setting(name, overrides, experiment, sweep)
    return sweep


def shape_error(sweep: Sweep) -> str | None:
    """What is wrong with the shape of a sweep's fields (a spec's, or a sweep folder's
    ``sweep.json``), or None; the settings themselves are checked by ``check_setting``."""
    from transfer.experiments.config import BUDGETS

    experiments, seeds, population = sweep.experiments, sweep.seeds, sweep.population
    if not isinstance(experiments, list) or not all(isinstance(e, str) for e in experiments):
        return f"experiments must be a list of some of {sorted(EXPERIMENTS)}"
    if not experiments or set(experiments) - set(EXPERIMENTS):
        return f"experiments must be some of {sorted(EXPERIMENTS)}, got {experiments}"
    if not isinstance(sweep.budget, str) or sweep.budget not in BUDGETS:
        return f"budget must be one of {sorted(BUDGETS)}, got {sweep.budget!r}"
    if (
        not isinstance(seeds, list)
        or not seeds
        or len(set(seeds)) != len(seeds)
        or not all(isinstance(s, int) and not isinstance(s, bool) for s in seeds)
    ):
        return f"seeds must be distinct integers, got {json.dumps(seeds)}"
    if not isinstance(population, bool) and not (isinstance(population, int) and population > 0):
        return f"population is true, false or a number of seeds per run, got {population!r}"
    if not isinstance(sweep.common, dict):
        return "set is a table of settings (KEY = VALUE)"
    if not isinstance(sweep.grid, dict) or not all(
        isinstance(v, list) and v for v in sweep.grid.values()
    ):
        return "grid is a table whose every entry is a non-empty list of values"
    if not isinstance(sweep.variants, list):
        return "variants is a list of tables ([[variants]])"
    return _variant_error(sweep.variants, experiments) or type_error(sweep)


def _variant_error(variants: list[Any], experiments: list[str]) -> str | None:
    """What is wrong with a spec's variants, or None."""
    for variant in variants:
        if (
            not isinstance(variant, dict)
            or not {"name", "set"} <= set(variant) <= {"name", "set", "experiments"}
            or not isinstance(variant["name"], str)
            or not variant["name"]
            or not isinstance(variant["set"], dict)
        ):
            return "every variant has a name, a set of settings and optionally its experiments, nothing else"
        chosen = variant.get("experiments", experiments)
        if not isinstance(chosen, list) or not set(chosen) <= set(experiments):
            return f"variant {variant['name']}: its experiments must be some of {experiments}"
    return None


def setting_config(
    overrides: dict[str, Any], experiment: str, budget: str, seeds: list[int]
) -> PipelineConfig:
    """The configuration a cell of this setting runs with, built as its pipeline builds it and
    checked whole (``ConfigError`` otherwise)."""
    from transfer.experiments.config import (
        REFUSED,
        ConfigError,
        PipelineConfig,
        apply_override,
        complete_config,
        default_config,
    )

    method = overrides.get("method", PipelineConfig.method)  # a spec's method is --method
    if not isinstance(method, str):
        raise ConfigError(f"method {method!r}: a method's name")
    config = default_config(EXPERIMENT_KINDS[experiment], budget, seeds=list(seeds), method=method)
    for key, value in overrides.items():
        if key == "method":
            continue
        if key in REFUSED:
            raise ConfigError(f"{key}: {REFUSED[key]}")
        apply_override(config, key, encode(value))
    return complete_config(config)


def check_setting(name: str, overrides: dict[str, Any], experiment: str, sweep: Sweep) -> None:
    """Check the configuration a cell of this setting runs with (``setting_config``), so that a
    typo or a value out of range fails now, not in every cell once the sweep is under way."""
    from transfer.experiments.config import ConfigError

    try:
        setting_config(overrides, experiment, sweep.budget, sweep.seeds)
    except ConfigError as error:
        where = f"setting {name or 'defaults'} ({experiment})"
        raise SweepError(f"{where}: {str(error).replace('--set ', '')}") from None


def check_defaults(folder: Path, sweep: Sweep, cells: list[Cell]) -> None:
    """Refuse to run ``cells`` of a sweep whose started cells this code would configure otherwise
    than they ran (a default changed since): a pending cell would run another setting under the
    name its finished siblings ran with. Nothing is refused when every cell to run has finished.
    The remedy is to run the sweep from a checkout of the code it started on."""
    from transfer.experiments.config import setting_differences

    if all((folder / "cells" / c.name / "results.json").exists() for c in cells):
        return
    drifted, commits = [], set()
    for cell in sweep.cells():
        saved = folder / "cells" / cell.name / "config.json"
        if not saved.is_file():
            continue
        config = setting_config(cell.overrides, cell.experiment, sweep.budget, list(cell.seeds))
        if differences := setting_differences(storage.read_json(saved), config):
            drifted.append((cell.name, differences))
            results = saved.parent / "results.json"
            if results.is_file() and (commit := storage.read_json(results).get("project_commit")):
                commits.add(commit[:7])
    if drifted:
        name, differences = drifted[0]
        finished = f" (its cells finished at {', '.join(sorted(commits))})" if commits else ""
        raise SweepError(
            f"{folder}: this code would run {len(drifted)} started cell(s) with other settings "
            f"than they ran with ({name}: {'; '.join(differences[:3])}): a default changed "
            f"since the sweep started; run it from a checkout of the code it started on{finished}"
        )


# ---------------------------------------------------------------------------------- sweep folder
def prepare(folder: Path, sweep: Sweep) -> list[Cell]:
    """Write ``sweep.json`` (or check that the folder holds this very sweep); returns its cells."""
    cells = sweep.cells()
    document = {
        "sweep": asdict(sweep),
        "cells": [
            {**asdict(c), "command": c.command(folder / "cells" / c.name, sweep.budget)[1:]}
            for c in cells
        ],
    }
    path = folder / "sweep.json"
    if path.exists():
        previous = storage.read_json(path)
        if not isinstance(previous, dict):
            raise SweepError(f"{path}: not a sweep of this version")
        if previous.get("sweep") != document["sweep"]:
            raise SweepError(f"{folder} holds another sweep; run this one in another folder")
    else:
        (folder / "cells").mkdir(parents=True, exist_ok=True)
        storage.atomic_write_json(path, document)
    return cells


def select(cells: list[Cell], patterns: list[str] | None) -> list[Cell]:
    """The cells whose names match one of the glob ``patterns`` (all for None), in their order;
    ``SweepError`` for a pattern that matches none (a typo would otherwise run nothing)."""
    if patterns is None:
        return cells
    for pattern in patterns:
        if not any(fnmatch.fnmatchcase(c.name, pattern) for c in cells):
            names = ", ".join(c.name for c in cells)
            raise SweepError(f"--cells {pattern}: matches no cell (the cells: {names})")
    return [c for c in cells if any(fnmatch.fnmatchcase(c.name, p) for p in patterns)]


def load(folder: Path) -> tuple[Sweep, list[Cell]]:
    path = Path(folder) / "sweep.json"
    if not path.is_file():
        raise SweepError(f"{folder}: not a sweep folder (no sweep.json)")
    document = storage.read_json(path)
    try:
        sweep = Sweep(**document["sweep"])
    except (KeyError, TypeError):
        raise SweepError(f"{path}: not a sweep of this version") from None
    if error := shape_error(sweep):
        raise SweepError(f"{path}: not a sweep of this version ({error})")
    return sweep, sweep.cells()


def _die_with_parent() -> None:
    """In the child: SIGKILL when the process that started it dies (Linux), so that a killed
    Ray worker or driver leaves no orphaned run writing into the cell's folder."""
    if sys.platform.startswith("linux"):
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG


def run_cell(folder: str, command: list[str]) -> int:
    """Run (or resume) one cell's pipeline command; its exit code, 0 at once when finished.
    Executed by a Ray worker; a lock on ``NAME.lock`` keeps two workers off one cell, so that
    two drivers can share a sweep: a worker finding the cell locked returns ``CELL_BUSY``."""
    folder_path = Path(folder)
    with open(f"{folder}.lock", "w") as lock:
        try:
            fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            return CELL_BUSY
        if (folder_path / "results.json").exists():
            return 0
        if (folder_path / "config.json").exists():
            command = [sys.executable, "-m", command[2], "--resume", folder, "--no-progress"]
        else:
            command = [sys.executable, *command[1:]]
        with open(f"{folder}.log", "a") as log:
            code = subprocess.run(
                command,
                stdout=log,
                stderr=subprocess.STDOUT,
                stdin=subprocess.DEVNULL,
                preexec_fn=_die_with_parent,
                check=False,
            ).returncode
        failed = Path(f"{folder}.failed")
        if code:
            failed.write_text(f"exit code {code}; see {folder}.log\n")
        else:
            failed.unlink(missing_ok=True)
            finalize(folder_path)
        return code


def finalize(folder: Path) -> None:
    """Make a finished cell small: checkpoints, recordings and heatmap streams removed, its
    metrics log compressed (its final policies stay in ``stages/*/policies``, its learned rewards
    in ``reward_artifacts/NAME``, where the pipeline copied them)."""
    import shutil

    for stage in (folder / "stages").glob("*"):
        shutil.rmtree(stage / "checkpoints", ignore_errors=True)
        shutil.rmtree(stage / "samples", ignore_errors=True)
        for stream in (*stage.glob("*.mcap"), *stage.glob("*.rrd")):
            stream.unlink()
    metrics = folder / "metrics.jsonl"
    if metrics.exists():  # kept, compressed: about a fifth of the size
        import gzip

        with open(metrics, "rb") as source, gzip.open(f"{metrics}.gz", "wb") as target:
            shutil.copyfileobj(source, target)
        metrics.unlink()


def execute(
    folder: Path,
    sweep: Sweep,
    cells: list[Cell],
    address: str | None,
    parallel: int | None,
    progress: bool,
) -> dict[str, int]:
    """Every unfinished cell as a Ray task; returns each cell's exit code."""
    import ray
    from tqdm import tqdm

    todo = [c for c in cells if not (folder / "cells" / c.name / "results.json").exists()]
    if not todo:
        return {}
    options = {"address": address} if address else {"num_cpus": parallel or os.cpu_count()}
    # Workers of an existing cluster do not inherit this shell's environment: pass what matters.
    passed = {
        k: os.environ[k]
        for k in ("TRANSFER_REWARDS_DIR", "XDG_DATA_HOME", "CXX")
        if k in os.environ
    }
    ray.init(
        **options,
        include_dashboard=False,
        log_to_driver=False,
        configure_logging=False,
        runtime_env={"env_vars": passed},
    )
    try:
        task = ray.remote(num_cpus=1, max_retries=3)(run_cell)
        pending = {
            task.remote(
                str(folder / "cells" / c.name), c.command(folder / "cells" / c.name, sweep.budget)
            ): c
            for c in todo
        }
        codes = {}
        with tqdm(
            total=len(cells),
            initial=len(cells) - len(todo),
            unit="run",
            desc="sweep",
            disable=not progress,
        ) as bar:
            while pending:
                (done,), _ = ray.wait(list(pending), num_returns=1)
                cell = pending.pop(done)
                codes[cell.name] = ray.get(done)
                bar.update(1)
                bar.set_postfix(failed=sum(1 for v in codes.values() if v not in (0, CELL_BUSY)))
        return codes
    finally:
        ray.shutdown()


# ---------------------------------------------------------------------------------- status, report
def cell_state(folder: Path) -> str:
    if (folder / "results.json").exists():
        return "done"
    lock = Path(f"{folder}.lock")
    if lock.exists():
        with open(lock) as handle:
            try:
                fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                return "running"
    if Path(f"{folder}.failed").exists():
        return "failed"
    return "started" if (folder / "config.json").exists() else "pending"


def last_return(folder: Path) -> str:
    """The last true return the cell's run logged: an evaluation, else the learner's agent;
    for a cell whose files are damaged, what is wrong with them."""
    try:
        return _last_return(folder)
    except storage.CorruptFileError as error:
        return f"(unreadable: {error})"


def _last_return(folder: Path) -> str:
    metrics = folder / "metrics.jsonl"
    if (folder / "results.json").exists():
        results = storage.read_json(folder / "results.json", {"headline": str, "results": dict})
        headline = results["headline"]
        where = (headline, "deterministic")
        storage.check_fields(
            results["results"],
            {(*where, "method_mean"): (int, float), (*where, "ratio"): (int, float)},
            f"{folder / 'results.json'}: results",
        )
        summary = results["results"][headline]["deterministic"]
        return (
            f"{headline}: {summary['method_mean']:.1f} ({summary['ratio']:.2f} of the ground truth)"
        )
    if not metrics.exists():
        return ""
    config = folder / "config.json"
    saved = storage.read_json(config) if config.exists() else {}
    schedule = saved.get("schedule", {}) if isinstance(saved, dict) else {}
    schedule = schedule if isinstance(schedule, dict) else {}
    total = schedule.get("irl_iterations", "?")
    last, destination = "", False  # once a destination SAC evaluates, the learner is done
    rates: deque[float] = deque(maxlen=ETA_WINDOW)
    for record in read_jsonl(metrics):
        if not isinstance(record, dict):
            continue
        if record.get("event") == "evaluation":
            if not (values := record.get("deterministic")) or not isinstance(values, list):
                continue  # a record without returns shows nothing
            mean = sum(values) / len(values)
            if "iteration" in record:  # the learner's agent, evaluated in the learner's env
                last = f"{record.get('stage', '')} iteration {record['iteration']}/{total}: agent {mean:.1f}"
            else:  # a destination SAC
                steps = schedule.get("transfer_steps", "?")
                last = f"{record.get('stage', '')} step {record['step']}/{steps}: {mean:.1f}"
                destination = True
        elif record.get("event") == "learner" and "agent_true_return" in record and not destination:
            returns = record["agent_true_return"]
            last = f"{record['method']} iteration {record['iteration']}/{total}: agent {sum(returns) / len(returns):.1f}"
            if record.get("env_steps_per_s"):
                rates.append(record["env_steps_per_s"])
            last += stage_eta(record["iteration"], rates, total, schedule.get("sac_steps"))
    return last


def stage_eta(iteration: int, rates: Sequence[float], total: object, sac_steps: object) -> str:
    """The learner's SAC steps to go at its recent rate, as ", at least H h left ...": ``rates``
    are the last iterations' ``env_steps_per_s`` (each member's SAC steps per second), averaged
    as times per iteration so that one slow iteration (a checkpoint, a busy core) does not swing
    it; reward steps, evaluations and checkpoints come on top. Empty when the log has no rate."""
    if not (isinstance(total, int) and isinstance(sac_steps, int) and rates):
        return ""
    seconds = sum(sac_steps / rate for rate in rates) / len(rates)
    hours = (total - iteration) * seconds / 3600
    return f", at least {hours:.1f} h left in this stage (its SAC steps alone)" if hours > 0 else ""


def failure(folder: Path) -> str:
    """Why a failed cell stopped: the last line of its log (a command's one-line error, or a
    traceback's last line), so that ``status`` does not show only its last progress."""
    log = Path(f"{folder}.log")
    lines = (
        [line.strip() for line in log.read_text(errors="replace").splitlines()]
        if log.exists()
        else []
    )
    lines = [line for line in lines if line]
    return f" -- failed: {lines[-1]}" if lines else ""


def status(folder: Path) -> str:
    _, cells = load(folder)
    states = {c.name: cell_state(folder / "cells" / c.name) for c in cells}
    counts = {
        s: list(states.values()).count(s)
        for s in ("done", "running", "started", "failed", "pending")
    }
    lines = [", ".join(f"{n} {s}" for s, n in counts.items()), ""]
    lines += [
        f"{states[c.name]:8s} {c.name}  {last_return(folder / 'cells' / c.name)}"
        + (failure(folder / "cells" / c.name) if states[c.name] == "failed" else "")
        for c in cells
    ]
    return "\n".join(lines)


def report(folder: Path) -> str:
    """report.md (one table per experiment, a row per setting, seeds merged; where the defaults
    ran, each change against them seed by seed) and report.png."""
    from transfer.analysis.table import group, markdown, run_rows, versus_comparison

    sweep, cells = load(folder)
    finished = [c for c in cells if (folder / "cells" / c.name / "results.json").exists()]
    lines = [
        f"# Sweep {folder.name}",
        "",
        f"Budget `{sweep.budget}`, seeds {sweep.seeds}; {len(finished)} of "
        f"{len(cells)} runs finished. Ratio = mean true return / mean of SAC on the true reward (same seeds); "
        "95% CI: paired percentile bootstrap over seeds (scipy.stats.bootstrap).",
        "",
    ]
    all_rows = []
    for experiment in sweep.experiments:
        rows = group(
            [
                row
                for c in finished
                if c.experiment == experiment
                for row in run_rows(folder / "cells" / c.name)
            ]
        )
        names = {c.name: c.variant for c in finished}
        for row in rows:
            row_name = row.run.split(" +")[0]
            all_rows.append((names.get(row_name, row_name), row))
        lines += [
            f"## {experiment} transfer",
            "",
            markdown(rows) if rows else "(no finished run)",
            "",
        ]
        if any(row.changes == "defaults" for row in rows) and len(rows) > 1:
            lines += [
                "Each change against the defaults, on the seeds both ran (paired per seed):",
                "",
                versus_comparison(rows),
                "",
            ]
    (folder / "report.md").write_text("\n".join(lines))
    if all_rows:
        plot(folder / "report.png", all_rows)
    return "\n".join(lines)


def plot(path: Path, rows: list) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, ax = plt.subplots(figsize=(8, 0.45 * len(rows) + 1.2))
    for i, (_, row) in enumerate(rows):
        s = row.summary
        low, high = s.interval or (s.ratio, s.ratio)
        ax.errorbar(
            s.ratio,
            i,
            xerr=[[s.ratio - low], [high - s.ratio]],
            fmt="o",
            color=f"C{i % 10}",
            capsize=3,
        )
        ax.plot(s.per_seed, [i] * len(s.per_seed), "x", color=f"C{i % 10}", alpha=0.5)
    ax.set_yticks(
        range(len(rows)),
        [f"{row.kind.split('_')[0]}: {v} ({row.readout})" for v, row in rows],
        fontsize=7,
    )
    ax.axvline(1.0, color="grey", lw=0.8)
    ax.set_xlabel("ratio to SAC on the true reward (o: mean with 95% CI, x: seeds)")
    ax.invert_yaxis()
    figure.tight_layout()
    figure.savefig(path, dpi=110)
    plt.close(figure)


# ---------------------------------------------------------------------------------- command line
