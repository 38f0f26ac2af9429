"""Flight modes and the autopilot's safety rules, as pure functions of (state, event, time).

disarmed --arm--> armed --takeoff--> takeoff --(altitude held)--> flying --land--> landing
--(on the ground disarm_after_touchdown_s)--> disarmed; and, as PX4's offboard take-off, armed
--(setpoints streaming)--> flying on the stream. sim_host/state_table.py prints every state x
request or event (schemas/README.md). Touchdown is the land detector's (land_detector.py), so the
vehicle lands on whatever is below it; the descending target never leads it by more than
landing_max_lead_m. The arm is held stowed (folded up, clear of the ground under the feet) on the
ground, in the take-off and in the landing; it follows the pilot's joint targets only while
flying. Setpoints are taken in armed, takeoff and flying; once they stream at more than
min_stream_rate_hz they fly the vehicle ("offboard"). If they stop for setpoint_timeout_s: hold
position; hold_before_land_s later: land; disarm_after_touchdown_s after touchdown: disarm (PX4's
COM_OF_LOSS_T, COM_FAIL_ACT_T, COM_DISARM_LAND). Nothing resumes by itself: after a failsafe or a
pilot's hold, setpoints are refused until a 'resume' request.
Every number named here is a field of SafetyConfig, below, and its default the one place the value
lives (sim-host's flags take theirs from it); the geofence and speed limit, which the operator
must know too, come from schemas/vehicle_limits.py.
Times are simulation seconds; every refusal comes back as a Refusal (its reason, and the field at fault).
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, field, replace

import numpy as np

from schemas.vehicle_limits import GEOFENCE_MAX_ENU_M, GEOFENCE_MIN_ENU_M, MAX_SPEED_MPS
from sim_host.control import Target
from sim_host.land_detector import LandDetectorConfig
from sim_host.refusal import Refusal
from sim_host.rotation import Vec

# Why setpoints are blocked until 'resume' (FlightState.blocked, vehicle/status's setpoints_blocked).
BLOCKED_BY_LANDING = "landing"
BLOCKED_BY_PILOT_HOLD = "pilot hold"
BLOCKED_BY_FAILSAFE = "failsafe: setpoints lost"
DOING = {"armed": "armed", "takeoff": "taking off", "flying": "flying", "landing": "landing"}  # in reasons
STREAM_WINDOW_S = 1.0  # the stream is live with more than min_stream_rate_hz setpoints in this window


@dataclass(frozen=True, slots=True)
class SafetyConfig:
    setpoint_timeout_s: float = 1.0
    hold_before_land_s: float = 5.0
    disarm_after_touchdown_s: float = 2.0
    min_stream_rate_hz: float = 2.0
    takeoff_altitude_m: float = 1.5
    # The take-off is done (mode 'flying') once the vehicle holds the take-off altitude: within this
    # of it and this slow, so a pilot streaming from its pose then starts from the altitude itself.
    takeoff_reached_m: float = 0.01
    takeoff_settled_mps: float = 0.1
    landing_speed_mps: float = 0.5
    landing_max_lead_m: float = 0.3  # the descending target stays at most this far below the vehicle
    land_detector: LandDetectorConfig = field(default_factory=LandDetectorConfig)
    stowed_arm_rad: tuple[float, float, float] = (0.0, 0.78, 2.0)  # arm_yaw, arm_pitch, wrist
    geofence_min_enu_m: tuple[float, float, float] = GEOFENCE_MIN_ENU_M
    geofence_max_enu_m: tuple[float, float, float] = GEOFENCE_MAX_ENU_M
    max_speed_mps: float = MAX_SPEED_MPS
    # One commander at a time (sim_host/commander.py): silent this long, another may take command
    # (PX4's data-link loss, COM_DL_LOSS_T).
    commander_silence_s: float = 10.0


@dataclass(frozen=True, slots=True)
class FlightState:
    mode: str
    target: Target
    offboard: bool = False  # flying on the setpoint stream
    failsafe: str = "none"  # one of schemas.messages.FAILSAFES
    failsafe_since_s: float = 0.0
    blocked: str = ""  # why setpoints are refused until 'resume' ('' = they are not)
    last_setpoint_s: float = -np.inf
    recent_setpoints_s: tuple[float, ...] = ()
    touchdown_since_s: float | None = None

    @property
    def motors_on(self) -> bool:
        """Spinning under control; after touchdown in a landing they idle, as on a real autopilot."""
        touched_down = self.mode == "landing" and self.touchdown_since_s is not None
        return self.mode in ("takeoff", "flying", "landing") and not touched_down

    @property
    def armed(self) -> bool:
        return self.mode != "disarmed"


@dataclass(slots=True)  # not frozen: one is made every tick, and a frozen one costs 4x as much to make
class Vehicle:
    """What the safety logic needs to know of the vehicle now."""

    position_enu_m: Vec
    yaw_rad: float
    on_ground: bool  # the land detector's verdict
    velocity_enu_mps: Vec = field(default_factory=lambda: np.zeros(3))


def arm_goal_rad(state: FlightState, commanded_rad: Vec, config: SafetyConfig) -> Vec:
    """The joint targets the arm follows: the pilot's while flying, else the stowed pose."""
    if state.mode == "flying":
        return commanded_rad
    return np.array(config.stowed_arm_rad)


