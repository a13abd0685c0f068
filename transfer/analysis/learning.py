"""How a reward learner's iterations went, per seed: the curves behind a transfer result.

A run's ``metrics.jsonl`` holds one ``learner`` record per iteration and stage, each with one
value per member (seed). Four of them say whether the reward is still being learned or only
sharpened, and whether it is the reward or the agent that lags:

    agent_true_return         the agent's true return in the env the learner runs in;
    learned_true_correlation  Pearson r of learned and true per-step rewards on the agent's states;
    reward gap                mean r(s) on expert states - mean r(s) on agent states (the loss's
                              two terms): for ML-IRL's linear loss it grows without bound unless
                              the agent catches up or the reward is regularized;
    reward_std                the spread of the exported reward over the gradient's states;
    reward_pull               how hard the penalties and the weight decay pull the reward's
                              weights, relative to the loss (norms of their grad_theta): a
                              regularizer far below 1 there does not act, whatever its setting;
    expert_log_likelihood     mean_t log pi_k(a_t | s_t) over the expert's steps, pi_k the agent
                              SAC just trained: the term of ML-IRL's objective that depends on
                              the reward, so a measure of an iteration that does not look at the
                              true reward; plotted as its median over the steps, since a narrow
                              policy makes the mean the few expert steps it finds very unlikely;
    expert_on_clamp           the share of the expert's states at which the reward sits on its
                              output clamp, where its gradient is zero: the loss then can only
                              push the agent's states down.

A pipeline resumed from a checkpoint cuts its log back to that checkpoint; should a log still
hold an iteration twice, the last record of it is the one the finished run went through.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from transfer.common.metrics import read_jsonl
from transfer.errors import TransferError


def _regularizers_pull(record: dict[str, Any]) -> np.ndarray:
    pull = record["reward_pull"]
    terms = [value for name, value in pull.items() if name != "loss"]  # penalties, weight decay
    return np.sum(terms, axis=0) / np.maximum(pull["loss"], 1e-12)


#: (title, function of a record giving one value per member, y scale), in the order plotted.
PANELS = (
    ("agent's true return", lambda r: r["agent_true_return"], "linear"),
    ("learned vs true reward, per-step r", lambda r: r["learned_true_correlation"], "linear"),
    (
        "reward gap: expert - agent states",
        lambda r: np.subtract(r["reward_expert"], r["reward_agent"]),
        "linear",
    ),
    ("exported reward's spread", lambda r: r["reward_std"], "linear"),
    ("regularizers' pull / loss's", _regularizers_pull, "log"),
    (
        "expert's log-likelihood, median step",
        lambda r: r["expert_log_likelihood_median"],
        "linear",
    ),
    ("expert states on the reward's clamp", lambda r: r["expert_on_clamp"], "linear"),
)


class LearningError(TransferError):
    """A run folder without the learner records a learning curve needs."""


def learner_records(run_dir: Path) -> dict[str, list[dict[str, Any]]]:
    """Per learner stage, its iterations' records in order (the last of each iteration)."""
    run_dir = Path(run_dir)
    log = run_dir / "metrics.jsonl"
    log = log if log.is_file() else run_dir / "metrics.jsonl.gz"
    if not log.is_file():
        raise LearningError(f"{run_dir}: no metrics.jsonl(.gz)")
    stages: dict[str, dict[int, dict[str, Any]]] = {}
    for record in read_jsonl(log):
        if record.get("event") == "learner" and "iteration" in record:
            stages.setdefault(record.get("stage", ""), {})[record["iteration"]] = record
    if not stages:
        raise LearningError(f"{log}: no learner iterations logged")
    return {stage: [by[i] for i in sorted(by)] for stage, by in stages.items()}


