"""Replay recorded trajectories in Rerun: the robot in 3D, rewards and actions over time.

``python -m transfer.view FILE.mcap [--compare FILE2.mcap] [--save OUT.rrd] [--episode K]``
draws every body from the recorded robot description (``/robot_description``, the crippled legs
in their own colour), moves them with the recorded poses (``/tf``) and opens on a view that a person can use
at once: the camera tracks the torso, the floor is sized to the walk, the true and the learned
reward each on its own axis (a learned reward has its own scale), the reward terms in their own
panel, the actions one panel per leg (hip and ankle), each series with its own colour and the
legends in a corner. ``--compare`` puts a second recording beside the first on the same ``step``
timeline (e.g. the Custom-Ant expert and a transferred policy in Disabled-Ant): a robot view
each, both true rewards in one plot. With a display the viewer opens; without one (or with
``--save``) an .rrd file is written for ``rerun OUT.rrd``.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

import envs
from transfer.cli import ArgumentParser, UsageError, check_output_file, non_negative, run
from transfer.recording.mcap_files import McapFormatError, read_file

APP_ID = "transfer"
#: Series colours (Okabe-Ito: distinct for colour-blind readers, and on a dark background).
PALETTE = [
    (0, 114, 178),
    (230, 159, 0),
    (0, 158, 115),
    (204, 121, 167),
    (86, 180, 233),
    (213, 94, 0),
    (240, 228, 66),
    (150, 150, 150),
]
FLOOR_MARGIN = 2.0  # metres of floor around the walk


def rotate(quaternion_xyzw: np.ndarray, vector: np.ndarray) -> np.ndarray:
    x, y, z, w = quaternion_xyzw
    u = np.array([x, y, z])
    return vector + 2 * np.cross(u, np.cross(u, vector) + w * vector)


def log_geometry(
    rec: rr.RecordingStream, geometry, root: str, floor: tuple[np.ndarray, np.ndarray]
) -> None:
    """Each geom as a static shape under its body's entity (bodies move with their transforms);
    the floor, at height 0, as a box of ``floor`` = (centre, half extents): the ground under the walk."""
    rec.log(root, rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    centre, half = floor
    rec.log(
        f"{root}/floor",
        rr.Boxes3D(
            centers=[[*centre, -0.001]],
            half_sizes=[[*half, 0.001]],
            colors=[[200, 210, 200]],
            fill_mode="solid",
        ),
        static=True,
    )
    for geom in geometry.geoms:
        size, pos = np.array(geom.size), np.array(geom.position)
        quat, color = np.array(geom.quaternion_xyzw), (np.array(geom.rgba) * 255).astype(np.uint8)
        path = f"{root}/{geom.body}/{geom.name}"
        if geom.type == "capsule":  # Rerun's capsule starts at its origin and runs along +z
            start = pos - rotate(quat, np.array([0.0, 0.0, size[1]]))
            shape = rr.Capsules3D(
                lengths=[2 * size[1]],
                radii=[size[0]],
                translations=[start],
                quaternions=[rr.Quaternion(xyzw=quat)],
                colors=[color],
            )
        elif geom.type == "sphere":
            shape = rr.Ellipsoids3D(
                centers=[pos], half_sizes=[[size[0]] * 3], colors=[color], fill_mode="solid"
            )
        elif geom.type == "cylinder":
            shape = rr.Cylinders3D(
                lengths=[2 * size[1]],
                radii=[size[0]],
                centers=[pos],
                quaternions=[rr.Quaternion(xyzw=quat)],
                colors=[color],
            )
        elif geom.type == "box":
            shape = rr.Boxes3D(
                centers=[pos],
                half_sizes=[size[:3]],
                quaternions=[rr.Quaternion(xyzw=quat)],
                colors=[color],
                fill_mode="solid",
            )
        else:
            continue
        rec.log(path, shape, static=True)


def leg_actions(env_id: str | None, width: int) -> list[tuple[str, int]]:
    """(entity under ``actions/``, action index) per action: ``leg_1/hip`` ... for the ants (their
    motors are named ``hip_K``/``ankle_K``), ``a0``, ``a1`` ... for any other robot."""
    names = []
    if env_id:
        try:
            model = envs.make(env_id).unwrapped.model
            names = [model.actuator(i).name for i in range(model.nu)]
        except Exception:  # an env this machine cannot make: plain indices
            names = []
    if len(names) == width and all("_" in n for n in names):
        return [
            (f"leg_{n.rsplit('_', 1)[1]}/{n.rsplit('_', 1)[0]}", i) for i, n in enumerate(names)
        ]
    return [(f"a{i}", i) for i in range(width)]


def blueprint(roots: list[str], legs: list[str], has_learned: bool, terms: bool) -> rrb.Blueprint:
    """Robot views (one per recording, the camera tracking its torso) beside the plots."""
    robots = [
        rrb.Spatial3DView(
            origin=root,
            name="robot" if root == "world" else f"robot ({root.split('/')[0]})",
            eye_controls=rrb.EyeControls3D(
                tracking_entity=f"{root}/torso",
                position=[-3.0, -3.0, 2.0],
                look_target=[0.0, 0.0, 0.3],
            ),
        )
        for root in roots
    ]
    legend = rrb.PlotLegend(corner="RightTop")
    plots = [
        rrb.TimeSeriesView(
            origin="rewards",
            contents=["rewards/true", "rewards/compare/true"],
            name="true reward",
            plot_legend=legend,
        )
    ]
    if has_learned:
        plots.append(
            rrb.TimeSeriesView(
                origin="rewards/learned", name="learned reward (its own scale)", plot_legend=legend
            )
        )
    if terms:
        plots.append(
            rrb.TimeSeriesView(
                origin="rewards/terms", name="true reward's terms", plot_legend=legend
            )
        )
    # small panels: the colours are in the title, not in a legend over the data
    colours = "hip blue, ankle orange" + (" (compare: sky, red)" if len(roots) > 1 else "")
    actions = [
        rrb.TimeSeriesView(
            origin=f"actions/{leg}",
            name=f"actions, {leg.replace('_', ' ')}: {colours}",
            plot_legend=rrb.PlotLegend(visible=False),
        )
        for leg in legs
    ]
    if actions:
        plots.append(rrb.Grid(*actions, name="actions"))
    return rrb.Blueprint(
        rrb.Horizontal(rrb.Vertical(*robots), rrb.Vertical(*plots), column_shares=[3, 2]),
        collapse_panels=True,
    )


def walk_floor(transforms: list, chosen: list[int]) -> tuple[np.ndarray, np.ndarray]:
    """(centre, half extents) of the ground the torso crosses, with a margin."""
    xy = np.array(
        [
            [transforms[i].transforms[0].translation.x, transforms[i].transforms[0].translation.y]
            for i in chosen
        ]
    )
    low, high = xy.min(0) - FLOOR_MARGIN, xy.max(0) + FLOOR_MARGIN
    return (low + high) / 2, (high - low) / 2


def log_trajectories(
    rec: rr.RecordingStream, path: Path, episode: int | None = None, prefix: str = ""
) -> dict:
    """Log a recorded file under ``prefix`` (``""``, or ``compare/`` for a second one); returns
    what the blueprint needs: steps logged, its robot root, its action legs, whether it has a
    learned reward and reward terms."""
    metadata, steps, geometry, transforms = read_file(path)
    chosen = [i for i, m in enumerate(steps) if episode is None or m.episode == episode]
    if not chosen:
        raise UsageError(f"{path}: no steps{'' if episode is None else f' in episode {episode}'}")
    root = f"{prefix}world"
    moving = bool(transforms) and len(transforms) == len(steps)
    if geometry is not None:
        floor = walk_floor(transforms, chosen) if moving else (np.zeros(2), np.full(2, 10.0))
        log_geometry(rec, geometry, root, floor)
    index = rr.TimeColumn("step", sequence=np.arange(len(chosen)))
    picked = [steps[i] for i in chosen]
    label = f" ({prefix.rstrip('/')})" if prefix else ""

    def scalars(entity: str, values, name: str, color) -> None:
        rec.log(
            entity, rr.SeriesLines(names=[name + label], colors=[color], widths=[1.5]), static=True
        )
        rec.send_columns(
            entity,
            indexes=[index],
            columns=rr.Scalars.columns(scalars=np.asarray(values, dtype=np.float64)),
        )

    scalars(
        f"rewards/{prefix}true",
        [m.true_reward for m in picked],
        "true reward",
        PALETTE[1 if prefix else 0],
    )
    has_learned = any(m.has_learned_reward for m in picked)
    if has_learned:
        scalars(
            f"rewards/learned/{prefix}reward",
            [m.learned_reward for m in picked],
            "learned reward",
            PALETTE[5 if prefix else 1],
        )
    terms = sorted({t.name for m in picked for t in m.reward_terms})
    for k, term in enumerate(terms):
        values = [next((t.value for t in m.reward_terms if t.name == term), np.nan) for m in picked]
        scalars(f"rewards/terms/{prefix}{term}", values, term, PALETTE[(k + 2) % len(PALETTE)])
    actions = np.array([list(m.action) for m in picked])
    groups = leg_actions(metadata.get("env_id"), actions.shape[1])
    for k, (entity, i) in enumerate(groups):
        joint = entity.split("/")[-1]
        scalars(
            f"actions/{entity}/{prefix.rstrip('/') or 'main'}" if prefix else f"actions/{entity}",
            actions[:, i],
            joint,
            PALETTE[(k % 2) + (4 if prefix else 0)],
        )
    rec.send_columns(
        f"{prefix}episode",
        indexes=[index],
        columns=rr.Scalars.columns(scalars=np.array([m.episode for m in picked], dtype=np.float64)),
    )
    if moving:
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
                f"{root}/{body}",
                indexes=[index],
                columns=rr.Transform3D.columns(translation=translation, quaternion=rotation),
            )
    legs = sorted({entity.split("/")[0] for entity, _ in groups if "/" in entity})
    return {
        "steps": len(chosen),
        "root": root,
        "legs": legs,
        "learned": has_learned,
        "terms": bool(terms),
    }


def has_display() -> bool:
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def main(args) -> int:
    for file in (args.file, args.compare):
        if file is not None and not file.is_file():
            raise UsageError(f"{file}: no such file")
    check_output_file(args.save, "--save", ".rrd")
    save = args.save
    if save is None and not has_display():
        save = args.file.with_suffix(".rrd")
        check_output_file(save, "without a display, the recording goes to", ".rrd")
    rec = rr.RecordingStream(APP_ID, recording_id=str(args.file.resolve()))
    rec.set_log_time_enabled(False)  # deterministic files
    try:
        logged = [log_trajectories(rec, args.file, args.episode)]
        if args.compare is not None:
            logged.append(log_trajectories(rec, args.compare, args.episode, prefix="compare/"))
    except McapFormatError as error:
        raise UsageError(str(error)) from None
    legs = sorted({leg for entry in logged for leg in entry["legs"]})
    layout = blueprint(
        [e["root"] for e in logged],
        legs,
        any(e["learned"] for e in logged),
        any(e["terms"] for e in logged),
    )
    if save is not None:
        rec.save(save, default_blueprint=layout)
    else:
        rec.spawn(default_blueprint=layout)
    rec.flush()
    if save is not None:
        reason = "" if args.save else " (no display found)"
        count = " and ".join(str(e["steps"]) for e in logged)
        print(f"wrote {save}{reason}: {count} steps; open it with `rerun {save}`")
    return 0


def build_parser() -> ArgumentParser:
    parser = ArgumentParser(prog="python -m transfer.view", description=__doc__.split("\n")[0])
    parser.add_argument("file", type=Path, help="an MCAP file written by the platform")
    parser.add_argument(
        "--compare",
        type=Path,
        default=None,
        help="a second MCAP file, shown beside the first on the same step timeline",
    )
    parser.add_argument(
        "--save",
        type=Path,
        default=None,
        help="write this .rrd instead of opening the viewer (without a display: FILE.rrd)",
    )
    parser.add_argument("--episode", type=non_negative, default=None, help="show only this episode")
    return parser


if __name__ == "__main__":
    sys.exit(run(main, build_parser()))
