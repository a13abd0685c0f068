"""Sweeps on Ray: a grid expands to one run per cell, runs on a Ray cluster, resumes after kill -9."""

from __future__ import annotations

import json
import os
import secrets
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from commands import in_process
from figures import drawn_pixels

from transfer.experiments.sweeps.spec import Sweep, SweepError, parse_spec
from transfer.experiments.sweeps.status import status as sweep_status

ROOT = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.xdist_group("ray")  # one worker, so one Ray head for the module


@pytest.fixture(scope="module")
def ray_token(tmp_path_factory) -> Path:
    """The test cluster's own token, as ``ray get-auth-token --generate`` makes one (32 random
    bytes in hex), in a file that ``RAY_AUTH_TOKEN_PATH`` names: never one left in ``~/.ray``."""
    path = tmp_path_factory.mktemp("ray-token") / "auth_token"
    path.write_text(secrets.token_hex(32))
    path.chmod(0o600)
    return path


@pytest.fixture(scope="module")
def ray_address(tmp_path_factory, ray_token):
    """One Ray head for every test here, with token authentication on; the sweeps join it with
    --address and the same token. It runs in a session of its own and only that session is
    stopped afterwards: ``ray stop`` would stop every Ray instance on the machine, a user's
    running sweep included."""
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    temp = tmp_path_factory.mktemp("ray")
    head = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "ray.scripts.scripts",
            "start",
            "--head",
            "--block",
            f"--port={port}",
            "--num-cpus=2",
            "--include-dashboard=false",
            "--disable-usage-stats",
            f"--temp-dir={temp}",
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
        env=with_token(os.environ, ray_token),
    )
    deadline = time.monotonic() + 120
    while True:  # the head is up once its GCS port accepts connections
        with socket.socket() as client:
            if client.connect_ex(("127.0.0.1", port)) == 0:
                break
        if head.poll() is not None or time.monotonic() > deadline:
            raise RuntimeError("the test Ray head did not start")
        time.sleep(0.5)
    yield f"127.0.0.1:{port}"
    os.killpg(head.pid, signal.SIGTERM)
    try:
        head.wait(timeout=5)
    except subprocess.TimeoutExpired:  # `ray start --block` can take half a minute to stop
        os.killpg(head.pid, signal.SIGKILL)
        head.wait()


def sweep(*args: str, env: dict, **kwargs) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "transfer.sweep", *args],
        capture_output=True,
        text=True,
        env=env,
        cwd=ROOT,
        **kwargs,
    )


def with_token(environ, token: Path) -> dict:
    """``environ`` with token authentication on and ``token`` as the token, whatever the machine's
    own Ray settings are."""
    kept = {k: v for k, v in environ.items() if k not in ("RAY_AUTH_TOKEN", "RAY_AUTH_MODE")}
    return {**kept, "RAY_AUTH_MODE": "token", "RAY_AUTH_TOKEN_PATH": str(token)}


@pytest.fixture()
def registry_env(tmp_path, ray_token):
    return {**with_token(os.environ, ray_token), "TRANSFER_REWARDS_DIR": str(tmp_path / "registry")}


def test_a_spec_expands_to_one_run_per_experiment_setting_and_seed() -> None:
    spec = parse_spec(
        {
            "experiments": ["reward", "data"],
            "budget": "smoke",
            "seeds": [0, 1],
            "set": {"sac.batch_size": 128},
            "grid": {"learner.obs_indices": ["all", "torso"]},
            "variants": [
                {"name": "fresh", "set": {"learner.agent_samples": "fresh"}},
                {"name": "plain", "set": {}},
            ],
        }
    )
    cells = spec.cells()
    assert len(cells) == 2 * 2 * 2 * 2
    assert cells[0].name == "reward-fresh_obs_indices=all-seed0"
    assert cells[0].overrides == {
        "sac.batch_size": 128,
        "learner.agent_samples": "fresh",
        "learner.obs_indices": "all",
    }
    command = cells[0].command(Path("/tmp/x"), "smoke")
    assert (
        command[1:4] == ["-m", "transfer.reward", "--seeds"]
        and "learner.obs_indices=all" in command
    )
    for bad, message in (
        ({"grid": {"learner.nope": [1]}}, "no setting 'nope'"),
        ({"population": "yes"}, "population is true, false or a number"),
        ({"population": 0}, "population is true, false or a number"),
        (
            {
                "experiments": ["data"],
                "variants": [{"name": "v", "set": {}, "experiments": ["reward"]}],
            },
            "its experiments must be some of",
        ),
        ({"set": {"learner.obs_indices": "legs"}}, "one of no_contacts, torso"),
        ({"experiments": ["both"]}, "experiments must be some of"),
        ({"set": {"learner.iterations": 3}}, "set schedule.irl_iterations"),
    ):
        with pytest.raises(SweepError, match=message):
            parse_spec(bad)


