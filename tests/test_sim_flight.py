"""The simulated vehicle flown in-process: hover, step response, arm disturbance, pick and place.

Each test asserts the figure the sim_host issue names. The sim is deterministic (no network, no
wall clock), so these hold on any machine.
"""

from __future__ import annotations

import numpy as np
import pytest

from sim_host import scenarios
from sim_host.control import GRAVITY_MPS2
from sim_host.rotors import hover_speed_rad_s
from sim_host.vehicle import Airframe


def test_hover_after_takeoff_holds_position_within_a_centimetre_rms() -> None:
    assert scenarios.hover_rms_m(10.0) <= 0.01


def test_hover_thrust_and_rotor_speeds_match_the_reference_airframe() -> None:
    core, hover = scenarios.airborne()
    scenarios.run(core, 2.0, scenarios.hover_target(hover))
    airframe = Airframe()
    mass_kg = core.physics.mass_kg
    assert 2.5 <= mass_kg <= 2.8
    assert core.rotor_thrusts_n.sum() == pytest.approx(mass_kg * GRAVITY_MPS2, rel=0.01)
    expected_rad_s = hover_speed_rad_s(mass_kg, GRAVITY_MPS2, airframe)
    assert 700 <= expected_rad_s <= 760
    assert np.all(np.abs(core.rotor_speeds_rad_s - expected_rad_s) < 0.03 * expected_rad_s)
    assert 4.2 <= airframe.rotor.max_thrust_n * 6 / (mass_kg * GRAVITY_MPS2) <= 4.6


def test_one_metre_lateral_step_meets_the_response_figures() -> None:
    figures = scenarios.lateral_step(1.0)
    assert figures.rise_95_s <= 1.2
    assert figures.overshoot <= 0.02
    assert figures.steady_state_error_m <= 0.01
    assert figures.altitude_deviation_m <= 0.01


def test_arm_sweeps_barely_disturb_the_vehicle() -> None:
    figures = scenarios.arm_sweep(yaw_rate_rad_s=1.0)
    assert figures.max_excursion_m <= 0.05
    assert figures.max_tilt_deg <= 5.0  # hovering needs no tilt: all of it is disturbance


def test_pick_and_place_of_the_160_g_object_ends_in_the_drop_zone() -> None:
    figures = scenarios.pick_and_place()
    assert figures.grasped
    assert figures.ends_in_zone, figures.final_position_enu_m
    assert figures.altitude_dip_m <= 0.05
    assert figures.recovery_s <= 2.0
