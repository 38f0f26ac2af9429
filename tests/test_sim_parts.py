"""sim_host's pure parts: allocation, rotors, controller, arm PD, world files, and the model file."""

from __future__ import annotations

import math
import xml.etree.ElementTree as ElementTree

import numpy as np
import pytest

from sim_host import arm, rotors
from sim_host.allocation import Allocator
from sim_host.control import (
    GRAVITY_MPS2,
    Applied,
    BaseState,
    ControllerState,
    Gains,
    Target,
    control,
    limit_tilt,
)
from sim_host.drive import Drive
from sim_host.physics import default_urdf
from sim_host.rotation import cross, matrix_from_quaternion, yaw_of
from sim_host.vehicle import Airframe
from sim_host.world import WorldError, default_world_path, load_world, parse_world

AIRFRAME = Airframe()
ALLOCATOR = Allocator.for_airframe(AIRFRAME)
MAX_N = AIRFRAME.rotor.max_thrust_n
LEVEL = np.array([0.0, 0.0, 0.0, 1.0])
INERTIA = np.array([0.011, 0.015, 0.021])


@pytest.mark.parametrize("on", [True, False], ids=["flying", "motors off"])
def test_the_drive_chains_allocation_motors_and_resultant_as_the_parts_do(on: bool) -> None:
    """Drive.tick, one compiled call, against the tested parts called one by one: the same numbers,
    and the wrench moved from the base origin to the centre of mass (force unchanged, torque less
    the lever's)."""
    dt_s, com_offset_m = 0.001, np.array([0.01, -0.02, -0.05])
    drive = Drive.for_airframe(AIRFRAME, com_offset_m, dt_s)
    rotation = matrix_from_quaternion(
        np.array([0.1, -0.05, 0.2, 0.97]) / np.linalg.norm([0.1, -0.05, 0.2, 0.97])
    )
    origin_m, desired, speeds = np.array([1.0, 2.0, 3.0]), np.full(6, 600.0), np.full(6, 650.0)
    command = (24.0, np.array([0.3, -0.2, 0.1])) if on else None
    driven = drive.tick(command, desired, speeds, origin_m, rotation)
    wanted = ALLOCATOR.rotor_thrusts(*command) if command is not None else None
    parts = rotors.tick(wanted, desired, speeds, AIRFRAME.rotor, dt_s)
    thrust_n, torque_flu_nm = rotors.resultant(parts[2], AIRFRAME.allocation_matrix())
    got = (driven.desired_speeds_rad_s, driven.speeds_rad_s, driven.thrusts_n)
    for value, expected in zip(got, parts, strict=True):
        np.testing.assert_array_equal(value, expected)
    np.testing.assert_array_equal(driven.torque_flu_nm, torque_flu_nm)
    np.testing.assert_allclose(driven.force_enu_n, rotation[:, 2] * thrust_n, rtol=1e-12)
    np.testing.assert_allclose(driven.com_enu_m, origin_m + rotation @ com_offset_m, rtol=1e-12)
    lever_nm = cross(com_offset_m, np.array([0.0, 0.0, thrust_n]))
    np.testing.assert_allclose(driven.torque_com_enu_nm, rotation @ (torque_flu_nm - lever_nm), atol=1e-12)


def test_allocation_is_exact_when_nothing_saturates() -> None:
    wanted = np.array([0.3, -0.2, 0.05])
    thrusts = ALLOCATOR.rotor_thrusts(26.0, wanted)
    produced = AIRFRAME.allocation_matrix() @ thrusts
    assert produced == pytest.approx([26.0, 0.3, -0.2, 0.05], abs=1e-9)
    assert np.all((thrusts >= 0) & (thrusts <= MAX_N))


def test_allocation_keeps_roll_and_pitch_before_yaw_when_saturated() -> None:
    thrusts = ALLOCATOR.rotor_thrusts(6 * MAX_N * 0.95, np.array([0.5, 0.0, 2.0]))
    produced = AIRFRAME.allocation_matrix() @ thrusts
    assert np.all((thrusts >= 0) & (thrusts <= MAX_N + 1e-9))
    assert produced[1] == pytest.approx(0.5, abs=1e-6)  # roll kept whole
    assert 0 <= produced[3] < 2.0  # yaw gave way


