"""Tables of finished run folders: one row per read-out, with its interval over seeds.

Rows are computed from what every run folder keeps whatever code made it (``config.json``, each
stage's ``done.json`` and ``agreement.json``), not from its report, so that runs of different
versions land in one table. A row names the settings in which its run differs from today's
defaults for its kind and budget, as the ``--set`` arguments that would reproduce it.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

import envs
from envs.ant import FEATURE_SETS
from rewards import storage
from transfer.analysis.stats import RatioSummary, paired_ratios, ratio_summary
from transfer.errors import TransferError
from transfer.learners.registry import learner
from transfer.methods import readouts

NOT_SETTINGS = {"kind", "budget", "seeds", "demos", "source_demos", "reward", "threads"}
KINDS = ("reward_transfer", "data_transfer")
#: What the tables read of a run's files (``storage.check_fields``): a hand-damaged file is one
#: ``CorruptFileError``.
CONFIG_FIELDS = {"budget": str, "seeds": list, "method": str, "readouts": list}
FINAL = {"final.deterministic": list}
POINT = {"step": int, "deterministic": list}
#: Settings that change how a run is observed or computed, or add a labelled read-out (its own
#: table row), not what it learns.
NOT_LEARNING = {
    "readouts",
    "retrain",
    "learner.average_window",
    "schedule.irl_record_every",
    "schedule.irl_checkpoint_every",
    "schedule.curve_episodes",
    "schedule.eval_every",
    "schedule.irl_eval_every",
    *(f"{p}.{k}" for p in ("sac", "learner.sac") for k in ("compile", "device", "flush_denormals")),
}


class TableError(TransferError):
    """A folder that is not a finished transfer run."""


@dataclass(frozen=True)
class Row:
    run: str
    """the run folder's name"""
    kind: str
    budget: str
    changes: str
    """settings that differ from today's defaults, as ``--set`` would give them ('defaults': none)"""
    readout: str
    summary: RatioSummary
    """deterministic policy, final evaluation"""
    kendall_tau: float | None
    """mean rank agreement of the learned rewards with the true return (``transfer.agreement``;
    None for a read-out whose rewards it did not score)"""
    commit: str | None


def encode(value: Any) -> str:
    return json.dumps(value, separators=(",", ":"))


def feature_name(indices: list[int] | None) -> str:
    """A reward's inputs as ``--set learner.obs_indices`` takes them: all, a named set, a list."""
    if indices is None:
        return "all"
    named = [name for name, members in FEATURE_SETS.items() if list(members) == list(indices)]
    return named[0] if named else encode(indices)


def changes(config: dict[str, Any]) -> str:
    """The run's settings that differ from today's defaults for its kind and budget (leaving out
    those that only change how it is observed or computed, ``NOT_LEARNING``)."""
    from transfer.experiments.config import (
        PipelineConfig,
        default_config,
        field_defaults,
        flatten,
    )

    ends = {k: config[k] for k in ("src", "dst", "method") if k in config}
    default = flatten(dataclasses.asdict(default_config(config["kind"], config["budget"], **ends)))
    ours = flatten({"demo_episodes": None, **config})  # the first runs used every demonstration
    # a setting newer than the run: it ran as the setting's field default (its code had no such
    # option), not as today's default for its envs
    ours = {**{k: v for k, v in field_defaults().items() if k in default}, **ours}
    # each method against its own defaults, and named when it is not the default one
    method = config.get("method", PipelineConfig.method)
    differ = [] if method == PipelineConfig.method else [f"method={encode(method)}"]
    for key, value in sorted(ours.items()):
        if key.split(".")[0] in NOT_SETTINGS or key in NOT_LEARNING or key not in default:
            continue
        normal = list(value) if isinstance(value, tuple) else value
        expected = list(default[key]) if isinstance(default[key], tuple) else default[key]
        if normal != expected:
            differ.append(
                f"{key}={feature_name(normal) if key.endswith('obs_indices') else encode(normal)}"
            )
    return " ".join(differ) or "defaults"


