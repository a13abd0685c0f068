"""The README's generated tables, made from the committed record: Table 2's rows
(``results/table2.json``), the transfer matrix (``matrix.json``) and the multi-source runs.

``python -m transfer.table --readme`` prints each block; ``--readme --write`` rewrites the
README's blocks in place, each between its markers (``<!-- table2:begin -->`` ...
``<!-- table2:end -->``). ``tests/test_analysis.py`` checks that the README holds exactly what
this makes of the committed rows, so that the README's numbers cannot drift from the record.
The rows and the README are the command's to read (the checkout's, by default): this module
reads no file.

- ``table2``: the headline, ML-IRL at the paper budget on the untouched seeds 300-305, the default
  and the paper's setting, beside the paper's own Table 2.
- ``methods``: every method at the quick budget on the tuning seeds 0-5, beside the paper's.
- ``new_tasks``: the transfer matrix of the default and its control into the ant variants, and
  the reward of all 111 entries learned from one, two and three robots, into Disabled-Ant.
"""

from __future__ import annotations

import dataclasses
import re
from dataclasses import dataclass

from transfer.errors import TransferError
from transfer.learners.registry import learner
from transfer.methods import REWARD_READOUTS

BLOCKS = ("table2", "methods", "new_tasks")

#: The new tasks' record, relative to the checkout: the matrix's folder, and per source set the
#: run folder of its reward of all 111 entries sent into Disabled-Ant (quick, seeds 0-2).
MATRIX = "results/new-tasks/matrix-ant-quick"
SOURCE_SETS = (
    ("Custom-Ant alone", "results/sweeps/table2-all-quick/cells/reward-all-seeds0+1+2"),
    (
        "Custom-Ant and Ant-Long-Legs",
        "results/new-tasks/multisource/reward-all-custom_ant+ant_long_legs-seeds0+1+2",
    ),
    (
        "Custom-Ant, Ant-Long-Legs and Ant-Heavy-Torso",
        "results/new-tasks/multisource/"
        "reward-all-custom_ant+ant_long_legs+ant_heavy_torso-seeds0+1+2",
    ),
)
KINDS = ("reward_transfer", "data_transfer")


class ReadmeError(TransferError):
    """A README without a block's markers, or a committed row the tables need that is missing."""


@dataclass(frozen=True)
class Setting:
    label: str
    method: str
    changes: dict[str, str | None]
    """per experiment, the row's ``changes`` as ``transfer.table`` prints it; None: not run"""


#: The headline's rows: ML-IRL at the paper budget on the untouched seeds 300-305.
HEADLINE = (
    Setting(
        "here: the default, a reward of the torso's linear velocity",
        "ml_irl",
        {"reward_transfer": "defaults", "data_transfer": "defaults"},
    ),
    Setting(
        "here: the paper's setting, a reward of all 111 entries",
        "ml_irl",
        {"reward_transfer": "learner.obs_indices=all", "data_transfer": "learner.obs_indices=all"},
    ),
)

#: The methods' rows: the quick budget on the tuning seeds 0-5. The other methods' rewards read
#: the torso's 11 state entries (their default between the ants), so ML-IRL's row on those
#: entries is the like-for-like one.
IQ_LEARN_REFERENCE = (
    'method="iq_learn" learner.sac.actor_lr=3e-05 learner.sac.alpha=0.001 '
    "learner.sac.critic_lr=0.0003 learner.sac.learn_alpha=false"
)
METHODS = (
    Setting(
        "ML-IRL, the default (the torso's linear velocity)",
        "ml_irl",
        {"reward_transfer": "defaults", "data_transfer": None},
    ),
    Setting(
        "ML-IRL, the torso's 11 entries (what the other methods read)",
        "ml_irl",
        {
            "reward_transfer": "learner.obs_indices=torso",
            "data_transfer": "learner.obs_indices=torso",
        },
    ),
    *(
        Setting(learner(m).label, m, {kind: f'method="{m}"' for kind in KINDS})
        for m in ("f_irl", "airl")
    ),
    Setting(
        "IQ-Learn (its reference's online form and Ant settings)",
        "iq_learn",
        {kind: IQ_LEARN_REFERENCE for kind in KINDS},
    ),
    Setting("GAIL", "gail", {kind: 'method="gail"' for kind in KINDS}),
    Setting("BC", "bc", {"reward_transfer": None, "data_transfer": 'method="bc"'}),
)


