"""The links fixed to a URDF's base folded into it, for PyBullet: the same rigid body with fewer links.

A fixed joint adds no freedom, but PyBullet's multibody still steps its child as a link of its own:
the vehicle's six rotors and two legs were eight of its thirteen links, and about half of PyBullet's
step. Folded here, the base carries their mass, centre of mass and inertia (parallel axis theorem)
and their collision and visual shapes, each placed as its joint placed it. PyBullet's own
URDF_MERGE_FIXED_LINKS is not used: it puts the merged centre of mass at the link's origin
(measured: 0.02 mm from it, where the assembly's is 21 mm below), which is another vehicle.

Pure: URDF text in, URDF text out. The served model (vehicle/model) is the file as written.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

Mat = NDArray[np.float64]
INERTIA_AXES = ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")


@dataclass(frozen=True, slots=True)
class Placement:
    """A frame in its parent's: origin (m) and rotation."""

    position_m: Mat
    rotation: Mat

    @staticmethod
    def of(element: ET.Element | None) -> Placement:
        """A URDF <origin xyz rpy> (absent: the identity)."""
        origin = None if element is None else element.find("origin")
        xyz = _floats(origin.get("xyz") if origin is not None else None)
        rpy = _floats(origin.get("rpy") if origin is not None else None)
        return Placement(np.array(xyz), rotation_from_rpy(*rpy))

    def then(self, inner: Placement) -> Placement:
        """`inner` (given in this frame) in the parent's frame."""
        return Placement(self.position_m + self.rotation @ inner.position_m, self.rotation @ inner.rotation)


def _floats(text: str | None) -> tuple[float, float, float]:
    values = [float(v) for v in text.split()] if text else [0.0, 0.0, 0.0]
    return values[0], values[1], values[2]


def rotation_from_rpy(roll: float, pitch: float, yaw: float) -> Mat:
    """URDF's fixed-axis roll, pitch, yaw: R = Rz(yaw) Ry(pitch) Rx(roll)."""
    cr, sr, cp, sp, cy, sy = (math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch),
                              math.cos(yaw), math.sin(yaw))  # fmt: skip
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def rpy_from_rotation(rotation: Mat) -> tuple[float, float, float]:
    pitch = math.asin(max(-1.0, min(1.0, -rotation[2, 0])))
    return math.atan2(rotation[2, 1], rotation[2, 2]), pitch, math.atan2(rotation[1, 0], rotation[0, 0])


@dataclass(frozen=True, slots=True)
class MassProperties:
    """Mass (kg), centre of mass (m) and inertia about it (kg·m²), in one frame."""

    mass_kg: float
    com_m: Mat
    inertia_kgm2: Mat

    @staticmethod
    def of(link: ET.Element, placement: Placement) -> MassProperties:
        """A link's <inertial>, in the frame `placement` places the link in (none: no mass)."""
        inertial = link.find("inertial")
        if inertial is None:
            return MassProperties(0.0, placement.position_m, np.zeros((3, 3)))
        mass = inertial.find("mass")
        tensor = inertial.find("inertia")
        i = {axis: float(tensor.get(axis, "0")) if tensor is not None else 0.0 for axis in INERTIA_AXES}
        local = np.array(
            [[i["ixx"], i["ixy"], i["ixz"]], [i["ixy"], i["iyy"], i["iyz"]], [i["ixz"], i["iyz"], i["izz"]]]
        )
        frame = placement.then(Placement.of(inertial))
        mass_kg = float(mass.get("value", "0")) if mass is not None else 0.0
        return MassProperties(mass_kg, frame.position_m, frame.rotation @ local @ frame.rotation.T)

    def plus(self, other: MassProperties) -> MassProperties:
        """The two as one rigid body (parallel axis theorem about the joint centre of mass)."""
        mass_kg = self.mass_kg + other.mass_kg
        com_m = (self.mass_kg * self.com_m + other.mass_kg * other.com_m) / mass_kg
        inertia = np.zeros((3, 3))
        for part in (self, other):
            d = part.com_m - com_m
            inertia += part.inertia_kgm2 + part.mass_kg * (float(d @ d) * np.eye(3) - np.outer(d, d))
        return MassProperties(mass_kg, com_m, inertia)


def fold_fixed_links(urdf_xml: str, mesh_dir: Path | None = None) -> str:
    """The URDF with each link that a fixed joint holds to the root link, and that holds nothing
    itself, folded into the root link. Relative mesh paths are made absolute against `mesh_dir`
    (the original file's folder), so the result loads from anywhere."""
    robot = ET.fromstring(urdf_xml)
    links = {link.get("name", ""): link for link in robot.findall("link")}
    joints = robot.findall("joint")
    children = {_attr(j, "child") for j in joints}
    parents = {_attr(j, "parent") for j in joints}
    root_name = next(name for name in links if name not in children)
    root = links[root_name]
    mass = MassProperties.of(root, Placement(np.zeros(3), np.eye(3)))
    for joint in joints:
        child = _attr(joint, "child")
        if joint.get("type") != "fixed" or _attr(joint, "parent") != root_name or child in parents:
            continue
        placement = Placement.of(joint)
        mass = mass.plus(MassProperties.of(links[child], placement))
        for shape in (*links[child].findall("visual"), *links[child].findall("collision")):
            _place(shape, placement)
            root.append(shape)
        robot.remove(links[child])
        robot.remove(joint)
    _set_inertial(root, mass)
    if mesh_dir is not None:
        for mesh in robot.iter("mesh"):
            name = mesh.get("filename", "")
            if name and "://" not in name and not Path(name).is_absolute():
                mesh.set("filename", str(mesh_dir / name))
    return ET.tostring(robot, encoding="unicode")


def _attr(joint: ET.Element, tag: str) -> str:
    element = joint.find(tag)
    return "" if element is None else element.get("link", "")


def _place(shape: ET.Element, placement: Placement) -> None:
    """Give a shape of the child link its origin in the root link's frame."""
    frame = placement.then(Placement.of(shape))
    origin = shape.find("origin")
    if origin is None:
        origin = ET.Element("origin")
        shape.insert(0, origin)
    origin.set("xyz", " ".join(f"{v:.17g}" for v in frame.position_m))
    origin.set("rpy", " ".join(f"{v:.17g}" for v in rpy_from_rotation(frame.rotation)))


def _set_inertial(link: ET.Element, mass: MassProperties) -> None:
    for old in link.findall("inertial"):
        link.remove(old)
    inertial = ET.Element("inertial")
    ET.SubElement(inertial, "origin", xyz=" ".join(f"{v:.17g}" for v in mass.com_m), rpy="0 0 0")
    ET.SubElement(inertial, "mass", value=f"{mass.mass_kg:.17g}")
    rows = {"ixx": (0, 0), "ixy": (0, 1), "ixz": (0, 2), "iyy": (1, 1), "iyz": (1, 2), "izz": (2, 2)}
    ET.SubElement(inertial, "inertia", {a: f"{mass.inertia_kgm2[r, c]:.17g}" for a, (r, c) in rows.items()})
    link.insert(0, inertial)


def base_link_inertia_kgm2(urdf_xml: str) -> Mat:
    """The root link's own inertia diagonal (ixx, iyy, izz) as its file gives it."""
    robot = ET.fromstring(urdf_xml)
    children = {_attr(j, "child") for j in robot.findall("joint")}
    root = next(link for link in robot.findall("link") if link.get("name", "") not in children)
    tensor = root.find("inertial/inertia")
    return np.array([float(tensor.get(a, "0")) if tensor is not None else 0.0 for a in ("ixx", "iyy", "izz")])
