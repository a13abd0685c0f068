"""Statistics over seeds and the run table: the numbers a reader quotes."""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from commands import in_process
from figures import drawn_pixels

from envs.ant import TORSO_INDICES
from transfer.analysis.stats import ratio_summary
from transfer.analysis.table import group, markdown, run_rows
from transfer.experiments.config import default_config

ROOT = Path(__file__).resolve().parents[1]


def test_ratio_summary_is_the_ratio_of_means_with_a_paired_interval_and_the_worst_seed() -> None:
    method, truth = (
        [300.0, 100.0, 250.0, 330.0, 200.0, 280.0],
        [400.0, 380.0, 360.0, 410.0, 390.0, 370.0],
    )
    summary = ratio_summary(range(100, 106), method, truth)
    assert summary.ratio == pytest.approx(np.mean(method) / np.mean(truth))
    assert summary.worst_seed == 101 and summary.worst == pytest.approx(100 / 380)
    low, high = summary.interval
    assert low < summary.ratio < high and high - low < 0.5
    assert summary.method_std == pytest.approx(np.std(method))
    assert ratio_summary(range(6), method, truth).interval == summary.interval  # fixed resampling
    assert ratio_summary([0, 1], method[:2], truth[:2]).interval is None  # two seeds: no interval
    with pytest.raises(ValueError, match="one method and one ground-truth return per seed"):
        ratio_summary([0, 1], [1.0], [1.0, 2.0])


def test_the_ratios_interval_resamples_each_seed_with_its_own_ground_truth() -> None:
    """Ground truths far apart and a method at 0.8 of each (within 1%): resampled in pairs, the
    ratio barely moves; resampled apart, it would swing with the ground truths' spread."""
    truth = np.array([100.0, 400.0, 250.0, 600.0, 150.0, 500.0])
    method = 0.8 * truth * (1 + 0.01 * np.array([1, -1, 0.5, -0.5, 0, 0.2]))
    low, high = ratio_summary(range(6), method, truth).interval
    assert low < 0.8 < high and high - low < 0.02
    # the same per-seed ratio everywhere: every paired resample gives it, [r, r]
    assert ratio_summary(range(3), [80.0, 320.0, 200.0], [100.0, 400.0, 250.0]).interval == (
        pytest.approx(0.8),
        pytest.approx(0.8),
    )


def test_paired_ratios_bootstrap_the_mean_difference_and_rank_the_seeds() -> None:
    from scipy import stats

    from transfer.analysis.stats import paired_ratios

    cheap, expensive = [0.5, 0.9, 0.7, 0.2, 0.6], [0.7, 0.95, 0.9, 0.3, 0.5]
    result = paired_ratios(range(5), cheap, expensive)
    d = np.subtract(expensive, cheap)
    assert result.mean_difference == pytest.approx(d.mean())
    low, high = result.interval
    assert d.min() <= low < d.mean() < high <= d.max()
    reference = stats.bootstrap(
        (d,),
        np.mean,
        confidence_level=0.95,
        n_resamples=10_000,
        method="percentile",
        rng=np.random.default_rng(0),
    ).confidence_interval
    assert (low, high) == pytest.approx((reference.low, reference.high))
    assert result.spearman == pytest.approx(stats.spearmanr(cheap, expensive).statistic)
    two = paired_ratios([0, 1], cheap[:2], expensive[:2])
    assert two.interval is None and two.spearman is None  # two seeds say nothing
    flat = paired_ratios(range(3), [0.5, 0.5, 0.5], [0.4, 0.6, 0.7])
    assert flat.spearman is None and flat.interval is not None  # no ranking on a constant side


def fake_run(
    folder: Path,
    kind: str,
    finals: dict[str, list[float]],
    seeds=(0, 1, 2),
    budget="quick",
    **learner,
) -> Path:
    config = default_config(kind, budget, seeds=list(seeds))
    config.learner = dataclasses.replace(config.learner, **learner)
    folder.mkdir(parents=True)
    (folder / "config.json").write_text(json.dumps(dataclasses.asdict(config)))
    for stage, final in finals.items():
        (folder / "stages" / stage).mkdir(parents=True)
        done = {"curve": [], "final": {"deterministic": final, "stochastic": final}}
        (folder / "stages" / stage / "done.json").write_text(json.dumps(done))
    (folder / "agreement.json").write_text(json.dumps({"kendall_tau": [0.5, 1.0, float("nan")]}))
    return folder


