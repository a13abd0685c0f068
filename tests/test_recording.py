"""MCAP recordings read back with the mcap reader, .rrd files read back with Rerun's reader."""

from __future__ import annotations

import os
import subprocess
import sys
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
import rerun as rr
import torch
from commands import in_process
from figures import colormap_shares
from mcap.reader import make_reader
from mcap.writer import Writer as RawWriter
from mcap_protobuf.decoder import DecoderFactory
from mcap_ros2.decoder import DecoderFactory as Ros2DecoderFactory

import envs
from envs.ant import OBSERVATION_NAMES
from rewards.nets import RewardNet, RewardSpec
from rewards.registry import Registry
from transfer.common.rollouts import collect
from transfer.experiments.config import DEFAULT_DEMOS
from transfer.experiments.folders import load_demos
from transfer.recording.mcap_files import (
    McapFormatError,
    TrajectoryWriter,
    read_demonstrations,
    read_file,
)
from transfer.rl.policy import Policy

ROOT = Path(__file__).resolve().parents[1]
EPISODES, STEPS = 2, 500


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    path = tmp_path_factory.mktemp("mcap") / "random.mcap"
    rng = np.random.default_rng(0)
    with TrajectoryWriter(
        path, "transfer/CustomAnt-v0", seed=7, policy="uniform random", iteration=3
    ) as writer:
        demos = collect(
            lambda obs: rng.uniform(-1, 1, 8), "custom_ant", EPISODES, seed=7, recorder=writer
        )
    return path, demos


def chunks(path: Path) -> dict[str, list]:
    by_entity: dict[str, list] = {}
    for chunk in rr.chunk.RrdReader(path).stream():
        by_entity.setdefault(chunk.entity_path, []).append(chunk.to_record_batch())
    return by_entity


def column(batches: list, name: str) -> list:
    return [
        value
        for batch in batches
        if name in batch.schema.names
        for value in batch.column(name).to_pylist()
    ]


TERMS = ("contact", "ctrl", "flipped", "forward")


