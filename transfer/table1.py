"""Table 1: imitation from one expert trajectory on the standard MuJoCo tasks, as one command.

``python -m transfer.table1 run SPEC --out DIR`` runs every method of the spec on every task, one
``transfer.irl`` run per cell (``DIR/TASK/METHOD``, all seeds in one population): a finished cell
is skipped and a stopped one resumes from its checkpoint. ``python -m transfer.table1 report DIR``
prints the paper's layout and writes it to ``DIR/table1.md`` and ``DIR/table1.json``: per task and
method, the learner's own agent's return as a fraction of the expert's (deterministic policy, the
spec's held-out episodes per seed), mean +- std over seeds, a 95% bootstrap interval and the worst
seed, the paper's fraction beside it. A cell not run reads ``pending``.
"""

from __future__ import annotations

import fnmatch
import subprocess
import sys
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

import assets
import envs
from rewards import storage
from transfer.analysis.stats import MIN_SEEDS_FOR_INTERVAL, _percentile_interval
from transfer.cli import ArgumentParser, UsageError, check_output_folder, run, say
from transfer.learners.registry import learner as method_class

#: The paper's Table 1: fraction of its expert's return per method, and the expert's return.
PAPER = {
    "hopper": {"bc": 0.01, "gail": 0.78, "iq_learn": 0.83, "f_irl": 0.86, "ml_irl_state": 0.86,
               "ml_irl_state_action": 0.87, "expert": 3592.63},
    "halfcheetah": {"bc": 0.00, "gail": 0.65, "iq_learn": 0.82, "f_irl": 0.86,
                    "ml_irl_state": 0.88, "ml_irl_state_action": 0.80, "expert": 5098.30},
    "walker2d": {"bc": 0.00, "gail": 0.21, "iq_learn": 0.74, "f_irl": 0.84, "ml_irl_state": 0.82,
                 "ml_irl_state_action": 0.84, "expert": 5344.21},
    "ant": {"bc": 0.13, "gail": 0.19, "iq_learn": 0.74, "f_irl": 0.77, "ml_irl_state": 0.79,
            "ml_irl_state_action": 0.84, "expert": 5926.18},
    "humanoid": {"bc": 0.01, "gail": 0.56, "iq_learn": 0.98, "f_irl": 0.98, "ml_irl_state": 1.01,
                 "ml_irl_state_action": 0.98, "expert": 5351.08},
}  # fmt: skip

SPEC_KEYS = {"seeds", "held_out_episodes", "demo_episodes", "tasks", "methods"}
TASK_KEYS = {"name", "env", "expert", "iterations", "set"}
METHOD_KEYS = {"name", "method", "label", "set"}


class Table1Error(UsageError):
    """A spec or a results folder that cannot be used."""


@dataclass(frozen=True)
class Task:
    name: str
    env: str
    """a registered Gymnasium id or short name"""
    demos: Path
    """the expert's demonstrations (``EXPERT/demos.safetensors``)"""
    iterations: int
    settings: dict[str, Any] = field(default_factory=dict)
    """``--set`` of every method on this task (its budget: e.g. ``learner.sac_steps``)"""


@dataclass(frozen=True)
class Column:
    name: str
    method: str
    label: str
    settings: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class Spec:
    seeds: list[int]
    held_out_episodes: int
    demo_episodes: int
    tasks: list[Task]
    methods: list[Column]


def _keys(table: dict[str, Any], allowed: set[str], where: str) -> None:
    if unknown := set(table) - allowed:
        raise Table1Error(f"{where}: unknown keys {sorted(unknown)}; allowed {sorted(allowed)}")