def curves(records: list[dict[str, Any]]) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Per panel: iterations (K,) and values (K, members); panels a method does not log are left out."""
    out = {}
    for title, value, _ in PANELS:
        try:
            rows = [(r["iteration"], np.asarray(value(r), dtype=float)) for r in records]
        except KeyError:
            continue
        out[title] = (np.array([i for i, _ in rows]), np.stack([v for _, v in rows]))
    return out


def plot_learning(
    path: Path, runs: dict[str, list[dict[str, Any]]], seeds: dict[str, list[int]]
) -> None:
    """One row of panels per run (label -> its records), one line per seed."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, axes = plt.subplots(
        len(runs), len(PANELS), figsize=(4 * len(PANELS), 2.8 * len(runs)), squeeze=False
    )
    for row, (label, records) in enumerate(runs.items()):
        panels = curves(records)
        for col, (title, _, scale) in enumerate(PANELS):
            ax = axes[row, col]
            if title in panels:
                iterations, values = panels[title]
                ax.set_yscale(scale)
                for k in range(values.shape[1]):
                    seed = seeds[label][k] if k < len(seeds[label]) else k
                    ax.plot(
                        iterations, values[:, k], color=f"C{k % 10}", lw=1, label=f"seed {seed}"
                    )
            ax.set_title(f"{label}\n{title}" if col == 0 else title, fontsize=9)
            ax.set_xlabel("iteration")
            ax.grid(alpha=0.3)
        axes[row, 0].legend(fontsize=7)
    figure.tight_layout()
    figure.savefig(path, dpi=100)
    plt.close(figure)


#: A seed whose reward sits on its clamp on more of the expert's states than this is flagged.
CLAMPED_WARNING = 0.25


def markdown(stages: dict[str, list[dict[str, Any]]], seeds: list[int]) -> str:
    """Per learner stage, its last iteration per seed: the reward gap, the share of the expert's
    states on the reward's clamp and the regularizers' pull over the loss's, and a warning for
    the seeds whose reward sits on its clamp on many expert states (there it no longer learns)."""
    lines = []
    for stage, records in stages.items():
        last = records[-1]
        panels = {title: values[-1] for title, (_, values) in curves([last]).items()}
        columns = [
            (title, panels[title])
            for title in (
                "reward gap: expert - agent states",
                "expert states on the reward's clamp",
                "regularizers' pull / loss's",
                "expert's log-likelihood, median step",
            )
            if title in panels
        ]
        if not columns:
            continue
        lines += [
            f"Learner `{stage}`, iteration {last['iteration']} (`learning.png` has every iteration):",
            "",
            "| seed | " + " | ".join(title for title, _ in columns) + " |",
            "|---|" + "---|" * len(columns),
        ]
        for k, seed in enumerate(seeds):
            lines.append(f"| {seed} | " + " | ".join(f"{v[k]:.3g}" for _, v in columns) + " |")
        clamped = panels.get("expert states on the reward's clamp")
        flagged = (
            []
            if clamped is None
            else [
                f"{seed} ({share:.0%})"
                for seed, share in zip(seeds, clamped, strict=True)
                if share > CLAMPED_WARNING
            ]
        )
        if flagged:
            lines += [
                "",
                f"**The reward sits on its output clamp on many of the expert's states** for seeds "
                f"{', '.join(flagged)}: its gradient is zero there, so the loss can only push the agent's "
                "states down (`learner.reward_clamp`).",
            ]
        lines.append("")
    return "\n".join(lines).rstrip()


#: The panels ``markdown_at`` tabulates: the ones that tell a sharpening reward from a healthy one.
AT_PANELS = (
    "agent's true return",
    "learned vs true reward, per-step r",
    "reward gap: expert - agent states",
    "expert states on the reward's clamp",
)


def markdown_at(stages: dict[str, list[dict[str, Any]]], iterations: list[int]) -> str:
    """Per learner stage, a row per asked iteration (the last logged at or before it; a run that
    ends sooner, its last): each panel's values per seed, in the order of the run's seeds."""
    lines = []
    for stage, records in stages.items():
        panels = curves(records)
        titles = [title for title in AT_PANELS if title in panels]
        if not titles:  # a learner without a reward logs none of them (BC)
            lines += [f"Learner `{stage}`: none of these logged.", ""]
            continue
        lines += [
            f"Learner `{stage}`, per seed:",
            "",
            "| iteration | " + " | ".join(titles) + " |",
            "|---|" + "---|" * len(titles),
        ]
        logged = panels[titles[0]][0]  # every panel has the same records' iterations
        rows = sorted({max(int(np.searchsorted(logged, k, "right")) - 1, 0) for k in iterations})
        for row in rows:
            cells = [" ".join(f"{v:.3g}" for v in panels[title][1][row]) for title in titles]
            lines.append(f"| {logged[row]} | " + " | ".join(cells) + " |")
        lines.append("")
    return "\n".join(lines).rstrip()
