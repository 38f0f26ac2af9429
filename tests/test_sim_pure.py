"""sim_host's pure parts: rotations, the first controller, flight modes."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim_host import modes
from sim_host.control import GRAVITY_MPS2, BaseState, Gains, Target, control_wrench
from sim_host.rotation import matrix_from_quaternion, yaw_of

LEVEL = np.array([0.0, 0.0, 0.0, 1.0])


def state(position: list[float], q_xyzw: np.ndarray = LEVEL, omega: list[float] | None = None) -> BaseState:
    return BaseState(np.array(position, float), np.zeros(3), q_xyzw, np.array(omega or [0.0, 0.0, 0.0]))


def test_quaternion_to_matrix_rotates_body_x_to_the_heading() -> None:
    yaw = 0.7
    q = np.array([0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2)])
    assert np.allclose(matrix_from_quaternion(q) @ [1, 0, 0], [math.cos(yaw), math.sin(yaw), 0])
    assert yaw_of(q) == pytest.approx(yaw)


def test_hovering_at_the_target_needs_exactly_the_weight() -> None:
    wrench = control_wrench(
        state([1, 2, 3]),
        Target(np.array([1.0, 2, 3]), np.zeros(3), 0.0),
        2.62,
        np.array([0.011, 0.015, 0.021]),
        Gains(),
    )
    assert np.allclose(wrench.force_enu_n, [0, 0, 2.62 * GRAVITY_MPS2])
    assert np.allclose(wrench.torque_enu_nm, 0)


def test_force_is_clamped_to_the_rotor_limit_and_never_pulls_down() -> None:
    far_below = control_wrench(
        state([0, 0, 100]), Target(np.zeros(3), np.zeros(3), 0.0), 2.62, np.ones(3) * 0.01, Gains()
    )
    assert far_below.force_enu_n[2] == 0.0
    far_above = control_wrench(
        state([0, 0, 0]),
        Target(np.array([0, 0, 100.0]), np.zeros(3), 0.0),
        2.62,
        np.ones(3) * 0.01,
        Gains(),
    )
    assert np.linalg.norm(far_above.force_enu_n) == pytest.approx(Gains().max_force_n)


def test_attitude_law_turns_toward_the_commanded_yaw() -> None:
    wrench = control_wrench(
        state([0, 0, 1]),
        Target(np.array([0, 0, 1.0]), np.zeros(3), 0.3),
        2.62,
        np.array([0.011, 0.015, 0.021]),
        Gains(),
    )
    assert wrench.torque_enu_nm[2] > 0 and abs(wrench.torque_enu_nm[0]) < 1e-12


def test_body_rate_is_damped() -> None:
    wrench = control_wrench(
        state([0, 0, 1], omega=[1.0, 0, 0]),
        Target(np.array([0, 0, 1.0]), np.zeros(3), 0.0),
        2.62,
        np.array([0.011, 0.015, 0.021]),
        Gains(),
    )
    assert wrench.torque_enu_nm[0] < 0


GROUND = np.array([0.0, 0.0, 0.2])


def test_mode_sequence_arm_takeoff_fly_land_disarm() -> None:
    flight = modes.initial_state(GROUND, 0.0)
    assert not flight.armed and not flight.motors_on
    flight, reason = modes.on_request(flight, "arm", GROUND, 0.0)
    assert reason is None and flight.mode == "armed" and not flight.motors_on
    flight, reason = modes.on_request(flight, "takeoff", GROUND, 0.0)
    assert reason is None and flight.mode == "takeoff" and flight.motors_on
    assert flight.target.position_enu_m[2] == pytest.approx(0.2 + modes.TAKEOFF_ALTITUDE_M)
    flight = modes.on_tick(flight, flight.target.position_enu_m, 0.2, 3.0, 0.001)
    assert flight.mode == "flying"
    flight, reason = modes.on_setpoint(flight, Target(np.array([1.0, 0, 1]), np.zeros(3), 0.0))
    assert reason is None and flight.mode == "flying"
    flight, reason = modes.on_request(flight, "land", np.array([1.0, 0, 1]), 0.0)
    assert reason is None and flight.mode == "landing"
    before = flight.target.position_enu_m[2]
    flight = modes.on_tick(flight, np.array([1.0, 0, 1]), 0.2, 4.0, 0.1)
    assert flight.target.position_enu_m[2] == pytest.approx(before - modes.LANDING_SPEED_MPS * 0.1)
    on_ground = np.array([1.0, 0, 0.21])
    flight = modes.on_tick(flight, on_ground, 0.2, 10.0, 0.001)
    assert flight.mode == "landing"
    flight = modes.on_tick(flight, on_ground, 0.2, 10.0 + modes.TOUCHDOWN_DWELL_S, 0.001)
    assert flight.mode == "disarmed"


@pytest.mark.parametrize(
    ("mode", "mode_request"),
    [
        ("disarmed", "takeoff"),
        ("disarmed", "land"),
        ("flying", "disarm"),
        ("flying", "arm"),
        ("armed", "hold"),
        ("landing", "takeoff"),
    ],
)
def test_requests_that_make_no_sense_are_refused_with_a_reason(mode: str, mode_request: str) -> None:
    flight = modes.FlightState(mode, Target(GROUND.copy(), np.zeros(3), 0.0))
    after, reason = modes.on_request(flight, mode_request, GROUND, 0.0)
    assert after == flight
    assert reason is not None and mode_request in reason and mode in reason


@pytest.mark.parametrize("mode", ["disarmed", "landing"])
def test_setpoints_are_refused_unless_armed_or_flying(mode: str) -> None:
    flight = modes.FlightState(mode, Target(GROUND.copy(), np.zeros(3), 0.0))
    after, reason = modes.on_setpoint(flight, Target(np.array([5.0, 5, 5]), np.zeros(3), 0.0))
    assert after == flight and reason is not None
