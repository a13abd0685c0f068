"""Tabulate finished transfer runs: ratio to the ground truth, 95% interval, worst seed, per run.

``python -m transfer.table RUN_DIR [RUN_DIR ...]`` prints one markdown row per read-out (SAC on
the learned reward; the ML-IRL agent and, when run, the retrained SAC of data transfer), naming
the settings in which each run differs from today's defaults; runs that differ only in their seeds
(one run per seed, as sweeps make them) are merged into one row; repeats of a seed stay apart. ``--out`` also writes it to a file
and ``--json`` writes the rows as JSON. This is how the README's tables are made.

``--matched-steps`` adds a data transfer's learner agent at the ground truth's env steps, read
from its evaluation curve (a labelled row: the headline agent trains on five times the steps).
``--budgets`` adds how well the ``quick`` budget predicts the ``paper`` one: for every setting run
at both, on the seeds they share, the per-seed ratios side by side, their mean difference with a
bootstrap interval, and the rank correlation over seeds. ``--versus defaults`` pairs every
changed setting with the defaults' run of the same experiment, budget and read-out the same way
(an ablation table of per-seed effects with the interval of the mean effect); ``--versus
CHANGES`` pairs every other setting with the run of that one instead, as the table's "changes"
column prints it (e.g. a regularizer against the run without it).

``--readme`` prints the README's generated tables (Table 2's headline, the methods', the new tasks'
rows) from the committed rows, ``results/table2.json`` (``--rows``); with ``--write`` it
rewrites them in README.md, between their markers (``transfer.analysis.readme``).
``--package-rows`` prints the committed rows a run's report quotes (every paper-budget row and
the quick rows of their settings), which the package ships as ``transfer/experiments/table2.json``;
with ``--write`` it rewrites that copy. Both read the checkout the command runs in.

``--learning PNG`` plots each run's learner iterations, a row of panels per run and a line per
seed (``transfer.analysis.learning``: the agent's true return, the learned reward's per-step
correlation with the true one, the expert-minus-agent reward gap, the reward's spread);
``--learning-at 100,250,500`` tabulates them per seed at those iterations.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path

from rewards import storage
from transfer.analysis import readme
from transfer.analysis.learning import LearningError, learner_records, markdown_at, plot_learning
from transfer.analysis.table import (
    TableError,
    budget_comparison,
    group,
    markdown,
    run_rows,
    versus_comparison,
)
from transfer.cli import ArgumentParser, UsageError, check_output_file, run
from transfer.experiments import report

#: The committed Table 2 rows (``--json`` of the runs results/TABLE2.md names), in a checkout.
COMMITTED_ROWS = Path("results") / "table2.json"


def build_parser() -> ArgumentParser:
    parser = ArgumentParser(prog="python -m transfer.table", description=__doc__.split("\n")[0])
    parser.add_argument(
        "runs", nargs="*", type=Path, metavar="RUN_DIR", help="finished run folders"
    )
    parser.add_argument(
        "--readme",
        nargs="?",
        type=Path,
        const=Path("README.md"),
        default=None,
        metavar="README",
        help="instead of tables of RUN_DIRs: the README's generated tables, from the committed "
        "rows (--rows); README names the file --write rewrites (default: README.md)",
    )
    parser.add_argument(
        "--package-rows",
        nargs="?",
        type=Path,
        const=report.TABLE_2,
        default=None,
        metavar="JSON",
        help="instead of tables of RUN_DIRs: the committed rows (--rows) a run's report quotes, "
        "every paper-budget row and the quick rows of their settings; JSON names the file "
        "--write rewrites (default: the package's copy, transfer/experiments/table2.json)",
    )
    parser.add_argument(
        "--rows",
        type=Path,
        default=COMMITTED_ROWS,
        metavar="JSON",
        help="with --readme or --package-rows: the committed Table 2 rows (default: "
        f"{COMMITTED_ROWS}, in the checkout the command runs in)",
    )
    parser.add_argument(
        "--write",
        action="store_true",
        help="with --readme or --package-rows: rewrite the README's generated tables in place, "
        "between their markers, or the package's rows",
    )
    parser.add_argument("--out", type=Path, default=None, help="also write the markdown table here")
    parser.add_argument("--json", type=Path, default=None, help="write the rows as JSON here")
    parser.add_argument(
        "--per-run",
        action="store_true",
        help="one row per run folder (default: runs that differ only in their seeds are merged)",
    )
    parser.add_argument(
        "--matched-steps",
        action="store_true",
        help="also read out each data transfer's learner agent at the ground truth's env steps "
        "(its evaluation curve there: schedule.curve_episodes episodes), a row of its own",
    )
    parser.add_argument(
        "--budgets",
        action="store_true",
        help="also compare each setting's quick and paper budgets on the seeds they share",
    )
    parser.add_argument(
        "--versus",
        default=None,
        metavar="CHANGES",
        help="also compare each setting with the run of CHANGES ('defaults', or a 'changes' cell "
        "of the table, e.g. 'learner.reward_grad_penalty=0.0') of the same experiment, budget and "
        "read-out, seed by seed (an ablation table)",
    )
    parser.add_argument(
        "--learning",
        type=Path,
        default=None,
        metavar="PNG",
        help="also plot each run's learner iterations per seed into this PNG",
    )
    parser.add_argument(
        "--learning-at",
        type=iterations_list,
        default=None,
        metavar="K1,K2",
        help="also tabulate each run's learner at these iterations, per seed (true return, "
        "per-step correlation, reward gap, expert states on the clamp)",
    )
    return parser


def iterations_list(text: str) -> list[int]:
    """argparse type: comma-separated iterations, each at least 1."""
    try:
        values = [int(v) for v in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: comma-separated integers") from None
    if min(values) < 1:
        raise argparse.ArgumentTypeError(f"{text}: iterations start at 1")
    return values


def new_tasks_record(root: Path) -> dict:
    """The new tasks' block's inputs from the checkout at ``root``: the matrix's ``matrix.json``
    and each source set's headline summary (None where its run has not finished)."""
    sources = {}
    for label, folder in readme.SOURCE_SETS:
        try:
            sources[label] = run_rows(root / folder)[0].summary.to_json()
        except TableError:
            sources[label] = None
    return {"matrix": storage.read_json(root / readme.MATRIX / "matrix.json"), "sources": sources}


