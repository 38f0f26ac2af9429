"""The fixed links folded into the base (sim_host/rigid.py): the same rigid body as PyBullet's own
multibody of the file as written, with fewer links."""

from __future__ import annotations

import math
import tempfile
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pybullet
import pytest

from sim_host.physics import PhysicsWorld, default_urdf
from sim_host.rigid import fold_fixed_links, rotation_from_rpy, rpy_from_rotation
from sim_host.vehicle import ARM_JOINTS, FINGER_JOINTS
from sim_host.world import default_world_path, load_world

TWO_MASSES = """<robot name="two">
  <link name="base">
    <inertial><mass value="1"/><inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/></inertial>
    <collision><geometry><box size="0.1 0.1 0.1"/></geometry></collision></link>
  <link name="weight"><inertial><origin xyz="0 0 0.5"/><mass value="1"/>
      <inertia ixx="0.1" ixy="0" ixz="0" iyy="0.2" iyz="0" izz="0.3"/></inertial>
    <collision><origin xyz="0 0 0.5"/><geometry><sphere radius="0.05"/></geometry></collision></link>
  <joint name="mount" type="fixed"><parent link="base"/><child link="weight"/>
    <origin xyz="0.5 0 0" rpy="0 0 1.5707963267948966"/></joint>
</robot>"""


def _inertial(xml: str) -> tuple[float, np.ndarray, np.ndarray]:
    inertial = ET.fromstring(xml).find("link/inertial")
    assert inertial is not None
    mass, origin, tensor = inertial.find("mass"), inertial.find("origin"), inertial.find("inertia")
    assert mass is not None and origin is not None and tensor is not None
    t = {a: float(tensor.get(a, "nan")) for a in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")}
    inertia = np.array(
        [[t["ixx"], t["ixy"], t["ixz"]], [t["ixy"], t["iyy"], t["iyz"]], [t["ixz"], t["iyz"], t["izz"]]]
    )
    return (
        float(mass.get("value", "nan")),
        np.array([float(v) for v in origin.get("xyz", "").split()]),
        inertia,
    )


def test_two_masses_fold_into_one_body_by_the_parallel_axis_theorem() -> None:
    folded = fold_fixed_links(TWO_MASSES)
    mass_kg, com_m, inertia = _inertial(folded)
    assert mass_kg == 2.0
    assert np.allclose(com_m, [0.25, 0.0, 0.25])  # the weight sits at (0.5, 0, 0.5)
    # The weight's own inertia turned 90° about z (its x is the base's y), plus both point masses
    # 0.25 * sqrt(2) from the centre of mass, along (±1, 0, ±1).
    own = np.diag([0.2, 0.1, 0.3])
    points = 2 * (0.125 * np.eye(3) - np.outer([0.25, 0, 0.25], [0.25, 0, 0.25]))
    assert np.allclose(inertia, own + points)
    robot = ET.fromstring(folded)
    assert [link.get("name") for link in robot.findall("link")] == ["base"] and robot.find("joint") is None
    sphere = [c for c in robot.findall("link/collision") if c.find("geometry/sphere") is not None]
    origin = sphere[0].find("origin")
    assert origin is not None  # the joint's turn applied to the shape's own offset
    assert np.allclose([float(v) for v in origin.get("xyz", "").split()], [0.5, 0.0, 0.5])
    assert np.allclose([float(v) for v in origin.get("rpy", "").split()], [0.0, 0.0, math.pi / 2])


def test_roll_pitch_yaw_go_to_a_rotation_and_back() -> None:
    for rpy in ((0.1, -0.4, 2.0), (0.0, 0.0, 0.0), (-1.2, 0.3, -2.9)):
        rotation = rotation_from_rpy(*rpy)
        assert np.allclose(rotation @ rotation.T, np.eye(3))
        assert np.allclose(rpy_from_rotation(rotation), rpy)


def _pybullet_assembly(urdf: Path, client: int) -> tuple[float, np.ndarray]:
    """Mass and world centre of mass of the base and its fixed links, as PyBullet's multibody of
    the file as written has them."""
    robot = pybullet.loadURDF(str(urdf), [0.0, 0.0, 1.0], flags=pybullet.URDF_USE_INERTIA_FROM_FILE,
                              physicsClientId=client)  # fmt: skip
    masses = [pybullet.getDynamicsInfo(robot, -1, physicsClientId=client)[0]]
    centres = [pybullet.getBasePositionAndOrientation(robot, physicsClientId=client)[0]]
    for index in range(pybullet.getNumJoints(robot, physicsClientId=client)):
        if pybullet.getJointInfo(robot, index, physicsClientId=client)[2] == pybullet.JOINT_FIXED:
            masses.append(pybullet.getDynamicsInfo(robot, index, physicsClientId=client)[0])
            centres.append(pybullet.getLinkState(robot, index, physicsClientId=client)[0])
    weights = np.array(masses)
    return float(weights.sum()), (weights[:, None] * np.array(centres)).sum(axis=0) / weights.sum()


def test_the_folded_vehicle_has_the_assemblys_mass_and_centre_of_mass_and_keeps_its_moving_joints() -> None:
    urdf = default_urdf()
    client = pybullet.connect(pybullet.DIRECT)
    try:
        mass_kg, centre_m = _pybullet_assembly(urdf, client)
        with tempfile.TemporaryDirectory() as folder:
            folded = Path(folder) / "folded.urdf"
            folded.write_text(fold_fixed_links(urdf.read_text(), urdf.parent))
            robot = pybullet.loadURDF(str(folded), [0.0, 0.0, 1.0], flags=pybullet.URDF_USE_INERTIA_FROM_FILE,
                                      physicsClientId=client)  # fmt: skip
        base = pybullet.getDynamicsInfo(robot, -1, physicsClientId=client)
        assert base[0] == pytest.approx(mass_kg, abs=1e-12)
        position = pybullet.getBasePositionAndOrientation(robot, physicsClientId=client)[0]
        assert np.allclose(position, centre_m, atol=1e-12)
        names = [pybullet.getJointInfo(robot, i, physicsClientId=client)[1].decode() for i in range(5)]
        assert pybullet.getNumJoints(robot, physicsClientId=client) == 5
        assert names == [*ARM_JOINTS, *FINGER_JOINTS]
    finally:
        pybullet.disconnect(client)


def test_the_base_reads_as_its_link_frame_not_its_principal_axes() -> None:
    """The folded legs give the base a product of inertia, so PyBullet turns its inertial frame
    (0.25° about y): the state is still the link's, level where it was put."""
    start_m = np.array([0.3, -0.2, 1.5])
    physics = PhysicsWorld(default_urdf(), load_world(default_world_path()), 1000.0, start_m)
    try:
        state = physics.base_state()
        assert np.allclose(state.orientation_xyzw, [0.0, 0.0, 0.0, 1.0], atol=1e-12)
        assert np.allclose(state.position_enu_m, start_m, atol=1e-12)
        assert np.allclose(state.velocity_enu_mps, 0.0) and np.allclose(state.angular_velocity_flu_rps, 0.0)
    finally:
        physics.close()
