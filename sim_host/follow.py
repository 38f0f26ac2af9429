"""Hand following, measured in-process: a pilot's hand path → the operator's shaping → the sim.

The hand is sampled at the operator's 50 Hz, shaped as the operator does before publishing
(`operator_host.limits.ShapedSetpoint` within `Limits`) and each setpoint handed to the sim core
(at once, or after a seeded arrival jitter; no network, no threads, no wall clock), which steps at
1 kHz. So the figures — how far
the setpoints and the vehicle trail the hand, and how far they overshoot where it stops — are
deterministic and hold on any machine. Hand paths are displacements from the hover point, ENU m.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from operator_host.limits import Limits, ShapedSetpoint
from sim_host import scenarios
from sim_host.control import Target
from sim_host.core import CoreConfig
from sim_host.rotation import Vec

HandPath = Callable[[float], Vec]  # hand displacement from the hover point at t_s, ENU m

# The measured manoeuvre: a 0.4 m radius circle in 8 s, then a 0.5 m reach over 1 s.
CIRCLE_RADIUS_M = 0.4
CIRCLE_PERIOD_S = 8.0
STEP_M = 0.5
STEP_DURATION_S = 1.0


@dataclass(frozen=True, slots=True)
class Flight:
    """What a hand-following flight recorded, as displacements from the hover point."""

    setpoint_t_s: Vec  # (n,) when each setpoint was made (and the hand sampled)
    setpoint_enu_m: Vec  # (n, 3)
    vehicle_t_s: Vec  # (m,) every physics tick
    vehicle_enu_m: Vec  # (m, 3)


def fly(
    path: HandPath,
    seconds: float,
    limits: Limits | None = None,
    config: CoreConfig | None = None,
    arrival_jitter_s: float = 0.0,
    seed: int = 0,
) -> Flight:
    """Take off, then follow `path` (from t = 0) for `seconds` of sim time, shaped within `limits`.

    Each setpoint reaches the sim at once, or up to `arrival_jitter_s` later (uniformly, seeded);
    as the daemon does, the sim takes the newest that has arrived at each tick."""
    limits = limits or Limits()
    rng = np.random.default_rng(seed)
    core, hover = scenarios.airborne(config)
    shaped = ShapedSetpoint()
    shaped.reset(hover, 0.0, limits)
    every = round(scenarios.SETPOINT_PERIOD_S / core.dt_s)
    in_flight: list[tuple[int, Target]] = []  # (the tick it arrives at, the setpoint)
    setpoint_t: list[float] = []
    setpoints: list[Vec] = []
    vehicle: list[Vec] = []
    ticks = round(seconds / core.dt_s)
    for tick in range(ticks):
        t_s = tick * core.dt_s
        if tick % every == 0:
            shaped.step_towards(hover + path(t_s), 0.0, scenarios.SETPOINT_PERIOD_S, limits)
            delay_ticks = round(float(rng.uniform(0.0, arrival_jitter_s)) / core.dt_s)
            sent = Target(shaped.position_enu_m.copy(), shaped.feed_forward_mps.copy(), shaped.yaw_rad)
            in_flight.append((tick + delay_ticks, sent))
            setpoint_t.append(t_s)
            setpoints.append(shaped.position_enu_m - hover)
        arrived = [setpoint for due, setpoint in in_flight if due <= tick]
        if arrived:
            in_flight = [(due, setpoint) for due, setpoint in in_flight if due > tick]
            reason = core.setpoint(arrived[-1])
            if reason is not None:
                raise RuntimeError(f"setpoint refused: {reason.reason}")
        core.step()
        vehicle.append(core.state.position_enu_m - hover)
    core.close()
    vehicle_t = np.arange(1, ticks + 1, dtype=float) * core.dt_s
    return Flight(np.array(setpoint_t), np.array(setpoints), vehicle_t, np.array(vehicle))


def lag_s(
    t_s: Vec,
    positions_enu_m: Vec,
    path: HandPath,
    window_s: tuple[float, float],
    max_lag_s: float = 0.3,
    resolution_s: float = 0.001,
) -> float:
    """The time shift that best aligns `positions` with the hand's path (least squares) in `window_s`:
    positive when they trail the hand. Samples are thinned to every 10 ms; shifts step by 1 ms."""
    inside = np.flatnonzero((t_s >= window_s[0]) & (t_s <= window_s[1]))
    thin = inside[:: max(1, round(0.01 / float(np.median(np.diff(t_s)))))]
    times, actual = t_s[thin], positions_enu_m[thin]
    shifts = np.arange(-0.1, max_lag_s + resolution_s / 2, resolution_s)
    errors = [
        float(np.mean(np.sum((actual - np.array([path(t - shift) for t in times])) ** 2, axis=1)))
        for shift in shifts
    ]
    return round(float(shifts[int(np.argmin(errors))]), 6)


def overshoot_m(t_s: Vec, positions_enu_m: Vec, after_s: float, stop_enu_m: Vec, direction: Vec) -> float:
    """How far past `stop_enu_m` along `direction` the positions went after `after_s` (0 if never)."""
    unit = direction / np.linalg.norm(direction)
    beyond = (positions_enu_m[t_s >= after_s] - stop_enu_m) @ unit
    return max(0.0, float(beyond.max()))


def circle_then_reach(
    radius_m: float = CIRCLE_RADIUS_M,
    period_s: float = CIRCLE_PERIOD_S,
    start_s: float = 0.5,
    turns: float = 1.5,
    rest_s: float = 2.0,
    step_m: float = STEP_M,
    step_duration_s: float = STEP_DURATION_S,
) -> HandPath:
    """The hand rests, goes round a horizontal circle (through the hover point, counter-clockwise
    from east) for `turns`, stops dead on it, rests, then reaches `step_m` east in a minimum-jerk
    move over `step_duration_s`, as a hand does."""
    rate_rad_s = 2.0 * math.pi / period_s
    stop_s = start_s + turns * period_s
    reach_s = stop_s + rest_s

    def on_circle(t_s: float) -> Vec:
        angle = rate_rad_s * min(max(t_s - start_s, 0.0), stop_s - start_s)
        return np.array([radius_m * math.sin(angle), radius_m * (1.0 - math.cos(angle)), 0.0])

    def path(t_s: float) -> Vec:
        progress = min(max((t_s - reach_s) / step_duration_s, 0.0), 1.0)
        share = progress**3 * (10.0 - 15.0 * progress + 6.0 * progress**2)
        reached: Vec = on_circle(t_s) + np.array([step_m * share, 0.0, 0.0])
        return reached

    return path


@dataclass(frozen=True, slots=True)
class FollowFigures:
    setpoint_lag_s: float  # behind the hand on the circle, s
    vehicle_lag_s: float  # behind the hand on the circle, s
    stop_setpoint_overshoot_m: float  # past where the hand stopped dead on the circle, along its way
    stop_vehicle_overshoot_m: float
    reach_setpoint_overshoot_m: float  # past the end of the 0.5 m reach
    reach_vehicle_overshoot_m: float


def hand_follow(
    radius_m: float = CIRCLE_RADIUS_M,
    period_s: float = CIRCLE_PERIOD_S,
    limits: Limits | None = None,
    config: CoreConfig | None = None,
    arrival_jitter_s: float = 0.0,
) -> FollowFigures:
    """Fly `circle_then_reach` (three quarters of a turn) and measure it: the lags from the first
    quarter turn on (steady by then), the overshoots of the dead stop and of the reach."""
    start_s, turns, rest_s = 0.5, 0.75, 2.0
    path = circle_then_reach(radius_m, period_s, start_s, turns, rest_s)
    stop_s = start_s + turns * period_s
    reach_s = stop_s + rest_s
    flight = fly(path, reach_s + STEP_DURATION_S + 2.0, limits, config, arrival_jitter_s)
    stopped, reached = path(stop_s), path(reach_s + STEP_DURATION_S)
    heading = stopped - path(stop_s - 0.01)  # the way the hand was going when it stopped
    east = np.array([1.0, 0.0, 0.0])  # the reach's way

    def overshoots(t_s: Vec, positions_enu_m: Vec) -> tuple[float, float]:
        still = t_s < reach_s  # the stop is overshot, if at all, before the reach starts
        return (
            overshoot_m(t_s[still], positions_enu_m[still], stop_s, stopped, heading),
            overshoot_m(t_s, positions_enu_m, reach_s, reached, east),
        )

    window = (start_s + period_s / 4.0, stop_s)
    setpoint_stop, setpoint_reach = overshoots(flight.setpoint_t_s, flight.setpoint_enu_m)
    vehicle_stop, vehicle_reach = overshoots(flight.vehicle_t_s, flight.vehicle_enu_m)
    return FollowFigures(
        lag_s(flight.setpoint_t_s, flight.setpoint_enu_m, path, window),
        lag_s(flight.vehicle_t_s, flight.vehicle_enu_m, path, window),
        setpoint_stop,
        vehicle_stop,
        setpoint_reach,
        vehicle_reach,
    )
