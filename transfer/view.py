"""Replay a recorded trajectory file in Rerun: the robot in 3D, rewards and actions over time.

``python -m transfer.view FILE.mcap [--save OUT.rrd] [--episode K]`` draws every body from the
model's geoms (``/robot_geometry``), moves them with the recorded poses (``/tf``), and plots true
vs learned reward, the reward terms and the actions on a ``step`` timeline. With a display the
viewer opens; without one (or with ``--save``) an .rrd file is written for ``rerun OUT.rrd``.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from transfer.cli import ArgumentParser, UsageError, run
from transfer.recording.mcap_files import McapFormatError, read_file

APP_ID = "transfer"


def rotate(quaternion_xyzw: np.ndarray, vector: np.ndarray) -> np.ndarray:
    x, y, z, w = quaternion_xyzw
    u = np.array([x, y, z])
    return vector + 2 * np.cross(u, np.cross(u, vector) + w * vector)


def log_geometry(rec: rr.RecordingStream, geometry) -> None:
    """Each geom as a static shape under its body's entity (bodies move with their transforms)."""
    rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    for geom in geometry.geoms:
        size, pos = np.array(geom.size), np.array(geom.position)
        quat, color = np.array(geom.quaternion_xyzw), (np.array(geom.rgba) * 255).astype(np.uint8)
        base = "world" if geom.body == geometry.bodies[0] else f"world/{geom.body}"
        path = f"{base}/{geom.name}"
        if geom.type == "capsule":  # Rerun's capsule starts at its origin and runs along +z
            start = pos - rotate(quat, np.array([0.0, 0.0, size[1]]))
            rec.log(
                path,
                rr.Capsules3D(
                    lengths=[2 * size[1]],
                    radii=[size[0]],
                    translations=[start],
                    quaternions=[rr.Quaternion(xyzw=quat)],
                    colors=[color],
                ),
                static=True,
            )
        elif geom.type == "sphere":
            rec.log(
                path,
                rr.Ellipsoids3D(
                    centers=[pos], half_sizes=[[size[0]] * 3], colors=[color], fill_mode="solid"
                ),
                static=True,
            )
        elif geom.type == "plane":
            half = [min(size[0], 20.0), min(size[1], 20.0), 0.001]
            rec.log(
                path,
                rr.Boxes3D(
                    centers=[pos], half_sizes=[half], colors=[[200, 210, 200]], fill_mode="solid"
                ),
                static=True,
            )
        elif geom.type == "box":
            rec.log(
                path,
                rr.Boxes3D(
                    centers=[pos],
                    half_sizes=[size[:3]],
                    quaternions=[rr.Quaternion(xyzw=quat)],
                    colors=[color],
                    fill_mode="solid",
                ),
                static=True,
            )


def blueprint() -> rrb.Blueprint:
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial3DView(origin="world", name="robot"),
            rrb.Vertical(
                rrb.TimeSeriesView(origin="rewards", name="true vs learned reward"),
                rrb.TimeSeriesView(origin="actions", name="actions"),
            ),
            column_shares=[3, 2],
        ),
        collapse_panels=True,
    )


def log_trajectories(rec: rr.RecordingStream, path: Path, episode: int | None = None) -> int:
    """Log a recorded file; returns the number of steps logged."""
    _, steps, geometry, transforms = read_file(path)
    chosen = [i for i, m in enumerate(steps) if episode is None or m.episode == episode]
    if not chosen:
        raise UsageError(f"{path}: no steps{'' if episode is None else f' in episode {episode}'}")
    if geometry is not None:
        log_geometry(rec, geometry)
    index = rr.TimeColumn("step", sequence=np.arange(len(chosen)))
    picked = [steps[i] for i in chosen]

    def scalars(entity: str, values) -> None:
        rec.send_columns(
            entity,
            indexes=[index],
            columns=rr.Scalars.columns(scalars=np.asarray(values, dtype=np.float64)),
        )

    scalars("rewards/true", [m.true_reward for m in picked])
    if any(m.has_learned_reward for m in picked):
        scalars("rewards/learned", [m.learned_reward for m in picked])
    for term in {t.name for m in picked for t in m.reward_terms}:
        scalars(
            f"rewards/terms/{term}",
            [next((t.value for t in m.reward_terms if t.name == term), np.nan) for m in picked],
        )
    actions = np.array([list(m.action) for m in picked])
    for k in range(actions.shape[1]):
        scalars(f"actions/{k}", actions[:, k])
    scalars("episode", [m.episode for m in picked])
    if transforms and len(transforms) == len(steps):
        frames = [transforms[i] for i in chosen]
        for b, body in enumerate(t.child_frame_id for t in frames[0].transforms):
            translation = np.array(
                [
                    [
                        f.transforms[b].translation.x,
                        f.transforms[b].translation.y,
                        f.transforms[b].translation.z,
                    ]
                    for f in frames
                ]
            )
            rotation = np.array(
                [
                    [
                        f.transforms[b].rotation.x,
                        f.transforms[b].rotation.y,
                        f.transforms[b].rotation.z,
                        f.transforms[b].rotation.w,
                    ]
                    for f in frames
                ]
            )
            rec.send_columns(
                f"world/{body}",
                indexes=[index],
                columns=rr.Transform3D.columns(translation=translation, quaternion=rotation),
            )
    return len(chosen)


def has_display() -> bool:
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def main(args) -> int:
    save = args.save
    if save is None and not has_display():
        save = args.file.with_suffix(".rrd")
    rec = rr.RecordingStream(APP_ID, recording_id=str(args.file.resolve()))
    rec.set_log_time_enabled(False)  # deterministic files
    if save is not None:
        rec.save(save, default_blueprint=blueprint())
    else:
        rec.spawn(default_blueprint=blueprint())
    try:
        count = log_trajectories(rec, args.file, args.episode)
    except McapFormatError as error:
        raise UsageError(str(error)) from None
    rec.flush()
    if save is not None:
        reason = "" if args.save else " (no display found)"
        print(f"wrote {save}{reason}: {count} steps; open it with `rerun {save}`")
    return 0


def build_parser() -> ArgumentParser:
    parser = ArgumentParser(prog="python -m transfer.view", description=__doc__.split("\n")[0])
    parser.add_argument("file", type=Path, help="an MCAP file written by the platform")
    parser.add_argument(
        "--save", type=Path, default=None, help="write this .rrd instead of opening the viewer"
    )
    parser.add_argument("--episode", type=int, default=None, help="show only this episode")
    return parser


if __name__ == "__main__":
    sys.exit(run(main, build_parser()))
