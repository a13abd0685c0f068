"""A sweep's report: one table per experiment, and a figure of every setting's ratio."""

from __future__ import annotations

from pathlib import Path

from transfer.experiments.sweeps.spec import load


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
