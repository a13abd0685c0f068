"""Tabulate finished transfer runs: ratio to the ground truth, 95% interval, worst seed, per run.

``python -m transfer.table RUN_DIR [RUN_DIR ...]`` prints one markdown row per read-out (SAC on
the learned reward; the ML-IRL agent and, when run, the retrained SAC of data transfer), naming
the settings in which each run differs from today's defaults; runs that differ only in their seeds
(one run per seed, as sweeps make them) are merged into one row; repeats of a seed stay apart. ``--out`` also writes it to a file
and ``--json`` writes the rows as JSON. This is how the README's tables are made.

``--budgets`` adds how well the ``quick`` budget predicts the ``paper`` one: for every setting run
at both, on the seeds they share, the per-seed ratios side by side, their mean difference with a
bootstrap interval, and the rank correlation over seeds.

``--learning PNG`` plots each run's learner iterations, a row of panels per run and a line per
seed (``transfer.analysis.learning``: the agent's true return, the learned reward's per-step
correlation with the true one, the expert-minus-agent reward gap, the reward's spread).
"""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

from rewards import storage
from transfer.analysis.learning import LearningError, learner_records, plot_learning
from transfer.analysis.table import TableError, budget_comparison, group, markdown, run_rows
from transfer.cli import ArgumentParser, UsageError, check_output_file, run


def build_parser() -> ArgumentParser:
    parser = ArgumentParser(prog="python -m transfer.table", description=__doc__.split("\n")[0])
    parser.add_argument(
        "runs", nargs="+", type=Path, metavar="RUN_DIR", help="finished run folders"
    )
    parser.add_argument("--out", type=Path, default=None, help="also write the markdown table here")
    parser.add_argument("--json", type=Path, default=None, help="write the rows as JSON here")
    parser.add_argument(
        "--per-run",
        action="store_true",
        help="one row per run folder (default: runs that differ only in their seeds are merged)",
    )
    parser.add_argument(
        "--budgets",
        action="store_true",
        help="also compare each setting's quick and paper budgets on the seeds they share",
    )
    parser.add_argument(
        "--learning",
        type=Path,
        default=None,
        metavar="PNG",
        help="also plot each run's learner iterations per seed into this PNG",
    )
    return parser


def main(args) -> int:
    check_output_file(args.out, "--out")
    check_output_file(args.json, "--json", ".json")
    check_output_file(args.learning, "--learning", ".png")
    rows, learning, seeds = [], {}, {}
    for folder in args.runs:
        try:
            rows += run_rows(folder)
            if args.learning:
                for stage, records in learner_records(folder).items():
                    label = f"{folder.name}, {stage}"
                    learning[label] = records
                    seeds[label] = storage.read_json(folder / "config.json")["seeds"]
        except (TableError, LearningError, storage.CorruptFileError) as error:
            raise UsageError(str(error)) from None
    rows = rows if args.per_run else group(rows)
    text = markdown(rows)
    if args.budgets:
        text += "\n\nHow well the `quick` budget predicts the `paper` one:\n\n" + budget_comparison(
            rows
        )
    print(text)
    if args.out:
        args.out.write_text(text + "\n")
    if args.learning:
        plot_learning(args.learning, learning, seeds)
    if args.json:
        storage.atomic_write_json(args.json, [dataclasses.asdict(row) for row in rows])
    return 0


if __name__ == "__main__":
    sys.exit(run(main, build_parser()))