def matched_label(method: str) -> str:
    """The label of a data transfer's learner agent read out at the ground truth's env steps."""
    return f"{learner(method).label} agent at the ground truth's env steps (curve evaluation)"


def matched_steps(learner: Path, truth: Path) -> list[float] | None:
    """The learner agent's true returns per seed at the ground-truth SAC's env steps: its
    evaluation curve's last point at or before the ground truth's final step (a data transfer's
    agent trains for ``iterations x sac_steps`` env steps, e.g. 1.25M at the paper budget, the
    ground truth for its own 250k, so its final ratio mixes the reward's quality with five times
    the experience). The curve's points are deterministic evaluations on the final one's seeds
    but of ``schedule.curve_episodes`` episodes (not ``eval_episodes``); None without a point."""
    steps = storage.read_json(truth / "done.json", {"final.step": int})["final"]["step"]
    curve = storage.read_json(learner / "done.json", {}).get("curve") or []
    for number, point in enumerate(curve):
        storage.check_fields(point, POINT, f"{learner / 'done.json'}: curve[{number}]")
    points = [p for p in curve if p["step"] <= steps]
    return points[-1]["deterministic"] if points else None


def run_rows(run_dir: Path, matched: bool = False) -> list[Row]:
    """Every read-out of one finished run folder; with ``matched``, a data transfer's learner
    agent at the ground truth's env steps too (``matched_steps``), a labelled row of its own."""
    run_dir = Path(run_dir)
    if not (run_dir / "config.json").is_file():
        raise TableError(f"{run_dir}: not a run folder (no config.json)")
    config = storage.read_json(run_dir / "config.json")
    if not isinstance(config, dict) or config.get("kind") not in KINDS:
        raise TableError(f"{run_dir}: not a transfer run folder")
    storage.check_fields(config, CONFIG_FIELDS, str(run_dir / "config.json"))
    stages = {p.name.split("_", 1)[-1]: p for p in sorted((run_dir / "stages").glob("*_*"))}
    truth = stages.get("sac_true_reward")
    if truth is None or not (truth / "done.json").is_file():
        raise TableError(f"{run_dir}: the ground-truth stage is not finished")
    ground_truth = storage.read_json(truth / "done.json", FINAL)["final"]["deterministic"]
    floor = envs.score_floor(config["dst"])
    agreement = run_dir / "agreement.json"
    expect = {"kendall_tau": list}
    taus = storage.read_json(agreement, expect)["kendall_tau"] if agreement.is_file() else []
    taus = [t for t in taus if t == t]  # NaN where a reward ranked nothing
    results = run_dir / "results.json"
    commit = storage.read_json(results, {}).get("project_commit") if results.is_file() else None
    rows = []
    labels = readouts(config["kind"], config["method"], config["readouts"])
    destination = f"{learner(config['method']).method}_destination"
    learner_stage = stages.get(destination)
    for number, (stage, label) in enumerate(labels.items()):
        if stage == "closest":  # the learner stage's agents closest to the expert's states
            done = learner_stage / "done.json" if learner_stage is not None else None
            picked = storage.read_json(done, {}).get("closest") if done and done.is_file() else None
            if not picked:
                continue
            final = storage.check_fields(picked, FINAL, f"{done}: closest")["final"][
                "deterministic"
            ]
        elif stage not in stages or not (stages[stage] / "done.json").is_file():
            continue
        else:
            final = storage.read_json(stages[stage] / "done.json", FINAL)["final"]["deterministic"]
        # transfer.agreement scores the headline's rewards: every data-transfer read-out's,
        # only the first read-out's of a reward transfer
        scored = taus and stage != "closest" and (config["kind"] == "data_transfer" or number == 0)
        row = Row(
            run=run_dir.name,
            kind=config["kind"],
            budget=config["budget"],
            changes=changes(config),
            readout=label,
            summary=ratio_summary(config["seeds"], final, ground_truth, floor=floor),
            kendall_tau=float(np.mean(taus)) if scored else None,
            commit=commit,
        )
        rows.append(row)
        if matched and stage == destination:
            early = matched_steps(stages[stage], truth)
            if early is not None:
                rows.append(
                    dataclasses.replace(
                        row,
                        readout=matched_label(config["method"]),
                        summary=ratio_summary(config["seeds"], early, ground_truth, floor=floor),
                        kendall_tau=None,
                    )
                )
    if not rows:
        raise TableError(f"{run_dir}: no finished read-out stage")
    return rows


