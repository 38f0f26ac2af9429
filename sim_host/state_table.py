"""The flight-mode state machine as a table, made by running safety.py's pure functions over every
state x request or event: `python -m sim_host.state_table` prints the table in schemas/README.md,
and a test keeps the document in step with the code.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from schemas.messages import MODE_REQUESTS, ModeCommand, Setpoint
from sim_host import safety
from sim_host.control import Target
from sim_host.refusal import Refusal
from sim_host.safety import FlightState, SafetyConfig, Vehicle

BEGIN = "<!-- generated state table: python -m sim_host.state_table -->"
END = "<!-- end of generated state table -->"
NOW_S = 100.0  # the representative states' clock: the newest setpoint, failsafe or touchdown was now
TICK_S = 0.001  # one physics tick at the default 1 kHz
SETPOINT_PERIOD_S = 0.02  # the operator's default 50 Hz
STREAMED_SETPOINTS = 3  # more than min_stream_rate_hz within a second
GROUND = Vehicle(np.array([0.0, 0.0, 0.33]), 0.0, on_ground=True)
AIR = Vehicle(np.array([0.0, 0.0, 1.83]), 0.0, on_ground=False)
CLIMBING = Vehicle(
    np.array([0.0, 0.0, 1.0]), 0.0, on_ground=False, velocity_enu_mps=np.array([0.0, 0.0, 0.8])
)


@dataclass(frozen=True, slots=True)
class Situation:
    """A state of the machine and the vehicle in it (where it is, whether it rests on something)."""

    state: FlightState
    vehicle: Vehicle


Outcome = tuple[FlightState, Refusal | None]


@dataclass(frozen=True, slots=True)
class Event:
    name: str
    key: str  # the command key whose refusal this event can be, '' for the sim's own events
    applies: Callable[[Situation], bool]
    happen: Callable[[Situation, SafetyConfig], Outcome]


def name_of(state: FlightState) -> str:
    """The table's name of a state; ValueError for a state the table does not know (a test runs
    every state x event, so a transition to an unnamed state fails it)."""
    if state.mode in ("disarmed", "armed", "takeoff"):
        return state.mode
    if state.mode == "landing":
        name = "landing, failsafe" if state.failsafe == "land" else "landing"
        return f"{name}, touched down" if state.touchdown_since_s is not None else name
    flying = {
        (True, ""): "flying on the stream",
        (False, ""): "flying, hovering",
        (False, safety.BLOCKED_BY_PILOT_HOLD): "flying, pilot's hold",
        (False, safety.BLOCKED_BY_FAILSAFE): "flying, failsafe hold",
    }
    flying_name = flying.get((state.offboard, state.blocked)) if state.mode == "flying" else None
    if flying_name is None:
        raise ValueError(f"a state the table does not name: {state}")
    return flying_name


def situations() -> list[Situation]:
    """Every state the machine can be in, as its pure functions make them, at NOW_S."""
    rest, hover = safety.hold_at(GROUND), safety.hold_at(AIR)
    above = Target(
        GROUND.position_enu_m + np.array([0.0, 0.0, SafetyConfig().takeoff_altitude_m]), np.zeros(3), 0.0
    )
    streamed = tuple(NOW_S - SETPOINT_PERIOD_S * n for n in reversed(range(STREAMED_SETPOINTS)))
    flying = FlightState("flying", hover, last_setpoint_s=NOW_S, recent_setpoints_s=streamed)
    lost = replace(flying, failsafe="hold", failsafe_since_s=NOW_S, blocked=safety.BLOCKED_BY_FAILSAFE)
    landing = FlightState("landing", hover, blocked=safety.BLOCKED_BY_LANDING)
    failsafe_landing = replace(lost, mode="landing", failsafe="land")
    return [
        Situation(FlightState("disarmed", rest), GROUND),
        Situation(FlightState("armed", rest), GROUND),
        Situation(FlightState("takeoff", above), CLIMBING),
        Situation(FlightState("flying", hover), AIR),
        Situation(replace(flying, offboard=True), AIR),
        Situation(replace(flying, blocked=safety.BLOCKED_BY_PILOT_HOLD), AIR),
        Situation(replace(lost, last_setpoint_s=NOW_S - 1.0), AIR),
        Situation(landing, AIR),
        Situation(replace(landing, touchdown_since_s=NOW_S), GROUND),
        Situation(failsafe_landing, AIR),
        Situation(replace(failsafe_landing, touchdown_since_s=NOW_S), GROUND),
    ]


def _request(request: str) -> Callable[[Situation, SafetyConfig], Outcome]:
    def happen(situation: Situation, config: SafetyConfig) -> Outcome:
        return safety.on_request(situation.state, request, situation.vehicle, config)

    return happen


def _setpoints(count: int) -> Callable[[Situation, SafetyConfig], Outcome]:
    """`count` setpoints 20 ms apart, each checked first as the sim does (the first refusal ends it)."""

    def happen(situation: Situation, config: SafetyConfig) -> Outcome:
        state = situation.state
        goal = Target(situation.vehicle.position_enu_m + np.array([0.5, 0.0, 0.5]), np.zeros(3), 0.0)
        for n in range(1, count + 1):
            refusal = safety.setpoint_refusal(state)
            if refusal is not None:
                return state, refusal
            state = safety.on_setpoint(state, goal, NOW_S + SETPOINT_PERIOD_S * n, config)
        return state, None

    return happen


def _tick(
    vehicle: Callable[[Situation], Vehicle], since_s: Callable[[FlightState, SafetyConfig], float]
) -> Callable[[Situation, SafetyConfig], Outcome]:
    """One tick of the sim's own rules, `since_s` after the state's clock, with this vehicle."""

    def happen(situation: Situation, config: SafetyConfig) -> Outcome:
        state = situation.state
        return safety.on_tick(state, vehicle(situation), since_s(state, config), TICK_S, config), None

    return happen


def _setpoints_stop(state: FlightState, config: SafetyConfig) -> float:
    newest_s = state.last_setpoint_s if math.isfinite(state.last_setpoint_s) else NOW_S
    return newest_s + config.setpoint_timeout_s + TICK_S


def _failsafe_lasts(state: FlightState, config: SafetyConfig) -> float:
    return state.failsafe_since_s + config.hold_before_land_s + TICK_S


def _on_the_ground_for(state: FlightState, config: SafetyConfig) -> float:
    since_s = state.touchdown_since_s if state.touchdown_since_s is not None else NOW_S
    return since_s + config.disarm_after_touchdown_s + TICK_S


def _at_target(situation: Situation) -> Vehicle:
    return replace(
        situation.vehicle, position_enu_m=situation.state.target.position_enu_m, velocity_enu_mps=np.zeros(3)
    )


def _touching_down(situation: Situation) -> Vehicle:
    return replace(situation.vehicle, on_ground=True, velocity_enu_mps=np.zeros(3))


def _unchanged(situation: Situation) -> Vehicle:
    return situation.vehicle


def _now(_state: FlightState, _config: SafetyConfig) -> float:
    return NOW_S + TICK_S


def _in_failsafe_hold(situation: Situation) -> bool:
    return situation.state.failsafe == "hold"


def _always(_situation: Situation) -> bool:
    return True


def _in_the_air(situation: Situation) -> bool:
    return not situation.vehicle.on_ground


def _on_the_ground(situation: Situation) -> bool:
    return situation.vehicle.on_ground


def events() -> list[Event]:
    """Every request, the setpoints, and the sim's own events (each where it can happen)."""
    always, unchanged, now = _always, _unchanged, _now
    requests = [Event(f"`{r}` request", ModeCommand.KEY, always, _request(r)) for r in MODE_REQUESTS]
    return [
        *requests,
        Event("one setpoint", Setpoint.KEY, always, _setpoints(1)),
        Event("setpoints streaming (3 within 1 s)", Setpoint.KEY, always, _setpoints(STREAMED_SETPOINTS)),
        Event("no setpoint for 1 s", "", always, _tick(unchanged, _setpoints_stop)),
        Event("5 s into the failsafe hold", "", _in_failsafe_hold, _tick(unchanged, _failsafe_lasts)),
        Event("holding its target (within 1 cm, < 0.1 m/s)", "", _in_the_air, _tick(_at_target, now)),
        Event("touchdown (the land detector)", "", _in_the_air, _tick(_touching_down, now)),
        Event("2 s on the ground", "", _on_the_ground, _tick(unchanged, _on_the_ground_for)),
    ]


def rows(config: SafetyConfig | None = None) -> list[tuple[str, str, str, str]]:
    """(state, request or event, resulting state, refusal) for every request and setpoint event in
    every state, and every other event where it changes the state."""
    config = config or SafetyConfig()
    table = []
    for situation in situations():
        before = name_of(situation.state)
        for event in events():
            if not event.applies(situation):
                continue
            after, refusal = event.happen(situation, config)
            if refusal is not None:
                table.append((before, event.name, "(unchanged)", refusal.text(event.key)))
            elif event.key == Setpoint.KEY and not after.offboard:
                table.append((before, event.name, f"{name_of(after)} (taken, not flown on)", ""))
            elif event.key or name_of(after) != before:
                table.append((before, event.name, name_of(after), ""))
    return table


def generated_table() -> str:
    lines = [BEGIN, "", "| state | request or event | becomes | refused with |", "| --- | --- | --- | --- |"]
    lines += [
        f"| {state} | {event} | {after} | {f'`{refusal}`' if refusal else ''} |"
        for state, event, after, refusal in rows()
    ]
    return "\n".join([*lines, "", END])


if __name__ == "__main__":
    print(generated_table())