def headline_readout(kind: str, method: str) -> str:
    """The label of a run's headline read-out, as the table rows name it."""
    if kind == "reward_transfer":
        return REWARD_READOUTS["last"][1]
    return f"{learner(method).label} agent"


def find(rows: list[dict], kind: str, budget: str, changes: str, readout: str, seeds) -> dict:
    """The one committed row of this experiment, budget, setting, read-out and seeds."""
    match = [
        r
        for r in rows
        if (r["kind"], r["budget"], r["changes"], r["readout"]) == (kind, budget, changes, readout)
        and sorted(r["summary"]["seeds"]) == sorted(seeds)
    ]
    if len(match) != 1:
        raise ReadmeError(
            f"results/table2.json: {len(match)} rows of {kind}, budget {budget}, `{changes}`, "
            f"{readout!r}, seeds {min(seeds)}-{max(seeds)} (the README's tables need one)"
        )
    return match[0]


def ratio(row: dict, bold: bool = True) -> str:
    s = row["summary"]
    value = f"**{s['ratio']:.2f}**" if bold else f"{s['ratio']:.2f}"
    interval = f" [{s['interval'][0]:.2f}, {s['interval'][1]:.2f}]" if s["interval"] else ""
    return f"{value}{interval}, worst {s['worst']:.2f}"


def paper_ratio(method: str, kind: str) -> str:
    from transfer.experiments.config import PAPER_GROUND_TRUTH

    if (row := learner(method).paper_table_2) is None:
        return "(no row)"
    return f"{getattr(row, kind) / PAPER_GROUND_TRUTH:.2f}"


def table2(rows: list[dict]) -> str:
    """Table 2's headline: the default and the paper's setting on the untouched seeds."""
    from transfer.analysis.table import matched_label
    from transfer.experiments.config import FINAL_SEEDS, PAPER_GROUND_TRUTH

    paper = dataclasses.asdict(learner("ml_irl").paper_table_2)
    lines = [
        "| ML-IRL, paper budget, one expert trajectory | reward transfer | data transfer | data transfer at the ground truth's 250k steps |",
        "|---|---|---|---|",
        f"| the paper's Table 2 (its reward picked by true return) | {paper_ratio('ml_irl', 'reward_transfer')} "
        f"({paper['reward_transfer']:.2f} / {PAPER_GROUND_TRUTH:.2f}) | "
        f"{paper_ratio('ml_irl', 'data_transfer')} ({paper['data_transfer']:.2f} / {PAPER_GROUND_TRUTH:.2f}) | "
        "(not reported) |",
    ]
    truth = None
    for setting in HEADLINE:
        cells = []
        for kind in KINDS:
            row = find(
                rows,
                kind,
                "paper",
                setting.changes[kind],
                headline_readout(kind, setting.method),
                FINAL_SEEDS,
            )
            truth = row["summary"]
            cells.append(ratio(row))
        early = find(
            rows,
            "data_transfer",
            "paper",
            setting.changes["data_transfer"],
            matched_label(setting.method),
            FINAL_SEEDS,
        )
        cells.append(ratio(early, bold=False))
        lines.append(f"| {setting.label}, untouched seeds 300-305 | " + " | ".join(cells) + " |")
    lines += [
        "",
        f"Ratio: mean true return in Disabled-Ant over that of SAC on the true reward, the same "
        f"seeds (here {truth['ground_truth_mean']:.1f} +- {truth['ground_truth_std']:.1f}, "
        f"250k steps; the paper's {PAPER_GROUND_TRUTH:.2f}), with a 95% bootstrap interval over "
        "the six seeds and the worst seed.",
    ]
    return "\n".join(lines)


