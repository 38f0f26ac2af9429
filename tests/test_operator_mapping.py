"""The controller → command mapping: clutch, frames, yaw, limits, fence, tracking loss, buttons, arm."""

from __future__ import annotations

import math

import numpy as np
import pytest

from operator_host.controller import BUTTON_A, BUTTON_B, ControllerState, HandState
from operator_host.frames import tracking_to_enu, wrap_angle, yaw_quaternion_tracking
from operator_host.limits import Limits
from operator_host.mapping import Commands, Mapper, MappingConfig, VehicleView

DT_S = 0.02
FLYING = VehicleView("flying", "", (1.0, 2.0, 1.5), 0.0)
IDENTITY = (0.0, 0.0, 0.0, 1.0)
FAST = Limits(max_speed_mps=100.0, max_acceleration_mps2=1e6, max_yaw_rate_rps=1e3)


def hand(
    position: tuple[float, float, float] | None = (0.0, 1.2, 0.0),
    yaw_rad: float = 0.0,
    grip: float = 0.0,
    trigger: float = 0.0,
    buttons: tuple[bool, ...] = (),
    thumbstick: tuple[float, float] = (0.0, 0.0),
) -> HandState:
    orientation = yaw_quaternion_tracking(yaw_rad) if position is not None else None
    return HandState(position, orientation, trigger, grip, buttons, thumbstick)


class Pilot:
    """Steps a Mapper at 50 Hz with a clock, like the daemon does."""

    def __init__(self, config: MappingConfig | None = None, vehicle: VehicleView = FLYING) -> None:
        self.mapper = Mapper(config or MappingConfig(limits=FAST))
        self.vehicle = vehicle
        self.t_s = 0.0

    def step(self, right: HandState | None = None, left: HandState | None = None, n: int = 1) -> Commands:
        for _ in range(n):
            self.t_s += DT_S
            commands = self.mapper.update(
                ControllerState(self.t_s, left, right), self.t_s, DT_S, self.vehicle
            )
        return commands

    def position(self, commands: Commands) -> np.ndarray:
        assert commands.setpoint is not None
        return np.array(commands.setpoint.position_enu_m)


def test_streaming_starts_at_the_vehicle_pose_and_waits_while_it_is_not_flying() -> None:
    pilot = Pilot(vehicle=VehicleView("takeoff", "", (0.0, 0.0, 1.0), 0.0))
    assert pilot.step(hand()).setpoint is None
    pilot.vehicle = FLYING
    commands = pilot.step(hand())
    assert np.allclose(pilot.position(commands), FLYING.position_enu_m)
    pilot.vehicle = VehicleView("flying", "pilot hold", (1.0, 2.0, 1.5), 0.0)
    assert pilot.step(hand()).setpoint is None


def test_clutch_latches_on_the_rising_edge_and_follows_the_displacement() -> None:
    pilot = Pilot()
    pilot.step(hand((0.3, 1.0, 0.2)))  # moving without the grip does nothing
    assert np.allclose(pilot.position(pilot.step(hand((0.5, 1.4, -0.7)))), FLYING.position_enu_m)
    engaged = pilot.step(hand((0.5, 1.4, -0.7), grip=1.0))
    assert engaged.clutched and "clutch engaged" in engaged.events
    assert np.allclose(pilot.position(engaged), FLYING.position_enu_m)  # latching does not move it
    moved = pilot.step(hand((0.5, 1.4, -1.2), grip=1.0), n=3)
    assert np.allclose(pilot.position(moved), np.add(FLYING.position_enu_m, (0.5, 0.0, 0.0)))


def test_y_up_tracking_axes_become_enu_z_up() -> None:
    to_enu = tracking_to_enu(0.0)
    assert np.allclose(to_enu @ [0, 0, -1], [1, 0, 0])  # forward → east
    assert np.allclose(to_enu @ [1, 0, 0], [0, -1, 0])  # right → south
    assert np.allclose(to_enu @ [0, 1, 0], [0, 0, 1])  # up → up
    assert np.isclose(np.linalg.det(to_enu), 1.0)
    assert np.allclose(tracking_to_enu(math.pi / 2) @ [0, 0, -1], [0, 1, 0])  # facing north