def test_a_population_spec_runs_all_seeds_of_a_setting_in_one_run_and_variants_in_their_experiments() -> (
    None
):
    spec = parse_spec(
        {
            "experiments": ["reward", "data"],
            "budget": "smoke",
            "seeds": [0, 1, 5],
            "population": True,
            "grid": {"learner.obs_indices": ["all", "torso"]},
            "variants": [
                {"name": "both", "set": {}},
                {"name": "gp", "experiments": ["data"], "set": {"learner.reward_grad_penalty": 1}},
            ],
        }
    )
    cells = spec.cells()
    assert [c.name for c in cells[:2]] == [
        "reward-both_obs_indices=all-seeds0+1+5",
        "data-both_obs_indices=all-seeds0+1+5",
    ]
    assert len(cells) == 2 * 2 + 2  # the second variant runs in data transfer only
    assert [c.experiment for c in cells if c.variant.startswith("gp_")] == ["data", "data"]
    command = cells[0].command(Path("/tmp/x"), "smoke")
    assert command[command.index("--seeds") + 1 : command.index("--budget")] == ["0", "1", "5"]
    gp = next(c for c in cells if c.variant.startswith("gp_")).command(Path("/tmp/x"), "smoke")
    assert "learner.reward_grad_penalty=1" in gp and gp[2] == "transfer.data"


def test_a_population_of_n_runs_each_setting_n_seeds_at_a_time_the_first_seeds_of_all_settings_first() -> (
    None
):
    spec = parse_spec(
        {
            "experiments": ["data"],
            "budget": "smoke",
            "seeds": [0, 1, 2, 3, 4],
            "population": 2,
            "variants": [{"name": "a", "set": {}}, {"name": "b", "set": {}}],
        }
    )
    assert [c.name for c in spec.cells()] == [
        "data-a-seeds0+1",
        "data-b-seeds0+1",
        "data-a-seeds2+3",
        "data-b-seeds2+3",
        "data-a-seed4",
        "data-b-seed4",
    ]


