"""Scripted flights of the sim, and the figures they measure (used by tests, sim-bench and
`sim-host --scenario`).

A flight is a generator that gives the core one tick's commands, then yields; whoever plays it
steps the core once per yield: play() in process (the figures), or sim-host's loop, publishing as
it flies. Setpoints stream every 20 ms of sim time, as the operator's default 50 Hz; nothing here
touches the network or the wall clock, so every figure is deterministic.
"""

from __future__ import annotations

from collections.abc import Callable, Generator, Sequence
from dataclasses import dataclass, field
from typing import TypeVar

import numpy as np

from sim_host.control import Target
from sim_host.core import CoreConfig, SimCore
from sim_host.rotation import Vec

SETPOINT_PERIOD_S = 0.02
STEP_FLIGHT_S = 5.0  # how long the lateral step is flown and measured
HOVER_SCENARIO_S = 10.0  # how long `--scenario hover` hovers after taking off


def hover_target(position: Vec | list[float], yaw_rad: float = 0.0) -> Target:
    return Target(np.array(position, dtype=float), np.zeros(3), yaw_rad)


R = TypeVar("R")
Flight = Generator[None, None, R]  # yields once per tick, after giving the core that tick's commands


class ScenarioError(RuntimeError):
    """The sim refused a scripted command (a geofence or a mode that does not allow it)."""


def hold(core: SimCore, seconds: float, target: Target | None = None) -> Flight[None]:
    """`seconds` of ticks streaming `target` (if any) every 20 ms."""
    every = round(SETPOINT_PERIOD_S / core.dt_s)
    for tick in range(round(seconds / core.dt_s)):
        if target is not None and tick % every == 0:
            refusal = core.setpoint(target)
            if refusal is not None:
                raise ScenarioError(f"setpoint refused: {refusal.reason}")
        yield


def play(core: SimCore, flight: Flight[R], each_tick: Callable[[SimCore], None] | None = None) -> R:
    """Fly `flight` in process, stepping the core once for each tick it yields; what it returns."""
    while True:
        try:
            next(flight)
        except StopIteration as done:
            result: R = done.value
            return result
        core.step()
        if each_tick is not None:
            each_tick(core)


def run(
    core: SimCore,
    seconds: float,
    target: Target | None = None,
    each_tick: Callable[[SimCore], None] | None = None,
) -> None:
    """Step for `seconds` of sim time, streaming `target` (if any) every 20 ms."""
    play(core, hold(core, seconds, target), each_tick)


def take_off(core: SimCore, settle_s: float = 5.0) -> Flight[Vec]:
    """Arm, take off and settle, then fly on the setpoint stream where it hovers (returned)."""
    for request in ("arm", "takeoff"):
        refusal = core.request_mode(request)
        if refusal is not None:
            raise ScenarioError(refusal.reason)
    yield from hold(core, settle_s)
    hover = core.state.position_enu_m.copy()
    yield from hold(core, 0.1, hover_target(hover))
    return hover


def airborne(config: CoreConfig | None = None, settle_s: float = 5.0) -> tuple[SimCore, Vec]:
    """A core that took off, settled, and flies on the setpoint stream; and where it hovers."""
    core = SimCore(config or CoreConfig())
    return core, play(core, take_off(core, settle_s))


def tilt_deg(core: SimCore) -> float:
    x, y, _, _ = core.state.orientation_xyzw
    return float(np.degrees(np.arccos(np.clip(1 - 2 * (x * x + y * y), -1.0, 1.0))))


def hover_rms_m(seconds: float = 10.0, config: CoreConfig | None = None) -> float:
    core, hover = airborne(config)
    errors: list[float] = []
    run(
        core,
        seconds,
        hover_target(hover),
        lambda c: errors.append(float(np.linalg.norm(c.state.position_enu_m - hover))),
    )
    core.close()
    return float(np.sqrt(np.mean(np.square(errors))))