def hold_at(vehicle: Vehicle) -> Target:
    return Target(vehicle.position_enu_m.copy(), np.zeros(3), vehicle.yaw_rad)


def initial_state(vehicle: Vehicle) -> FlightState:
    return FlightState("disarmed", hold_at(vehicle))


def check_setpoint(
    position_enu_m: Iterable[float], velocity_enu_mps: Iterable[float], config: SafetyConfig
) -> Refusal | None:
    """Geofence and speed limit; the refusal when the setpoint is outside them. Plain comparisons,
    not numpy: the sim checks every setpoint that reaches it, thousands a second in a flood."""
    x, y, z = position_enu_m
    (low_x, low_y, low_z), (high_x, high_y, high_z) = config.geofence_min_enu_m, config.geofence_max_enu_m
    if not (low_x <= x <= high_x and low_y <= y <= high_y and low_z <= z <= high_z):
        return Refusal(
            f"{[round(float(p), 2) for p in (x, y, z)]} m is outside the geofence "
            f"{list(config.geofence_min_enu_m)}..{list(config.geofence_max_enu_m)} m",
            "position_enu_m",
        )
    vx, vy, vz = velocity_enu_mps
    if vx * vx + vy * vy + vz * vz > config.max_speed_mps**2:
        speed = math.sqrt(vx * vx + vy * vy + vz * vz)
        return Refusal(
            f"speed {speed:.2f} m/s is above the limit {config.max_speed_mps} m/s", "velocity_enu_mps"
        )
    return None


def check_joint_targets(
    targets_rad: Iterable[float], limits_rad: list[tuple[float, float]], names: tuple[str, ...]
) -> Refusal | None:
    """The refusal when a joint target is outside the model's joint range (targets are not clamped)."""
    for index, (name, value, (low, high)) in enumerate(zip(names, targets_rad, limits_rad, strict=True)):
        if not low <= value <= high:
            return Refusal(
                f"{name} target {value:.3f} rad is outside its range [{low}, {high}] rad",
                f"joint_positions_rad[{index}]",
            )
    return None


def on_request(
    state: FlightState, request: str, vehicle: Vehicle, config: SafetyConfig
) -> tuple[FlightState, Refusal | None]:
    """Apply a pilot's mode request; the second value is the refusal when it is refused."""
    mode = state.mode
    if request == "arm":
        if mode != "disarmed":
            return state, Refusal(
                "arm: vehicle is already armed" + ("" if mode == "armed" else f", {DOING[mode]}")
            )
        if not vehicle.on_ground:
            return state, Refusal("arm: vehicle is not on the ground")
        return FlightState("armed", hold_at(vehicle)), None
    if request == "disarm":
        if mode == "disarmed":
            return state, Refusal("disarm: vehicle is already disarmed")
        if not vehicle.on_ground:
            return state, Refusal(f"disarm: vehicle is {DOING[mode]} and not on the ground, land first")
        return FlightState("disarmed", hold_at(vehicle)), None
    if request == "takeoff":
        return _takeoff(state, vehicle, config)
    if request in STOPS:
        return _stop(state, request, vehicle)
    if request == "resume":
        if mode not in ("flying", "landing") or not state.blocked:
            return state, Refusal(f"resume: nothing to resume ({mode}, setpoints not blocked)")
        return replace(
            state,
            mode="flying",
            target=_here(state, vehicle),
            failsafe="none",
            blocked="",
            touchdown_since_s=None,
        ), None
    return state, Refusal(f"unknown request '{request}'", "request")


# land and hold: the mode each leaves the vehicle in, why setpoints are then blocked, and why it is
# refused while the vehicle lands.
STOPS = {
    "land": ("landing", BLOCKED_BY_LANDING, "vehicle is already landing"),
    "hold": ("flying", BLOCKED_BY_PILOT_HOLD, "vehicle is landing; 'resume' stops the landing and holds"),
}