def test_mcap_channels_schemas_counts_and_values(recording) -> None:
    path, demos = recording
    with path.open("rb") as file:
        reader = make_reader(file, decoder_factories=[DecoderFactory(), Ros2DecoderFactory()])
        summary = reader.get_summary()
        schemas = {c.topic: summary.schemas[c.schema_id].name for c in summary.channels.values()}
        assert schemas == {
            "/step": "transfer.Step",
            "/tf": "foxglove.FrameTransforms",
            "/robot_description": "std_msgs/msg/String",
            "/joint_states": "sensor_msgs/msg/JointState",
            "/reward/true": "std_msgs/msg/Float64MultiArray",
        } | {f"/reward/terms/{t}": "std_msgs/msg/Float64MultiArray" for t in TERMS}
        counts = Counter(
            summary.channels[k].topic
            for k, n in summary.statistics.channel_message_counts.items()
            for _ in range(n)
        )
        assert counts == {t: EPISODES * STEPS for t in schemas} | {"/robot_description": 1}
        assert {chunk.compression for chunk in summary.chunk_indexes} == {"zstd"}
        metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}["transfer"]
        assert metadata["env_id"] == "transfer/CustomAnt-v0" and metadata["seed"] == "7"
        assert (
            metadata["policy"] == "uniform random"
            and metadata["iteration"] == "3"
            and "project_version" in metadata
        )
        steps = [m for _, c, _, m in reader.iter_decoded_messages(topics=["/step"])]
        tf = [m for _, c, _, m in reader.iter_decoded_messages(topics=["/tf"])]
        # the ROS 2 channels, read by Foxglove's own CDR decoder
        joints = [m for _, _, _, m in reader.iter_decoded_messages(topics=["/joint_states"])]
        true = [m for _, _, _, m in reader.iter_decoded_messages(topics=["/reward/true"])]
        channels = {
            t: [
                m.data[0]
                for _, _, _, m in reader.iter_decoded_messages(topics=[f"/reward/terms/{t}"])
            ]
            for t in TERMS
        }
        (urdf_text,) = [
            m for _, _, _, m in reader.iter_decoded_messages(topics=["/robot_description"])
        ]
    assert list(joints[0].name) == [f"{j}_{k}" for k in range(1, 5) for j in ("hip", "ankle")]
    # each joint's effort is the action of the motor that drives it (motors come in another order)
    model = envs.make("custom_ant").unwrapped.model
    by_motor = dict(
        zip([model.actuator(i).name for i in range(model.nu)], demos.actions[0, 0], strict=True)
    )
    np.testing.assert_allclose(joints[0].effort, [by_motor[n] for n in joints[0].name], rtol=1e-6)
    # joint angles after each step: qpos[7:] is next_obs[5:13]
    np.testing.assert_allclose(joints[0].position, demos.next_observations[0, 0, 5:13], rtol=1e-6)
    np.testing.assert_allclose([m.data[0] for m in true], demos.rewards.ravel(), rtol=1e-6)
    assert 'type="floating"' in urdf_text.data and '<capsule radius="0.08"' in urdf_text.data
    first = steps[0]
    np.testing.assert_allclose(first.observation, demos.observations[0, 0], rtol=1e-6)
    np.testing.assert_allclose(first.action, demos.actions[0, 0], rtol=1e-6)
    assert first.true_reward == pytest.approx(demos.rewards[0, 0], rel=1e-6)
    # every step's reward terms: on /step and on their own channels alike, summing to the true
    # reward, and each the one the env computes when its actions are replayed
    assert {t.name for t in first.reward_terms} == {f"reward_{t}" for t in TERMS}
    for t in TERMS:
        on_step = [next(x.value for x in m.reward_terms if x.name == f"reward_{t}") for m in steps]
        np.testing.assert_array_equal(channels[t], on_step)
    np.testing.assert_allclose(
        sum(np.array(channels[t]) for t in TERMS), demos.rewards.ravel(), atol=1e-9
    )
    env, replayed = envs.make("custom_ant"), {t: [] for t in TERMS}
    rng = np.random.default_rng(0)  # the fixture's actions again, at full precision
    for episode in range(EPISODES):
        env.reset(seed=7 + episode)
        for _ in range(STEPS):
            info = env.step(rng.uniform(-1, 1, 8))[-1]
            for t in TERMS:
                replayed[t].append(info[f"reward_{t}"])
    for t in TERMS:
        np.testing.assert_allclose(channels[t], replayed[t], rtol=1e-6, atol=1e-9, err_msg=t)
    assert np.ptp(channels["forward"]) > 0 and np.ptp(channels["ctrl"]) > 0  # real values
    assert steps[-1].truncated and not any(m.terminated for m in steps)
    assert [t.child_frame_id for t in tf[0].transforms][:2] == ["torso", "front_left_leg"]
    torso_z = [frame.transforms[0].translation.z for frame in tf[:STEPS]]
    # poses are taken after each step: the torso height is next_obs[0] (qpos[2])
    np.testing.assert_allclose(torso_z, demos.next_observations[0, :, 0], rtol=1e-6)


def test_mcap_round_trip_gives_the_same_demonstrations(recording) -> None:
    path, demos = recording
    loaded = read_demonstrations(path)
    for name in ("observations", "actions", "rewards", "next_observations"):
        np.testing.assert_array_equal(getattr(loaded, name), getattr(demos, name))
    assert loaded.env_id == "transfer/CustomAnt-v0"
    assert load_demos(str(path)).episodes == EPISODES  # a demonstration format for the learners


def test_truncated_and_foreign_files_are_clear_errors(recording, tmp_path) -> None:
    path, _ = recording
    truncated = tmp_path / "truncated.mcap"
    truncated.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    with pytest.raises(McapFormatError, match=r"truncated|not a readable"):
        read_demonstrations(truncated)
    foreign = tmp_path / "foreign.mcap"
    with foreign.open("wb") as file:
        writer = RawWriter(file)
        writer.start()
        schema = writer.register_schema("other.Thing", "jsonschema", b"{}")
        channel = writer.register_channel("/thing", "json", schema)
        writer.add_message(channel, 0, b"{}", 0)
        writer.finish()
    with pytest.raises(McapFormatError, match="not a transfer trajectory file"):
        read_demonstrations(foreign)
    result = subprocess.run(
        [sys.executable, "-m", "transfer.view", str(truncated), "--save", str(tmp_path / "x.rrd")],
        capture_output=True,
        text=True,
        cwd=ROOT,
    )
    assert (
        result.returncode == 2
        and result.stderr.count("\n") == 1
        and "Traceback" not in result.stderr
    )
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"hello")  # shorter than an MCAP header
    with pytest.raises(McapFormatError, match="not a readable MCAP file"):
        read_demonstrations(junk)