@dataclass(frozen=True, slots=True)
class StepFigures:
    rise_95_s: float
    overshoot: float  # fraction of the step
    steady_state_error_m: float
    altitude_deviation_m: float


def step_figures(x_m: Sequence[float], z_m: Sequence[float], step_m: float, dt_s: float) -> StepFigures:
    """The figures of a step along x from the offsets from hover after each tick: x along the step,
    z in altitude (any simulator's, so that the peers in sim-bench are measured alike)."""
    xs = np.array(x_m) / step_m
    return StepFigures(
        float((np.argmax(xs >= 0.95) + 1) * dt_s),
        float(xs.max() - 1.0),
        float(abs(x_m[-1] - step_m)),
        float(np.abs(np.array(z_m)).max()),
    )


def fly_lateral_step(
    core: SimCore, hover: Vec, step_m: float, seconds: float = STEP_FLIGHT_S
) -> tuple[list[float], list[float]]:
    """Stream the setpoint `step_m` along x from `hover`: the x and z offsets from hover each tick."""
    x: list[float] = []
    z: list[float] = []

    def record(c: SimCore) -> None:
        x.append(float(c.state.position_enu_m[0] - hover[0]))
        z.append(float(c.state.position_enu_m[2] - hover[2]))

    play(core, step(core, hover, step_m, seconds), record)
    return x, z


def step(core: SimCore, hover: Vec, step_m: float = 1.0, seconds: float = STEP_FLIGHT_S) -> Flight[None]:
    """From hovering at `hover`, a step of `step_m` along x, held `seconds`."""
    yield from hold(core, seconds, hover_target(hover + np.array([step_m, 0.0, 0.0])))


def lateral_step(step_m: float = 1.0, config: CoreConfig | None = None) -> StepFigures:
    core, hover = airborne(config)
    x, z = fly_lateral_step(core, hover, step_m)
    core.close()
    return step_figures(x, z, step_m, core.dt_s)


@dataclass(frozen=True, slots=True)
class SweepFigures:
    max_excursion_m: float
    max_tilt_deg: float


def arm_sweep(yaw_rate_rad_s: float = 1.0, config: CoreConfig | None = None) -> SweepFigures:
    """Yaw the arm through a full turn at yaw_rate, then pitch it to +45° and -45°, hovering."""
    core, hover = airborne(config)
    excursion: list[float] = []
    tilt: list[float] = []

    def record(c: SimCore) -> None:
        excursion.append(float(np.linalg.norm(c.state.position_enu_m - hover)))
        tilt.append(tilt_deg(c))

    for yaw_rad in np.arange(0.0, 2 * np.pi, yaw_rate_rad_s * SETPOINT_PERIOD_S):
        core.arm_command(np.array([yaw_rad, 0.0, 0.0]), False)
        run(core, SETPOINT_PERIOD_S, hover_target(hover), record)
    for pitch_rad in (0.785, -0.785, 0.0):
        core.arm_command(np.array([0.0, pitch_rad, 0.0]), False)
        run(core, 2.0, hover_target(hover), record)
    core.close()
    return SweepFigures(max(excursion), max(tilt))


@dataclass(frozen=True, slots=True)
class PickAndPlaceFigures:
    grasped: bool
    ends_in_zone: bool
    final_position_enu_m: tuple[float, ...]
    altitude_dip_m: float
    recovery_s: float  # after the lift, until the altitude stays within 1 cm


@dataclass(slots=True)
class PickAndPlaceLog:
    """What a pick-and-place flight saw, for its figures."""

    grasped: bool = False
    lift_errors_m: list[float] = field(default_factory=list)  # target - altitude, each 20 ms of the lift
    settle_errors_m: list[float] = field(default_factory=list)  # |altitude - lifted|, each tick after


