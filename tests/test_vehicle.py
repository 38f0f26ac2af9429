"""One vehicle file: the URDF PyBullet simulates agrees with every number of sim_host/vehicle.py (and
the joint names and ranges of schemas/vehicle_limits.py), so changing one without the other fails."""

from __future__ import annotations

import xml.etree.ElementTree as ET

import numpy as np
import pytest

from schemas.vehicle_limits import ARM_PITCH_RANGE_RAD, WRIST_RANGE_RAD
from sim_host.physics import PhysicsWorld, default_urdf
from sim_host.vehicle import (
    ARM_JOINTS,
    BASE_INERTIA_KGM2,
    BASE_MASS_KG,
    FINGER_JOINTS,
    FINGER_LINKS,
    FINGER_MAX_FORCE_N,
    FINGER_OPEN_M,
    GRIPPER_LINK,
    TYPHOON_H480_ROTORS,
)
from sim_host.world import default_world_path, load_world

URDF = ET.parse(default_urdf()).getroot()


def _link(name: str) -> ET.Element:
    link = URDF.find(f"link[@name='{name}']")
    assert link is not None, f"no link {name} in the URDF"
    return link


def _joint(name: str) -> ET.Element:
    joint = URDF.find(f"joint[@name='{name}']")
    assert joint is not None, f"no joint {name} in the URDF"
    return joint


def _floats(text: str | None) -> tuple[float, ...]:
    assert text is not None
    return tuple(float(v) for v in text.split())


def test_the_base_links_mass_and_inertia_are_the_vehicle_files() -> None:
    inertial = _link("base_link").find("inertial")
    assert inertial is not None
    mass, inertia = inertial.find("mass"), inertial.find("inertia")
    assert mass is not None and inertia is not None
    assert float(mass.get("value", "nan")) == BASE_MASS_KG
    assert tuple(float(inertia.get(axis, "nan")) for axis in ("ixx", "iyy", "izz")) == BASE_INERTIA_KGM2
    assert all(float(inertia.get(axis, "nan")) == 0.0 for axis in ("ixy", "ixz", "iyz"))


def test_each_rotor_sits_where_the_vehicle_file_puts_it_and_spins_its_way() -> None:
    for index, rotor in enumerate(TYPHOON_H480_ROTORS):
        origin = _joint(f"rotor_{index}_mount").find("origin")
        assert origin is not None
        assert _floats(origin.get("xyz")) == rotor.position_flu_m, f"rotor {index}"
    text = default_urdf().read_text(encoding="utf-8")
    for index, rotor in enumerate(TYPHOON_H480_ROTORS):
        spin = "ccw" if rotor.spins_ccw else "cw"
        assert f'<link name="rotor_{index}"><!-- spins {spin} -->' in text, f"rotor {index}"


def test_the_arm_and_the_gripper_are_the_vehicle_files() -> None:
    limits = {name: _joint(name).find("limit") for name in (*ARM_JOINTS, *FINGER_JOINTS)}
    assert _joint("arm_yaw").get("type") == "continuous"
    for name, (low, high) in (("arm_pitch", ARM_PITCH_RANGE_RAD), ("wrist", WRIST_RANGE_RAD)):
        limit = limits[name]
        assert limit is not None
        assert (float(limit.get("lower", "nan")), float(limit.get("upper", "nan"))) == (low, high)
    for name in FINGER_JOINTS:
        limit = limits[name]
        assert _joint(name).get("type") == "prismatic" and limit is not None
        assert (float(limit.get("lower", "nan")), float(limit.get("upper", "nan"))) == (0.0, FINGER_OPEN_M)
        assert float(limit.get("effort", "nan")) == FINGER_MAX_FORCE_N
    for name in (*FINGER_LINKS, GRIPPER_LINK):
        _link(name)


def test_pybullet_loads_the_base_as_the_vehicle_file_says() -> None:
    """What the simulation really uses: PyBullet's reading of the URDF."""
    physics = PhysicsWorld(
        default_urdf(), load_world(default_world_path()), 1000.0, np.array([0.0, 0.0, 0.5])
    )
    try:
        assert tuple(physics.base_inertia_kgm2.tolist()) == pytest.approx(BASE_INERTIA_KGM2)
        assert physics.mass_kg > BASE_MASS_KG  # the body, and the arm and gripper it carries
    finally:
        physics.close()
