"""Trajectories to and from MCAP files (protobuf channels, ZSTD chunks).

Channels: ``/step`` (``transfer.Step``: observation, action, true reward and its terms, learned
reward, flags, next observation: the complete record), and what other tools draw by themselves:
``/tf`` (``foxglove.FrameTransforms``: every body's pose in the world frame), ``/robot_description``
(a URDF in a ROS 2 ``std_msgs/msg/String``, once: the links' geometry), ``/joint_states``
(``sensor_msgs/msg/JointState``: named joint positions and velocities, the actions as efforts),
``/reward/true``, ``/reward/learned`` and ``/reward/terms/NAME`` (``std_msgs/msg/Float64MultiArray``,
one value each). Log times are wall-clock nanoseconds from the file's start plus simulated time,
so a viewer's time axis starts at the recording, not at 1970. File metadata ``transfer``:
environment, seed, policy, iteration, project version. ``read_demonstrations`` turns a file back
into ``Demonstrations``, so MCAP is also a demonstration format for the learners.
"""

from __future__ import annotations

import struct
import time
from collections import defaultdict
from collections.abc import Callable
from pathlib import Path
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np
from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
from google.protobuf.message import Message
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.well_known import MessageEncoding, SchemaEncoding
from mcap.writer import CompressionType, Writer
from mcap_protobuf.decoder import DecoderFactory
from mcap_protobuf.schema import build_file_descriptor_set

from rewards import __version__
from transfer.common.rollouts import Demonstrations
from transfer.errors import TransferError
from transfer.recording import messages, ros2, urdf

STEP_TOPIC, TF_TOPIC, ROBOT_TOPIC = "/step", "/tf", "/robot_description"
JOINTS_TOPIC, REWARD_TOPIC = "/joint_states", "/reward"


class McapFormatError(TransferError):
    """A truncated MCAP file, or one that this platform did not write."""


def _mujoco(env: gym.Env) -> tuple[mujoco.MjModel, mujoco.MjData] | None:
    base = env.unwrapped
    return (base.model, base.data) if hasattr(base, "model") and hasattr(base, "data") else None