def test_allocation_gives_up_collective_thrust_before_attitude() -> None:
    thrusts = ALLOCATOR.rotor_thrusts(0.5, np.array([1.5, 0.0, 0.0]))
    produced = AIRFRAME.allocation_matrix() @ thrusts
    assert produced[1] == pytest.approx(1.5, abs=1e-6)
    assert produced[0] > 0.5 and thrusts.min() == pytest.approx(0.0, abs=1e-9)


def test_allocation_never_leaves_the_rotor_limits() -> None:
    rng = np.random.default_rng(7)
    for _ in range(500):
        thrusts = ALLOCATOR.rotor_thrusts(float(rng.uniform(-20, 200)), rng.normal(0, 3, 3))
        assert np.all((thrusts >= 0) & (thrusts <= MAX_N + 1e-9))


def test_motor_lag_uses_the_up_and_down_time_constants() -> None:
    rotor = AIRFRAME.rotor
    wanted = np.array([rotor.thrust_coefficient_n_per_rad2s2 * 1000.0**2])  # held: no lead
    _, up, _ = rotors.tick(wanted, np.array([1000.0]), np.zeros(1), rotor, rotor.time_constant_up_s)
    _, down, _ = rotors.tick(None, np.zeros(1), np.array([1000.0]), rotor, rotor.time_constant_down_s)
    assert up[0] == pytest.approx(1000 * (1 - math.exp(-1)))
    assert down[0] == pytest.approx(1000 * math.exp(-1))


def test_thrust_and_reaction_torque_follow_the_motor_model() -> None:
    rotor = AIRFRAME.rotor
    top = np.full(6, 1500.0)
    desired, _, thrusts = rotors.tick(np.full(6, 1000.0), top, top, rotor, 0.001)  # far above the maximum
    assert desired == pytest.approx(top)
    assert thrusts == pytest.approx(np.full(6, 8.54858e-06 * 1500**2))
    one_ccw = np.array([0.0, 10.0, 0.0, 0.0, 0.0, 0.0])  # rotor_1 spins ccw: pushes the body clockwise
    thrust_n, torque_flu_nm = rotors.resultant(one_ccw, AIRFRAME.allocation_matrix())
    assert thrust_n == pytest.approx(10.0)
    assert torque_flu_nm[2] == pytest.approx(-0.6)


def state_at(position: list[float], q: np.ndarray = LEVEL, omega: list[float] | None = None) -> BaseState:
    return BaseState(np.array(position, float), np.zeros(3), q, np.array(omega or [0.0, 0.0, 0.0]))


def test_controller_asks_for_the_weight_when_hovering_on_target() -> None:
    weight = Applied(np.array([0.0, 0.0, 2.62 * GRAVITY_MPS2]), np.zeros(3))
    command, _ = control(
        state_at([1, 2, 3]),
        Target(np.array([1.0, 2, 3]), np.zeros(3), 0.0),
        ControllerState(),
        weight,
        2.62,
        INERTIA,
        Gains(),
        0.001,
    )
    assert command.thrust_n == pytest.approx(2.62 * GRAVITY_MPS2)
    assert command.torque_flu_nm == pytest.approx(np.zeros(3), abs=1e-12)


def test_controller_tilts_toward_a_target_to_the_east_and_turns_to_the_commanded_yaw() -> None:
    command, _ = control(
        state_at([0, 0, 1]),
        Target(np.array([1.0, 0, 1]), np.zeros(3), 0.3),
        ControllerState(),
        Applied(np.zeros(3), np.zeros(3)),
        2.62,
        INERTIA,
        Gains(),
        0.001,
    )
    body_z = command.desired_rotation[:, 2]
    assert body_z[0] > 0.1 and abs(body_z[1]) < 1e-9
    assert command.torque_flu_nm[1] > 0  # pitch nose down (about +y in FLU) to go forward/east
    assert command.torque_flu_nm[2] > 0


def test_disturbance_observer_learns_a_constant_push() -> None:
    state = state_at([0, 0, 1])
    push = np.array([0.0, 0.0, -1.57])  # a 160 g payload's weight
    previous = ControllerState()
    weight = np.array([0.0, 0.0, 2.62 * GRAVITY_MPS2])
    for _ in range(3000):  # the vehicle does not move: applied force exactly cancels weight + push
        _, previous = control(
            state,
            Target(np.array([0.0, 0, 1]), np.zeros(3), 0.0),
            previous,
            Applied(weight - push, np.zeros(3)),
            2.62,
            INERTIA,
            Gains(),
            0.001,
        )
    assert previous.disturbance_enu_n == pytest.approx(push, abs=0.01)