def methods(rows: list[dict]) -> str:
    """Every method at the quick budget on the tuning seeds, beside the paper's ratios."""
    from transfer.experiments.config import TUNING_SEEDS

    lines = [
        "| quick budget, tuning seeds 0-5 | reward transfer | data transfer | the paper: reward, data |",
        "|---|---|---|---|",
    ]
    for setting in METHODS:
        cells = []
        for kind in KINDS:
            changes = setting.changes[kind]
            if changes is None:
                reward_less = (
                    kind == "reward_transfer" and not learner(setting.method).learns_reward
                )
                cells.append("(no reward)" if reward_less else "(not run)")
                continue
            readout = headline_readout(kind, setting.method)
            row = find(rows, kind, "quick", changes, readout, TUNING_SEEDS)
            cells.append(ratio(row, bold=False))
        paper = ", ".join(paper_ratio(setting.method, kind) for kind in KINDS)
        paper = "(no row)" if "(no row)" in paper else paper
        lines.append(f"| {setting.label} | " + " | ".join(cells) + f" | {paper} |")
    return "\n".join(lines)


def summary_text(summary: dict | None) -> str:
    if summary is None:
        return "pending"
    low, high = summary["interval"] or (summary["ratio"], summary["ratio"])
    return f"**{summary['ratio']:.2f}** [{low:.2f}, {high:.2f}], worst {summary['worst']:.2f}"


def new_tasks(record: dict) -> str:
    """The matrix's finished columns (its reward-transfer settings by destination) and the
    source sets' row; ``record`` is ``{"matrix": matrix.json, "sources": {label: summary or
    None}}``."""
    matrix = record["matrix"]["matrix"].get("reward", {})
    columns = [
        d for d in record["matrix"]["destinations"] if any(d in row for row in matrix.values())
    ]
    lines = [
        "| reward transfer from Custom-Ant, quick, seeds 0-2 | " + " | ".join(columns) + " |",
        "|---|" + "---|" * len(columns),
    ]
    for setting, row in sorted(matrix.items(), key=lambda item: item[0] == "control"):
        cells = [summary_text(row.get(d)) for d in columns]
        lines.append(f"| {setting} | " + " | ".join(cells) + " |")
    lines += [
        "",
        "| a reward of all 111 entries into Disabled-Ant, learned from | ratio [95% CI], worst seed |",
        "|---|---|",
    ]
    for label, summary in record["sources"].items():
        lines.append(f"| {label} | {summary_text(summary)} |")
    return "\n".join(lines)


def blocks(rows: list[dict], new_tasks_record: dict) -> dict[str, str]:
    """Each generated block of the README, by name."""
    return {
        "table2": table2(rows),
        "methods": methods(rows),
        "new_tasks": new_tasks(new_tasks_record),
    }


def markers(name: str) -> tuple[str, str]:
    return f"<!-- {name}:begin -->", f"<!-- {name}:end -->"


def extract(text: str, name: str) -> str:
    """The block ``name`` of a README's text (between its markers, without them)."""
    begin, end = markers(name)
    found = re.search(re.escape(begin) + r"\n(.*?)\n?" + re.escape(end), text, re.DOTALL)
    if found is None:
        raise ReadmeError(f"no block {name!r}: the README lacks the line {begin} or {end}")
    return found.group(1)


def replace(text: str, new: dict[str, str]) -> str:
    """``text`` with each named block's content replaced by ``new[name]``."""
    for name, content in new.items():
        begin, end = markers(name)
        extract(text, name)  # both markers are there
        start = text.index(begin) + len(begin)
        stop = text.index(end, start)
        text = f"{text[:start]}\n{content}\n{text[stop:]}"
    return text