def test_two_cell_sweep_runs_on_ray_and_reports_one_row_per_setting(
    tmp_path, ray_address, registry_env
) -> None:
    result = sweep(
        "run",
        "--experiments",
        "data",
        "--budget",
        "smoke",
        "--seeds",
        "0",
        "--grid",
        "learner.obs_indices=all,torso_linear_velocity",
        "--out",
        str(tmp_path / "sweep"),
        "--address",
        ray_address,
        "--no-progress",
        env=registry_env,
        timeout=600,
    )
    assert result.returncode == 0, result.stderr
    folder = tmp_path / "sweep"
    cells = json.loads((folder / "sweep.json").read_text())["cells"]
    assert [c["name"] for c in cells] == [
        "data-obs_indices=all-seed0",
        "data-obs_indices=torso_linear_velocity-seed0",
    ]
    for cell in cells:
        run_dir = folder / "cells" / cell["name"]
        assert (run_dir / "results.json").is_file()
        # finished: self-contained (its reward as a file) and small (no checkpoints, no recordings)
        assert (
            run_dir / "reward_artifacts" / "data_transfer-DisabledAnt-v0-seed0" / "reward.json"
        ).is_file()
        assert not list(run_dir.glob("stages/*/checkpoints")) and not list(run_dir.rglob("*.mcap"))
    report = (folder / "report.md").read_text()
    assert "`learner.obs_indices=all`" in report and "`defaults`" in report  # ML-IRL's default
    # the change against the defaults, paired on seed 0 (one seed: no interval)
    assert "| data transfer | smoke | `learner.obs_indices=all` | ML-IRL agent | 0 |" in report
    # the figure: a mean with its interval for each row, in the row's colour
    assert min(drawn_pixels(folder / "report.png", c) for c in ("C0", "C1")) > 20
    status = sweep("status", str(folder), env=registry_env)
    assert status.stdout.startswith("2 done, 0 running") and "of the ground truth" in status.stdout
    # The rewards went to the registry this shell names, although the Ray workers were started elsewhere.
    assert (tmp_path / "registry" / "data_transfer-DisabledAnt-v0-seed0").is_dir()
    again = sweep(
        "run",
        "--experiments",
        "data",
        "--budget",
        "smoke",
        "--seeds",
        "0",
        "--grid",
        "learner.obs_indices=all,torso_linear_velocity",
        "--out",
        str(folder),
        "--address",
        ray_address,
        "--no-progress",
        env=registry_env,
        timeout=120,
    )
    assert again.returncode == 0 and "2 of 2 runs finished" in again.stdout  # nothing run twice
    other = sweep("run", "--experiments", "reward", "--out", str(folder), env=registry_env)
    assert other.returncode == 2 and "holds another sweep" in other.stderr


def test_killed_sweep_resumes_its_runs_without_redoing_finished_stages(
    tmp_path, ray_address, registry_env
) -> None:
    folder = tmp_path / "sweep"
    args = [
        sys.executable,
        "-m",
        "transfer.sweep",
        "run",
        "--experiments",
        "reward",
        "--budget",
        "smoke",
        "--seeds",
        "0",
        "--set",  # a shorter destination SAC and final evaluation: the resume is what is tested
        "schedule.transfer_steps=600",
        "--set",
        "schedule.eval_episodes=1",
        "--out",
        str(folder),
        "--address",
        ray_address,
        "--no-progress",
    ]
    driver = subprocess.Popen(
        args, env=registry_env, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
    )
    cell = folder / "cells" / "reward-defaults-seed0"
    deadline = time.time() + 300
    while (
        time.time() < deadline and not (cell / "stages" / "1_ml_irl_source" / "done.json").exists()
    ):
        time.sleep(0.2)
    os.kill(driver.pid, signal.SIGKILL)
    driver.wait()
    deadline = time.time() + 60  # the run dies with its Ray worker
    while time.time() < deadline and "running" in sweep_status(folder):
        time.sleep(0.5)
    assert not (cell / "results.json").exists()
    resumed = subprocess.run(
        args, env=registry_env, cwd=ROOT, capture_output=True, text=True, timeout=600
    )
    assert resumed.returncode == 0, resumed.stderr
    assert (cell / "results.json").is_file()
    commands = json.loads((cell / "commands.json").read_text())
    assert len(commands) == 2 and "--resume" in commands[1]
    assert (
        "1_ml_irl_source: already done"
        in (folder / "cells" / "reward-defaults-seed0.log").read_text()
    )


