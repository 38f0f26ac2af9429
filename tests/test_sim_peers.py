"""sim-bench's peers: RotorPy built from our airframe and URDF, flying the same 1 m step as ours.

RotorPy is installed with the test environment (the [peers] extra), so nothing here skips. The
flights are short (2 s of step); the figures are checked with generous bounds, never timings.
"""

from __future__ import annotations

import numpy as np
import pytest

from sim_host import peers
from sim_host.control import Gains
from sim_host.core import CoreConfig
from sim_host.physics import default_urdf
from sim_host.scenarios import StepFigures
from sim_host.vehicle import Airframe

STEP_S = 2.0


@pytest.fixture(scope="module")
def runs() -> tuple[peers.PeerRun, peers.PeerRun]:
    return peers.compare(1.0, STEP_S)


def test_composite_moves_each_link_inertia_to_the_common_centre_of_mass() -> None:
    body = peers.composite(
        np.array([1.0, 1.0]), np.array([[1.0, 0.0, 0.0], [-1.0, 0.0, 0.0]]), np.zeros((2, 3, 3))
    )
    assert body.mass_kg == 2.0
    np.testing.assert_allclose(body.com_flu_m, 0.0)
    np.testing.assert_allclose(body.inertia_flu_kgm2, np.diag([0.0, 2.0, 2.0]))


def test_the_peer_params_come_from_our_airframe_and_urdf() -> None:
    airframe, gains = Airframe(), Gains()
    body = peers.rigid_body(default_urdf(), np.zeros(3))
    params = peers.quad_params(airframe, body, gains)
    assert 2.5 <= params["mass"] <= 2.8  # the base, legs, arm and gripper of the URDF
    assert params["num_rotors"] == len(params["rotor_pos"]) == len(airframe.rotors) == 6
    assert params["k_eta"] == airframe.rotor.thrust_coefficient_n_per_rad2s2
    assert params["k_m"] == pytest.approx(airframe.rotor.moment_constant_m * params["k_eta"])
    assert params["rotor_speed_max"] == airframe.rotor.max_speed_rad_s
    assert params["tau_m"] == airframe.rotor.time_constant_up_s
    np.testing.assert_array_equal(params["rotor_directions"], airframe.yaw_torque_signs())
    np.testing.assert_array_equal(params["kp_att"], gains.attitude_per_s2)
    # The arm hangs below the base: the centre of mass is lower, the roll and pitch inertia larger.
    assert -0.1 < body.com_flu_m[2] < 0.0
    inertia = body.inertia_flu_kgm2
    np.testing.assert_allclose(inertia, inertia.T)
    assert np.all(np.linalg.eigvalsh(inertia) > 0.0)
    assert params["Ixx"] > 0.011 and params["Iyy"] > 0.015  # the base link's own (URDF)
    first = airframe.rotors[0].position_flu_m
    np.testing.assert_allclose(params["rotor_pos"]["r1"], np.array(first) - body.com_flu_m)


# Each simulator's bounds on the step's figures; `runs` holds (ours, RotorPy's).
STEP_BOUNDS = {
    peers.OURS: {"rise_95_s": 1.2, "overshoot": 0.02, "altitude_deviation_m": 0.01},
    peers.ROTORPY: {
        "rise_95_s": 1.5,
        "overshoot": 0.1,
        "steady_state_error_m": 0.05,
        "altitude_deviation_m": 0.1,
    },
}


@pytest.mark.parametrize(("index", "name"), [(0, peers.OURS), (1, peers.ROTORPY)])
def test_each_simulator_flies_the_step_in_the_same_run_within_its_bounds(
    runs: tuple[peers.PeerRun, peers.PeerRun], index: int, name: str
) -> None:
    run = runs[index]
    assert run.name == name
    assert run.ticks == round(STEP_S * CoreConfig().physics_rate_hz)
    for figure, bound in STEP_BOUNDS[name].items():
        assert getattr(run.figures, figure) <= bound, figure
    assert run.cpu_s > 0.0 and run.wall_s > 0.0


def test_the_rotorpy_workaround_ends_with_the_flight(runs: tuple[peers.PeerRun, peers.PeerRun]) -> None:
    with pytest.raises(np.linalg.LinAlgError):
        np.linalg.inv(np.ones((4, 6)))


def test_the_table_puts_both_simulators_side_by_side(runs: tuple[peers.PeerRun, peers.PeerRun]) -> None:
    ours, peer = runs
    header, our_row, peer_row, ratio_row = peers.comparison_lines(ours, peer)
    assert "steps/s CPU" in header and "overshoot %" in header
    assert our_row.startswith(peers.OURS) and peer_row.startswith(peers.ROTORPY)
    assert f"{ours.steps_per_s_cpu:,.0f}" in our_row and f"{peer.steps_per_s_cpu:,.0f}" in peer_row
    assert f"{ours.figures.rise_95_s:.3f}" in our_row and f"{peer.figures.rise_95_s:.3f}" in peer_row
    assert ratio_row.startswith("ours / RotorPy")
    assert f"{ours.steps_per_s_cpu / peer.steps_per_s_cpu:.2f}x" in ratio_row


def test_the_table_gives_no_ratio_to_a_figure_that_prints_as_zero() -> None:
    flat = StepFigures(1.0, 0.0, 0.0, 0.004)
    ours = peers.PeerRun(peers.OURS, 1000, 0.25, 0.5, flat)
    peer = peers.PeerRun(peers.ROTORPY, 1000, 1.0, 2.0, StepFigures(0.5, -1e-6, 0.0, 0.002))
    ratios = peers.comparison_lines(ours, peer)[-1].split()[3:]
    assert ratios == ["4.00x", "4.00x", "2.00x", "-", "-", "2.00x"]