def test_table_rows_name_what_a_run_changed_and_every_read_out(tmp_path) -> None:
    reward = fake_run(
        tmp_path / "torso",
        "reward_transfer",
        {"2_sac_learned_reward": [300, 350, 100], "3_sac_true_reward": [400, 350, 400]},
        obs_indices=None,
    )
    data = fake_run(
        tmp_path / "data",
        "data_transfer",
        {
            "1_ml_irl_destination": [200, 100, 300],
            "2_sac_true_reward": [400, 350, 400],
            "3_sac_learned_reward": [380, 300, 400],
        },
    )
    (row,) = run_rows(reward)
    assert row.changes == "learner.obs_indices=all"  # the ants' default is the torso's state
    assert row.summary.ratio == pytest.approx(750 / 1150) and row.summary.worst_seed == 2
    assert row.kendall_tau == pytest.approx(0.75)  # NaN taus left out
    rows = run_rows(data)
    assert [r.readout for r in rows] == ["ML-IRL agent", "SAC retrained on the learned reward"]
    assert rows[0].changes == "defaults"
    assert all(r.kendall_tau == pytest.approx(0.75) for r in rows)  # one reward, both read-outs
    text = markdown([row, *rows])
    assert text.count("\n") == 4 and "**0.65**" in text and "0.25 (seed 2)" in text
    # the learner stage's agents closest to the expert's states: a row of their own, between
    learner = data / "stages" / "1_ml_irl_destination" / "done.json"
    done = json.loads(learner.read_text())
    done["closest"] = {"final": {"deterministic": [400, 350, 200]}, "iteration": [3, 1, 2]}
    learner.write_text(json.dumps(done))
    rows = run_rows(data)
    assert rows[1].readout == "ML-IRL agent closest to the expert's states"
    assert rows[1].summary.ratio == pytest.approx(950 / 1150) and rows[1].kendall_tau is None
    # Read-outs of one learning run: a row each, the same settings; the agreement scored the
    # headline's rewards only.
    readouts = fake_run(
        tmp_path / "readouts",
        "reward_transfer",
        {
            "2_sac_standardized_reward": [300, 350, 100],
            "3_sac_true_reward": [400, 350, 400],
            "4_sac_oracle_reward": [400, 350, 400],
        },
    )
    config = json.loads((readouts / "config.json").read_text())
    config["readouts"], config["learner"]["average_window"] = ["standardized", "oracle"], 3
    (readouts / "config.json").write_text(json.dumps(config))
    first, oracle = run_rows(readouts)
    assert first.readout == "SAC on the standardized learned reward" and first.changes == "defaults"
    assert oracle.changes == "defaults" and oracle.summary.ratio == pytest.approx(1.0)
    assert first.kendall_tau == pytest.approx(0.75) and oracle.kendall_tau is None


