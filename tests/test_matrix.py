"""Transfer matrices: one reward into many destinations, learned once, on the sweep machinery
(a local Ray instance: these tests need no shared head, so they run beside the other modules)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from figures import colormap_shares

from transfer.experiments.sweeps.spec import SweepError, parse_spec

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture()
def registry_env(tmp_path):
    return {**os.environ, "TRANSFER_REWARDS_DIR": str(tmp_path / "registry")}


def test_a_matrix_learns_once_per_setting_and_sends_the_reward_to_every_destination() -> None:
    spec = parse_spec(
        {
            "experiments": ["reward", "data"],
            "budget": "smoke",
            "seeds": [0, 1],
            "population": True,
            "destinations": ["disabled_ant", "custom_ant"],
            "set": {"sac.batch_size": 128, "learner.reward_lr": 3e-4},
            "variants": [
                {"name": "learned", "set": {}},
                {"name": "given", "set": {}, "reward": ["r@1", "r@2"], "experiments": ["reward"]},
            ],
        }
    )
    cells = {c.name: c for c in spec.cells()}
    assert list(cells) == [
        "truth-disabled_ant-seeds0+1",
        "truth-custom_ant-seeds0+1",
        "reward-learned-disabled_ant-seeds0+1",
        "reward-learned-custom_ant-seeds0+1",
        "data-learned-disabled_ant-seeds0+1",  # no data transfer into its own source
        "reward-given-disabled_ant-seeds0+1",
        "reward-given-custom_ant-seeds0+1",
    ]
    folder = Path("/sweep/cells")

    def command(name: str) -> list[str]:
        return cells[name].command(folder / name, "smoke")

    def option(args: list[str], flag: str) -> list[str]:
        start = args.index(flag) + 1
        end = next((i for i in range(start, len(args)) if args[i].startswith("--")), len(args))
        return args[start:end]

    learned = command("reward-learned-disabled_ant-seeds0+1")
    assert "--reward" not in learned and option(learned, "--dst") == ["disabled_ant"]
    sent = command("reward-learned-custom_ant-seeds0+1")
    assert option(sent, "--dst") == ["custom_ant"]
    assert option(sent, "--reward") == [str(folder / "reward-learned-disabled_ant-seeds0+1")]
    assert (
        cells["reward-learned-custom_ant-seeds0+1"].after
        == learned[learned.index("--out") + 1].split("/")[-1]
    )
    given = command("reward-given-custom_ant-seeds0+1")
    assert option(given, "--reward") == ["r@1", "r@2"] and option(given, "--dst") == ["custom_ant"]
    truth = command("truth-custom_ant-seeds0+1")
    assert truth[2] == "transfer.experiments.baselines" and option(truth, "--dst") == ["custom_ant"]
    # a ground truth takes what its baseline depends on, and nothing of the learner
    assert option(truth, "--set") == ["sac.batch_size=128"]
    for document, message in (
        ({"destinations": ["disabled_ant", "nowhere"]}, "unknown environment 'nowhere'"),
        ({"destinations": ["disabled_ant", "disabled_ant"]}, "each once"),
        ({"destinations": []}, "non-empty list"),
        (
            {"experiments": ["data"], "variants": [{"name": "a", "set": {}, "reward": ["r"]}]},
            "reward experiments only",
        ),
    ):
        with pytest.raises(SweepError, match=message):
            parse_spec(document)


def test_a_matrix_from_the_reward_command_trains_each_cell_in_its_destination(
    tmp_path, registry_env, monkeypatch
) -> None:
    monkeypatch.setenv("TRANSFER_REWARDS_DIR", registry_env["TRANSFER_REWARDS_DIR"])
    folder = tmp_path / "matrix"
    command = [
        sys.executable, "-m", "transfer.reward", "--dst", "disabled_ant,custom_ant",
        "--budget", "smoke", "--seeds", "0", "--set", "schedule.transfer_steps=600",
        "--set", "schedule.eval_episodes=1", "--out", str(folder), "--no-progress",
    ]  # fmt: skip
    result = subprocess.run(
        command, capture_output=True, text=True, env=registry_env, cwd=ROOT, timeout=600
    )
    assert result.returncode == 0, result.stderr
    cells = folder / "cells"
    learned = cells / "reward-ml_irl-disabled_ant-seed0"
    sent = cells / "reward-ml_irl-custom_ant-seed0"
    for cell, env in ((learned, "DisabledAnt"), (sent, "CustomAnt")):
        results = json.loads((cell / "results.json").read_text())
        assert results["dst"] == f"transfer/{env}-v0"
        assert (cell / "agreement.json").is_file()  # the matrix's Kendall tau
    # learned once: the second cell trained on the first one's reward, with no learner stage
    assert (
        json.loads((sent / "config.json").read_text())["reward"]
        == json.loads((learned / "rewards.json").read_text())["rewards"]
    )
    assert not (sent / "stages" / "1_ml_irl_source").exists()
    # each destination's ground truth computed once, by its own cell, and reused by the others
    assert "reusing the ground-truth baseline" in (cells / f"{sent.name}.log").read_text()
    matrix = json.loads((folder / "matrix.json").read_text())["matrix"]["reward"]["ml_irl"]
    truth = json.loads((cells / "truth-custom_ant-seed0" / "results.json").read_text())
    assert matrix["custom_ant"]["ground_truth"] == truth["final"]["deterministic"]
    assert set(matrix) == {"disabled_ant", "custom_ant"} and "| ml_irl | **" in result.stdout
    assert colormap_shares(folder / "matrix.png", "RdYlGn")[0] > 0.2  # its squares drawn
    again = subprocess.run(
        command, capture_output=True, text=True, env=registry_env, cwd=ROOT, timeout=120
    )  # the same command again
    assert (
        again.returncode == 0 and "4 of 4 runs finished" in again.stdout
    )  # resumed: nothing redone


def test_the_committed_ground_truths_are_found_by_the_present_code() -> None:
    """Every baseline the committed matrix computed is the one its truth cells' settings key
    today: a new SAC setting at its default must not send a rerun to compute them again."""
    from transfer.experiments.baselines import baseline_key
    from transfer.experiments.config import config_from_json

    cells = ROOT / "results" / "new-tasks" / "matrix-ant-quick" / "cells"
    keys = set()
    for truth in (p for p in cells.glob("truth-*-seeds*") if p.is_dir()):
        config = config_from_json(json.loads((truth / "config.json").read_text()))
        keys.add(baseline_key(config, config.dst))
    committed = {p.name for p in (cells / "baselines").iterdir() if p.is_dir()}
    assert committed and committed <= keys
