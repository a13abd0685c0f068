"""Trajectories to and from MCAP files (protobuf channels, ZSTD chunks).

Channels: ``/step`` (``transfer.Step``: observation, action, true reward and its terms, learned
reward, flags, next observation), ``/tf`` (``foxglove.FrameTransforms``: every body's pose in the
world frame), ``/robot_geometry`` (``transfer.RobotGeometry``, once). File metadata ``transfer``:
environment, seed, policy, iteration, project version. ``read_demonstrations`` turns a file back
into ``Demonstrations``, so MCAP is also a demonstration format for the learners.
"""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np
from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory
from mcap_protobuf.writer import Writer

from rewards import __version__
from transfer.common.rollouts import Demonstrations
from transfer.errors import TransferError
from transfer.recording import messages

STEP_TOPIC, TF_TOPIC, GEOMETRY_TOPIC = "/step", "/tf", "/robot_geometry"
GEOM_TYPES = {0: "plane", 2: "sphere", 3: "capsule", 4: "ellipsoid", 5: "cylinder", 6: "box"}


class McapFormatError(TransferError):
    """A truncated MCAP file, or one that this platform did not write."""


def _mujoco(env: gym.Env) -> tuple[mujoco.MjModel, mujoco.MjData] | None:
    base = env.unwrapped
    return (base.model, base.data) if hasattr(base, "model") and hasattr(base, "data") else None


def _body_names(model: mujoco.MjModel) -> list[str]:
    return [model.body(i).name or f"body_{i}" for i in range(model.nbody)]


def robot_geometry(model: mujoco.MjModel, name: str) -> Any:
    """Every geom of the model, in its body's frame (MuJoCo quaternions are w, x, y, z)."""
    bodies = _body_names(model)
    message = messages.RobotGeometry(model=name, bodies=bodies)
    for i in range(model.ngeom):
        w, x, y, z = model.geom_quat[i]
        message.geoms.add(
            name=model.geom(i).name or f"geom_{i}",
            body=bodies[model.geom_bodyid[i]],
            type=GEOM_TYPES.get(int(model.geom_type[i]), str(int(model.geom_type[i]))),
            size=model.geom_size[i].tolist(),
            position=model.geom_pos[i].tolist(),
            quaternion_xyzw=[x, y, z, w],
            rgba=model.geom_rgba[i].tolist(),
        )
    return message


class TrajectoryWriter:
    """Record rollouts of one environment to an MCAP file; always closes the file (use ``with``)."""

    def __init__(self, path: Path, env_id: str, **metadata: Any) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file = self.path.open("wb")
        self._writer = Writer(self._file)
        info = {"env_id": env_id, "project_version": __version__, **metadata}
        self._writer.add_metadata("transfer", {k: str(v) for k, v in info.items()})
        self._geometry_written = False
        self._scratch: mujoco.MjData | None = None
        self._time_ns = 0
        self.steps = 0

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
        if sim is not None and not self._geometry_written:
            self._writer.write_message(
                GEOMETRY_TOPIC,
                robot_geometry(sim[0], env.spec.id if env.spec else "model"),
                log_time=self._time_ns,
                publish_time=self._time_ns,
            )
            self._geometry_written = True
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
        for key, value in info.items():
            if key.startswith("reward_"):
                message.reward_terms.add(name=key, value=float(value))
        self._writer.write_message(
            STEP_TOPIC,
            message,
            log_time=self._time_ns,
            publish_time=self._time_ns,
            sequence=self.steps,
        )
        if sim is not None:
            # After mj_step, data.xpos still holds the poses computed before the last substep;
            # recompute them from the current qpos, on a scratch copy so the env is untouched.
            model, env_data = sim
            if self._scratch is None:
                self._scratch = mujoco.MjData(model)
            data = self._scratch
            data.qpos[:] = env_data.qpos
            mujoco.mj_kinematics(model, data)
            transforms = FrameTransforms()
            for body, name in enumerate(_body_names(model)[1:], start=1):
                t = transforms.transforms.add(parent_frame_id="world", child_frame_id=name)
                t.timestamp.FromNanoseconds(self._time_ns)
                t.translation.x, t.translation.y, t.translation.z = data.xpos[body]
                w, x, y, z = data.xquat[body]
                t.rotation.x, t.rotation.y, t.rotation.z, t.rotation.w = x, y, z, w
            self._writer.write_message(
                TF_TOPIC, transforms, log_time=self._time_ns, publish_time=self._time_ns
            )
        self.steps += 1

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


def read_file(path: Path) -> tuple[dict[str, str], list[Any], Any | None, list[Any]]:
    """(metadata, Step messages, RobotGeometry or None, FrameTransforms) of a platform MCAP file."""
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
            for _, channel, _, decoded in reader.iter_decoded_messages():
                if channel.topic == STEP_TOPIC:
                    steps.append(decoded)
                elif channel.topic == TF_TOPIC:
                    transforms.append(decoded)
                elif channel.topic == GEOMETRY_TOPIC:
                    geometry = decoded
    except McapFormatError:
        raise
    except OSError as error:
        raise McapFormatError(f"{path}: cannot read ({error.strerror or error})") from None
    except (McapError, ValueError, KeyError, EOFError) as error:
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