class TrajectoryWriter:
    """Record rollouts of one environment to an MCAP file; always closes the file (use ``with``).

    The first message is stamped with the wall-clock time the file was opened; later ones follow
    at the environment's simulated time step."""

    def __init__(self, path: Path, env_id: str, **metadata: Any) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file = self.path.open("wb")
        self._writer = Writer(self._file, compression=CompressionType.ZSTD)
        self._writer.start(profile="", library=f"transfer {__version__}")
        info = {"env_id": env_id, "project_version": __version__, **metadata}
        self._writer.add_metadata("transfer", {k: str(v) for k, v in info.items()})
        self._channels: dict[str, int] = {}
        self._schemas: dict[str, int] = {}
        self._robot_written = False
        self._scratch: mujoco.MjData | None = None
        self._time_ns = time.time_ns()
        self._joints: tuple[list[int], list[str], dict[int, int]] | None = None
        self.steps = 0

    def _channel(self, topic: str, schema: str, encoding: str, data: Callable[[], bytes]) -> int:
        """The topic's channel, registered (with its schema, ``data()``) on first use."""
        if topic not in self._channels:
            if schema not in self._schemas:
                self._schemas[schema] = self._writer.register_schema(schema, encoding, data())
            message_encoding = (
                MessageEncoding.Protobuf
                if encoding == SchemaEncoding.Protobuf
                else MessageEncoding.CDR
            )
            self._channels[topic] = self._writer.register_channel(
                topic, message_encoding, self._schemas[schema]
            )
        return self._channels[topic]

    def _protobuf(self, topic: str, message: Message, sequence: int = 0) -> None:
        channel = self._channel(
            topic,
            message.DESCRIPTOR.full_name,
            SchemaEncoding.Protobuf,
            lambda: build_file_descriptor_set(type(message)).SerializeToString(),
        )
        self._writer.add_message(
            channel, self._time_ns, message.SerializeToString(), self._time_ns, sequence
        )

    def _ros2(self, topic: str, schema: tuple[str, str], data: bytes) -> None:
        channel = self._channel(topic, schema[0], SchemaEncoding.ROS2, schema[1].encode)
        self._writer.add_message(channel, self._time_ns, data, self._time_ns)

    def write_step(
        self,
        env: gym.Env,
        episode: int,
        step: int,
        obs: np.ndarray,
        action: np.ndarray,
        reward: float,
        info: dict[str, Any],
        next_obs: np.ndarray,
        terminated: bool,
        truncated: bool,
        learned_reward: float | None = None,
    ) -> None:
        """Log one transition; call it right after ``env.step`` so that body poses are current."""
        sim = _mujoco(env)
        if sim is not None and not self._robot_written:
            name = env.spec.id if env.spec else "model"
            self._ros2(
                ROBOT_TOPIC,
                (ros2.STRING_TYPE, ros2.STRING_SCHEMA),
                ros2.encode_string(urdf.from_model(sim[0], name)),
            )
            self._robot_written = True
        dt = getattr(env.unwrapped, "dt", 0.05)
        self._time_ns += round(dt * 1e9)
        message = messages.Step(
            episode=episode,
            step=step,
            observation=np.ravel(obs).tolist(),
            action=np.ravel(action).tolist(),
            true_reward=float(reward),
            learned_reward=float(learned_reward or 0.0),
            has_learned_reward=learned_reward is not None,
            terminated=bool(terminated),
            truncated=bool(truncated),
            sim_time=(step + 1) * dt,
            next_observation=np.ravel(next_obs).tolist(),
        )
        terms = {k: float(v) for k, v in info.items() if k.startswith("reward_")}
        for key, value in terms.items():
            message.reward_terms.add(name=key, value=value)
        self._protobuf(STEP_TOPIC, message, sequence=self.steps)
        scalar = (ros2.FLOAT_ARRAY_TYPE, ros2.FLOAT_ARRAY_SCHEMA)
        self._ros2(f"{REWARD_TOPIC}/true", scalar, ros2.encode_float_array([float(reward)]))
        if learned_reward is not None:
            self._ros2(
                f"{REWARD_TOPIC}/learned", scalar, ros2.encode_float_array([float(learned_reward)])
            )
        for key, value in terms.items():
            self._ros2(
                f"{REWARD_TOPIC}/terms/{key.removeprefix('reward_')}",
                scalar,
                ros2.encode_float_array([value]),
            )
        if sim is not None:
            self._write_pose(*sim, np.ravel(action))
        self.steps += 1

    def _write_pose(
        self, model: mujoco.MjModel, env_data: mujoco.MjData, action: np.ndarray
    ) -> None:
        # After mj_step, data.xpos still holds the poses computed before the last substep;
        # recompute them from the current qpos, on a scratch copy so the env is untouched.
        if self._scratch is None:
            self._scratch = mujoco.MjData(model)
        data = self._scratch
        data.qpos[:] = env_data.qpos
        mujoco.mj_kinematics(model, data)
        transforms = FrameTransforms()
        for body, name in enumerate(urdf.body_names(model)[1:], start=1):
            t = transforms.transforms.add(parent_frame_id=urdf.WORLD, child_frame_id=name)
            t.timestamp.FromNanoseconds(self._time_ns)
            t.translation.x, t.translation.y, t.translation.z = data.xpos[body]
            w, x, y, z = data.xquat[body]
            t.rotation.x, t.rotation.y, t.rotation.z, t.rotation.w = x, y, z, w
        self._protobuf(TF_TOPIC, transforms)
        if self._joints is None:  # the model's hinge and slide joints and their motors, once
            joints = [
                j
                for j in range(model.njnt)
                if int(model.jnt_type[j])
                in (mujoco.mjtJoint.mjJNT_HINGE.value, mujoco.mjtJoint.mjJNT_SLIDE.value)
            ]
            motors = {
                int(model.actuator_trnid[a, 0]): a
                for a in range(model.nu)
                if int(model.actuator_trntype[a]) == mujoco.mjtTrn.mjTRN_JOINT.value
            }
            self._joints = joints, [model.joint(j).name for j in joints], motors
        joints, names, motors = self._joints
        effort = [
            float(action[motors[j]]) if j in motors and motors[j] < action.size else 0.0
            for j in joints
        ]
        self._ros2(
            JOINTS_TOPIC,
            (ros2.JOINT_STATE_TYPE, ros2.JOINT_STATE_SCHEMA),
            ros2.encode_joint_state(
                self._time_ns,
                names,
                [float(env_data.qpos[model.jnt_qposadr[j]]) for j in joints],
                [float(env_data.qvel[model.jnt_dofadr[j]]) for j in joints],
                effort,
            ),
        )

    def close(self) -> None:
        if not self._file.closed:
            try:
                self._writer.finish()
            finally:
                self._file.close()

    def __enter__(self) -> TrajectoryWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def read_file(
    path: Path,
) -> tuple[dict[str, str], list[Any], urdf.RobotGeometry | None, list[Any]]:
    """(metadata, Step messages, the robot's geometry or None, FrameTransforms) of a platform
    MCAP file (the other channels are for other viewers)."""
    path = Path(path)
    try:
        with path.open("rb") as file:
            reader = make_reader(file, decoder_factories=[DecoderFactory()])
            summary = reader.get_summary()
            if summary is None:
                raise McapFormatError(
                    f"{path}: truncated MCAP file (no summary; was the writer closed?)"
                )
            schemas = {
                channel.topic: summary.schemas[channel.schema_id].name
                for channel in summary.channels.values()
            }
            if schemas.get(STEP_TOPIC) != "transfer.Step":
                raise McapFormatError(
                    f"{path}: not a transfer trajectory file (no {STEP_TOPIC} channel of transfer.Step)"
                )
            metadata = next(
                (dict(m.metadata) for m in reader.iter_metadata() if m.name == "transfer"), {}
            )
            steps, transforms, geometry = [], [], None
            for _, channel, _, decoded in reader.iter_decoded_messages(
                topics=[STEP_TOPIC, TF_TOPIC]
            ):
                (steps if channel.topic == STEP_TOPIC else transforms).append(decoded)
            for _, _, message in reader.iter_messages(topics=[ROBOT_TOPIC]):
                geometry = urdf.parse(ros2.decode_string(message.data))
    except McapFormatError:
        raise
    except OSError as error:
        raise McapFormatError(f"{path}: cannot read ({error.strerror or error})") from None
    except (McapError, ValueError, KeyError, EOFError, struct.error) as error:
        raise McapFormatError(
            f"{path}: not a readable MCAP file ({type(error).__name__}: {error})"
        ) from None
    return metadata, steps, geometry, transforms


def read_demonstrations(path: Path) -> Demonstrations:
    """Whole episodes recorded by ``TrajectoryWriter``, as arrays (the demonstration format)."""
    metadata, steps, _, _ = read_file(path)
    episodes: dict[int, list[Any]] = defaultdict(list)
    for message in steps:
        episodes[message.episode].append(message)
    lengths = {len(v) for v in episodes.values()}
    if len(lengths) != 1:
        raise McapFormatError(
            f"{path}: episodes of different lengths {sorted(lengths)}: not usable as demonstrations"
        )
    ordered = [sorted(episodes[k], key=lambda m: m.step) for k in sorted(episodes)]

    def stack(field: str) -> np.ndarray:
        return np.array(
            [[list(getattr(m, field)) for m in episode] for episode in ordered], dtype=np.float32
        )

    rewards = np.array([[m.true_reward for m in episode] for episode in ordered], dtype=np.float32)
    meta = {k: v for k, v in metadata.items() if k != "env_id"} | {"source": str(path)}
    return Demonstrations(
        stack("observation"),
        stack("action"),
        rewards,
        stack("next_observation"),
        env_id=metadata.get("env_id", "unknown"),
        meta=meta,
    )