def test_displacement_is_scaled() -> None:
    pilot = Pilot(MappingConfig(translation_scale=2.5, limits=FAST))
    pilot.step(hand((0.0, 1.0, 0.0), grip=1.0))
    moved = pilot.step(hand((0.1, 1.2, -0.2), grip=1.0), n=3)
    expected = np.add(FLYING.position_enu_m, 2.5 * np.array([0.2, -0.1, 0.2]))
    assert np.allclose(pilot.position(moved), expected)


def test_no_jump_on_release_and_re_clutch() -> None:
    pilot = Pilot()
    pilot.step(hand((0.0, 1.0, 0.0), grip=1.0))
    held = pilot.position(pilot.step(hand((0.0, 1.0, -0.4), grip=1.0), n=3))
    released = pilot.step(hand((0.0, 1.0, -0.4), grip=0.0))
    assert "clutch released: holding" in released.events
    # The hand goes back (ratcheting) without the grip: the setpoint stays.
    assert np.allclose(pilot.position(pilot.step(hand((0.0, 1.0, 0.3)), n=5)), held)
    regrip = pilot.step(hand((0.0, 1.0, 0.3), grip=1.0))
    assert np.allclose(pilot.position(regrip), held)
    again = pilot.step(hand((0.0, 1.0, -0.1), grip=1.0), n=3)
    assert np.allclose(pilot.position(again), held + np.array([0.4, 0.0, 0.0]))


def test_yaw_follows_the_controller_heading_and_wraps_at_pi() -> None:
    pilot = Pilot(vehicle=VehicleView("flying", "", (0.0, 0.0, 1.5), math.pi - 0.1))
    pilot.step(hand(yaw_rad=0.0, grip=1.0))
    commands = pilot.step(hand(yaw_rad=0.3, grip=1.0), n=2)  # turned left by 0.3 rad
    assert commands.setpoint is not None
    assert math.isclose(commands.setpoint.yaw_rad, wrap_angle(math.pi + 0.2), abs_tol=1e-9)
    assert -math.pi <= commands.setpoint.yaw_rad < math.pi
    # Across the controller's own ±π seam too: from 3.0 to -3.0 rad is +0.28 rad, not -6.
    pilot = Pilot(vehicle=VehicleView("flying", "", (0.0, 0.0, 1.5), 0.0))
    pilot.step(hand(yaw_rad=3.0, grip=1.0))
    commands = pilot.step(hand(yaw_rad=-3.0, grip=1.0), n=2)
    assert commands.setpoint is not None
    assert math.isclose(commands.setpoint.yaw_rad, 2 * math.pi - 6.0, abs_tol=1e-9)


def test_thumbstick_turns_the_yaw_at_its_rate() -> None:
    pilot = Pilot(MappingConfig(stick_yaw_rate_rps=1.0, stick_deadzone=0.0, limits=FAST))
    commands = pilot.step(hand(thumbstick=(-1.0, 0.0)), n=50)  # full left for 1 s
    assert commands.setpoint is not None
    assert math.isclose(commands.setpoint.yaw_rad, 1.0, abs_tol=1e-6)


def test_speed_and_acceleration_are_limited_before_publishing() -> None:
    limits = Limits(max_speed_mps=1.0, max_acceleration_mps2=2.0)
    pilot = Pilot(MappingConfig(limits=limits, frozen_pose_s=None))
    pilot.step(hand((0.0, 1.0, 0.0), grip=1.0))
    positions, velocities = [], []
    for _ in range(300):  # a 3 m step of the hand
        commands = pilot.step(hand((0.0, 1.0, -3.0), grip=1.0))
        assert commands.setpoint is not None
        positions.append(commands.setpoint.position_enu_m)
        velocities.append(commands.setpoint.velocity_enu_mps)
    speeds = np.linalg.norm(np.array(velocities), axis=1)
    assert speeds.max() <= 1.0 + 1e-9
    assert np.abs(np.diff(speeds)).max() <= 2.0 * DT_S + 1e-9
    steps = np.linalg.norm(np.diff(np.array(positions), axis=0), axis=1)
    assert steps.max() <= 1.0 * DT_S + 1e-9
    assert np.allclose(positions[-1], np.add(FLYING.position_enu_m, (3.0, 0.0, 0.0)), atol=0.01)


