"""Flight modes: which requests and setpoints are accepted in which mode, and what the target is.

disarmed --arm--> armed --takeoff--> takeoff --(reached)--> flying --land--> landing --(touchdown)--> disarmed
A setpoint is accepted when armed, taking off or flying, and puts the vehicle in flying.
Pure: the caller passes in the vehicle's state and gets back the new mode state and any refusal.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from sim_host.control import Target
from sim_host.rotation import Vec

TAKEOFF_ALTITUDE_M = 1.5
TAKEOFF_REACHED_M = 0.1
LANDING_SPEED_MPS = 0.5
TOUCHDOWN_HEIGHT_M = 0.03
TOUCHDOWN_DWELL_S = 1.0
MOTORS_ON = ("takeoff", "flying", "landing")


@dataclass(frozen=True, slots=True)
class FlightState:
    mode: str
    target: Target
    touchdown_since_s: float | None = None

    @property
    def motors_on(self) -> bool:
        return self.mode in MOTORS_ON

    @property
    def armed(self) -> bool:
        return self.mode != "disarmed"


def initial_state(position_enu_m: Vec, yaw_rad: float) -> FlightState:
    return FlightState("disarmed", Target(position_enu_m.copy(), np.zeros(3), yaw_rad))


def _hold_here(position_enu_m: Vec, yaw_rad: float) -> Target:
    return Target(position_enu_m.copy(), np.zeros(3), yaw_rad)


def on_request(
    state: FlightState, request: str, position_enu_m: Vec, yaw_rad: float
) -> tuple[FlightState, str | None]:
    """Apply a mode request; the second value is the reason when it is refused."""
    mode = state.mode
    if request == "arm":
        if mode != "disarmed":
            return state, f"arm refused: already {mode}"
        return FlightState("armed", _hold_here(position_enu_m, yaw_rad)), None
    if request == "disarm":
        if mode not in ("armed", "disarmed"):
            return state, f"disarm refused: vehicle is {mode}, land first"
        return FlightState("disarmed", _hold_here(position_enu_m, yaw_rad)), None
    if request == "takeoff":
        if mode != "armed":
            return state, f"takeoff refused: vehicle is {mode}, must be armed on the ground"
        above = position_enu_m + np.array([0.0, 0.0, TAKEOFF_ALTITUDE_M])
        return FlightState("takeoff", Target(above, np.zeros(3), yaw_rad)), None
    if request == "land":
        if mode not in ("takeoff", "flying"):
            return state, f"land refused: vehicle is {mode}"
        return FlightState("landing", _hold_here(position_enu_m, state.target.yaw_rad)), None
    if request == "hold":
        if mode not in ("takeoff", "flying"):
            return state, f"hold refused: vehicle is {mode}"
        return FlightState("flying", _hold_here(position_enu_m, state.target.yaw_rad)), None
    return state, f"unknown request '{request}'"


def on_setpoint(state: FlightState, target: Target) -> tuple[FlightState, str | None]:
    if state.mode not in ("armed", "takeoff", "flying"):
        return state, f"setpoint refused: vehicle is {state.mode}"
    return FlightState("flying", target), None


def on_tick(
    state: FlightState, position_enu_m: Vec, ground_height_m: float, sim_time_s: float, dt_s: float
) -> FlightState:
    """Advance the automatic parts: takeoff completion, landing descent, touchdown → disarmed."""
    if state.mode == "takeoff":
        if np.linalg.norm(state.target.position_enu_m - position_enu_m) < TAKEOFF_REACHED_M:
            return replace(state, mode="flying")
        return state
    if state.mode != "landing":
        return state
    descending = state.target.position_enu_m.copy()
    descending[2] = max(descending[2] - LANDING_SPEED_MPS * dt_s, ground_height_m - 0.2)
    target = replace(state.target, position_enu_m=descending)
    if position_enu_m[2] - ground_height_m > TOUCHDOWN_HEIGHT_M:
        return replace(state, target=target, touchdown_since_s=None)
    since = state.touchdown_since_s if state.touchdown_since_s is not None else sim_time_s
    if sim_time_s - since >= TOUCHDOWN_DWELL_S:
        return FlightState("disarmed", _hold_here(position_enu_m, state.target.yaw_rad))
    return replace(state, target=target, touchdown_since_s=since)