def load_spec(path: Path) -> Spec:
    """The spec at ``path``, every task's expert and every method checked."""
    if not path.is_file():
        raise Table1Error(f"{path}: no such spec file")
    try:
        document = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as error:
        raise Table1Error(f"{path}: not TOML ({error})") from None
    _keys(document, SPEC_KEYS, str(path))
    tasks = []
    for table in document.get("tasks", []):
        _keys(table, TASK_KEYS, f"{path}: task {table.get('name', '?')}")
        envs.resolve_env_id(table["env"])  # an unknown environment is one line
        given = Path(table["expert"])  # a folder, or a shipped one: experts/NAME
        folder = given if given.is_dir() else assets.path(table["expert"])
        demos = folder / "demos.safetensors"
        if not demos.is_file():
            raise Table1Error(f"{path}: task {table['name']}: no expert demonstrations at {demos}")
        tasks.append(
            Task(table["name"], table["env"], demos, int(table["iterations"]), table.get("set", {}))
        )
    methods = []
    for table in document.get("methods", []):
        _keys(table, METHOD_KEYS, f"{path}: method {table.get('name', '?')}")
        chosen = method_class(table.get("method", table["name"]))
        methods.append(
            Column(
                table["name"], chosen.method, table.get("label", chosen.label), table.get("set", {})
            )
        )
    if not tasks or not methods:
        raise Table1Error(f"{path}: a spec needs at least one [[tasks]] and one [[methods]]")
    return Spec(
        seeds=[int(s) for s in document.get("seeds", [0, 1, 2, 3, 4, 5])],
        held_out_episodes=int(document.get("held_out_episodes", 20)),
        demo_episodes=int(document.get("demo_episodes", 1)),
        tasks=tasks,
        methods=methods,
    )


def _setting(key: str, value: Any) -> str:
    text = str(value).replace(" ", "") if isinstance(value, list) else str(value)
    return f"{key}={text}"


def cell_command(spec: Spec, task: Task, column: Column, out: Path) -> list[str]:
    """The ``transfer.irl`` arguments of one cell."""
    settings = {**task.settings, **column.settings}
    command = [
        "--env", task.env, "--demos", str(task.demos), "--demo-episodes", str(spec.demo_episodes),
        "--method", column.method, "--seeds", *map(str, spec.seeds),
        "--iterations", str(task.iterations), "--held-out-episodes", str(spec.held_out_episodes),
        "--name", f"table1-{task.name}-{column.name}", "--out", str(out / task.name / column.name),
    ]  # fmt: skip
    for key, value in settings.items():
        command += ["--set", _setting(key, value)]
    return command


def run_table(args) -> int:
    spec = load_spec(args.spec)
    check_output_folder(args.out, "--out")
    cells = [
        (task, column)
        for task in spec.tasks
        for column in spec.methods
        if any(fnmatch.fnmatch(f"{task.name}/{column.name}", pattern) for pattern in args.cells)
    ]
    if not cells:
        raise Table1Error(f"--cells {' '.join(args.cells)}: no task/method of {args.spec} matches")
    for number, (task, column) in enumerate(cells, start=1):
        folder = args.out / task.name / column.name
        if (folder / "result.json").is_file():
            say(f"[{number}/{len(cells)}] {task.name}/{column.name}: done")
            continue
        say(f"[{number}/{len(cells)}] {task.name}/{column.name}: {folder}")
        command = cell_command(spec, task, column, args.out)
        if args.no_progress:
            command.append("--no-progress")
        done = subprocess.run([sys.executable, "-m", "transfer.irl", *command])
        if done.returncode != 0:
            say(f"{task.name}/{column.name} stopped (exit {done.returncode}); run again to resume")
            return done.returncode
    return 0


def summary(values: list[float]) -> dict[str, Any]:
    """Mean, std (ddof 0), 95% percentile bootstrap interval of the mean, the worst value."""
    data = np.asarray(values, dtype=float)
    interval = None
    if len(data) >= MIN_SEEDS_FOR_INTERVAL:
        interval = (float(data[0]),) * 2
        if not np.allclose(data, data[0]):
            interval = _percentile_interval((data,), np.mean, seed=0)
    return {
        "mean": float(data.mean()),
        "std": float(data.std()),
        "interval": list(interval) if interval else None,
        "worst": float(data.min()),
        "per_seed": data.tolist(),
    }