def write_readme(args) -> int:
    """``--readme``: print the README's generated tables; with ``--write``, put them in place."""
    if args.runs:
        raise UsageError(f"--readme reads {args.rows}: give it no RUN_DIR")
    try:
        root = args.rows.resolve().parent.parent  # the checkout of results/table2.json
        blocks = readme.blocks(storage.read_json(args.rows), new_tasks_record(root))
        if args.write:
            check_output_file(args.readme, "--readme")
            text = args.readme.read_text() if args.readme.is_file() else ""
            new = readme.replace(text, blocks)
            if new != text:
                storage.atomic_write_bytes(args.readme, new.encode())
            print(f"{args.readme}: {'rewritten' if new != text else 'already up to date'}")
            return 0
    except (readme.ReadmeError, storage.CorruptFileError) as error:
        raise UsageError(str(error)) from None
    for name, block in blocks.items():
        begin, end = readme.markers(name)
        print(f"{begin}\n{block}\n{end}\n")
    return 0


def write_package_rows(args) -> int:
    """``--package-rows``: print the committed rows a report quotes; with ``--write``, rewrite
    the package's copy of them."""
    if args.runs:
        raise UsageError(f"--package-rows reads {args.rows}: give it no RUN_DIR")
    try:
        rows = report.quoted_rows(storage.read_json(args.rows))
    except storage.CorruptFileError as error:
        raise UsageError(str(error)) from None
    if not args.write:
        print(json.dumps(rows, indent=2, sort_keys=True))
        return 0
    check_output_file(args.package_rows, "--package-rows", ".json")
    same = args.package_rows.is_file() and storage.read_json(args.package_rows) == rows
    if not same:
        storage.atomic_write_json(args.package_rows, rows)
    print(f"{args.package_rows}: {'already up to date' if same else 'rewritten'}, {len(rows)} rows")
    return 0


def main(args) -> int:
    if args.readme is not None and args.package_rows is not None:
        raise UsageError("--readme or --package-rows, not both")
    if args.readme is not None:
        return write_readme(args)
    if args.package_rows is not None:
        return write_package_rows(args)
    if args.write:
        raise UsageError(
            "--write rewrites the README's tables or the package's rows: give it with --readme "
            "or --package-rows"
        )
    if not args.runs:
        raise UsageError("give one or more finished RUN_DIRs (or --readme)")
    check_output_file(args.out, "--out")
    check_output_file(args.json, "--json", ".json")
    check_output_file(args.learning, "--learning", ".png")
    rows, learning, seeds, at = [], {}, {}, []
    for folder in args.runs:
        try:
            rows += run_rows(folder, args.matched_steps)
            if args.learning_at:
                at.append(
                    f"`{folder}`\n\n" + markdown_at(learner_records(folder), args.learning_at)
                )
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
    if args.versus:
        if not any(row.changes == args.versus for row in rows):
            raise UsageError(
                f"--versus {args.versus!r}: no run of that setting among the runs given "
                f"(their settings: {', '.join(sorted({row.changes for row in rows}))})"
            )
        text += f"\n\nEach setting against `{args.versus}`, on the seeds both ran:\n\n"
        text += versus_comparison(rows, args.versus)
    if at:
        text += "\n\nThe learners at iterations " + ", ".join(map(str, args.learning_at))
        text += " (`--learning-at`):\n\n" + "\n\n".join(at)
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
