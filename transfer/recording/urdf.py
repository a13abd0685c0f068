"""A MuJoCo model's geometry as URDF, the robot description that viewers draw by themselves.

Each body becomes a link with one visual per geom (named after the geom, in the body's frame,
MuJoCo's colour); each link hangs from a ``world`` link by a floating joint, because a recording
gives every body's world pose (``/tf``), not joint angles. Floors (planes) are left to the viewer.
URDF sizes are full lengths where MuJoCo's are halves: a capsule of MuJoCo size (r, h) is a URDF
capsule of radius r and length 2h, a box of half extents e a box of size 2e. URDF orientations are
fixed-axis roll, pitch, yaw: R = Rz(yaw) Ry(pitch) Rx(roll).
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass

import mujoco
from scipy.spatial.transform import Rotation

WORLD = "world"
_TYPES = {2: "sphere", 3: "capsule", 5: "cylinder", 6: "box"}  # mjtGeom values drawn


@dataclass(frozen=True)
class Geom:
    """One visual: MuJoCo's conventions (half sizes), in its body's frame."""

    name: str
    body: str
    type: str
    """``sphere``, ``capsule``, ``cylinder`` or ``box``"""
    size: tuple[float, ...]
    """sphere (r,), capsule and cylinder (r, half length), box (half extents x, y, z)"""
    position: tuple[float, float, float]
    quaternion_xyzw: tuple[float, float, float, float]
    rgba: tuple[float, float, float, float]


@dataclass(frozen=True)
class RobotGeometry:
    model: str
    bodies: tuple[str, ...]
    """every link but ``world``, in the model's body order"""
    geoms: tuple[Geom, ...]


def body_names(model: mujoco.MjModel) -> list[str]:
    return [model.body(i).name or f"body_{i}" for i in range(model.nbody)]


def _numbers(values) -> str:
    return " ".join(f"{float(v):.9g}" for v in values)


def from_model(model: mujoco.MjModel, name: str) -> str:
    """The URDF text of ``model``'s bodies (the world body's geoms, the floor, left out)."""
    bodies = body_names(model)
    robot = ET.Element("robot", name=name)
    ET.SubElement(robot, "link", name=WORLD)
    links = {b: ET.SubElement(robot, "link", name=bodies[b]) for b in range(1, model.nbody)}
    for g in range(model.ngeom):
        kind = _TYPES.get(int(model.geom_type[g]))
        body = int(model.geom_bodyid[g])
        if kind is None or body == 0:
            continue
        w, x, y, z = model.geom_quat[g]
        visual = ET.SubElement(links[body], "visual", name=model.geom(g).name or f"geom_{g}")
        ET.SubElement(
            visual,
            "origin",
            xyz=_numbers(model.geom_pos[g]),
            rpy=_numbers(Rotation.from_quat([x, y, z, w]).as_euler("xyz")),
        )
        size = model.geom_size[g]
        shape = {
            "sphere": {"radius": _numbers(size[:1])},
            "capsule": {"radius": _numbers(size[:1]), "length": _numbers([2 * size[1]])},
            "cylinder": {"radius": _numbers(size[:1]), "length": _numbers([2 * size[1]])},
            "box": {"size": _numbers(2 * size[:3])},
        }[kind]
        ET.SubElement(ET.SubElement(visual, "geometry"), kind, **shape)
        material = ET.SubElement(visual, "material", name=f"{visual.get('name')}_colour")
        ET.SubElement(material, "color", rgba=_numbers(model.geom_rgba[g]))
    for b in range(1, model.nbody):
        joint = ET.SubElement(robot, "joint", name=f"{bodies[b]}_pose", type="floating")
        ET.SubElement(joint, "parent", link=WORLD)
        ET.SubElement(joint, "child", link=bodies[b])
    ET.indent(robot)
    return ET.tostring(robot, encoding="unicode")


def parse(text: str) -> RobotGeometry:
    """The visuals of a URDF written by ``from_model``; raises ``ValueError`` on other text."""
    try:
        robot = ET.fromstring(text)
    except ET.ParseError as error:
        raise ValueError(f"robot description is not XML ({error})") from None
    if robot.tag != "robot":
        raise ValueError("robot description is not a URDF <robot>")
    bodies, geoms = [], []
    for link in robot.iter("link"):
        body = link.get("name", "")
        if body == WORLD:
            continue
        bodies.append(body)
        for visual in link.iter("visual"):
            origin = visual.find("origin")
            xyz = (
                [float(v) for v in origin.get("xyz", "0 0 0").split()]
                if origin is not None
                else [0.0] * 3
            )
            rpy = (
                [float(v) for v in origin.get("rpy", "0 0 0").split()]
                if origin is not None
                else [0.0] * 3
            )
            shape = next(iter(visual.find("geometry")), None)
            if shape is None or shape.tag not in ("sphere", "capsule", "cylinder", "box"):
                continue
            if shape.tag == "box":
                size = tuple(float(v) / 2 for v in shape.get("size").split())
            elif shape.tag == "sphere":
                size = (float(shape.get("radius")),)
            else:
                size = (float(shape.get("radius")), float(shape.get("length")) / 2)
            color = visual.find("material/color")
            rgba = (
                [float(v) for v in color.get("rgba").split()]
                if color is not None
                else [0.5] * 3 + [1.0]
            )
            geoms.append(
                Geom(
                    name=visual.get("name", f"{body}_visual_{len(geoms)}"),
                    body=body,
                    type=shape.tag,
                    size=size,
                    position=tuple(xyz),
                    quaternion_xyzw=tuple(Rotation.from_euler("xyz", rpy).as_quat()),
                    rgba=tuple(rgba),
                )
            )
    return RobotGeometry(model=robot.get("name", ""), bodies=tuple(bodies), geoms=tuple(geoms))