def pick_and_place_flight(
    core: SimCore, log: PickAndPlaceLog, object_name: str = "payload", zone_name: str = "drop_zone"
) -> Flight[None]:
    """From hovering: fly above the object, descend, grasp, climb, fly to the zone, release it there."""
    world = core.world_description
    payload, zone = world.body(object_name), world.zone(zone_name)
    above = np.array([payload.position_enu_m[0], payload.position_enu_m[1], 1.5])
    grasp_z = payload.position_enu_m[2] + 0.35  # fingertips just above the table top
    core.arm_command(np.zeros(3), False)
    yield from hold(core, 5.0, hover_target(above))
    for z in np.linspace(above[2], grasp_z, 50):  # descend over 2 s
        yield from hold(core, 0.04, hover_target([above[0], above[1], z]))
    at_grasp = np.array([above[0], above[1], grasp_z])
    yield from hold(core, 2.0, hover_target(at_grasp))
    core.arm_command(np.zeros(3), True)
    yield from hold(core, 1.0, hover_target(at_grasp))
    log.grasped = core.physics.grasped == object_name
    # Lift 0.5 m at 0.25 m/s (with velocity feed-forward, so without a load it tracks exactly):
    # the dip is how far the load pulls the vehicle below the lifting target.
    lift_speed_mps, lift_m = 0.25, 0.5
    for tick in range(round(lift_m / lift_speed_mps / SETPOINT_PERIOD_S)):
        z = at_grasp[2] + lift_speed_mps * SETPOINT_PERIOD_S * (tick + 1)
        lifting = Target(np.array([at_grasp[0], at_grasp[1], z]), np.array([0.0, 0.0, lift_speed_mps]), 0.0)
        yield from hold(core, SETPOINT_PERIOD_S, lifting)
        log.lift_errors_m.append(z - float(core.state.position_enu_m[2]))
    lifted = at_grasp + np.array([0.0, 0.0, lift_m])
    for _ in hold(core, 3.0, hover_target(lifted)):
        yield
        log.settle_errors_m.append(abs(float(core.state.position_enu_m[2]) - lifted[2]))
    drop = np.array([zone.center_enu_m[0], zone.center_enu_m[1], 1.0])
    yield from hold(core, 6.0, hover_target(drop))
    core.arm_command(np.zeros(3), False)
    yield from hold(core, 3.0, hover_target(drop))


def pick_and_place(
    object_name: str = "payload", zone_name: str = "drop_zone", config: CoreConfig | None = None
) -> PickAndPlaceFigures:
    """Fly above the object, descend, grasp, climb, fly to the zone and release it there."""
    core, _ = airborne(config)
    log = PickAndPlaceLog()
    play(core, pick_and_place_flight(core, log, object_name, zone_name))
    zone = core.world_description.zone(zone_name)
    final = next(o for o in core.objects() if o.name == object_name).position_enu_m
    core.close()
    off = [i for i, e in enumerate(log.settle_errors_m) if e > 0.01]
    return PickAndPlaceFigures(
        log.grasped,
        zone.contains((float(final[0]), float(final[1]), float(final[2]))) and final[2] < 0.1,
        tuple(final.tolist()),
        max(log.lift_errors_m),
        (off[-1] + 1) * core.dt_s if off else 0.0,
    )


def _hover_scenario(core: SimCore) -> Flight[None]:
    hover = yield from take_off(core)
    yield from hold(core, HOVER_SCENARIO_S, hover_target(hover))


def _step_scenario(core: SimCore) -> Flight[None]:
    hover = yield from take_off(core)
    yield from step(core, hover)


def _pick_and_place_scenario(core: SimCore) -> Flight[None]:
    yield from take_off(core)
    yield from pick_and_place_flight(core, PickAndPlaceLog())


# `sim-host --scenario NAME`: each takes off from where the sim starts, flies, and ends.
SCENARIOS: dict[str, Callable[[SimCore], Flight[None]]] = {
    "hover": _hover_scenario,
    "step": _step_scenario,
    "pick-and-place": _pick_and_place_scenario,
}
