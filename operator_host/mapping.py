"""The controller → command mapping: clutch, frames, yaw, arm, gripper, buttons, limits. Pure.

Right hand flies the vehicle. Its grip is the clutch: on the rising edge the controller pose and
the current target are latched; while held the target follows the controller's displacement from
the latch (scaled, turned from the y-up tracking frame into world ENU), and its heading change
turns the yaw; releasing holds the target. The right thumbstick turns the yaw (x) and the wrist (y).
Left hand drives the arm: its grip latches its pointing direction and the arm targets, then the
change in heading turns `arm_yaw` and the change in elevation `arm_pitch`; its thumbstick does the
same at a rate; its trigger closes the gripper. Buttons: A arm + take off, B land, X hold, Y resume.
A hand whose pose is NaN, missing, stale or frozen is lost: the clutch lets go and the target holds
where the published setpoint is, so nothing jumps; it re-latches when tracking returns.
Setpoints stream only while the vehicle flies and accepts them; they start from its pose.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from operator_host.controller import BUTTON_A, BUTTON_B, ControllerState, HandState
from operator_host.frames import Array, heading_and_elevation, tracking_to_enu, wrap_angle
from operator_host.limits import Limits, ShapedSetpoint
from schemas import ArmCommand, ModeCommand, Setpoint
from schemas.vehicle_limits import ARM_PITCH_RANGE_RAD, WRIST_RANGE_RAD

CLUTCH_ENGAGED = "clutch engaged"
CLUTCH_RELEASED = "clutch released: holding"
CLUTCH_EVENTS = (CLUTCH_ENGAGED, CLUTCH_RELEASED)  # meaningless for a virtual hand (always held)
# Requests after which the vehicle refuses setpoints: the stream stops when they are sent, not when
# the vehicle's status says so a moment later (a setpoint in between would only be refused), and
# starts again once the vehicle accepts setpoints anew, or after REQUEST_PAUSE_S if it never stopped.
STOPS_STREAMING = ("hold", "land")
REQUEST_PAUSE_S = 0.5


@dataclass(frozen=True, slots=True)
class MappingConfig:
    translation_scale: float = 1.0  # vehicle metres per controller metre
    pilot_heading_rad: float = 0.0  # where "forward" points in the world (0 = east)
    yaw_from_controller: bool = True
    yaw_scale: float = 1.0
    stick_yaw_rate_rps: float = 0.8
    stick_deadzone: float = 0.15
    press_above: float = 0.6  # an analog grip or trigger engages above this ...
    release_below: float = 0.4  # ... and lets go below this (hysteresis)
    arm_from_controller: bool = True
    arm_pitch_sign: float = 1.0  # +1: controller nose up → arm_pitch up
    stick_arm_rate_rps: float = 0.8
    stick_wrist_rate_rps: float = 0.8
    stale_after_s: float = 0.25  # no new input for this long → the hands are lost
    frozen_pose_s: float | None = 1.0  # a held pose identical for this long → lost (None: never)
    limits: Limits = field(default_factory=Limits)


@dataclass(frozen=True, slots=True)
class VehicleView:
    """What the mapping needs to know of the vehicle (from vehicle/status and vehicle/pose)."""

    mode: str = ""  # '' until a status arrives
    setpoints_blocked: str = ""
    position_enu_m: tuple[float, ...] | None = None
    yaw_rad: float = 0.0

    @property
    def accepts_setpoints(self) -> bool:
        return self.mode == "flying" and not self.setpoints_blocked and self.position_enu_m is not None


@dataclass(frozen=True, slots=True)
class Commands:
    setpoint: Setpoint | None
    arm: ArmCommand
    modes: tuple[ModeCommand, ...] = ()
    events: tuple[str, ...] = ()  # what changed, for the log
    clutched: bool = False


@dataclass(slots=True)
class _Latch:
    position_m: Array
    heading_rad: float
    elevation_rad: float
    targets: Array  # what it moves: the vehicle's target position, or the arm's joint targets
    target_yaw_rad: float


@dataclass(slots=True)
class _Tracking:
    """Per-hand freeze detection: how long the pose has been bit-identical while new frames came."""

    pose: tuple[object, ...] | None = None
    since_s: float = 0.0

    def frozen(self, hand: HandState, t_s: float, limit_s: float | None) -> bool:
        pose = (hand.position_m, hand.orientation_xyzw)
        if pose != self.pose:
            self.pose, self.since_s = pose, t_s
            return False
        return limit_s is not None and t_s - self.since_s >= limit_s


class Mapper:
    """Turns controller states into commands, one call per streaming period."""

    def __init__(self, config: MappingConfig | None = None) -> None:
        self.config = config or MappingConfig()
        self._to_enu = tracking_to_enu(self.config.pilot_heading_rad)
        self.streaming = False
        self.shaped = ShapedSetpoint()
        self.target_enu_m = np.zeros(3)
        self.target_yaw_rad = 0.0
        self.arm_rad = np.zeros(3)  # [arm_yaw, arm_pitch, wrist]
        self.gripper_closed = False
        self._fly_latch: _Latch | None = None
        self._arm_latch: _Latch | None = None
        self._engaged = {"right_grip": False, "left_grip": False, "left_trigger": False}
        self._previous_buttons: dict[str, tuple[bool, ...]] = {"left": (), "right": ()}
        self._tracking = {"left": _Tracking(), "right": _Tracking()}
        # Per hand, for the pilot: "ok", "no input", "stale", "not tracked" or "frozen".
        self.tracking = {"left": "no input", "right": "no input"}
        self.clutch_note = ""  # why the clutch let go without the pilot releasing it, until it engages
        self._paused_until_s: float | None = None  # a hold or land was requested: see STOPS_STREAMING

    @property
    def latch_position_m(self) -> tuple[float, ...] | None:
        """Where the right controller was when the clutch engaged (tracking frame), None if released."""
        latch = self._fly_latch
        return None if latch is None else tuple(float(v) for v in latch.position_m)

    def update(
        self, state: ControllerState | None, now_s: float, dt_s: float, vehicle: VehicleView
    ) -> Commands:
        events: list[str] = []
        fresh = state is not None and now_s - state.t_s <= self.config.stale_after_s
        left = state.left if state is not None and fresh else None
        right = state.right if state is not None and fresh else None
        modes = self._buttons(left, right, vehicle)
        if any(mode.request in STOPS_STREAMING for mode in modes):
            self._paused_until_s = now_s + REQUEST_PAUSE_S
            if self.streaming:
                self.streaming, self._fly_latch = False, None
                events.append(f"setpoints paused ({'/'.join(m.request for m in modes)} requested)")
        self._gate_streaming(vehicle, now_s, events)
        if state is not None:
            right_ok = self._usable("right", right, state.t_s)
            left_ok = self._usable("left", left, state.t_s)
        else:
            right_ok = left_ok = False
        if not fresh:
            self.tracking = dict.fromkeys(self.tracking, "stale" if state is not None else "no input")
        self._fly(right, right_ok, dt_s, events)
        self._drive_arm(left, left_ok, right, dt_s, events)
        setpoint = None
        if self.streaming:
            self.shaped.step_towards(self.target_enu_m, self.target_yaw_rad, dt_s, self.config.limits)
            setpoint = self.shaped.as_setpoint()
        arm = ArmCommand(tuple(float(v) for v in self.arm_rad), self.gripper_closed)
        return Commands(setpoint, arm, modes, tuple(events), self._fly_latch is not None)

    def _usable(self, name: str, hand: HandState | None, t_s: float) -> bool:
        if hand is None or not hand.tracked:
            self.tracking[name] = "no input" if hand is None else "not tracked"
            return False
        frozen = self._tracking[name].frozen(hand, t_s, self.config.frozen_pose_s)
        self.tracking[name] = "frozen" if frozen else "ok"
        return not frozen

    def _gate_streaming(self, vehicle: VehicleView, now_s: float, events: list[str]) -> None:
        if self._paused_until_s is not None:
            if vehicle.accepts_setpoints and now_s < self._paused_until_s:
                return  # the vehicle has not taken the request in yet
            self._paused_until_s = None
        if vehicle.accepts_setpoints and not self.streaming:
            assert vehicle.position_enu_m is not None
            self.shaped.reset(np.array(vehicle.position_enu_m), vehicle.yaw_rad, self.config.limits)
            self.target_enu_m = self.shaped.position_enu_m.copy()
            self.target_yaw_rad = self.shaped.yaw_rad
            self._fly_latch = None
            self.streaming = True
            events.append("streaming setpoints from the vehicle's pose")
        elif not vehicle.accepts_setpoints and self.streaming:
            self.streaming = False
            self._fly_latch = None
            events.append(f"setpoints paused (vehicle {vehicle.mode or 'unknown'}{_why(vehicle)})")

    def _engage(self, key: str, value: float) -> bool:
        """Analog input with hysteresis; returns whether it is engaged now."""
        threshold = self.config.release_below if self._engaged[key] else self.config.press_above
        self._engaged[key] = value > threshold
        return self._engaged[key]

    def _latch(self, hand: HandState, target_enu_m: Array, target_yaw_rad: float) -> _Latch:
        assert hand.position_m is not None and hand.orientation_xyzw is not None
        heading, elevation = heading_and_elevation(hand.orientation_xyzw, self._to_enu)
        return _Latch(np.array(hand.position_m), heading, elevation, target_enu_m.copy(), target_yaw_rad)

    def _fly(self, right: HandState | None, tracked: bool, dt_s: float, events: list[str]) -> None:
        config = self.config
        held = self._engage("right_grip", right.grip if right is not None else 0.0)
        stick_x = _deadzone(right.thumbstick[0], config.stick_deadzone) if right is not None else 0.0
        yaw_step = -stick_x * config.stick_yaw_rate_rps * dt_s  # stick right → clockwise
        if not self.streaming:
            return
        if self._fly_latch is not None and not (held and tracked):
            if held:  # still gripping, but the hand is lost: stop where the published setpoint is
                self.target_enu_m = self.shaped.position_enu_m.copy()
                self.target_yaw_rad = self.shaped.yaw_rad
                self.clutch_note = f"dropped: right controller {self.tracking['right']}"
                events.append(f"right controller tracking lost ({self.tracking['right']}): holding")
            elif right is None:  # no fresh input: the page or the link stalled
                self.clutch_note = f"dropped: right controller {self.tracking['right']}"
                events.append(f"right controller input {self.tracking['right']}: clutch dropped, holding")
            else:
                events.append(CLUTCH_RELEASED)
            self._fly_latch = None
        if held and tracked and self._fly_latch is None:
            assert right is not None
            self._fly_latch = self._latch(right, self.target_enu_m, self.target_yaw_rad)
            self.clutch_note = ""
            events.append(CLUTCH_ENGAGED)
        latch = self._fly_latch
        if latch is None:
            self.target_yaw_rad = wrap_angle(self.target_yaw_rad + yaw_step)
            return
        assert right is not None and right.position_m is not None and right.orientation_xyzw is not None
        latch.target_yaw_rad = wrap_angle(latch.target_yaw_rad + yaw_step)
        displacement = self._to_enu @ (np.array(right.position_m) - latch.position_m)
        self.target_enu_m = latch.targets + config.translation_scale * displacement
        yaw = latch.target_yaw_rad
        if config.yaw_from_controller:
            heading, _ = heading_and_elevation(right.orientation_xyzw, self._to_enu)
            yaw += config.yaw_scale * wrap_angle(heading - latch.heading_rad)
        self.target_yaw_rad = wrap_angle(yaw)

    def _drive_arm(
        self,
        left: HandState | None,
        tracked: bool,
        right: HandState | None,
        dt_s: float,
        events: list[str],
    ) -> None:
        config = self.config
        held = (
            self._engage("left_grip", left.grip if left is not None else 0.0) and config.arm_from_controller
        )
        if self._arm_latch is not None and not (held and tracked):
            self._arm_latch = None
        if held and tracked and self._arm_latch is None:
            assert left is not None
            self._arm_latch = self._latch(left, self.arm_rad, 0.0)
            events.append("arm clutch engaged")
        if self._arm_latch is not None:
            assert left is not None and left.orientation_xyzw is not None
            heading, elevation = heading_and_elevation(left.orientation_xyzw, self._to_enu)
            latched = self._arm_latch.targets
            self.arm_rad[0] = latched[0] + wrap_angle(heading - self._arm_latch.heading_rad)
            self.arm_rad[1] = latched[1] + config.arm_pitch_sign * (elevation - self._arm_latch.elevation_rad)
        if left is not None:
            stick = [_deadzone(v, config.stick_deadzone) for v in left.thumbstick]
            self.arm_rad[0] -= stick[0] * config.stick_arm_rate_rps * dt_s
            self.arm_rad[1] += stick[1] * config.stick_arm_rate_rps * dt_s
            if self._arm_latch is not None:  # keep the stick's change when the hand moves next
                self._arm_latch.targets[0] -= stick[0] * config.stick_arm_rate_rps * dt_s
                self._arm_latch.targets[1] += stick[1] * config.stick_arm_rate_rps * dt_s
            closed = self._engage("left_trigger", left.trigger)
            if closed != self.gripper_closed:
                events.append("gripper " + ("closing" if closed else "opening"))
            self.gripper_closed = closed
        if right is not None:
            wrist = _deadzone(right.thumbstick[1], config.stick_deadzone)
            self.arm_rad[2] += wrist * config.stick_wrist_rate_rps * dt_s
        self.arm_rad[0] = wrap_angle(float(self.arm_rad[0]))
        self.arm_rad[1] = float(np.clip(self.arm_rad[1], *ARM_PITCH_RANGE_RAD))
        self.arm_rad[2] = float(np.clip(self.arm_rad[2], *WRIST_RANGE_RAD))

    def _buttons(
        self, left: HandState | None, right: HandState | None, vehicle: VehicleView
    ) -> tuple[ModeCommand, ...]:
        requests: list[str] = []
        if self._rising("right", right, BUTTON_A):
            requests += {"": ["arm", "takeoff"], "disarmed": ["arm", "takeoff"], "armed": ["takeoff"]}.get(
                vehicle.mode, []
            )
        if self._rising("right", right, BUTTON_B):
            requests.append("land")
        if self._rising("left", left, BUTTON_A):
            requests.append("hold")
        if self._rising("left", left, BUTTON_B):
            requests.append("resume")
        self._previous_buttons = {
            "left": left.buttons if left is not None else (),
            "right": right.buttons if right is not None else (),
        }
        return tuple(ModeCommand(r) for r in requests)

    def _rising(self, name: str, hand: HandState | None, index: int) -> bool:
        before = self._previous_buttons[name]
        return hand is not None and hand.pressed(index) and not (index < len(before) and before[index])


def _deadzone(value: float, deadzone: float) -> float:
    if abs(value) <= deadzone:
        return 0.0
    return (abs(value) - deadzone) / (1.0 - deadzone) * (1.0 if value > 0 else -1.0)


def _why(vehicle: VehicleView) -> str:
    return f": {vehicle.setpoints_blocked}" if vehicle.setpoints_blocked else ""
