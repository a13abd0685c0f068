"""A sweep's report: one table per experiment, and a figure of every setting's ratio."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from rewards import storage
from transfer.experiments.sweeps.spec import Cell, Sweep, load


def report(folder: Path) -> str:
    """report.md (one table per experiment, a row per setting, seeds merged; where the defaults
    ran, each change against them seed by seed) and report.png; for a matrix, its table,
    ``matrix.json`` and ``matrix.png`` instead."""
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
    for experiment in [] if sweep.matrix else sweep.experiments:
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
    if sweep.matrix:
        lines += matrix_report(folder, sweep, finished)
    (folder / "report.md").write_text("\n".join(lines))
    if all_rows:
        plot(folder / "report.png", all_rows)
    return "\n".join(lines)


def matrix_entries(folder: Path, sweep: Sweep, finished: list[Cell]) -> dict[str, Any]:
    """``{experiment: {setting: {destination: entry}}}`` over the finished cells, each entry
    the headline read-out's ratio to the destination's ground truth with its 95% interval,
    worst seed, per-seed ratios and the rewards' Kendall tau (where ``transfer.agreement``
    scored them), a setting's seed groups merged."""
    from transfer.analysis.agreement import diagnosis
    from transfer.analysis.table import group, run_rows

    matrix: dict[str, Any] = {}
    for experiment in sweep.experiments:
        for setting in sweep.settings():
            for dst in sweep.destinations:
                cells = [
                    c
                    for c in finished
                    if (c.experiment, c.variant, c.dst) == (experiment, setting.name, dst)
                ]
                if not cells:
                    continue
                rows = [run_rows(folder / "cells" / c.name)[0] for c in cells]  # the headline
                (row,) = group(rows)
                verdicts = [
                    v
                    for c in cells
                    if (scored := folder / "cells" / c.name / "agreement.json").is_file()
                    for v in diagnosis(storage.read_json(scored, {"policies": list}))
                ]
                matrix.setdefault(experiment, {}).setdefault(setting.name, {})[dst] = {
                    **row.summary.to_json(),
                    "kendall_tau": row.kendall_tau,
                    "diagnosis": verdicts,
                    "cells": [c.name for c in cells],
                }
    return matrix


def matrix_report(folder: Path, sweep: Sweep, finished: list[Cell]) -> list[str]:
    """The matrix (settings by destinations) as markdown lines, ``matrix.json`` and
    ``matrix.png``."""
    matrix = matrix_entries(folder, sweep, finished)
    storage.atomic_write_json(
        folder / "matrix.json",
        {"src": sweep.src, "destinations": sweep.destinations, "budget": sweep.budget,
         "seeds": sweep.seeds, "matrix": matrix},
    )  # fmt: skip
    lines = []
    for experiment, settings in matrix.items():
        lines += [
            f"## Matrix: {experiment} transfer from {sweep.src}",
            "",
            "Ratio to the destination's SAC on the true reward (deterministic policy), its 95% "
            "interval, the worst seed, and the learned rewards' Kendall tau with the true return.",
            "",
            "| setting | " + " | ".join(sweep.destinations) + " |",
            "|---|" + "---|" * len(sweep.destinations),
        ]
        for name, row in settings.items():
            lines.append(
                f"| {name} | "
                + " | ".join(entry_text(row.get(d)) for d in sweep.destinations)
                + " |"
            )
        lines += ["", *diagnosis_lines(settings)]
    if matrix:
        plot_matrix(folder / "matrix.png", sweep, matrix)
    return lines


def diagnosis_lines(settings: dict[str, Any]) -> list[str]:
    """Where a seed fell short of the ground truth, whether its reward or SAC failed
    (``transfer.analysis.agreement.diagnosis``), one bullet per cell."""
    lines = []
    for name, row in settings.items():
        for dst, entry in row.items():
            short = [v for v in entry.get("diagnosis", []) if v["verdict"] != "reached"]
            if not short:
                continue
            parts = []
            for v in short:
                (mine, best), (paid_mine, paid_best) = v["true_returns"], v["learned_returns"]
                why = (
                    "the optimiser: its reward pays the ground truth's policy more"
                    if v["verdict"] == "optimiser"
                    else "the reward: it pays its own weaker policy at least as much"
                )
                parts.append(
                    f"seed {v['seed']}, {why} (true return {mine:.1f} against {best:.1f}; "
                    f"learned {paid_mine:.1f} against {paid_best:.1f})"
                )
            lines.append(f"- {name} -> {dst}: " + "; ".join(parts) + ".")
    return [*lines, ""] if lines else []


def entry_text(entry: dict[str, Any] | None) -> str:
    if entry is None:
        return "pending"
    interval = entry["interval"]
    text = f"**{entry['ratio']:.2f}**"
    text += f" [{interval[0]:.2f}, {interval[1]:.2f}]" if interval else ""
    text += f", worst {entry['worst']:.2f}"
    if entry["kendall_tau"] is not None:
        text += f", tau {entry['kendall_tau']:+.2f}"
    return text


def plot_matrix(path: Path, sweep: Sweep, matrix: dict[str, Any]) -> None:
    """One heatmap per experiment: settings by destinations, coloured by the mean ratio, each
    square labelled with it and its worst seed."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    experiments = list(matrix)
    width = 1.3 * len(sweep.destinations) + 2.5
    height = sum(0.5 * len(matrix[e]) + 1.2 for e in experiments)
    figure, axes = plt.subplots(len(experiments), 1, figsize=(width, height), squeeze=False)
    for ax, experiment in zip(axes[:, 0], experiments, strict=True):
        settings = list(matrix[experiment])
        values = np.full((len(settings), len(sweep.destinations)), np.nan)
        for i, name in enumerate(settings):
            for j, dst in enumerate(sweep.destinations):
                if (entry := matrix[experiment][name].get(dst)) is not None:
                    values[i, j] = entry["ratio"]
                    ax.text(j, i, f"{entry['ratio']:.2f}\n({entry['worst']:.2f})",
                            ha="center", va="center", fontsize=7)  # fmt: skip
        image = ax.imshow(values, cmap="RdYlGn", vmin=0.0, vmax=1.2, aspect="auto")
        ax.set_xticks(range(len(sweep.destinations)), sweep.destinations, rotation=30,
                      ha="right", fontsize=7)  # fmt: skip
        ax.set_yticks(range(len(settings)), settings, fontsize=7)
        ax.set_title(f"{experiment} transfer from {sweep.src}: ratio to ground truth (worst seed)",
                     fontsize=8)  # fmt: skip
        figure.colorbar(image, ax=ax, fraction=0.03)
    figure.tight_layout()
    figure.savefig(path, dpi=110)
    plt.close(figure)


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