def seed_pool(seeds: list[int]) -> str:
    """The named pool (``SEED_POOLS``: 'tuning', 'held-out', 'fresh', 'final') that holds all of
    ``seeds``, else 'other': pools a table never merges."""
    from transfer.experiments.config import SEED_POOLS

    for name, pool in SEED_POOLS.items():
        if set(seeds) <= set(pool):
            return name
    return "other"


def group(rows: list[Row]) -> list[Row]:
    """Rows that differ only in their seeds (e.g. one run per seed) merged into one, in order
    of first appearance; a merged row's run is the first run's name with ``+K`` more. Runs that
    share a seed and a setting are repeats (other code, other streams) and stay apart, and so do
    the tuning and the held-out seeds (a result on the one is no evidence on the other)."""
    groups: list[tuple[tuple, list[Row]]] = []
    for row in rows:
        key = (row.kind, row.budget, row.changes, row.readout, seed_pool(row.summary.seeds))
        key += (row.summary.floor,)
        fits = [
            members
            for k, members in groups
            if k == key
            and not {s for r in members for s in r.summary.seeds} & set(row.summary.seeds)
        ]
        if fits:
            fits[0].append(row)
        else:
            groups.append((key, [row]))
    merged = []
    for _, members in groups:
        seeds = [s for r in members for s in r.summary.seeds]
        summary = ratio_summary(
            seeds,
            [v for r in members for v in r.summary.method],
            [v for r in members for v in r.summary.ground_truth],
            floor=members[0].summary.floor,
        )
        taus = [r.kendall_tau for r in members if r.kendall_tau is not None]
        commits = sorted({r.commit for r in members if r.commit})
        name = members[0].run + (f" +{len(members) - 1}" if len(members) > 1 else "")
        merged.append(
            dataclasses.replace(
                members[0],
                run=name,
                summary=summary,
                kendall_tau=float(np.mean(taus)) if taus else None,
                commit=",".join(commits) or None,
            )
        )
    return merged