def collect(out: Path) -> dict[str, dict[str, Any]]:
    """Every finished cell under ``out``: {task: {method: entry}}."""
    if not out.is_dir():
        raise Table1Error(f"{out}: no such folder")
    table: dict[str, dict[str, Any]] = {}
    for result in sorted(out.glob("*/*/result.json")):
        document = storage.read_json(result, {"results": list, "expert_return": float})
        rows = document["results"]
        table.setdefault(result.parent.parent.name, {})[result.parent.name] = {
            "seeds": [r["seed"] for r in rows],
            "expert_return": document["expert_return"],
            "return": summary([r["held_out_return"] for r in rows]),
            "fraction": summary([r["fraction_of_expert"] for r in rows]),
            "command": document.get("command"),
        }
    return table


def _cell(entry: dict[str, Any] | None) -> str:
    if entry is None:
        return "pending"
    f = entry["fraction"]
    interval = f"[{f['interval'][0]:.2f}, {f['interval'][1]:.2f}]" if f["interval"] else "n/a"
    return f"**{f['mean']:.2f}** +- {f['std']:.2f} {interval}"


def markdown(table: dict[str, dict[str, Any]]) -> str:
    """The paper's layout, ours beside the paper's: rows tasks, columns methods."""
    methods = ["bc", "gail", "iq_learn", "f_irl", "airl", "ml_irl_state", "ml_irl_state_action"]
    methods += sorted({m for row in table.values() for m in row} - set(methods))
    tasks = [*PAPER, *sorted(set(table) - set(PAPER))]
    lines = [
        "Fraction of the expert's return (deterministic policy; mean +- std over seeds, 95% "
        "bootstrap interval), the paper's in parentheses.",
        "",
        "| task | " + " | ".join(methods) + " | expert (ours; the paper's) |",
        "|---|" + "---|" * (len(methods) + 1),
    ]
    for task in tasks:
        row, paper = table.get(task, {}), PAPER.get(task, {})
        cells = []
        for method in methods:
            theirs = f" ({paper[method]:.2f})" if method in paper else ""
            cells.append(_cell(row.get(method)) + theirs)
        experts = {round(e["expert_return"], 1) for e in row.values()}
        ours = ", ".join(f"{e:.1f}" for e in sorted(experts)) or "pending"
        expert = f"{ours}; {paper['expert']:.2f}" if "expert" in paper else ours
        lines.append(f"| {task} | " + " | ".join(cells) + f" | {expert} |")
    lines += ["", "| task | method | seeds | return | worst fraction | per-seed fractions |"]
    lines.append("|---|---|---|---|---|---|")
    for task, row in table.items():
        for method, entry in row.items():
            r, f = entry["return"], entry["fraction"]
            per_seed = " ".join(f"{v:.2f}" for v in f["per_seed"])
            lines.append(
                f"| {task} | {method} | {','.join(map(str, entry['seeds']))} | "
                f"{r['mean']:.1f} +- {r['std']:.1f} | {f['worst']:.2f} | {per_seed} |"
            )
    return "\n".join(lines) + "\n"


def report(args) -> int:
    table = collect(args.folder)
    text = markdown(table)
    print(text, end="")
    (args.folder / "table1.md").write_text(text)
    storage.atomic_write_json(args.folder / "table1.json", {"cells": table, "paper": PAPER})
    return 0


def build_parser() -> ArgumentParser:
    parser = ArgumentParser(prog="python -m transfer.table1", description=__doc__.split("\n")[0])
    commands = parser.add_subparsers(dest="command", required=True, parser_class=ArgumentParser)
    start = commands.add_parser("run", help="run (or continue) the spec's cells")
    start.add_argument(
        "spec", type=Path, help="Table 1 spec (TOML), e.g. sweeps/table1/table1.toml"
    )
    start.add_argument("--out", type=Path, required=True, help="results folder")
    start.add_argument(
        "--cells", nargs="+", default=["*"], metavar="GLOB", help="TASK/METHOD patterns to run"
    )
    start.add_argument("--no-progress", action="store_true", help="no progress bars")
    table = commands.add_parser("report", help="the table of a results folder")
    table.add_argument("folder", type=Path, help="results folder of `run`")
    return parser


def main(args) -> int:
    return run_table(args) if args.command == "run" else report(args)


if __name__ == "__main__":
    sys.exit(run(main, build_parser()))
