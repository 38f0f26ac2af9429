"""Landing anywhere: the land detector (pure), the stowed arm, and real landings on the ground and
on the table, in-process at full speed."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from sim_host import land_detector, safety
from sim_host.control import Target
from sim_host.core import CoreConfig, SimCore
from sim_host.land_detector import LandDetectorConfig, Motion
from sim_host.scenarios import airborne, hover_target, run, tilt_deg

DETECTOR = LandDetectorConfig()
CONFIG = safety.SafetyConfig()
HOVER_N = 25.7
RESTING = Motion(0.0, 0.0, 0.0, 0.0, HOVER_N)


@pytest.mark.parametrize(
    "moving",
    [
        replace(RESTING, vertical_speed_mps=-0.3),  # still descending
        replace(RESTING, vertical_speed_mps=0.3),
        replace(RESTING, horizontal_speed_mps=1.0),  # sliding
        replace(RESTING, rotation_rad_s=1.0),  # tumbling
        replace(RESTING, thrust_command_n=0.5 * HOVER_N),  # the rotors still carry half of it
    ],
)
def test_a_vehicle_that_moves_or_is_carried_by_its_rotors_is_not_resting(moving: Motion) -> None:
    assert land_detector.resting(RESTING, DETECTOR)
    assert not land_detector.resting(moving, DETECTOR)


def test_landed_once_resting_for_the_trigger_time_without_a_break() -> None:
    dt_s, held = 0.001, 0.0
    for _ in range(round(DETECTOR.trigger_s / dt_s) - 1):
        held = land_detector.held_s(held, RESTING, dt_s, DETECTOR)
    assert not land_detector.landed(held, DETECTOR)
    held = land_detector.held_s(held, RESTING, dt_s, DETECTOR)
    assert land_detector.landed(held, DETECTOR)
    bounce = replace(RESTING, vertical_speed_mps=0.2)
    assert land_detector.held_s(held, bounce, dt_s, DETECTOR) == 0.0


def test_the_landing_target_descends_but_never_further_than_the_lead_below_the_vehicle() -> None:
    on_table = safety.Vehicle(np.array([2.0, 0.0, 1.04]), 0.0, on_ground=False)
    flight = safety.FlightState("landing", Target(on_table.position_enu_m.copy(), np.zeros(3), 0.0))
    for tick in range(3000):  # 3 s at 0.5 m/s would be 1.5 m
        flight = safety.on_tick(flight, on_table, tick * 0.001, 0.001, CONFIG)
    lead_m = on_table.position_enu_m[2] - flight.target.position_enu_m[2]
    assert lead_m == pytest.approx(CONFIG.landing_max_lead_m)


@pytest.mark.parametrize(("mode", "follows"), [("disarmed", False), ("armed", False), ("takeoff", False),
                                                ("flying", True), ("landing", False)])  # fmt: skip
def test_the_arm_follows_the_pilot_only_while_flying(mode: str, follows: bool) -> None:
    flight = safety.FlightState(mode, Target(np.zeros(3), np.zeros(3), 0.0))
    down = np.zeros(3)
    goal = safety.arm_goal_rad(flight, down, CONFIG)
    assert np.array_equal(goal, down) == follows
    if not follows:
        assert np.array_equal(goal, np.array(CONFIG.stowed_arm_rad))


def land_watching(core: SimCore, seconds: float) -> tuple[float, float]:
    """Request a landing and step; the smallest arm-ground clearance and the largest tilt seen."""
    assert core.request_mode("land") is None
    clearance_m: list[float] = []
    tilts_deg: list[float] = []

    def watch(c: SimCore) -> None:
        tilts_deg.append(tilt_deg(c))
        if len(tilts_deg) % 10 == 0:
            clearance_m.append(c.physics.arm_clearance_m())

    run(core, seconds, None, watch)
    return min(clearance_m), max(tilts_deg)


def test_landing_with_the_arm_down_stows_it_stays_level_and_disarms_on_its_legs() -> None:
    core, hover = airborne()
    rest_height_m = hover[2] - CONFIG.takeoff_altitude_m
    core.arm_command(np.zeros(3), False)  # pointing straight down, below the feet
    run(core, 2.0, hover_target(hover))
    assert core.physics.arm_clearance_m() < hover[2] - rest_height_m  # it reaches below the feet
    clearance_m, tilt_deg_max = land_watching(core, 8.0)
    assert core.flight.mode == "disarmed"
    assert clearance_m > 0.0  # no arm link ever touched or went into the ground
    assert tilt_deg_max < 3.0
    assert abs(core.state.position_enu_m[2] - rest_height_m) < 0.02
    assert np.allclose(core.joints().arm_positions_rad, CONFIG.stowed_arm_rad, atol=0.05)
    assert core.request_mode("arm") is None  # and it is on the ground as far as arming goes
    core.close()


def test_landing_on_the_table_disarms_there() -> None:
    core, hover = airborne()
    rest_height_m = hover[2] - CONFIG.takeoff_altitude_m
    table = core.world_description.body("table")
    top_m = table.position_enu_m[2] + table.size_m[2] / 2
    # Over the table's west half, clear of the payload at its centre.
    above = np.array([table.position_enu_m[0] - 0.2, table.position_enu_m[1], top_m + 0.8])
    run(core, 6.0, hover_target(above))
    _, tilt_deg_max = land_watching(core, 8.0)
    assert core.flight.mode == "disarmed"
    position = core.state.position_enu_m
    assert abs(position[2] - (top_m + rest_height_m)) < 0.02  # standing on the table top
    assert np.linalg.norm(position[:2] - above[:2]) < 0.05
    assert tilt_deg_max < 3.0
    core.close()


def test_on_the_ground_the_arm_stays_stowed_and_unfolds_once_flying() -> None:
    core = SimCore(CoreConfig())
    core.arm_command(np.zeros(3), False)
    assert core.request_mode("arm") is None
    run(core, 1.0)
    assert np.allclose(core.joints().arm_positions_rad, CONFIG.stowed_arm_rad, atol=0.05)
    assert core.request_mode("takeoff") is None
    clearance_m: list[float] = []
    run(core, 6.0, None, lambda c: clearance_m.append(c.physics.arm_clearance_m()))
    assert core.flight.mode == "flying"
    assert min(clearance_m) > 0.0
    assert np.allclose(core.joints().arm_positions_rad, np.zeros(3), atol=0.02)
    core.close()


def test_a_takeoff_ends_at_the_take_off_altitude_above_where_it_rested() -> None:
    core = SimCore(CoreConfig())
    rest_m = float(core.state.position_enu_m[2])
    assert core.request_mode("arm") is None and core.request_mode("takeoff") is None
    for _ in range(5000):
        if core.flight.mode == "flying":
            break
        core.step()
    assert core.flight.mode == "flying"
    above_m = float(core.state.position_enu_m[2]) - rest_m
    core.close()
    # measured: flying after 1.42 s, 1.490 m above the resting height
    assert abs(above_m - CONFIG.takeoff_altitude_m) <= CONFIG.takeoff_reached_m + 1e-3, above_m