def markdown(rows: list[Row]) -> str:
    """One line per row: settings, per-seed ratios, mean ratio with its interval, worst seed."""
    lines = [
        "| run | kind | budget | changes from the defaults | read-out | seeds | return | ground truth | ratio | 95% CI | worst seed | per-seed ratios | tau |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for row in rows:
        s = row.summary
        interval = f"[{s.interval[0]:.2f}, {s.interval[1]:.2f}]" if s.interval else "n/a"
        tau = f"{row.kendall_tau:+.2f}" if row.kendall_tau is not None else ""
        lines.append(
            f"| {row.run} | {row.kind.replace('_', ' ')} | {row.budget} | `{row.changes}` | {row.readout} | "
            f"{','.join(map(str, s.seeds))} | {s.method_mean:.1f} +- {s.method_std:.1f} | "
            f"{s.ground_truth_mean:.1f} +- {s.ground_truth_std:.1f} | **{s.ratio:.2f}** | {interval} | "
            f"{s.worst:.2f} (seed {s.worst_seed}) | {' '.join(f'{r:.2f}' for r in s.per_seed)} | {tau} |"
        )
    return "\n".join(lines)


def _on_seeds(summary: RatioSummary, seeds: list[int]) -> RatioSummary:
    """``summary`` restricted to ``seeds``."""
    at = [summary.seeds.index(s) for s in seeds]
    return ratio_summary(
        seeds,
        [summary.method[i] for i in at],
        [summary.ground_truth[i] for i in at],
        floor=summary.floor,
    )


def _paired_lines(pairs: list[tuple[Row, Row]], columns: list[str]) -> list[str]:
    """A markdown row per (base, other) pair, on the seeds the two share: the two ratios there,
    the per-seed ratios side by side, the mean difference with its interval, the Spearman.
    ``columns`` are the first cells of each row, one per pair, then the pair itself."""
    lines = []
    for first, (a, b) in zip(columns, pairs, strict=True):
        seeds = [s for s in a.summary.seeds if s in b.summary.seeds]
        if not seeds:
            continue
        shared = [_on_seeds(row.summary, seeds) for row in (a, b)]
        paired = paired_ratios(seeds, *(r.per_seed for r in shared))
        interval = (
            f"[{paired.interval[0]:+.2f}, {paired.interval[1]:+.2f}]" if paired.interval else "n/a"
        )
        rho = f"{paired.spearman:+.2f}" if paired.spearman is not None else "n/a"
        pairs_text = " ".join(
            f"{x:.2f}->{y:.2f}" for x, y in zip(paired.base, paired.other, strict=True)
        )
        lines.append(
            f"| {first} | {','.join(map(str, seeds))} | {shared[0].ratio:.2f} | "
            f"{shared[1].ratio:.2f} | {pairs_text} | {paired.mean_difference:+.2f} {interval} | "
            f"{rho} |"
        )
    return lines


def budget_comparison(rows: list[Row], cheap: str = "quick", expensive: str = "paper") -> str:
    """For every setting and read-out run at both budgets, on the seeds they share: the two
    ratios on those seeds, the per-seed ratios side by side, the mean difference with its
    interval, and the rank correlation over seeds; a markdown table (no rows: a sentence)."""
    pairs = [
        (a, b)
        for a in rows
        for b in rows
        if (a.kind, a.changes, a.readout) == (b.kind, b.changes, b.readout)
        and (a.budget, b.budget) == (cheap, expensive)
    ]
    columns = [f"{a.kind.replace('_', ' ')} | `{a.changes}` | {a.readout}" for a, _ in pairs]
    lines = _paired_lines(pairs, columns)
    if not lines:
        return f"No setting was run at both the `{cheap}` and the `{expensive}` budget on shared seeds."
    return "\n".join(
        [
            f"| kind | changes from the defaults | read-out | seeds | {cheap} | {expensive} | per-seed {cheap} -> {expensive} | mean difference, 95% CI | Spearman over seeds |",
            "|---|---|---|---|---|---|---|---|---|",
            *lines,
        ]
    )


def versus_comparison(rows: list[Row], base: str = "defaults") -> str:
    """Every other setting against the run whose changes are ``base`` ('defaults': today's
    defaults; or a changes string as the table prints it, e.g. ``learner.reward_grad_penalty=0.0``),
    of the same experiment, budget and read-out, on the seeds both ran: what the difference does
    seed by seed, with the interval of its mean effect (a paired comparison: each seed's two runs
    share their ground truth and expert trajectory); a markdown table (no pairs: a sentence)."""
    pairs = [
        (a, b)
        for b in rows
        for a in rows
        if a.changes == base != b.changes
        and (a.kind, a.budget, a.readout) == (b.kind, b.budget, b.readout)
    ]
    columns = [
        f"{b.kind.replace('_', ' ')} | {b.budget} | `{b.changes}` | {b.readout}" for _, b in pairs
    ]
    lines = _paired_lines(pairs, columns)
    if not lines:
        return (
            f"No other setting shares seeds with a run of `{base}` "
            "(same experiment, budget and read-out)."
        )
    return "\n".join(
        [
            f"| kind | budget | setting | read-out | seeds | `{base}` | setting | per-seed `{base}` -> setting | mean difference, 95% CI | Spearman over seeds |",
            "|---|---|---|---|---|---|---|---|---|---|",
            *lines,
        ]
    )