def test_status_piped_into_a_reader_that_leaves_stops_without_a_traceback() -> None:
    folder = ROOT / "results" / "table2-paper" / "sharpening"
    buffered = {k: v for k, v in os.environ.items() if k != "PYTHONUNBUFFERED"}
    child = subprocess.Popen(
        [sys.executable, "-m", "transfer.sweep", "status", str(folder)],
        cwd=ROOT,
        env=buffered,  # as a pipe's stdout is by default: written at the end, or at exit
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    child.stdout.close()  # the reader is gone before the first line is written
    stderr = child.stderr.read().decode()
    assert child.wait(timeout=60) == 141, stderr
    assert stderr == ""


def test_sweep_bad_input_is_one_line_exit_2(tmp_path, registry_env, monkeypatch) -> None:
    monkeypatch.setenv("TRANSFER_REWARDS_DIR", registry_env["TRANSFER_REWARDS_DIR"])
    (tmp_path / "bad.toml").write_text("budget = [")
    for args, message in (
        (("run", str(tmp_path / "missing.toml")), "no such sweep spec"),
        (("run", str(tmp_path / "bad.toml")), "not TOML"),
        (("run", "--grid", "learner.reward_lr", "--out", str(tmp_path / "x")), "use KEY=VALUE"),
        (("status", str(tmp_path)), "not a sweep folder"),
        (("run", "--set", "method=bogus", "--out", str(tmp_path / "x")), "one of airl, bc,"),
        (("run", "--set", "method=bc", "--out", str(tmp_path / "x")), "learns no reward"),
        (("run", "--set", "learner.reward_lr=-1", "--out", str(tmp_path / "x")), "reward_lr"),
        (("run", "--set", "seeds=[1]", "--out", str(tmp_path / "x")), "--seeds sets it"),
        (("run", "--parallel", "0", "--out", str(tmp_path / "x")), "--parallel: 0: at least 1"),
        (("run", "--out", str(tmp_path / "bad.toml")), "a file, not a folder"),
        (("run", "--cells", "data-*", "--out", str(tmp_path / "x")), "matches no cell"),
    ):
        code, stderr = in_process("transfer.sweep", *args, progress_flag=False)
        assert code == 2 and message in stderr, (args, stderr)
        assert stderr.count("\n") == 1 and "Traceback" not in stderr
    assert not (tmp_path / "x").exists()  # refused before the sweep folder is made
    # and as a user runs it: a fresh interpreter, the same one line
    result = sweep("run", str(tmp_path / "bad.toml"), env=registry_env)
    assert result.returncode == 2 and "not TOML" in result.stderr
    assert result.stderr.count("\n") == 1 and "Traceback" not in result.stderr


def test_a_cluster_it_cannot_join_is_one_line_exit_2_before_any_folder(
    tmp_path, ray_address, registry_env
) -> None:
    with socket.socket() as probe:  # a port nobody listens on
        probe.bind(("127.0.0.1", 0))
        closed = f"127.0.0.1:{probe.getsockname()[1]}"
    wrong = tmp_path / "wrong_token"
    wrong.write_text(secrets.token_hex(32))
    for address, env, message in (
        (closed, registry_env, "no Ray cluster answers there"),
        ("nowhere", registry_env, "give it as HOST:PORT"),
        (ray_address, with_token(registry_env, wrong), "refused this machine's token"),
    ):
        result = sweep(
            "run", "--budget", "smoke", "--seeds", "0", "--out", str(tmp_path / "x"),
            "--address", address, env=env, timeout=60,
        )  # fmt: skip
        assert result.returncode == 2 and message in result.stderr, (address, result.stderr)
        assert result.stderr.count("\n") == 1 and "Traceback" not in result.stderr
    assert not (tmp_path / "x").exists()


@pytest.mark.parametrize(
    ("document", "message"),
    [
        ({"set": "x"}, "set is a table of settings"),
        ({"grid": [1]}, "grid is a table"),
        ({"experiments": 5}, "experiments must be a list"),
        ({"seeds": 5}, "seeds must be distinct integers"),
        ({"variants": 5}, "variants is a list of tables"),
        ({"variants": [{"name": "a", "set": "x"}]}, "every variant has a name, a set"),
        ({"variants": [{"name": 1, "set": {}}]}, "every variant has a name, a set"),
    ],
)
def test_a_spec_of_the_wrong_shape_is_a_sweep_error(document, message) -> None:
    with pytest.raises(SweepError, match=message):
        parse_spec(document)


def test_a_sweep_folder_of_the_wrong_shape_is_refused_by_every_command(tmp_path) -> None:
    from transfer.experiments.sweeps.spec import load, prepare

    (tmp_path / "sweep.json").write_text("[]")
    with pytest.raises(SweepError, match="not a sweep of this version"):
        prepare(tmp_path, parse_spec({"seeds": [0]}))
    (tmp_path / "sweep.json").write_text(
        json.dumps({"sweep": {"experiments": ["reward"], "budget": "quick", "seeds": "ab"}})
    )
    with pytest.raises(SweepError, match='seeds must be distinct integers, got "ab"'):
        load(tmp_path)


def test_cells_option_keeps_the_matching_cells_in_the_sweeps_order() -> None:
    from transfer.experiments.sweeps.spec import select

    spec = parse_spec(
        {
            "experiments": ["reward", "data"],
            "seeds": [0, 1],
            "variants": [{"name": "a", "set": {}}, {"name": "b", "set": {}}],
        }
    )
    cells = spec.cells()
    assert select(cells, None) == cells
    chosen = [c.name for c in select(cells, ["data-*", "reward-b-seed1"])]
    assert chosen == [
        c.name for c in cells if c.name.startswith("data-") or c.name == "reward-b-seed1"
    ]
    assert len(chosen) == 5
    with pytest.raises(SweepError, match="--cells data-c-\\*: matches no cell"):
        select(cells, ["data-*", "data-c-*"])


def test_a_cell_another_driver_holds_is_skipped_and_not_reported_failed(
    tmp_path, monkeypatch, capsys
) -> None:
    import fcntl

    from transfer import sweep as command
    from transfer.experiments.sweeps import execution as sweeps

    cell = tmp_path / "cells" / "reward-seed0"
    cell.mkdir(parents=True)
    with open(f"{cell}.lock", "w") as other_driver:
        fcntl.flock(other_driver, fcntl.LOCK_EX)
        code = sweeps.run_cell(str(cell), [sys.executable, "-m", "transfer.reward", "--bogus"])
    assert code == sweeps.CELL_BUSY
    assert not Path(f"{cell}.log").exists() and not Path(f"{cell}.failed").exists()  # not run

    monkeypatch.setattr(
        command,
        "execute",
        lambda folder, sweep, cells, *rest: {c.name: sweeps.CELL_BUSY for c in cells},
    )
    args = command.build_parser().parse_args(
        ["run", "--budget", "smoke", "--seeds", "0", "--out", str(tmp_path / "sweep")]
    )
    assert command.main(args) == 0
    err = capsys.readouterr().err
    assert "1 run(s) skipped, another driver is running them: reward-defaults-seed0" in err
    assert "failed" not in err


def test_a_sweeps_method_runs_with_that_methods_defaults_not_ml_irls(tmp_path) -> None:
    from transfer import data
    from transfer.experiments.cli import resolve

    spec = parse_spec(
        {
            "experiments": ["data"],
            "seeds": [0],
            "variants": [{"name": "gail", "set": {"method": "gail"}}],
        }
    )
    (cell,) = spec.cells()
    command = cell.command(tmp_path / "cell", spec.budget)
    assert command[command.index("--method") + 1] == "gail" and "method=" not in " ".join(command)
    config, _ = resolve(data.build_parser().parse_args(command[3:]), "data_transfer")
    assert config.method == "gail"
    # GAIL's own defaults between the ants, not ML-IRL's (no clamp, a gradient penalty of 100)
    assert (config.learner.reward_clamp, config.learner.reward_grad_penalty) == (10.0, 0.0)


def test_a_sweep_whose_started_cells_this_code_would_configure_otherwise_is_refused(
    tmp_path,
) -> None:
    from transfer.experiments.cli import resolve
    from transfer.experiments.sweeps.spec import EXPERIMENTS, check_defaults, prepare
    from transfer.reward import build_parser

    spec = parse_spec(
        {
            "experiments": ["reward"],
            "budget": "smoke",
            "seeds": [0, 1],
            "variants": [{"name": "ml", "set": {}}, {"name": "gail", "set": {"method": "gail"}}],
        }
    )
    folder = tmp_path / "sweep"
    cells = prepare(folder, spec)
    for cell in cells[:2]:  # started, each by its own command, as a driver starts it
        command = cell.command(folder / "cells" / cell.name, spec.budget)
        assert command[2] == EXPERIMENTS["reward"]
        resolve(build_parser().parse_args(command[3:]), "reward_transfer")
    check_defaults(folder, spec, cells)  # the same code: nothing differs
    saved = folder / "cells" / cells[0].name / "config.json"
    then = json.loads(saved.read_text())
    then["learner"]["reward_lr"] *= 10  # the default it started with, since changed
    then["learner"]["gone"] = 1  # an option this code no longer has
    saved.write_text(json.dumps(then))
    with pytest.raises(SweepError, match="a default changed since the sweep started") as error:
        check_defaults(folder, spec, cells)
    assert f"({cells[0].name}: learner.gone: 1 -> (no such setting); learner.reward_lr" in str(
        error.value
    )
    for cell in cells:  # when every cell to run has finished, nothing runs under a stale name
        (folder / "cells" / cell.name / "results.json").parent.mkdir(parents=True, exist_ok=True)
        (folder / "cells" / cell.name / "results.json").write_text("{}")
    check_defaults(folder, spec, cells)
    del then["learner"]["reward_lr"], then["learner"]["gone"]  # older code: the field default
    saved.write_text(json.dumps(then))
    (folder / "cells" / cells[-1].name / "results.json").unlink()
    check_defaults(folder, spec, cells)


def test_grid_values_split_at_the_commas_outside_brackets() -> None:
    from transfer.sweep import split_values

    assert split_values("[0,1,2],torso,all") == ["[0,1,2]", "torso", "all"]
    assert split_values('{"a":1,"b":2},3e-4') == ['{"a":1,"b":2}', "3e-4"]
    assert split_values("0.1") == ["0.1"]


def test_status_shows_a_running_cells_iteration_of_its_total_and_its_agents_return(
    tmp_path,
) -> None:
    from transfer.experiments.sweeps.status import last_return

    cell = tmp_path / "cell"
    cell.mkdir()
    (cell / "config.json").write_text(json.dumps({"schedule": {"irl_iterations": 500}}))
    records = [
        {"event": "learner", "method": "ml_irl", "iteration": i, "agent_true_return": [i, 3 * i]}
        for i in (1, 2)
    ]
    lines = [json.dumps(r) for r in records] + ['{"event": "learner", "iter']  # cut by a kill
    (cell / "metrics.jsonl").write_text("\n".join(lines))
    assert last_return(cell) == "ml_irl iteration 2/500: agent 4.0"


def test_status_shows_a_destination_sacs_step_of_its_total(tmp_path) -> None:
    from transfer.experiments.sweeps.status import last_return

    cell = tmp_path / "cell"
    cell.mkdir()
    schedule = {"irl_iterations": 100, "transfer_steps": 150_000}
    (cell / "config.json").write_text(json.dumps({"schedule": schedule}))
    learner = {"event": "learner", "method": "ml_irl", "iteration": 100, "agent_true_return": [1.0]}
    evaluation = {"event": "evaluation", "stage": "2_sac_learned_reward", "step": 30_000}
    (cell / "metrics.jsonl").write_text(
        json.dumps(learner) + "\n" + json.dumps({**evaluation, "deterministic": [170.0, 190.0]})
    )
    assert last_return(cell) == "2_sac_learned_reward step 30000/150000: 180.0"


def test_status_labels_the_learners_evaluated_agent_and_keeps_the_destination_once_it_started(
    tmp_path,
) -> None:
    from transfer.experiments.sweeps.status import last_return

    cell = tmp_path / "cell"
    cell.mkdir()
    schedule = {"irl_iterations": 100, "transfer_steps": 150_000}
    (cell / "config.json").write_text(json.dumps({"schedule": schedule}))
    evaluated = {
        "event": "evaluation",
        "stage": "1_ml_irl",
        "iteration": 100,
        "deterministic": [3.0],
    }
    (cell / "metrics.jsonl").write_text(json.dumps(evaluated))
    assert last_return(cell) == "1_ml_irl iteration 100/100: agent 3.0"
    destination = {"event": "evaluation", "stage": "3_sac", "step": 10_000, "deterministic": [5.0]}
    learner = {"event": "learner", "method": "ml_irl", "iteration": 100, "agent_true_return": [1.0]}
    lines = [json.dumps(r) for r in (evaluated, destination, learner)]
    (cell / "metrics.jsonl").write_text("\n".join(lines))
    assert last_return(cell) == "3_sac step 10000/150000: 5.0"


def test_status_bounds_the_time_the_learner_stage_has_left_by_its_recent_sac_rate(tmp_path) -> None:
    from transfer.experiments.sweeps.status import last_return

    cell = tmp_path / "cell"
    cell.mkdir()
    schedule = {"irl_iterations": 500, "sac_steps": 2500}
    (cell / "config.json").write_text(json.dumps({"schedule": schedule}))
    record = {"event": "learner", "method": "ml_irl", "agent_true_return": [1.0]}
    # Rates that no window of recent iterations averages to the last one's: 100 iterations
    # far too slow, 19 at 125 steps/s (20 s each), one slow one at 25 (100 s).
    rates = [1.0] * 100 + [125.0] * 19 + [25.0]
    lines = [
        json.dumps({**record, "iteration": 200 + i + 1, "env_steps_per_s": rate})
        for i, rate in enumerate(rates)
    ]
    (cell / "metrics.jsonl").write_text("\n".join(lines))
    # the last 20 iterations: (19 x 20 s + 100 s) / 20 = 24 s each; 180 to go: 4,320 s = 1.2 h
    assert (
        last_return(cell)
        == "ml_irl iteration 320/500: agent 1.0, at least 1.2 h left in this stage (its SAC steps alone)"
    )


def test_status_of_a_failed_cell_ends_with_the_last_line_of_its_log(tmp_path) -> None:
    from transfer.experiments.sweeps.status import failure

    cell = tmp_path / "cell"
    assert failure(cell) == ""  # no log yet
    Path(f"{cell}.log").write_text(
        "[10:52] 1_ml_irl_source: already done\nerror: no reward named 'r'\n\n"
    )
    assert failure(cell) == " -- failed: error: no reward named 'r'"


#: Every committed sweep spec, each in the folder of the study it belongs to (sweeps/README.md);
#: sweeps/table1/ holds transfer.table1's specs instead (tests/test_table1.py).
SPECS = sorted(p for p in (ROOT / "sweeps").rglob("*.toml") if p.parent.name != "table1")


def test_the_sweep_specs_are_grouped_by_study_and_each_is_indexed() -> None:
    index = (ROOT / "sweeps" / "README.md").read_text()
    assert SPECS and all(spec.parent.parent == ROOT / "sweeps" for spec in SPECS)
    for spec in SPECS:
        assert f"]({spec.relative_to(ROOT / 'sweeps').as_posix()})" in index, spec.name


@pytest.mark.parametrize("spec", SPECS, ids=lambda p: p.stem)
def test_every_committed_sweep_spec_passes_the_settings_check(spec: Path) -> None:
    import tomllib

    sweep = parse_spec(tomllib.loads(spec.read_text()))  # raises SweepError on a bad setting
    assert sweep.cells()
    assert "--out results/" in spec.read_text(), "the spec's header names the folder it fills"


@pytest.mark.parametrize("spec", SPECS, ids=lambda p: p.stem)
def test_a_committed_spec_still_describes_the_sweep_its_committed_folder_ran(spec: Path) -> None:
    """An edited spec would orphan its folder (``prepare`` refuses "another sweep"), and the
    record's commands that name both would no longer reproduce it."""
    import re
    import tomllib
    from dataclasses import asdict

    text = spec.read_text()
    path = re.escape(spec.relative_to(ROOT).as_posix())
    folders = re.findall(rf"transfer\.sweep run {path} --out (\S+)", text)
    assert folders, "the spec's header gives its own run command"
    recorded = [ROOT / f / "sweep.json" for f in folders if (ROOT / f / "sweep.json").exists()]
    if not recorded:  # a sweep not yet run (or not committed) has none
        pytest.skip(f"{spec.name}: no committed folder yet")
    for path in recorded:  # read as prepare reads it: a field added since takes its default
        ran = json.loads(json.dumps(asdict(Sweep(**json.loads(path.read_text())["sweep"]))))
        assert json.loads(json.dumps(asdict(parse_spec(tomllib.loads(text))))) == ran