def _stop(state: FlightState, request: str, vehicle: Vehicle) -> tuple[FlightState, Refusal | None]:
    """land or hold: from the air, where the vehicle is now, with its heading, setpoints blocked."""
    mode, blocked, while_landing = STOPS[request]
    if state.mode == "landing":
        return state, Refusal(f"{request}: {while_landing}")
    if state.mode not in ("takeoff", "flying"):
        return state, Refusal(f"{request}: vehicle is {state.mode}, not in the air")
    return replace(state, mode=mode, target=_here(state, vehicle), offboard=False, blocked=blocked), None


def _here(state: FlightState, vehicle: Vehicle) -> Target:
    """Hold where the vehicle is now, on the heading it was told to keep."""
    return replace(hold_at(vehicle), yaw_rad=state.target.yaw_rad)


def _takeoff(
    state: FlightState, vehicle: Vehicle, config: SafetyConfig
) -> tuple[FlightState, Refusal | None]:
    """Climb takeoff_altitude_m above where the vehicle rests, by itself (PX4's AUTO.TAKEOFF)."""
    if state.mode in ("takeoff", "flying"):
        return state, Refusal(
            f"takeoff: vehicle is already {DOING[state.mode]}; a take-off starts armed on the ground"
        )
    if state.mode != "armed":
        return state, Refusal(f"takeoff: vehicle is {state.mode}, it must be armed on the ground")
    above = vehicle.position_enu_m + np.array([0.0, 0.0, config.takeoff_altitude_m])
    return replace(state, mode="takeoff", target=Target(above, np.zeros(3), vehicle.yaw_rad)), None


def setpoint_refusal(state: FlightState) -> Refusal | None:
    """Why a setpoint cannot be taken in this state, or None: taken in armed, takeoff and flying."""
    if state.blocked:
        return Refusal(f"setpoints blocked: {state.blocked} ({state.mode}); send 'resume' to re-engage")
    if state.mode not in ("armed", "takeoff", "flying"):
        return Refusal(f"vehicle is {state.mode}")
    return None


def on_setpoint(state: FlightState, target: Target, now_s: float, config: SafetyConfig) -> FlightState:
    """A setpoint neither setpoint_refusal() nor check_setpoint() refused, arriving at now_s: it
    counts towards the stream, and once the stream is live (more than min_stream_rate_hz in a
    second) the vehicle flies on it (`offboard`), from armed on the ground too (PX4's offboard
    take-off). Applied iff the result is offboard."""
    recent = (*tuple(t for t in state.recent_setpoints_s if now_s - t < STREAM_WINDOW_S), now_s)
    streaming = state.offboard or len(recent) > config.min_stream_rate_hz * STREAM_WINDOW_S
    if not streaming:  # taken, not flown on: the stream has to prove it is alive first
        return replace(state, last_setpoint_s=now_s, recent_setpoints_s=recent[-10:])
    return replace(
        state,
        last_setpoint_s=now_s,
        recent_setpoints_s=recent[-10:],
        mode="flying",
        target=target,
        offboard=True,
    )


def on_tick(
    state: FlightState, vehicle: Vehicle, now_s: float, dt_s: float, config: SafetyConfig
) -> FlightState:
    """The automatic parts: takeoff completion, link-loss failsafe, landing descent, disarm."""
    if state.mode == "takeoff":
        off_m = float(np.linalg.norm(state.target.position_enu_m - vehicle.position_enu_m))
        speed_mps = float(np.linalg.norm(vehicle.velocity_enu_mps))
        if off_m < config.takeoff_reached_m and speed_mps < config.takeoff_settled_mps:
            return replace(state, mode="flying")
        return state
    if (
        state.mode == "flying"
        and state.offboard
        and now_s - state.last_setpoint_s > config.setpoint_timeout_s
    ):
        target = _here(state, vehicle)
        return replace(
            state,
            target=target,
            offboard=False,
            failsafe="hold",
            failsafe_since_s=now_s,
            blocked=BLOCKED_BY_FAILSAFE,
        )
    if (
        state.failsafe == "hold"
        and state.mode == "flying"
        and now_s - state.failsafe_since_s >= config.hold_before_land_s
    ):
        target = _here(state, vehicle)
        return replace(state, mode="landing", target=target, failsafe="land", failsafe_since_s=now_s)
    if state.mode != "landing":
        return state
    descending = state.target.position_enu_m.copy()
    lowest_m = float(vehicle.position_enu_m[2]) - config.landing_max_lead_m
    descending[2] = max(descending[2] - config.landing_speed_mps * dt_s, lowest_m)
    state = replace(state, target=replace(state.target, position_enu_m=descending))
    if not vehicle.on_ground:
        return replace(state, touchdown_since_s=None)
    since = state.touchdown_since_s if state.touchdown_since_s is not None else now_s
    if now_s - since >= config.disarm_after_touchdown_s:
        return FlightState("disarmed", hold_at(vehicle), failsafe=state.failsafe)
    return replace(state, touchdown_since_s=since)