def test_writer_closes_the_file_when_the_rollout_fails(tmp_path) -> None:
    path = tmp_path / "interrupted.mcap"
    calls = 0

    def failing_policy(obs):
        nonlocal calls
        calls += 1
        if calls > 30:
            raise KeyboardInterrupt
        return np.zeros(8)

    with (
        pytest.raises(KeyboardInterrupt),
        TrajectoryWriter(path, "transfer/CustomAnt-v0") as writer,
    ):
        collect(failing_policy, "custom_ant", 1, seed=0, recorder=writer)
    with path.open("rb") as file:
        summary = make_reader(file).get_summary()
    counts = {
        summary.channels[k].topic: n for k, n in summary.statistics.channel_message_counts.items()
    }
    assert counts["/step"] == counts["/tf"] == 30 and counts["/robot_description"] == 1


def blueprint_views(path: Path) -> dict[str, dict]:
    """The saved blueprint's views: display name -> class, origin, tracked entity."""
    reader = rr.chunk.RrdReader(path)
    entities: dict[str, dict] = {}
    for chunk in reader.stream(store=reader.blueprints()[0]):
        batch = chunk.to_record_batch()
        view = chunk.entity_path.split("/")[2] if chunk.entity_path.startswith("/view/") else None
        if view:
            for name in batch.schema.names:
                if ":" in name:
                    entities.setdefault(view, {})[name.split(":")[1]] = np.ravel(
                        batch.column(name).to_pylist()
                    )[0]
    return {v["display_name"]: v for v in entities.values() if "display_name" in v}


def test_view_opens_on_a_tracked_robot_and_plots_each_reward_on_its_own_axis(
    recording, tmp_path
) -> None:
    path, demos = recording
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    copy = tmp_path / "episode.mcap"
    copy.write_bytes(path.read_bytes())
    result = subprocess.run(
        [sys.executable, "-m", "transfer.view", str(copy), "--compare", str(copy)],
        capture_output=True,
        text=True,
        env=env,
        cwd=ROOT,
    )
    assert result.returncode == 0, result.stderr
    assert "no display found" in result.stdout and (tmp_path / "episode.rrd").exists()
    (tmp_path / "blocked.mcap").write_bytes(path.read_bytes())
    (tmp_path / "blocked.rrd").mkdir()  # where the recording would go without a display
    refused = subprocess.run(
        [sys.executable, "-m", "transfer.view", str(tmp_path / "blocked.mcap")],
        capture_output=True,
        text=True,
        env=env,
        cwd=ROOT,
    )
    assert refused.returncode == 2 and "blocked.rrd: a folder, not a file" in refused.stderr
    assert refused.stderr.count("\n") == 1 and "Traceback" not in refused.stderr
    entities = chunks(tmp_path / "episode.rrd")
    for prefix in ("", "compare/"):
        np.testing.assert_allclose(
            np.ravel(column(entities[f"/rewards/{prefix}true"], "Scalars:scalars")),
            demos.rewards.ravel(),
            rtol=1e-6,
        )
        torso = np.array(
            column(entities[f"/{prefix}world/torso"], "Transform3D:translation")
        ).reshape(-1, 3)
        assert len(torso) == EPISODES * STEPS
        # the floor covers the walk, and not the model's 40 x 40 m plane
        half = np.ravel(column(entities[f"/{prefix}world/floor"], "Boxes3D:half_sizes"))
        centre = np.ravel(column(entities[f"/{prefix}world/floor"], "Boxes3D:centers"))
        assert (np.abs(torso[:, :2] - centre[:2]) <= np.array(half[:2])).all() and max(
            half[:2]
        ) < 20
    assert "Capsules3D:lengths" in entities["/world/shin_1/shin_1_geom"][0].schema.names
    assert "Ellipsoids3D:half_sizes" in entities["/world/torso/torso_geom"][0].schema.names
    # actions grouped per leg by the motors' names (hip_K, ankle_K)
    assert {f"/actions/leg_{k}/{j}" for k in range(1, 5) for j in ("hip", "ankle")} <= set(entities)
    views = blueprint_views(tmp_path / "episode.rrd")
    assert views["robot"]["tracking_entity"] == "world/torso"
    assert views["robot (compare)"]["tracking_entity"] == "compare/world/torso"
    assert views["true reward"]["class_identifier"] == "TimeSeries"
    assert (
        views["true reward's terms"]["space_origin"] == "rewards/terms"
    )  # not on the reward's axis
    actions = {name: v for name, v in views.items() if name.startswith("actions, leg ")}
    assert sorted(name[: len("actions, leg K")] for name in actions) == [
        f"actions, leg {k}" for k in range(1, 5)
    ]
    # small panels name their colours instead of a legend over the data
    assert all("hip blue, ankle orange" in n and not v["visible"] for n, v in actions.items())


