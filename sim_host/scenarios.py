"""Scripted flights of the in-process sim that measure its figures (used by tests and sim-bench).

Setpoints stream every 20 ms of sim time, as the operator's default 50 Hz; nothing here touches the
network or the wall clock, so every figure is deterministic.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from sim_host.control import Target
from sim_host.core import CoreConfig, SimCore
from sim_host.rotation import Vec

SETPOINT_PERIOD_S = 0.02
STEP_FLIGHT_S = 5.0  # how long the lateral step is flown and measured


def hover_target(position: Vec | list[float], yaw_rad: float = 0.0) -> Target:
    return Target(np.array(position, dtype=float), np.zeros(3), yaw_rad)


def run(
    core: SimCore,
    seconds: float,
    target: Target | None = None,
    each_tick: Callable[[SimCore], None] | None = None,
) -> None:
    """Step for `seconds` of sim time, streaming `target` (if any) every 20 ms."""
    every = round(SETPOINT_PERIOD_S / core.dt_s)
    for tick in range(round(seconds / core.dt_s)):
        if target is not None and tick % every == 0:
            reason = core.setpoint(target)
            if reason is not None:
                raise RuntimeError(f"setpoint refused: {reason.reason}")
        core.step()
        if each_tick is not None:
            each_tick(core)


def airborne(config: CoreConfig | None = None, settle_s: float = 5.0) -> tuple[SimCore, Vec]:
    """A core that took off, settled, and flies on the setpoint stream; and where it hovers."""
    core = SimCore(config or CoreConfig())
    for request in ("arm", "takeoff"):
        refusal = core.request_mode(request)
        if refusal is not None:
            raise RuntimeError(refusal.reason)
    run(core, settle_s)
    hover = core.state.position_enu_m.copy()
    run(core, 0.1, hover_target(hover))
    return core, hover


def tilt_deg(core: SimCore) -> float:
    x, y, _, _ = core.state.orientation_xyzw
    return float(np.degrees(np.arccos(np.clip(1 - 2 * (x * x + y * y), -1.0, 1.0))))


def hover_rms_m(seconds: float = 10.0) -> float:
    core, hover = airborne()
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

    run(core, seconds, hover_target(hover + np.array([step_m, 0.0, 0.0])), record)
    return x, z


def lateral_step(step_m: float = 1.0) -> StepFigures:
    core, hover = airborne()
    x, z = fly_lateral_step(core, hover, step_m)
    core.close()
    return step_figures(x, z, step_m, core.dt_s)


@dataclass(frozen=True, slots=True)
class SweepFigures:
    max_excursion_m: float
    max_tilt_deg: float


def arm_sweep(yaw_rate_rad_s: float = 1.0) -> SweepFigures:
    """Yaw the arm through a full turn at yaw_rate, then pitch it to +45° and -45°, hovering."""
    core, hover = airborne()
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


def pick_and_place(object_name: str = "payload", zone_name: str = "drop_zone") -> PickAndPlaceFigures:
    """Fly above the object, descend, grasp, climb, fly to the zone and release it there."""
    core, _ = airborne()
    world = core.world_description
    payload, zone = world.body(object_name), world.zone(zone_name)
    above = np.array([payload.position_enu_m[0], payload.position_enu_m[1], 1.5])
    grasp_z = payload.position_enu_m[2] + 0.35  # fingertips just above the table top
    core.arm_command(np.zeros(3), False)
    run(core, 5.0, hover_target(above))
    for z in np.linspace(above[2], grasp_z, 50):  # descend over 2 s
        run(core, 0.04, hover_target([above[0], above[1], z]))
    at_grasp = np.array([above[0], above[1], grasp_z])
    run(core, 2.0, hover_target(at_grasp))
    core.arm_command(np.zeros(3), True)
    run(core, 1.0, hover_target(at_grasp))
    grasped = core.physics.grasped == object_name
    # Lift 0.5 m at 0.25 m/s (with velocity feed-forward, so without a load it tracks exactly):
    # the dip is how far the load pulls the vehicle below the lifting target.
    lift_speed_mps, lift_m = 0.25, 0.5
    errors: list[float] = []
    for tick in range(round(lift_m / lift_speed_mps / SETPOINT_PERIOD_S)):
        z = at_grasp[2] + lift_speed_mps * SETPOINT_PERIOD_S * (tick + 1)
        lifting = Target(np.array([at_grasp[0], at_grasp[1], z]), np.array([0.0, 0.0, lift_speed_mps]), 0.0)
        run(core, SETPOINT_PERIOD_S, lifting)
        errors.append(z - float(core.state.position_enu_m[2]))
    lifted = at_grasp + np.array([0.0, 0.0, lift_m])
    settle: list[float] = []
    run(
        core,
        3.0,
        hover_target(lifted),
        lambda c: settle.append(abs(float(c.state.position_enu_m[2]) - lifted[2])),
    )
    off = [i for i, e in enumerate(settle) if e > 0.01]
    drop = np.array([zone.center_enu_m[0], zone.center_enu_m[1], 1.0])
    run(core, 6.0, hover_target(drop))
    core.arm_command(np.zeros(3), False)
    run(core, 3.0, hover_target(drop))
    final = next(o for o in core.objects() if o.name == object_name).position_enu_m
    core.close()
    return PickAndPlaceFigures(
        grasped,
        zone.contains((float(final[0]), float(final[1]), float(final[2]))) and final[2] < 0.1,
        tuple(final.tolist()),
        max(errors),
        (off[-1] + 1) * core.dt_s if off else 0.0,
    )
