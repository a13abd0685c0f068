"""A run's results: results.json, report.md (ratios with intervals, per seed, agreement), curves."""

from __future__ import annotations

import os
import platform
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

import envs
from envs.ant import FEATURE_SETS, FEATURE_TEXT, OBSERVATION_NAMES
from rewards import storage
from rewards.registry import project_commit
from transfer import __version__
from transfer.analysis.agreement import markdown as agreement_markdown
from transfer.analysis.agreement import run_agreement
from transfer.analysis.learning import LearningError, learner_records, plot_learning
from transfer.analysis.learning import markdown as learning_markdown
from transfer.analysis.stats import ratio_summary
from transfer.experiments.config import MODES, PAPER_GROUND_TRUTH, env_shape
from transfer.experiments.folders import Run
from transfer.experiments.sources import sources_text
from transfer.learners.registry import learner

#: The source and destination of the paper's Table 2.
PAPER_PAIR = ("transfer/CustomAnt-v0", "transfer/DisabledAnt-v0")


def write_report(
    run: Run,
    method: str,
    readouts: dict[str, dict[str, Any]],
    baseline: dict[str, Any],
    extra: dict[str, Any],
) -> dict[str, Any]:
    """results.json, report.md (a Table-2-style table with a bootstrap interval over seeds, the
    per-seed values and the reward agreement of ``transfer.agreement``), agreement.json and
    curves.png. ``readouts`` maps a label to a stage result; the first is the headline. Without
    learned rewards (``extra["rewards"]`` empty: BC) there is no agreement to compute."""
    cfg = run.config
    floor = envs.score_floor(cfg.dst)
    summaries = {
        label: {
            mode: ratio_summary(
                cfg.seeds, result["final"][mode], baseline["final"][mode], floor=floor
            )
            for mode in MODES
        }
        for label, result in readouts.items()
    }
    headline = next(iter(readouts))
    method_class = learner(cfg.method)
    row = method_class.paper_table_2
    on_paper_pair = is_paper_pair(cfg)
    paper_return = None if row is None or not on_paper_pair else getattr(row, cfg.kind)
    paper_ratio = None if paper_return is None else paper_return / PAPER_GROUND_TRUTH
    method_label = method_class.label
    if paper_ratio is not None:
        paper_text = f"the paper reports {paper_ratio:.2f} for {method_label}"
    elif on_paper_pair:
        paper_text = f"the paper's Table 2 has no {method_label} row"
    else:
        paper_text = "the paper's Table 2 is of Custom-Ant -> Disabled-Ant only"
    features = reward_features(cfg.learner.obs_indices, env_shape(cfg.dst)[0])
    reads = (
        f"{method_label} learns no reward"
        if not method_class.learns_reward
        else f"The reward reads {features}"
    )
    horizon = env_shape(cfg.dst)[1]
    # A resumed run may finish on newer code: keep every commit and date that wrote its results.
    path = run.dir / "results.json"
    before = storage.read_json(path) if path.exists() else {}
    commits = before.get("project_commits") or [c for c in [before.get("project_commit")] if c]
    dates = before.get("dates") or [d for d in [before.get("date")] if d]
    commit, today = project_commit(), time.strftime("%Y-%m-%d")
    results = {
        "kind": cfg.kind,
        "src": envs.resolve_env_id(cfg.src),
        "dst": envs.resolve_env_id(cfg.dst),
        "seeds": cfg.seeds,
        "budget": cfg.budget,
        "episodes_per_evaluation": cfg.schedule.eval_episodes,
        "reward_features": features,
        "headline": headline,
        "results": {
            label: {mode: summary.to_json() for mode, summary in by_mode.items()}
            for label, by_mode in summaries.items()
        },
        "method": cfg.method,
        "paper": {
            "method": cfg.method,
            "return": paper_return,
            "ground_truth": PAPER_GROUND_TRUTH,
            "ratio": paper_ratio,
        },
        "curves": {
            "ground_truth": baseline["curve"],
            **{label: r["curve"] for label, r in readouts.items()},
        },
        "wall_time_s": round(run.wall_time(), 1),
        "machine": f"{os.cpu_count()} cores, {platform.machine()}, CPU, torch {torch.__version__}, {cfg.threads} thread(s)",
        "date": today,
        "dates": [*dates, today] if dates[-1:] != [today] else dates,
        "project_version": __version__,
        "project_commit": commit,
        "project_commits": [*commits, commit] if commits[-1:] != [commit] else commits,
        "command": run.commands[0],
        "resumed_with": run.commands[1:],
        **extra,
    }
    if cfg.sources:  # several sources (``transfer.experiments.sources``); src is the first
        results["sources"] = [envs.resolve_env_id(name) for name in cfg.sources]
    title = {"reward_transfer": "Reward transfer", "data_transfer": "Data transfer"}[cfg.kind]
    best = summaries[headline]["deterministic"]
    lines = [
        f"# {title}: {' + '.join(results.get('sources', [results['src']]))} -> {results['dst']}",
        "",
        f"**{best.ratio:.2f} of the ground truth** ({best.interval_text()}, worst seed {best.worst_seed}: "
        f"{best.worst:.2f}; {len(cfg.seeds)} seeds, budget `{cfg.budget}`, deterministic policy); "
        f"{paper_text}. {reads}.",
        "",
        f"True return over {cfg.schedule.eval_episodes} episodes of {horizon} steps per seed at the end of training; mean +- "
        "std over seeds; ratio = mean / mean of SAC on the true reward (the same seeds)"
        + (
            f", both taken above {floor:.1f}, the mean return of random actions there (0: random, 1: "
            "the ground truth)"
            if floor
            else ""
        )
        + "; 95% interval: paired percentile bootstrap over seeds (scipy.stats.bootstrap).",
        "",
        "| read-out | policy | return | ground-truth SAC | ratio | 95% CI | worst seed | paper ratio |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for label, by_mode in summaries.items():
        for mode, row in by_mode.items():
            interval = f"[{row.interval[0]:.2f}, {row.interval[1]:.2f}]" if row.interval else "n/a"
            lines.append(
                f"| {label} | {mode} | {row.method_mean:.1f} +- {row.method_std:.1f} | "
                f"{row.ground_truth_mean:.1f} +- {row.ground_truth_std:.1f} | {row.ratio:.2f} | {interval} | "
                f"{row.worst:.2f} (seed {row.worst_seed}) | "
                + ("n/a" if paper_ratio is None else f"{paper_ratio:.2f}")
                + " |"
            )
    lines += [
        "",
        "Per seed (deterministic policy): true return, and its ratio to the same seed's ground truth.",
        "",
        "| seed | ground-truth SAC | " + " | ".join(summaries) + " |",
        "|---|---|" + "---|" * len(summaries),
    ]
    for i, seed in enumerate(cfg.seeds):
        cells = [
            f"{by_mode['deterministic'].method[i]:.1f} ({by_mode['deterministic'].per_seed[i]:.2f})"
            for by_mode in summaries.values()
        ]
        lines.append(f"| {seed} | {best.ground_truth[i]:.1f} | " + " | ".join(cells) + " |")
    for label, result in readouts.items():
        if picks := result.get("restarts"):
            restarts = len(picks["learned_returns"])
            chosen = ", ".join(
                f"{seed} {m // len(cfg.seeds)}"
                for seed, m in zip(cfg.seeds, picks["picked"], strict=True)
            )
            lines += [
                "",
                f"{label}: each learned reward trained {restarts} SACs from their own seeds; the read-out is, "
                f"per seed, the one whose policy that reward scores highest (never the true return); "
                f"restart picked per seed: {chosen}.",
            ]
    resumed = (
        f" (resumed {len(run.commands) - 1} time(s), last with `{run.commands[-1]}`)"
        if run.commands[1:]
        else ""
    )
    lines += [
        "",
        f"Method: {method}.",
        f"Command: `{results['command']}`{resumed}",
        f"Machine: {results['machine']}; wall time "
        f"{results['wall_time_s'] / 60:.1f} min; {' and '.join(results['dates'])}.",
    ]
    if cfg.sources:
        lines += ["", sources_text(cfg)]
    if source := extra.get("source_agent"):  # several sources: each one's agent in its own
        for each in source if isinstance(source, list) else [source]:
            lines += ["", source_note(each, method_label, cfg.seeds)]
    if cfg.budget != "paper":
        lines += ["", paper_budget_note(cfg)]
    if extra.get("rewards"):  # a policy-only method (BC) has no reward to compare with the true one
        agreement = run_agreement(run.dir, episodes=min(5, cfg.schedule.eval_episodes))
        lines += ["", agreement_markdown(agreement)]
    try:  # a transferred registry reward (``--reward``) has no learner stage
        stages = learner_records(run.dir)
    except LearningError:
        stages = {}
    if stages and (learning := learning_markdown(stages, list(cfg.seeds))):
        lines += ["", learning]
    storage.atomic_write_bytes(run.dir / "report.md", ("\n".join(lines) + "\n").encode())
    plot_curves(
        run.dir / "curves.png",
        title,
        {label: r["curve"] for label, r in readouts.items()},
        baseline["curve"],
        horizon,
    )
    if stages:
        plot_learning(
            run.dir / "learning.png",
            {f"{method_class.method}, {stage}": records for stage, records in stages.items()},
            {f"{method_class.method}, {stage}": list(cfg.seeds) for stage in stages},
        )
    # last: a run, and a sweep's cell, is finished once its results.json is there
    storage.atomic_write_json(path, results)
    return results


def source_note(source: dict[str, Any], method_label: str, seeds: list[int]) -> str:
    """Table 1's measure: the method's own agent in the source environment, as a fraction of
    the expert's return there (the mean return of the demonstrations it learned from), both
    above the source's score floor where it declares one (``envs.score_floor``)."""
    returns = np.asarray(source["final"]["deterministic"], dtype=float)
    floor = envs.score_floor(source["env"])
    fractions = (returns - floor) / (source["expert_return"] - floor)
    per_seed = ", ".join(f"{s} {f:.2f}" for s, f in zip(seeds, fractions, strict=True))
    return (
        f"In {source['env']} itself, {method_label}'s agent ended at {returns.mean():.1f} +- "
        f"{returns.std():.1f} (deterministic policy): **{fractions.mean():.2f} of the expert's "
        f"return** ({source['expert_return']:.1f}, the demonstrations'"
        + (f"; both above random actions' {floor:.1f}" if floor else "")
        + f"); per seed {per_seed}."
    )


#: The committed Table 2 rows a report quotes (``quoted_rows`` of the record's
#: results/table2.json), shipped with the package so that an installed one quotes them too;
#: ``python -m transfer.table --package-rows --write`` rewrites it from the record, and
#: tests/test_analysis.py checks that the two agree.
TABLE_2 = Path(__file__).with_name("table2.json")


def is_paper_pair(cfg) -> bool:
    """Whether the run goes from Custom-Ant to Disabled-Ant, the pair of the paper's Table 2 and
    of the committed Table 2 rows (which do not name their environments)."""
    return (envs.resolve_env_id(cfg.src), envs.resolve_env_id(cfg.dst)) == PAPER_PAIR


def quoted_rows(rows: list[dict]) -> list[dict]:
    """What of the committed Table 2 rows (``python -m transfer.table ... --json``) a report
    quotes (``paper_budget_note``): every paper-budget row, and every quick row of a paper row's
    experiment, setting and read-out; in their order."""
    paper = {(r["kind"], r["changes"], r["readout"]) for r in rows if r["budget"] == "paper"}
    return [
        r
        for r in rows
        if r["budget"] == "paper"
        or (r["budget"] == "quick" and (r["kind"], r["changes"], r["readout"]) in paper)
    ]


def paper_budget_note(cfg, rows: list[dict] | None = None) -> str:
    """What the ``paper`` budget gave with this run's settings, from the committed Table 2 rows
    (``rows``; by default those shipped with the package, ``TABLE_2``)."""
    import dataclasses

    from transfer.analysis.table import changes, seed_pool

    if not is_paper_pair(cfg):
        return (
            f"Budget `{cfg.budget}` is not the paper's; the committed paper-budget runs "
            "are of Custom-Ant -> Disabled-Ant only."
        )
    ours = changes(dataclasses.asdict(cfg))
    if rows is None:
        rows = storage.read_json(TABLE_2) if TABLE_2.is_file() else []
    match = [
        r for r in rows if r["kind"] == cfg.kind and r["budget"] == "paper" and r["changes"] == ours
    ]
    if not match:
        return (
            f"Budget `{cfg.budget}` is not the paper's (500 ML-IRL iterations), and no paper-budget run with "
            f"these settings (`{ours}`) is committed yet (results/table2.json)."
        )
    notes = []
    for row in match:
        s = row["summary"]
        interval = (
            f", 95% CI [{s['interval'][0]:.2f}, {s['interval'][1]:.2f}]" if s["interval"] else ""
        )
        pool = seed_pool(s["seeds"])
        notes.append(
            f"{s['ratio']:.2f}{interval}, worst seed {s['worst']:.2f} ({row['readout']}, "
            f"{'' if pool == 'other' else pool + ' '}seeds {', '.join(map(str, s['seeds']))}, "
            f"run {row['run']})"
        )
    return (
        f"Budget `{cfg.budget}` is not the paper's; with these settings the `paper` budget gave "
        + "; ".join(notes)
        + "."
        + quick_versus_paper(rows, match)
    )


def quick_versus_paper(rows: list[dict], paper_rows: list[dict]) -> str:
    """For each paper-budget row, the ``quick`` row of its setting on the seeds both ran: how
    far apart the two budgets' ratios are there (empty when no such row is committed)."""
    from transfer.analysis.stats import paired_ratios

    notes = []
    for paper in paper_rows:
        for quick in rows:
            key = ("kind", "changes", "readout")
            if quick["budget"] != "quick" or any(quick[k] != paper[k] for k in key):
                continue
            q, p = quick["summary"], paper["summary"]
            seeds = [s for s in q["seeds"] if s in p["seeds"]]
            if not seeds:
                continue
            pick = [
                [summary["per_seed"][summary["seeds"].index(s)] for s in seeds]
                for summary in (q, p)
            ]
            agreement = paired_ratios(seeds, *pick)
            rho = (
                f", Spearman {agreement.spearman:+.2f} over seeds"
                if agreement.spearman is not None
                else ""
            )
            notes.append(
                f" On seeds {', '.join(map(str, seeds))}, which both budgets ran, the paper budget's "
                f"ratio was {agreement.mean_difference:+.2f} from the quick one's per seed on "
                f"average{rho} ({quick['readout']})."
            )
    return "".join(notes)


def reward_features(indices: tuple[int, ...] | None, obs_dim: int = len(OBSERVATION_NAMES)) -> str:
    """What a reward reads, in words: all ``obs_dim`` entries, or the named ones (the ants')."""
    if indices is None:
        return f"all {obs_dim} observation entries"
    for name, members in FEATURE_SETS.items():
        if list(indices) == list(members):
            return FEATURE_TEXT[name]
    return f"{len(indices)} observation entries {list(indices)}"


def plot_curves(
    path: Path,
    title: str,
    method_curves: dict[str, list[dict]],
    baseline_curve: list[dict],
    horizon: int,
) -> None:
    """Each curve's mean over seeds with its min-max band, per evaluation mode. The ground
    truth is drawn wider, beneath the read-outs, so that one which matches it (before any
    learning, both are the same seed's initial policy) still shows it at its edges."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, axes = plt.subplots(1, 2, figsize=(10, 3.6), sharey=True)
    curves = [("ground-truth SAC", baseline_curve), *method_curves.items()]
    for ax, mode in zip(axes, MODES, strict=True):
        for k, (label, curve) in enumerate(curves):
            if not curve:
                continue
            steps = np.array([p["step"] for p in curve])
            values = np.array([p[mode] for p in curve])
            ax.plot(steps, values.mean(1), color=f"C{k}", label=label, lw=3.5 if k == 0 else 1.5)
            ax.fill_between(steps, values.min(1), values.max(1), color=f"C{k}", alpha=0.2)
        ax.set_title(f"{title}: {mode} policy")
        ax.set_xlabel("env steps in the destination")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel(f"true return ({horizon} steps)")
    axes[0].legend()
    figure.tight_layout()
    figure.savefig(path, dpi=110)
    plt.close(figure)