def test_tilt_limit_keeps_the_vertical_force() -> None:
    limited = limit_tilt(np.array([100.0, 0.0, 25.0]), 0.7, 2.5)
    assert limited[2] == 25.0
    assert math.atan2(limited[0], limited[2]) == pytest.approx(0.7)


def test_with_almost_no_thrust_asked_for_a_small_push_tilts_little() -> None:
    # Resting on a surface the desired force points down; its small horizontal part must not
    # become a full-tilt attitude (that lifted the vehicle off again, the allocator keeping attitude).
    limited = limit_tilt(np.array([0.3, 0.0, -5.0]), 0.7, 2.5)
    assert limited[2] == 2.5
    assert math.atan2(limited[0], limited[2]) < 0.15


def test_rotation_helpers_agree() -> None:
    yaw = 0.7
    q = np.array([0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2)])
    assert matrix_from_quaternion(q) @ [1, 0, 0] == pytest.approx([math.cos(yaw), math.sin(yaw), 0])
    assert yaw_of(q) == pytest.approx(yaw)
    a, b = np.array([1.0, 2, 3]), np.array([-2.0, 0.5, 4])
    assert cross(a, b) == pytest.approx(np.cross(a, b))


def test_arm_target_is_rate_limited_and_the_torque_clipped() -> None:
    target = arm.rate_limited_target(np.zeros(3), np.array([1.0, -1.0, 0.0005]), 1.5, 0.001)
    assert target == pytest.approx([0.0015, -0.0015, 0.0005])
    gains = arm.ArmGains()
    held = np.array([10.0, -10.0, 0.01])  # the target already at the goal: no rate, the PD alone
    _, torque = arm.tick(np.zeros(3), np.zeros(3), held, held, gains, 0.001)
    assert torque == pytest.approx([gains.max_torque_nm[0], -gains.max_torque_nm[1], 0.03])


def test_model_file_matches_the_reference_airframe() -> None:
    robot = ElementTree.parse(default_urdf()).getroot()
    joints = {j.get("name"): j for j in robot.iter("joint")}
    for index, rotor in enumerate(AIRFRAME.rotors):
        origin = joints[f"rotor_{index}_mount"].find("origin")
        assert origin is not None
        assert [float(v) for v in str(origin.get("xyz")).split()] == pytest.approx(list(rotor.position_flu_m))
    base = next(link for link in robot.iter("link") if link.get("name") == "base_link")
    mass = base.find("inertial/mass")
    assert mass is not None and float(str(mass.get("value"))) == 2.02
    limits = {name: joints[name].find("limit") for name in ("arm_pitch", "wrist")}
    assert [float(str(limits["arm_pitch"].get(k))) for k in ("lower", "upper")] == [-0.785, 0.785]  # type: ignore[union-attr]
    assert [float(str(limits["wrist"].get(k))) for k in ("lower", "upper")] == [-1.05, 2.09]  # type: ignore[union-attr]
    assert joints["arm_yaw"].get("type") == "continuous"


def test_default_world_has_the_table_the_160_g_object_and_the_drop_zone() -> None:
    world = load_world(default_world_path())
    assert world.body("payload").mass_kg == 0.16 and world.body("payload").graspable
    assert not world.body("table").movable
    assert world.zone("drop_zone").contains((0.1, 2.1, 0.0))
    assert sum(1 for b in world.bodies if not b.movable) >= 3


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("[[body]]\nname = 'a'\nshape = 'cone'\nsize_m = [1,1,1]\nposition_enu_m = [0,0,0]\n", "shape"),
        ("[[body]]\nname = 'a'\nsize_m = [1,0,1]\nposition_enu_m = [0,0,0]\n", "size_m"),
        ("[[body]]\nname = 'a'\nsize_m = [1,1,1]\nposition_enu_m = [0,0]\n", "position_enu_m"),
        ("[[body]]\nname = 'a'\nsize_m = [1,1,1]\nposition_enu_m = [0,0,0]\nmass = 1\n", "unknown field"),
        (
            "[[zone]]\nname = 'z'\ncenter_enu_m = [0,0,0]\nsize_m = [1,1,1]\n[[zone]]\nname = 'z'\n"
            "center_enu_m = [0,0,0]\nsize_m = [1,1,1]\n",
            "unique",
        ),
    ],
)
def test_bad_world_files_are_refused_naming_the_field(text: str, expected: str) -> None:
    with pytest.raises(WorldError) as caught:
        parse_world(text, "w.toml")
    assert expected in str(caught.value)
