"""Table 1 as a command (transfer.table1): a spec of tasks and methods run cell by cell through
transfer.irl, and the paper's layout built from the finished cells."""

import json
from pathlib import Path

import pytest
from commands import in_process
from pendulums import PENDULUM, demos

from transfer.table1 import PAPER, load_spec

ROOT = Path(__file__).resolve().parents[1]

SPEC = """
seeds = [0, 1, 2]
held_out_episodes = 1
[[tasks]]
name = "pendulum"
env = "Pendulum-v1"
expert = "{expert}"
iterations = 1
set = {{ "learner.sac_steps" = 200, "learner.reward_hidden" = [16, 16] }}
[[methods]]
name = "ml_irl_state"
method = "ml_irl"
[[methods]]
name = "ml_irl_state_action"
method = "ml_irl"
set = {{ "learner.reward_inputs" = "state_action" }}
[[methods]]
name = "bc"
"""


@pytest.fixture()
def spec(tmp_path, monkeypatch) -> Path:
    monkeypatch.setenv("TRANSFER_REWARDS_DIR", str(tmp_path / "registry"))
    expert = tmp_path / "expert"
    expert.mkdir()
    demos(PENDULUM, episodes=2).save(expert / "demos.safetensors")
    path = tmp_path / "table1.toml"
    path.write_text(SPEC.format(expert=expert))
    return path


def test_table1_runs_each_cell_once_with_its_tasks_budget_and_reports_the_papers_layout(
    spec, tmp_path
) -> None:
    out = tmp_path / "table1"
    code, stderr = in_process(
        "transfer.table1", "run", str(spec), "--out", str(out), "--no-progress", progress_flag=False
    )
    assert code == 0, stderr
    cells = {p.parent.name: json.loads(p.read_text()) for p in out.glob("pendulum/*/result.json")}
    assert set(cells) == {"ml_irl_state", "ml_irl_state_action", "bc"}
    inputs = {"ml_irl_state": "state", "ml_irl_state_action": "state_action", "bc": None}
    for name, result in cells.items():
        assert [r["seed"] for r in result["results"]] == [0, 1, 2] and result["iterations"] == 1
        assert "learner.sac_steps=200" in result["command"]  # the task's budget reached the cell
        assert result["inputs"] == inputs[name]  # BC learns a policy and no reward
    assert all(r["reward"] is None for r in cells["bc"]["results"])
    code, stderr = in_process(
        "transfer.table1", "run", str(spec), "--out", str(out), "--no-progress", progress_flag=False
    )
    assert code == 0 and stderr.count(": done") == 3  # finished cells are not run again
    code, stderr = in_process("transfer.table1", "report", str(out), progress_flag=False)
    assert code == 0, stderr
    table = json.loads((out / "table1.json").read_text())
    entry = table["cells"]["pendulum"]["ml_irl_state"]
    fractions = [r["fraction_of_expert"] for r in cells["ml_irl_state"]["results"]]
    assert entry["fraction"]["per_seed"] == fractions
    assert entry["fraction"]["mean"] == pytest.approx(sum(fractions) / 3)
    low, high = entry["fraction"]["interval"]
    assert low <= entry["fraction"]["mean"] <= high
    text = (out / "table1.md").read_text()
    hopper = next(line for line in text.splitlines() if line.startswith("| hopper |"))
    assert "pending (0.86)" in hopper and f"{PAPER['hopper']['expert']:.2f}" in hopper
    assert f"**{entry['fraction']['mean']:.2f}**" in text


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda s: s + 'colour = "red"\n', "unknown keys"),
        (
            lambda s: s.replace('method = "ml_irl"\n[[methods]]', 'method = "mle"\n[[methods]]'),
            "mle",
        ),
        (lambda s: s.replace('env = "Pendulum-v1"', 'env = "no_such_env"'), "no_such_env"),
        (lambda s: s.replace('expert = "', 'expert = "/nowhere'), "no expert demonstrations"),
    ],
)
def test_a_bad_table1_spec_is_one_line_exit_2_before_any_run(spec, tmp_path, edit, message) -> None:
    spec.write_text(edit(spec.read_text()))
    out = tmp_path / "table1"
    code, stderr = in_process(
        "transfer.table1", "run", str(spec), "--out", str(out), progress_flag=False
    )
    assert code == 2 and message in stderr and len(stderr.strip().splitlines()) == 1
    assert not out.exists()


@pytest.mark.parametrize("path", sorted((ROOT / "sweeps" / "table1").glob("*.toml")), ids=str)
def test_every_committed_table1_spec_loads_and_is_indexed(path: Path) -> None:
    spec = load_spec(path)
    assert spec.seeds == [0, 1, 2, 3, 4, 5] and spec.demo_episodes == 1
    assert all(task.name in PAPER for task in spec.tasks)
    assert f"](table1/{path.name})" in (ROOT / "sweeps" / "README.md").read_text()