def test_matched_steps_reads_the_learner_agent_at_the_ground_truths_env_steps(tmp_path) -> None:
    data = fake_run(
        tmp_path / "data",
        "data_transfer",
        {"1_ml_irl_destination": [500, 450, 600], "2_sac_true_reward": [400, 350, 400]},
    )
    truth = data / "stages" / "2_sac_true_reward" / "done.json"
    done = json.loads(truth.read_text())
    done["final"]["step"] = 150
    truth.write_text(json.dumps(done))
    learner = data / "stages" / "1_ml_irl_destination" / "done.json"
    done = json.loads(learner.read_text())
    done["curve"] = [
        {"step": step, "deterministic": [step, 2 * step, 3 * step], "stochastic": [0, 0, 0]}
        for step in (50, 100, 200, 250)
    ]  # no point at 150: the last one before it
    learner.write_text(json.dumps(done))
    assert [r.readout for r in run_rows(data)] == ["ML-IRL agent"]  # only when asked
    agent, early = run_rows(data, matched=True)
    assert early.readout == "ML-IRL agent at the ground truth's env steps (curve evaluation)"
    assert early.summary.method == [100, 200, 300] and early.summary.ground_truth == [400, 350, 400]
    assert agent.summary.method == [500, 450, 600] and early.kendall_tau is None
    printed = subprocess.run(
        [sys.executable, "-m", "transfer.table", str(data), "--matched-steps"],
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    assert "env steps (curve evaluation) | 0,1,2 | 200.0 +- 81.6 |" in printed
    done["curve"] = [{"step": 200, "deterministic": [1, 1, 1], "stochastic": [1, 1, 1]}]
    learner.write_text(json.dumps(done))
    assert len(run_rows(data, matched=True)) == 1  # no point that early: no row
    reward = fake_run(
        tmp_path / "reward",
        "reward_transfer",
        {"2_sac_learned_reward": [300, 350, 100], "3_sac_true_reward": [400, 350, 400]},
    )
    for stage in ("2_sac_learned_reward", "3_sac_true_reward"):
        path = reward / "stages" / stage / "done.json"
        done = json.loads(path.read_text())
        done["curve"] = [{"step": 100, "deterministic": [1, 1, 1], "stochastic": [1, 1, 1]}]
        done["final"]["step"] = 150
        path.write_text(json.dumps(done))
    assert len(run_rows(reward, matched=True)) == 1  # the destination SAC's steps match already


def test_table_command_refuses_an_unfinished_run_in_one_line(tmp_path) -> None:
    fake_run(tmp_path / "half", "reward_transfer", {"2_sac_learned_reward": [1, 2, 3]})
    finals = {"2_sac_learned_reward": [1, 2, 3], "3_sac_true_reward": [4, 5, 6]}
    fake_run(tmp_path / "done", "reward_transfer", finals)  # finished, but no metrics log
    for args, message in (
        ((tmp_path / "half",), "ground-truth stage is not finished"),
        ((tmp_path,), "no config.json"),
        ((tmp_path / "done", "--learning", tmp_path / "l.png"), "no metrics.jsonl"),
        ((tmp_path / "done", "--learning", tmp_path / "l.txt"), "a .png file"),
        ((tmp_path / "done", "--learning-at", "100,x"), "comma-separated integers"),
        ((tmp_path / "done", "--learning-at", "0,100"), "iterations start at 1"),
        ((tmp_path / "done", "--learning-at", "100"), "no metrics.jsonl"),
    ):
        code, stderr = in_process("transfer.table", *map(str, args), progress_flag=False)
        assert code == 2 and message in stderr and stderr.count("\n") == 1, (args, stderr)


def test_a_hand_damaged_run_file_is_one_error_naming_it_in_tables_and_sweep_status(
    tmp_path,
) -> None:
    from rewards.storage import CorruptFileError
    from transfer.experiments.sweeps.status import last_return

    finals = {"2_sac_learned_reward": [1.0, 2.0, 3.0], "3_sac_true_reward": [4.0, 5.0, 6.0]}
    damages = (
        ("agreement.json", {"taus": []}, "agreement.json: no kendall_tau"),
        ("stages/3_sac_true_reward/done.json", {"final": 3}, "done.json: no final.deterministic"),
        ("results.json", [], "results.json: not a JSON object"),
        ("config.json", "seeds", "config.json: seeds is not a list"),
    )
    for number, (name, content, message) in enumerate(damages):
        run = fake_run(tmp_path / f"run{number}", "reward_transfer", finals)
        if content == "seeds":
            content = json.loads((run / "config.json").read_text()) | {"seeds": 5}
        (run / name).write_text(json.dumps(content))
        with pytest.raises(CorruptFileError, match=message):
            run_rows(run)
    result = subprocess.run(
        [sys.executable, "-m", "transfer.table", str(tmp_path / "run0")],
        capture_output=True,
        text=True,
        cwd=ROOT,
    )
    assert result.returncode == 2 and "no kendall_tau" in result.stderr
    assert result.stderr.count("\n") == 1 and "Traceback" not in result.stderr
    # a finished cell whose results lack the headline's numbers: its status line says so
    results = {"headline": "SAC on the learned reward", "results": {}}
    (tmp_path / "run0" / "results.json").write_text(json.dumps(results))
    assert last_return(tmp_path / "run0").startswith("(unreadable: ")
    assert "no SAC on the learned reward.deterministic.method_mean" in last_return(
        tmp_path / "run0"
    )
    results["results"] = {
        results["headline"]: {"deterministic": {"method_mean": 1.5, "ratio": 0.5}}
    }
    (tmp_path / "run0" / "results.json").write_text(json.dumps(results))
    assert (
        last_return(tmp_path / "run0")
        == "SAC on the learned reward: 1.5 (0.50 of the ground truth)"
    )


def test_runs_that_differ_only_in_their_seeds_merge_into_one_row(tmp_path) -> None:
    per_seed = [
        fake_run(
            tmp_path / f"seed{s}",
            "reward_transfer",
            {"2_sac_learned_reward": [100.0 * (s + 1)], "3_sac_true_reward": [400.0]},
            seeds=[s],
        )
        for s in range(3)
    ]
    other = fake_run(
        tmp_path / "other",
        "reward_transfer",
        {"2_sac_learned_reward": [50.0], "3_sac_true_reward": [400.0]},
        seeds=[0],
        obs_indices=None,
    )
    rows = group([r for folder in (*per_seed, other) for r in run_rows(folder)])
    assert [r.run for r in rows] == ["seed0 +2", "other"]
    assert rows[0].summary.seeds == [0, 1, 2] and rows[0].summary.ratio == pytest.approx(0.5)
    assert rows[0].summary.interval is not None and rows[1].summary.interval is None
    repeated = group(run_rows(per_seed[0]) * 2)  # a repeat of the same seed stays its own row
    assert [r.run for r in repeated] == ["seed0", "seed0"]


def test_seeds_of_different_pools_never_merge_into_one_row_of_the_same_setting(tmp_path) -> None:
    runs = [
        fake_run(
            tmp_path / name,
            "reward_transfer",
            {"2_sac_learned_reward": [100.0, 200.0], "3_sac_true_reward": [400.0, 400.0]},
            seeds=seeds,
        )
        for name, seeds in (
            ("tuning", (0, 1)),
            ("held-out", (100, 101)),
            ("fresh", (200, 201)),
            ("more", (2, 3)),
            ("fresh-more", (202, 203)),
            ("final", (300, 301)),
            ("elsewhere", (7, 8)),
        )
    ]
    rows = group([r for folder in runs for r in run_rows(folder)])
    assert [(r.run, r.summary.seeds) for r in rows] == [
        ("tuning +1", [0, 1, 2, 3]),
        ("held-out", [100, 101]),
        ("fresh +1", [200, 201, 202, 203]),
        ("final", [300, 301]),
        ("elsewhere", [7, 8]),
    ]


def test_budget_comparison_pairs_a_settings_quick_and_paper_ratios_seed_by_seed(tmp_path) -> None:
    from transfer.analysis.table import budget_comparison

    truth = [400.0, 400.0, 400.0, 400.0]
    quick = fake_run(
        tmp_path / "quick",
        "reward_transfer",
        {"2_sac_learned_reward": [100, 200, 300, 400], "3_sac_true_reward": truth},
        seeds=(0, 1, 2, 3),
    )
    paper = fake_run(  # seeds 1-3 shared, the paper budget 0.1 higher on each, the same ranking
        tmp_path / "paper",
        "reward_transfer",
        {"2_sac_learned_reward": [240, 340, 440], "3_sac_true_reward": truth[:3]},
        seeds=(1, 2, 3),
        budget="paper",
    )
    other = fake_run(  # another setting at the paper budget: not paired with the quick row
        tmp_path / "other",
        "reward_transfer",
        {"2_sac_learned_reward": [0, 0, 0], "3_sac_true_reward": truth[:3]},
        budget="paper",
        obs_indices=None,
    )
    rows = [r for folder in (quick, paper, other) for r in run_rows(folder)]
    table = budget_comparison(rows).splitlines()
    assert len(table) == 3  # header, rule, one pair
    cells = [c.strip() for c in table[2].split("|")]
    assert cells[4] == "1,2,3" and cells[5] == "0.75" and cells[6] == "0.85"  # on shared seeds
    assert cells[7] == "0.50->0.60 0.75->0.85 1.00->1.10"
    assert cells[8] == "+0.10 [+0.10, +0.10]" and cells[9] == "+1.00"
    assert "No setting was run at both" in budget_comparison(run_rows(quick))
    result = subprocess.run(
        [sys.executable, "-m", "transfer.table", str(quick), str(paper), "--budgets"],
        capture_output=True,
        text=True,
        cwd=ROOT,
    )
    assert result.returncode == 0 and "0.50->0.60" in result.stdout, result.stderr


def test_versus_comparison_pairs_each_setting_with_the_base_run_seed_by_seed(tmp_path) -> None:
    from transfer.analysis.table import versus_comparison

    truth = [400.0, 400.0, 400.0, 400.0]
    defaults = fake_run(
        tmp_path / "defaults",
        "reward_transfer",
        {"2_sac_learned_reward": [100, 200, 300, 400], "3_sac_true_reward": truth},
        seeds=(0, 1, 2, 3),
    )
    changed = fake_run(  # seeds 0-2 shared: +0.25, 0, +0.25 on them
        tmp_path / "changed",
        "reward_transfer",
        {"2_sac_learned_reward": [200, 200, 400], "3_sac_true_reward": truth[:3]},
        obs_indices=None,
    )
    elsewhere = fake_run(  # the same change at another budget: no defaults run to pair it with
        tmp_path / "elsewhere",
        "reward_transfer",
        {"2_sac_learned_reward": [0, 0, 0], "3_sac_true_reward": truth[:3]},
        budget="paper",
        obs_indices=None,
    )
    rows = [r for folder in (defaults, changed, elsewhere) for r in run_rows(folder)]
    table = versus_comparison(rows).splitlines()
    assert len(table) == 3  # header, rule, one pair
    cells = [c.strip() for c in table[2].split("|")]
    assert cells[1:5] == [
        "reward transfer",
        "quick",
        "`learner.obs_indices=all`",
        "SAC on the learned reward",
    ]
    assert cells[5] == "0,1,2" and cells[6] == "0.50" and cells[7] == "0.67"
    assert cells[8] == "0.25->0.50 0.50->0.50 0.75->1.00"
    assert cells[9] == "+0.17 [+0.00, +0.25]" and cells[10] == "+0.87"  # tied ranks
    assert "No other setting" in versus_comparison(run_rows(defaults))
    # the other way round: the defaults against the changed setting, the differences negated
    flipped = [
        c.strip()
        for c in versus_comparison(rows, "learner.obs_indices=all").split("\n")[2].split("|")
    ]
    assert flipped[3] == "`defaults`" and flipped[8] == "0.50->0.25 0.50->0.50 1.00->0.75"
    assert flipped[9] == "-0.17 [-0.25, +0.00]"

    def table_command(*versus: str) -> subprocess.CompletedProcess:
        command = [sys.executable, "-m", "transfer.table", str(defaults), str(changed), *versus]
        return subprocess.run(command, capture_output=True, text=True, cwd=ROOT)

    result = table_command("--versus", "defaults")
    assert result.returncode == 0 and "0.25->0.50 0.50->0.50" in result.stdout, result.stderr
    result = table_command("--versus", "learner.obs_indices=none")  # no run of that setting
    assert result.returncode == 2 and "Traceback" not in result.stderr
    assert "learner.obs_indices=all" in result.stderr  # the settings it could have named


@pytest.mark.parametrize(
    "extra, group",
    [
        ("hip_1_velocity", "leg 1 joints"),
        ("torso_wy", "torso angular velocity"),  # rocking, apart from running
    ],
)
def test_attribution_finds_the_entry_a_reward_reads_that_the_true_one_does_not(
    extra: str, group: str
) -> None:
    import torch

    from envs.ant import OBSERVATION_NAMES
    from rewards.nets import RewardNet, RewardSpec
    from transfer.analysis.attribution import attribute
    from transfer.common.rollouts import collect

    rng = np.random.default_rng(0)
    states = collect(
        lambda o: rng.uniform(-1, 1, 8), "disabled_ant", episodes=1, seed=0
    ).observations[0]
    names = list(OBSERVATION_NAMES)
    weight = torch.zeros(111, 1)
    weight[names.index("torso_vx")] = 1.0  # the true reward's main term
    weight[names.index(extra)] = 3.0  # and what the true reward ignores
    net = RewardNet(
        RewardSpec(inputs="state", obs_dim=111, act_dim=8, hidden=(), clamp=None),
        [weight],
        [torch.zeros(1)],
    )
    result = attribute(net, states, states.mean(0))
    assert result.shares.sum() == pytest.approx(1.0)
    assert result.top(1)[0][0] == extra and result.top(1)[0][1] > 0.5
    groups = result.grouped()
    assert max(groups, key=groups.get).startswith(group)
    # where the two rewards agree, it pulls against the disagreement
    assert groups["torso linear velocity"] < 0


def test_a_report_says_what_the_paper_budget_gave_with_the_same_settings(
    tmp_path, monkeypatch
) -> None:
    from transfer.analysis.table import changes
    from transfer.experiments import report

    quick = default_config("reward_transfer", "quick", seeds=[0, 1, 2])
    quick.learner = dataclasses.replace(quick.learner, obs_indices=TORSO_INDICES)
    paper = fake_run(
        tmp_path / "paper",
        "reward_transfer",
        {"2_sac_learned_reward": [380.0, 300.0, 390.0], "3_sac_true_reward": [400.0, 350.0, 400.0]},
        seeds=(100, 101, 102),
        budget="paper",
        obs_indices=TORSO_INDICES,
    )
    (row,) = run_rows(paper)
    assert row.changes == changes(dataclasses.asdict(quick))  # the budget is not a setting
    table = tmp_path / "table2.json"
    table.write_text(json.dumps([dataclasses.asdict(row)]))
    monkeypatch.setattr(report, "TABLE_2", table)
    note = report.paper_budget_note(quick)
    assert (
        "the `paper` budget gave 0.93, 95% CI [" in note and "held-out seeds 100, 101, 102" in note
    )
    assert "which both budgets ran" not in note  # no quick run on those seeds committed
    quick_run = fake_run(  # the same setting at the quick budget, on two of the paper's seeds
        tmp_path / "quick",
        "reward_transfer",
        {"2_sac_learned_reward": [200.0, 380.0], "3_sac_true_reward": [400.0, 400.0]},
        seeds=(100, 102),
        obs_indices=TORSO_INDICES,
    )
    table.write_text(json.dumps([dataclasses.asdict(r) for r in (row, *run_rows(quick_run))]))
    note = report.paper_budget_note(quick)
    assert "On seeds 100, 102, which both budgets ran" in note
    assert "ratio was +0.24 from the quick one's per seed" in note  # (0.45 + 0.025) / 2
    every_entry = default_config("reward_transfer", "quick")
    every_entry.learner.obs_indices = None
    assert "no paper-budget run with these settings" in report.paper_budget_note(every_entry)


def test_the_package_ships_the_committed_rows_its_reports_quote(tmp_path) -> None:
    """transfer/experiments/table2.json, package data, is what ``python -m transfer.table
    --package-rows --write`` makes of the record's results/table2.json: every paper-budget row
    and the quick rows of their settings."""
    from rewards import storage
    from transfer.experiments import report

    committed = storage.read_json(ROOT / "results" / "table2.json")
    shipped = storage.read_json(report.TABLE_2)
    assert shipped == report.quoted_rows(committed), (
        "transfer/experiments/table2.json is stale: run python -m transfer.table --package-rows "
        "--write"
    )
    assert [r for r in committed if r["budget"] == "paper"] == [
        r for r in shipped if r["budget"] == "paper"
    ]
    quick = {(r["kind"], r["changes"], r["readout"]) for r in shipped if r["budget"] == "quick"}
    assert ("reward_transfer", "defaults", "SAC on the learned reward") in quick
    assert not any('method="' in changes for _, changes, _ in quick)  # no paper row of theirs
    target = tmp_path / "rows.json"
    rows = ("--rows", str(ROOT / "results" / "table2.json"))
    code, stderr = in_process(
        "transfer.table", "--package-rows", str(target), *rows, "--write", progress_flag=False
    )
    assert code == 0, stderr
    assert target.read_bytes() == report.TABLE_2.read_bytes()  # byte for byte
    code, stderr = in_process("transfer.table", "--package-rows", "--readme", progress_flag=False)
    assert code == 2 and "not both" in stderr


def test_the_reports_paper_budget_note_works_from_an_installed_wheel_outside_the_checkout(
    tmp_path,
) -> None:
    """Built as a wheel and installed (no checkout beside it, run from another folder), the
    main command's report still says what the paper budget gave with its settings: the rows it
    quotes ship with the package."""
    import os
    import shutil

    from transfer.experiments import report

    source = tmp_path / "source"
    source.mkdir()
    for name in ("pyproject.toml", "README.md", "LICENSE"):
        shutil.copy(ROOT / name, source / name)
    for package in ("transfer", "envs", "rewards", "assets"):
        shutil.copytree(
            ROOT / package, source / package, ignore=shutil.ignore_patterns("__pycache__")
        )
    pip = [sys.executable, "-m", "pip", "-q", "--disable-pip-version-check"]
    wheels, site = tmp_path / "wheels", tmp_path / "site"
    built = subprocess.run(
        [*pip, "wheel", "--no-deps", "--no-build-isolation", "-w", str(wheels), str(source)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert built.returncode == 0, built.stderr
    (wheel,) = wheels.glob("transfer-*.whl")
    installed = subprocess.run(
        [*pip, "install", "--no-deps", "--no-index", "--target", str(site), str(wheel)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert installed.returncode == 0, installed.stderr
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    script = (
        "import transfer\n"
        "from transfer.experiments.config import default_config\n"
        "from transfer.experiments.report import paper_budget_note\n"
        "print(transfer.__file__)\n"
        "print(paper_budget_note(default_config('reward_transfer', 'quick')))\n"
    )
    installed = subprocess.run(
        [sys.executable, "-c", script],
        capture_output=True,
        text=True,
        env={**os.environ, "PYTHONPATH": str(site)},
        cwd=elsewhere,
        timeout=120,
    )
    assert installed.returncode == 0, installed.stderr
    where, note = installed.stdout.splitlines()
    assert Path(where).is_relative_to(site)  # the wheel's package, not this checkout's
    assert "with these settings the `paper` budget gave 1.08, 95% CI [" in note
    assert "1.10, 95% CI [1.04, 1.16], worst seed 0.98" in note  # Table 2's, seeds 300-305
    assert note == report.paper_budget_note(default_config("reward_transfer", "quick"))


def test_read_out_settings_are_not_changes_to_what_a_run_learns() -> None:
    from transfer.analysis.table import changes

    config = default_config("reward_transfer", "quick", seeds=[0, 1, 2])
    config.readouts, config.retrain = ["last", "oracle"], True  # labelled read-outs, same learning
    assert changes(dataclasses.asdict(config)) == "defaults"
    config.learner.reward_lr = 3e-4
    assert changes(dataclasses.asdict(config)) == "learner.reward_lr=0.0003"


def test_each_method_is_named_and_compared_with_its_own_defaults() -> None:
    from transfer.analysis.table import changes

    gail = default_config("data_transfer", "quick", method="gail")
    assert changes(dataclasses.asdict(gail)) == 'method="gail"'  # not ML-IRL's regularizers
    gail.learner.reward_grad_penalty = 100.0
    assert changes(dataclasses.asdict(gail)) == 'method="gail" learner.reward_grad_penalty=100.0'
    ml_irl = default_config("data_transfer", "quick")
    ml_irl.learner.reward_clamp, ml_irl.learner.reward_grad_penalty = 10.0, 0.0  # the old default
    assert changes(dataclasses.asdict(ml_irl)) == (
        "learner.reward_clamp=10.0 learner.reward_grad_penalty=0.0"
    )


def test_a_setting_newer_than_the_run_counts_as_its_field_default() -> None:
    from transfer.analysis.table import changes

    old = dataclasses.asdict(default_config("reward_transfer", "quick"))
    old["learner"]["reward_clamp"] = 10.0
    del old["learner"]["reward_grad_penalty"]  # saved before the option existed: it ran without
    assert changes(old) == "learner.reward_clamp=10.0 learner.reward_grad_penalty=0.0"
    del old["learner"]["reward_clamp"]  # likewise: the field default 10, not the ants' none
    old["learner"]["reward_grad_penalty"] = 100.0
    assert changes(old) == "learner.reward_clamp=10.0"


def test_learning_curves_keep_the_last_record_of_a_resumed_iteration(tmp_path) -> None:
    import gzip

    from transfer.analysis.learning import (
        LearningError,
        curves,
        learner_records,
        markdown_at,
        plot_learning,
    )
    from transfer.analysis.learning import markdown as learning_markdown

    def record(iteration: int, value: float) -> str:
        return json.dumps(
            {
                "stage": "1_ml_irl_source",
                "event": "learner",
                "iteration": iteration,
                "agent_true_return": [value, -value],
                "reward_expert": [value, value],
                "reward_agent": [0.0, 1.0],
                "reward_pull": {
                    "loss": [100.0, 10.0],
                    "grad_penalty": [value, 0.0],
                    "weight_decay": [0.01, 0.01],
                },
                "expert_on_clamp": [0.1 * value, 0.0],
            }
        )

    # iterations 1-3, killed after 3, resumed from the checkpoint of 2: 3 is logged again; a
    # line cut by the kill, and a record of another kind, are passed over
    lines = [record(1, 1), record(2, 2), record(3, 30), '{"stage": "1_ml', record(3, 3)]
    lines.insert(2, json.dumps({"stage": "2_sac", "event": "evaluation", "step": 5}))
    with gzip.open(tmp_path / "metrics.jsonl.gz", "wt") as file:
        file.write("\n".join(lines) + "\n")
    stages = learner_records(tmp_path)
    assert list(stages) == ["1_ml_irl_source"]
    panels = curves(stages["1_ml_irl_source"])
    iterations, returns = panels["agent's true return"]
    assert iterations.tolist() == [1, 2, 3] and returns.tolist() == [[1, -1], [2, -2], [3, -3]]
    gap = panels["reward gap: expert - agent states"][1]
    assert gap.tolist() == [[1, 0], [2, 1], [3, 2]]
    pull = panels["regularizers' pull / loss's"][1]  # (penalty + decay) / loss, per member
    np.testing.assert_allclose(pull, [[0.0101, 0.001], [0.0201, 0.001], [0.0301, 0.001]])
    # the report's table: the last iteration per seed; seed 7's reward is on its clamp on 30% of
    # the expert's states (over the 25% mark), seed 8's on none
    table = learning_markdown(stages, [7, 8])
    assert "iteration 3" in table and "| 7 | 3 | 0.3 | 0.0301 |" in table
    assert "output clamp on many of the expert's states** for seeds 7 (30%):" in table
    calm = [dict(r, expert_on_clamp=[0.2, 0.0]) for r in stages["1_ml_irl_source"]]
    assert "many of the expert's states" not in learning_markdown({"s": calm}, [7, 8])
    assert "exported reward's spread" not in panels  # not logged: left out, not invented
    # asked for 2 and 9: iteration 2, and the last logged (3) for an iteration past the end
    at = markdown_at(stages, [2, 9]).splitlines()
    assert at[2] == (
        "| iteration | agent's true return | reward gap: expert - agent states"
        " | expert states on the reward's clamp |"
    )
    assert at[4:] == ["| 2 | 2 -2 | 2 1 | 0.2 0 |", "| 3 | 3 -3 | 3 2 | 0.3 0 |"]
    bare = {"bc": [{"iteration": 1, "bc_loss": [0.5, 0.4]}]}  # a policy-only learner's records
    assert markdown_at(bare, [1]) == "Learner `bc`: none of these logged."
    plot_learning(tmp_path / "l.png", {"run": stages["1_ml_irl_source"]}, {"run": [7, 8]})
    assert min(drawn_pixels(tmp_path / "l.png", c) for c in ("C0", "C1")) > 100  # seeds 7, 8
    # a run of one member draws one line, in the first seed's colour only
    one = [{"iteration": i, "agent_true_return": [float(i)]} for i in (1, 2, 3)]
    plot_learning(tmp_path / "one.png", {"run": one}, {"run": [7]})
    assert drawn_pixels(tmp_path / "one.png", "C0") > 100
    assert drawn_pixels(tmp_path / "one.png", "C1") == 0
    (tmp_path / "empty").mkdir()
    (tmp_path / "empty" / "metrics.jsonl").write_text(json.dumps({"event": "train"}) + "\n")
    with pytest.raises(LearningError, match="no learner iterations"):
        learner_records(tmp_path / "empty")


def test_clamp_shares_count_the_states_on_each_bound_before_the_output_standardization() -> None:
    import torch

    from rewards.nets import RewardNet, RewardSpec
    from transfer.analysis.attribution import clamp_shares

    spec = RewardSpec(inputs="state", obs_dim=2, act_dim=1, hidden=(), clamp=10.0)
    weight = torch.tensor([[100.0], [0.0]])  # r = clamp(100 x_0, -10, 10)
    states = np.array([[-1.0, 0.0], [-0.05, 0.0], [0.5, 3.0], [2.0, 0.0]])
    for standardized in (spec, dataclasses.replace(spec, out_shift=4.0, out_scale=0.1)):
        net = RewardNet(standardized, [weight], [torch.zeros(1)])
        assert clamp_shares(net, {"s": states}) == {"s": (0.5, 0.25)}
    unclamped = RewardNet(dataclasses.replace(spec, clamp=None), [weight], [torch.zeros(1)])
    assert clamp_shares(unclamped, {"s": states}) == {"s": (0.0, 0.0)}


def test_the_readmes_tables_are_what_the_table_command_makes_of_the_committed_rows() -> None:
    """README.md's Table 2, methods and new tasks tables are ``python -m transfer.table
    --readme``'s output from results/table2.json, the matrix and the multi-source runs, so that they cannot drift from the record
    (``python -m transfer.table --readme --write`` rewrites them)."""
    from rewards import storage
    from transfer.analysis import readme
    from transfer.table import new_tasks_record

    text = (ROOT / "README.md").read_text()
    made = readme.blocks(
        storage.read_json(ROOT / "results" / "table2.json"), new_tasks_record(ROOT)
    )
    assert set(made) == set(readme.BLOCKS)
    for name, block in made.items():
        assert readme.extract(text, name) == block, (
            f"README.md's {name} table is stale: run python -m transfer.table --readme --write"
        )


def test_the_readme_command_writes_the_tables_between_their_markers_and_only_there(
    tmp_path,
) -> None:
    from rewards import storage
    from transfer.analysis import readme
    from transfer.table import new_tasks_record

    made = readme.blocks(
        storage.read_json(ROOT / "results" / "table2.json"), new_tasks_record(ROOT)
    )
    stale = "# title\n\nbefore\n<!-- table2:begin -->\nold\n<!-- table2:end -->\nbetween\n"
    stale += "<!-- new_tasks:begin -->\n<!-- new_tasks:end -->\n"
    stale += "<!-- methods:begin -->\n<!-- methods:end -->\nafter\n"
    target = tmp_path / "README.md"
    target.write_text(stale)
    rows = ("--rows", str(ROOT / "results" / "table2.json"))
    code, stderr = in_process(
        "transfer.table", "--readme", str(target), *rows, "--write", progress_flag=False
    )
    assert code == 0, stderr
    text = target.read_text()
    assert all(readme.extract(text, name) == made[name] for name in made)
    assert text.startswith("# title\n\nbefore\n") and "\nbetween\n" in text
    assert text.endswith("<!-- methods:end -->\nafter\n")
    assert readme.replace(text, made) == text  # a second write changes nothing
    code, stderr = in_process(
        "transfer.table",
        *("--readme", str(target), "--write", "--rows", str(tmp_path / "no.json")),
        progress_flag=False,
    )
    assert code == 2 and "no.json: not a readable JSON file" in stderr
    target.write_text("# no markers\n")
    for args, message in (
        (("--readme", str(target), "--write"), "no block 'table2'"),
        (("--readme", str(target), str(tmp_path)), "give it no RUN_DIR"),
        (("--write",), "give it with --readme"),
        ((), "give one or more finished RUN_DIRs"),
    ):
        code, stderr = in_process("transfer.table", *args, progress_flag=False)
        assert code == 2 and message in stderr and stderr.count("\n") == 1, (args, stderr)
    assert target.read_text() == "# no markers\n"
