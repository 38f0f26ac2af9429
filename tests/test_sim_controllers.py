"""The controller contract: every controller in CONTROLLERS flies the sim's scenarios through the same
interface, and `sim-bench --controller NAME` picks one."""

from __future__ import annotations

import numpy as np
import pytest

from sim_host import bench, scenarios
from sim_host.control import Applied, BaseState, Target
from sim_host.controllers import CONTROLLERS, DEFAULT_CONTROLLER, CascadedPid
from sim_host.core import CoreConfig

LEVEL = np.array([0.0, 0.0, 0.0, 1.0])


def test_the_default_is_the_seeds_geometric_controller_and_sim_bench_offers_every_one() -> None:
    assert DEFAULT_CONTROLLER == "geometric" and CoreConfig().controller == DEFAULT_CONTROLLER
    parser = bench.build_parser()
    assert parser.parse_args([]).controller == DEFAULT_CONTROLLER
    for name in CONTROLLERS:
        assert parser.parse_args(["--controller", name]).controller == name
    with pytest.raises(SystemExit):
        parser.parse_args(["--controller", "no-such-controller"])


@pytest.mark.parametrize("name", sorted(CONTROLLERS))
def test_every_controller_flies_the_1_m_step(name: str) -> None:
    """Through the same interface, on the same vehicle: each takes off, steps 1 m and settles there."""
    figures = scenarios.lateral_step(1.0, CoreConfig(controller=name))
    assert figures.rise_95_s < 2.0, figures
    assert figures.overshoot < 0.2, figures
    assert figures.steady_state_error_m < 0.01, figures
    assert figures.altitude_deviation_m < 0.05, figures


def test_the_cascade_holds_a_hover_against_gravity_at_the_hover_thrust() -> None:
    """At rest on the target, level, the cascade asks for the weight and no torque."""
    mass_kg, inertia = 2.0, np.array([0.01, 0.015, 0.02])
    controller = CascadedPid(mass_kg, inertia)
    at = np.array([1.0, 2.0, 1.5])
    state = BaseState(at, np.zeros(3), LEVEL, np.zeros(3))
    command = controller.update(state, Target(at, np.zeros(3), 0.0), Applied(np.zeros(3), np.zeros(3)), 0.001)
    assert command.thrust_n == pytest.approx(mass_kg * 9.81)
    assert np.allclose(command.torque_flu_nm, 0.0)


def test_the_cascade_pushes_towards_the_target_and_forgets_on_reset() -> None:
    mass_kg, inertia = 2.0, np.array([0.01, 0.015, 0.02])
    controller = CascadedPid(mass_kg, inertia)
    state = BaseState(np.zeros(3), np.zeros(3), LEVEL, np.zeros(3))
    ahead = Target(np.array([1.0, 0.0, 0.0]), np.zeros(3), 0.0)
    command = controller.update(state, ahead, Applied(np.zeros(3), np.zeros(3)), 0.001)
    # Body z tilts towards +x (east): a positive pitch torque about body y.
    assert command.desired_rotation[0, 2] > 0.0 and command.torque_flu_nm[1] > 0.0
    assert controller.memory.velocity_integral_mps2[0] > 0.0
    controller.reset()
    memory = controller.memory
    assert not memory.velocity_integral_mps2.any() and not memory.rate_integral_per_s2.any()
    assert memory.previous_velocity_enu_mps is None


def test_the_cascade_carries_the_object_to_the_zone() -> None:
    """The seed's pick and place with the PX4-style cascade: grasped and placed (it dips more than the
    geometric controller, which observes the load: that is what the comparison shows)."""
    figures = scenarios.pick_and_place(config=CoreConfig(controller="cascaded-pid"))
    assert figures.grasped and figures.ends_in_zone, figures
    assert figures.altitude_dip_m < 0.1, figures


def test_an_unknown_controller_is_refused_by_name_with_the_known_ones() -> None:
    with pytest.raises(ValueError, match="controller 'pid' is not one of: cascaded-pid, geometric"):
        CoreConfig(controller="pid")