def test_geofence_clamps_the_target() -> None:
    limits = Limits(max_speed_mps=100.0, max_acceleration_mps2=1e6, geofence_max_enu_m=(45.0, 45.0, 2.0))
    pilot = Pilot(MappingConfig(translation_scale=10.0, limits=limits))
    pilot.step(hand((0.0, 1.0, 0.0), grip=1.0))
    commands = pilot.step(hand((0.0, 3.0, 0.0), grip=1.0), n=5)  # 20 m up
    assert pilot.position(commands)[2] == 2.0
    commands = pilot.step(hand((0.0, -3.0, 0.0), grip=1.0), n=5)  # through the floor
    assert math.isclose(pilot.position(commands)[2], limits.geofence_min_enu_m[2])


@pytest.mark.parametrize("lost", ["nan", "none", "stale", "frozen"])
def test_tracking_loss_holds_and_never_jumps(lost: str) -> None:
    limits = Limits(max_speed_mps=1.0, max_acceleration_mps2=2.0)
    pilot = Pilot(MappingConfig(limits=limits, frozen_pose_s=0.2))
    pilot.step(hand((0.0, 1.0, 0.0), grip=1.0))
    moving = pilot.step(hand((0.0, 1.0, -2.0), grip=1.0), n=20)  # on its way to +2 m
    before = pilot.position(moving)
    if lost == "nan":
        commands = pilot.step(HandState(None, None, 0.0, 1.0), n=100)
    elif lost == "none":
        commands = pilot.step(None, n=100)
    elif lost == "stale":  # the input stops: same state, the clock goes on
        state = ControllerState(pilot.t_s, None, hand((0.0, 1.0, -2.0), grip=1.0))
        for _ in range(100):
            pilot.t_s += DT_S
            commands = pilot.mapper.update(state, pilot.t_s, DT_S, pilot.vehicle)
    else:
        commands = pilot.step(hand((0.0, 1.0, -2.0), grip=1.0), n=100)
    after = pilot.position(commands)
    assert not commands.clutched
    assert after[0] - before[0] < 0.6  # braked near where it was, not flown on to +2 m
    assert np.allclose(after[1:], before[1:])
    # Tracking back at a different place: re-latches there, no jump.
    back = pilot.step(hand((0.7, 1.3, 0.9), grip=1.0), n=2)
    assert np.allclose(pilot.position(back), after, atol=1e-3)


def test_buttons_arm_take_off_land_hold_resume_on_their_rising_edge() -> None:
    pilot = Pilot(vehicle=VehicleView("disarmed", "", (0.0, 0.0, 0.1), 0.0))
    a, b = [False] * 6, [False] * 6
    a[BUTTON_A] = b[BUTTON_B] = True
    pressed = pilot.step(hand(buttons=tuple(a)))
    assert [m.request for m in pressed.modes] == ["arm", "takeoff"]
    assert pilot.step(hand(buttons=tuple(a))).modes == ()  # held: no repeat
    pilot.vehicle = FLYING
    pilot.step(hand())
    assert [m.request for m in pilot.step(hand(buttons=tuple(b))).modes] == ["land"]
    assert [m.request for m in pilot.step(hand(), left=hand(buttons=tuple(a))).modes] == ["hold"]
    assert [m.request for m in pilot.step(hand(), left=hand(buttons=tuple(b))).modes] == ["resume"]


def test_left_hand_drives_arm_yaw_pitch_and_the_trigger_closes_the_gripper() -> None:
    pilot = Pilot()
    pilot.step(left=hand(grip=1.0))
    tilted = (0.0, 1.0, 0.0)
    q_up = (math.sin(0.2 / 2), 0.0, 0.0, math.cos(0.2 / 2))  # nose up 0.2 rad (about tracking x)
    commands = pilot.step(left=HandState(tilted, q_up, 0.0, 1.0))
    assert np.allclose(commands.arm.joint_positions_rad, (0.0, 0.2, 0.0), atol=1e-9)
    commands = pilot.step(left=hand(yaw_rad=0.5, grip=1.0))
    assert np.allclose(commands.arm.joint_positions_rad, (0.5, 0.0, 0.0), atol=1e-9)
    assert not commands.arm.gripper_closed
    assert pilot.step(left=hand(trigger=0.9)).arm.gripper_closed
    assert pilot.step(left=hand(trigger=0.5)).arm.gripper_closed  # hysteresis
    assert not pilot.step(left=hand(trigger=0.1)).arm.gripper_closed
    pitched = pilot.step(left=hand(thumbstick=(0.0, 1.0)), n=200)  # stick: rate, within the range
    assert pitched.arm.joint_positions_rad[1] == 0.785