def test_rerun_mcap_convert_draws_the_robot_and_plots_on_the_recordings_clock(
    recording, tmp_path
) -> None:
    path, demos = recording
    rerun = Path(sys.executable).with_name("rerun")
    result = subprocess.run(
        [str(rerun), "mcap", "convert", str(path), "-o", str(tmp_path / "converted.rrd")],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert result.returncode == 0, result.stderr
    entities = chunks(tmp_path / "converted.rrd")
    children = column(entities["/tf"], "Transform3D:child_frame")
    assert len(children) == EPISODES * STEPS * 13 and "torso" in {
        c if isinstance(c, str) else c[0] for c in children
    }
    # the URDF's links become shapes in the frames that /tf moves
    shin = [e for e in entities if e.endswith("/shin_1/shin_1_geom")]
    assert shin and any("Capsules3D:radii" in b.schema.names for b in entities[shin[0]])
    assert "shin_1" in np.ravel(column(entities[shin[0]], "CoordinateFrame:frame")).tolist()
    # rewards and joints are plots, the joints named
    np.testing.assert_allclose(
        np.ravel(column(entities["/reward/true"], "Scalars:scalars")),
        demos.rewards.ravel(),
        rtol=1e-6,
    )
    names = np.ravel(column(entities["/joint_states/effort"], "SeriesLines:names")).tolist()
    assert names[:2] == ["hip_1", "ankle_1"]
    # the time axis starts at the recording, not at 1970
    times = np.concatenate(
        [
            b.column("message_log_time").cast("int64").to_numpy()
            for b in entities["/reward/true"]
            if "message_log_time" in b.schema.names
        ]
    )
    with path.open("rb") as stream:
        recorded = [
            message.log_time
            for _, channel, message in make_reader(stream).iter_messages()
            if channel.topic == "/reward/true"
        ]
    assert len(recorded) == EPISODES * STEPS and times.tolist() == recorded
    assert recorded[0] > 10**18 and np.all(np.diff(times) == 50_000_000)  # ns since 1970: past 2001


def test_heatmap_command_logs_each_rewards_standardized_values_on_labelled_grids(
    tmp_path, monkeypatch
) -> None:
    from envs.ant import state_reward
    from transfer.recording.heatmaps import Slices, net_reward, standardize

    monkeypatch.setenv("TRANSFER_REWARDS_DIR", str(tmp_path / "registry"))
    spec = RewardSpec(inputs="state", obs_dim=111, act_dim=8, hidden=(16, 16))
    Registry().save(
        "ant_reward",
        RewardNet(spec, seed=1),
        algorithm="ml_irl",
        config={},
        source_env={"id": "transfer/CustomAnt-v0", "observation_shape": [111], "action_shape": [8]},
    )
    rrd, png = tmp_path / "heatmaps.rrd", tmp_path / "heatmaps.png"
    result = subprocess.run(
        [
            sys.executable,
            "-m",
            "transfer.heatmap",
            "--reward",
            "ant_reward@1",
            "--grid",
            "20",
            "--save",
            str(rrd),
            "--png",
            str(png),
        ],
        capture_output=True,
        text=True,
        cwd=ROOT,
        env={**os.environ},
    )
    assert result.returncode == 0, result.stderr
    for args, message in (  # refused in one line before anything is computed or written
        (("--grid", "1"), "--grid: 1: at least 2"),
        (("--features", "0,999"), "the ants have 111 entries"),
        (("--png", str(tmp_path / "h.jpg")), "a .png file"),
        (("--save", str(tmp_path)), "a folder, not a file"),
    ):
        code, stderr = in_process(
            "transfer.heatmap", "--reward", "ant_reward@1", *args, progress_flag=False
        )
        assert code == 2 and message in stderr, (args, stderr)
        assert stderr.count("\n") == 1 and "Traceback" not in stderr
    (tmp_path / "heatmap-ant_reward-1.rrd").mkdir()  # where the heatmaps go by default
    refused = subprocess.run(
        [sys.executable, "-m", "transfer.heatmap", "--reward", "ant_reward@1"],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
    )
    assert refused.returncode == 2 and "heatmap-ant_reward-1.rrd: a folder" in refused.stderr
    assert refused.stderr.count("\n") == 1 and "Traceback" not in refused.stderr
    entities = chunks(rrd)
    demos = load_demos(str(DEFAULT_DEMOS))
    rewards = {"learned": net_reward(Registry().load("ant_reward@1").net), "true": state_reward}
    for pair in ("torso_vx__torso_vy", "torso_z__torso_vx"):
        x, y = (OBSERVATION_NAMES.index(n) for n in pair.split("__"))
        (grid,) = Slices.around(demos.observations, [pair.split("__")], size=20).states
        for kind in ("learned", "true"):
            root = f"/heatmaps/{pair}/{kind}"
            # each pixel is that reward at that grid state, standardized, y growing upward
            (buffer,) = column(entities[root], "DepthImage:buffer")[0]
            image = np.frombuffer(bytes(buffer), np.float32).reshape(20, 20)
            want = standardize(rewards[kind](grid))[::-1]
            np.testing.assert_allclose(image, want, atol=1e-5)
            assert image.std() > 0.5  # a real picture, not a constant
            # feature values on both axes: x ticks left to right, then y ticks top to bottom
            ticks = [
                float(v)
                for v in np.ravel(column(entities[f"{root}/axes/ticks"], "Points2D:labels"))
            ]
            x_ticks, y_ticks = ticks[:5], ticks[5:]
            assert x_ticks == sorted(x_ticks) and y_ticks == sorted(y_ticks, reverse=True)
            assert (
                x_ticks[0]
                < demos.observations[..., x].min()
                < demos.observations[..., x].max()
                < x_ticks[-1]
            )
            assert y_ticks[-1] < demos.observations[..., y].min()
            names = np.ravel(column(entities[f"{root}/axes/names"], "Points2D:labels")).tolist()
            assert names == [f"{pair.split('__')[0]} →", f"↑ {pair.split('__')[1]}"]
            # the colour scale: the fixed range, labelled at its ends
            bar = np.ravel(
                column(entities[f"{root}/colour_bar/labels"], "Points2D:labels")
            ).tolist()
            assert bar[0] == "+3" and bar[-1] == "-3"
            assert np.ravel(
                column(entities[f"{root}/colour_bar"], "DepthImage:depth_range")
            ).tolist() == [-3.0, 3.0]
    # one recording of static grids: no timeline at all
    assert not any(
        name in ("log_time", "log_tick")
        for batches in entities.values()
        for b in batches
        for name in b.schema.names
    )
    filled, top = colormap_shares(png)  # every panel drawn, none constant
    assert filled > 0.4 and top < 0.1, (filled, top)
    assert DEFAULT_DEMOS.exists()


def test_heatmap_grids_stay_where_the_robot_can_be() -> None:
    from transfer.recording.heatmaps import GRID_SIZE, Slices

    demos = load_demos(str(DEFAULT_DEMOS), 1)
    slices = Slices.around(demos.observations, [("torso_z", "torso_vx")])
    x_min, _, y_min, _ = slices.extents[0]
    assert x_min >= 0.25  # the torso sphere's centre never goes below its radius
    assert y_min < demos.observations[..., 13].min()  # velocities are padded freely
    assert slices.states[0].shape == (GRID_SIZE, GRID_SIZE, 111)


def test_record_command_plays_a_saved_policy_with_its_learned_reward(tmp_path, monkeypatch) -> None:
    monkeypatch.setenv("TRANSFER_REWARDS_DIR", str(tmp_path / "registry"))
    net = RewardNet(RewardSpec(inputs="state", obs_dim=111, act_dim=8, hidden=(16, 16)), seed=3)
    Registry().save(
        "ant_reward",
        net,
        algorithm="ml_irl",
        config={},
        source_env={"id": "transfer/CustomAnt-v0", "observation_shape": [111], "action_shape": [8]},
    )
    Registry().save(
        "pend",
        RewardNet(RewardSpec(inputs="state", obs_dim=3, act_dim=1, hidden=(4,)), seed=0),
        algorithm="ml_irl",
        config={},
        source_env={"id": "Pendulum-v1", "observation_shape": [3], "action_shape": [1]},
    )
    expert = ROOT / "assets" / "experts" / "custom_ant" / "policy"
    out = tmp_path / "expert.mcap"

    def record(*args: str) -> subprocess.CompletedProcess:
        return subprocess.run(
            [sys.executable, "-m", "transfer.record", *args],
            capture_output=True,
            text=True,
            cwd=ROOT,
            env={**os.environ},
        )

    result = record(
        str(expert), "--env", "disabled_ant", "--out", str(out), "--reward", "ant_reward"
    )
    assert result.returncode == 0, result.stderr
    demos = read_demonstrations(out)
    assert demos.env_id == "transfer/DisabledAnt-v0" and demos.episodes == 1
    # the saved policy's mean actions, played in the Disabled-Ant from reset seed 0
    policy = Policy.load(expert)
    actions = np.stack([policy(obs) for obs in demos.observations[0]])
    np.testing.assert_allclose(demos.actions[0], actions, rtol=1e-5, atol=1e-6)
    replayed = collect(policy, "disabled_ant", 1, seed=0)
    np.testing.assert_allclose(demos.rewards, replayed.rewards, rtol=1e-5, atol=1e-6)
    assert not np.allclose(demos.rewards, collect(policy, "custom_ant", 1, seed=0).rewards)
    _, steps, geometry, _ = read_file(out)
    with torch.no_grad():
        expected = net(torch.as_tensor(demos.observations[0], dtype=torch.float32)).numpy()
    np.testing.assert_allclose([m.learned_reward for m in steps], expected, rtol=1e-5, atol=1e-6)
    assert geometry is not None and "shin_1" in geometry.bodies
    for args, message in (
        ((str(tmp_path / "none"), "--env", "custom_ant", "--out", str(out)), "no such file"),
        ((str(expert), "--env", "custom_ant", "--out", str(out), "--reward", "nope"), "nope"),
        ((str(expert), "--env", "custom_ant", "--out", str(tmp_path / "x.txt")), ".mcap"),
        ((str(expert), "--env", "custom_ant", "--out", str(tmp_path)), "a folder, not a file"),
        ((str(expert), "--env", "Pendulum-v1", "--out", str(tmp_path / "p.mcap")), "has 3 and 1"),
        (
            (
                str(expert),
                "--env",
                "custom_ant",
                "--out",
                str(tmp_path / "p.mcap"),
                "--reward",
                "pend",
            ),
            "reads observations of shape (3,)",
        ),
    ):
        code, stderr = in_process("transfer.record", *args, progress_flag=False)
        assert code == 2 and message in stderr, (args, stderr)
        assert stderr.count("\n") == 1 and "Traceback" not in stderr
    assert not (tmp_path / "p.mcap").exists()  # refused before a file is started
