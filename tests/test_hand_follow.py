"""Following a pilot's hand: the operator's shaping of a moving target, the sim's reference from the
setpoint stream (acceleration feed-forward, extrapolation), and the two together in-process.

The flight is the deterministic in-process sim (no network, no wall clock), so its figures are
stable on any machine; the bounds leave the margins noted against the measured figures.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from operator_host.limits import Limits, ShapedSetpoint
from sim_host import follow
from sim_host.control import Target
from sim_host.reference import ReferenceConfig, Stream, extrapolated, with_acceleration

DT_S = 0.02
LIMITS = Limits()  # 1 m/s, 2 m/s², target braking factor 2
EAST = np.array([1.0, 0.0, 0.0])
START = np.array([0.0, 0.0, 1.5])
BOX = (np.array([-50.0, -50.0, 0.0]), np.array([50.0, 50.0, 30.0]))


def shaped_run(targets: list[np.ndarray], limits: Limits = LIMITS) -> tuple[np.ndarray, np.ndarray]:
    """Positions and velocities of the shaped setpoint stepped towards each target in turn."""
    shaped = ShapedSetpoint()
    shaped.reset(START, 0.0, limits)
    positions, velocities = [], []
    for target in targets:
        shaped.step_towards(target, 0.0, DT_S, limits)
        positions.append(shaped.position_enu_m.copy())
        velocities.append(shaped.velocity_enu_mps.copy())
    return np.array(positions), np.array(velocities)


def assert_within_limits(
    positions: np.ndarray, velocities: np.ndarray, limits: Limits = LIMITS, from_rest: bool = True
) -> None:
    """Within the speed limit, the acceleration limit and the distance a period at that speed
    goes; `from_rest`: the first velocity counts as a change from standing still."""
    speeds = np.linalg.norm(velocities, axis=1)
    assert speeds.max() <= limits.max_speed_mps + 1e-9
    before = np.zeros((1, 3)) if from_rest else velocities[:1]
    changes = np.linalg.norm(np.diff(velocities, axis=0, prepend=before), axis=1)
    assert changes.max() <= limits.max_acceleration_mps2 * DT_S + 1e-9
    steps = np.linalg.norm(np.diff(positions, axis=0), axis=1)
    assert steps.max() <= limits.max_speed_mps * DT_S + 1e-9


def moving(speed_mps: float, ticks: int) -> list[np.ndarray]:
    return [START + EAST * speed_mps * DT_S * (k + 1) for k in range(ticks)]


@pytest.mark.parametrize("factor", [1.0, 2.0, 4.0])
def test_a_steadily_moving_target_is_trailed_only_by_the_braking_reserve(factor: float) -> None:
    limits = Limits(target_braking_factor=factor)
    speed = 0.3
    targets = moving(speed, 200)
    positions, velocities = shaped_run(targets, limits)
    assert_within_limits(positions, velocities, limits)
    trail_m = float((targets[-1] - positions[-1]) @ EAST)
    # v/2a (1 - 1/factor) behind, less the half period the discrete braking gives back; never ahead.
    expected_m = speed**2 / (2 * limits.max_acceleration_mps2) * (1 - 1 / factor) - speed * DT_S / 2
    assert -1e-6 <= trail_m <= max(expected_m, 0.0) + 1e-3
    assert velocities[-1] == pytest.approx(EAST * speed, abs=1e-6)
    assert trail_m < speed**2 / (2 * limits.max_acceleration_mps2)  # less than the old v/2a lag


@pytest.mark.parametrize("initial_speed_mps", [0.0, 0.8])
def test_a_target_jump_is_a_smooth_move_within_the_limits_and_never_overshot(
    initial_speed_mps: float,
) -> None:
    """A jump of 3 m ahead (a keyboard step), and one back to where the setpoint is while it moves
    (the hand lost: the target holds there); the setpoint brakes and comes back without a jump."""
    approach = moving(initial_speed_mps, 100) if initial_speed_mps else [START] * 10
    shaped = ShapedSetpoint()
    shaped.reset(START, 0.0, LIMITS)
    for target in approach:
        shaped.step_towards(target, 0.0, DT_S, LIMITS)
    jumped = (shaped.position_enu_m + 3.0 * EAST) if not initial_speed_mps else shaped.position_enu_m.copy()
    positions, velocities = [shaped.position_enu_m.copy()], [shaped.velocity_enu_mps.copy()]
    for _ in range(400):
        shaped.step_towards(jumped, 0.0, DT_S, LIMITS)
        positions.append(shaped.position_enu_m.copy())
        velocities.append(shaped.velocity_enu_mps.copy())
    path, speeds = np.array(positions), np.array(velocities)
    assert_within_limits(path, speeds, from_rest=False)
    assert np.allclose(path[-1], jumped, atol=1e-3)
    if not initial_speed_mps:
        assert float(((path - jumped) @ EAST).max()) <= 1e-6  # a still target: no overshoot
    else:  # it was moving on: braking at the limit from 0.8 m/s takes v²/2a = 16 cm, no more
        assert float(((path - jumped) @ EAST).max()) <= 0.8**2 / (2 * 2.0) + 1e-3


def test_a_target_stopping_as_hard_as_the_factor_allows_is_not_overshot_and_a_dead_stop_barely() -> None:
    speed, braking = 0.6, LIMITS.max_acceleration_mps2 * LIMITS.target_braking_factor
    cruise = moving(speed, 100)
    braking_ticks = math.ceil(speed / (braking * DT_S))
    soft = [cruise[-1] + EAST * (speed * t - braking * t * t / 2) for t in DT_S * np.arange(1, braking_ticks)]
    soft_stop = cruise[-1] + EAST * speed**2 / (2 * braking)
    positions, _ = shaped_run(cruise + soft + [soft_stop] * 100)
    # Up to half a period of its speed: its velocity is read from its last period's change, which
    # runs half a period behind once it brakes.
    assert float(((positions - soft_stop) @ EAST).max()) <= speed * DT_S / 2 + 1e-3
    dead_stop = cruise[-1]
    positions, velocities = shaped_run(cruise + [dead_stop] * 100)
    assert_within_limits(positions, velocities)
    assert float(((positions - dead_stop) @ EAST).max()) <= speed**2 / (2 * braking) + 1e-3
    assert np.allclose(positions[-1], dead_stop, atol=1e-3)


def test_the_fence_holds_for_a_moving_target() -> None:
    limits = Limits(geofence_max_enu_m=(45.0, 45.0, 2.0))
    up = np.array([0.0, 0.0, 1.0])
    positions, velocities = shaped_run([START + up * 0.5 * DT_S * k for k in range(300)], limits)
    assert positions[:, 2].max() <= 2.0
    assert positions[-1, 2] == pytest.approx(2.0, abs=1e-3)
    assert_within_limits(positions, velocities, limits)
    with pytest.raises(ValueError, match="target_braking_factor"):
        Limits(target_braking_factor=0.5)


def test_the_acceleration_is_derived_from_successive_velocities_and_steps_get_none() -> None:
    config = ReferenceConfig()
    first, stream = with_acceleration(Target(START, EAST * 0.3, 0.0), 1.0, Stream(), np.zeros(3), config)
    assert not np.any(first.acceleration_enu_mps2)  # nothing to derive it from yet
    second, stream = with_acceleration(Target(START, EAST * 0.34, 0.0), 1.02, stream, np.zeros(3), config)
    assert second.acceleration_enu_mps2 == pytest.approx(EAST * 2.0)
    assert stream.ramp_s == pytest.approx(0.02)
    step, stream = with_acceleration(Target(START, EAST * 1.0, 0.0), 1.04, stream, EAST * 2.0, config)
    assert not np.any(step.acceleration_enu_mps2)  # 33 m/s²: a step in velocity, not a trajectory
    after_gap, _ = with_acceleration(Target(START, EAST * 0.5, 0.0), 2.0, stream, np.zeros(3), config)
    assert not np.any(after_gap.acceleration_enu_mps2)
    own = Target(START, EAST * 1.02, 0.0, EAST * -1.0)
    kept, _ = with_acceleration(own, 1.06, stream, np.zeros(3), config)
    assert kept.acceleration_enu_mps2 == pytest.approx(EAST * -1.0)


def test_the_reference_moves_on_between_setpoints_and_a_still_one_does_not() -> None:
    config = ReferenceConfig()
    still = Target(START, np.zeros(3), 0.3)
    _, arrived = with_acceleration(still, 1.0, Stream(), np.zeros(3), config)
    assert extrapolated(still, 0.015, arrived, config, *BOX) is still
    # Accelerating from 0 to 2 m/s² over the 20 ms ramp: the position is the velocity's integral.
    _, before = with_acceleration(Target(START, EAST * 0.3, 0.0), 0.0, Stream(), np.zeros(3), config)
    sent = Target(START, EAST * 0.3, 0.0, EAST * 2.0)
    setpoint, stream = with_acceleration(sent, 0.02, before, np.zeros(3), config)
    assert stream.ramp_s == pytest.approx(0.02) and not stream.still
    times = np.arange(0.0, 0.05, 0.001)
    refs = [extrapolated(setpoint, t, stream, config, *BOX) for t in times]
    positions = np.array([r.position_enu_m for r in refs])
    velocities = np.array([r.velocity_enu_mps for r in refs])
    accelerations = np.array([r.acceleration_enu_mps2 for r in refs])
    assert accelerations[10] == pytest.approx(EAST * 1.0) and accelerations[30] == pytest.approx(EAST * 2.0)
    integrated = START + np.cumsum((velocities[1:] + velocities[:-1]) / 2 * 0.001, axis=0)
    assert positions[1:] == pytest.approx(integrated, abs=1e-6)  # trapezoids on a parabola
    assert velocities[1:] - velocities[:-1] == pytest.approx(
        (accelerations[1:] + accelerations[:-1]) / 2 * 0.001, abs=1e-9
    )
    stalled = extrapolated(setpoint, 0.5, stream, config, *BOX)  # past the horizon: resting there
    assert not np.any(stalled.velocity_enu_mps) and not np.any(stalled.acceleration_enu_mps2)
    horizon = extrapolated(setpoint, config.horizon_s - 1e-9, stream, config, *BOX)
    assert stalled.position_enu_m == pytest.approx(horizon.position_enu_m, abs=1e-6)
    near_fence = Target(np.array([49.99, 0.0, 1.5]), EAST * 1.0, 0.0)
    _, moving_on = with_acceleration(near_fence, 0.0, Stream(), np.zeros(3), config)
    fenced = extrapolated(near_fence, 0.05, moving_on, config, *BOX)
    assert fenced.position_enu_m[0] == 50.0


def test_the_vehicle_follows_a_hand_on_a_circle_within_80_ms_and_overshoots_less_than_before() -> None:
    """The pilot's 0.4 m circle in 8 s, a dead stop on it, then a 0.5 m reach over 1 s.

    Measured: setpoints 29 ms and vehicle 29 ms behind the hand (before: 58 and 136 ms); past the
    dead stop the setpoint goes 12.3 mm (before 3.2) and the vehicle 30.5 mm (before 36.4); past
    the reach 0.0 and 18.9 mm (before 4.1 and 59.1). The 80 ms goal is for the whole chain with the
    headset; in-process there is no tracking or network delay, so 29 ms leaves ~50 ms for them.
    """
    figures = follow.hand_follow()
    assert 0.0 <= figures.setpoint_lag_s <= 0.04
    assert 0.0 <= figures.vehicle_lag_s <= 0.08
    speed_mps = 2 * math.pi * follow.CIRCLE_RADIUS_M / follow.CIRCLE_PERIOD_S
    dead_stop_m = speed_mps**2 / (2 * LIMITS.max_acceleration_mps2 * LIMITS.target_braking_factor)
    assert figures.stop_setpoint_overshoot_m <= dead_stop_m + 0.002
    assert figures.stop_vehicle_overshoot_m <= 0.035  # before: 36.4 mm
    assert figures.reach_setpoint_overshoot_m <= 0.002
    assert figures.reach_vehicle_overshoot_m <= 0.03  # before: 59.1 mm


@pytest.mark.parametrize("step_m", [0.1, 0.5, 1.0])
def test_a_keyboard_nudge_arrives_without_overshoot(step_m: float) -> None:
    """A target that jumps (a keyboard step) is flown without the velocity fed forward: the vehicle
    arrives on its own damping. Measured: 0.4, 0.3, 0.3 % past (fed forward: 31, 10.5, 3.3 %),
    within 5 % of the step after 1.3, 1.7, 2.0 s."""
    jump_s = 0.5

    def nudge(t_s: float) -> np.ndarray:
        return EAST * (step_m if t_s >= jump_s else 0.0)

    flight = follow.fly(nudge, jump_s + 4.0)
    along_m = flight.vehicle_enu_m @ EAST
    assert along_m.max() - step_m <= 0.03 * step_m, f"{100 * (along_m.max() / step_m - 1):.1f} % past"
    outside = np.flatnonzero(np.abs(along_m - step_m) > 0.05 * step_m)
    assert flight.vehicle_t_s[outside[-1]] - jump_s < 3.0  # and it gets there
