"""The autopilot's safety rules: modes, link-loss failsafe, the command gate, geofence and limits."""

from __future__ import annotations

import numpy as np
import pytest

from schemas import Header
from sim_host import safety
from sim_host.control import Target
from sim_host.gate import CommandGate
from sim_host.scenarios import airborne, hover_target, run

CONFIG = safety.SafetyConfig()
GROUND = safety.Vehicle(np.array([0.0, 0.0, 0.2]), 0.0, on_ground=True)
AIR = safety.Vehicle(np.array([0.0, 0.0, 1.7]), 0.0, on_ground=False)


def test_the_takeoff_is_done_only_once_the_vehicle_holds_the_altitude() -> None:
    """Not as it passes within reach on the way up: a pilot who then streams from the pose would
    hover short of the take-off altitude (1.40 m above the ground, not 1.5, before)."""
    flight, _ = safety.on_request(safety.initial_state(GROUND), "arm", GROUND, CONFIG)
    flight, _ = safety.on_request(flight, "takeoff", GROUND, CONFIG)
    target = flight.target.position_enu_m
    climbing = safety.Vehicle(target - [0.0, 0.0, 0.005], 0.0, False, np.array([0.0, 0.0, 0.4]))
    assert safety.on_tick(flight, climbing, 2.0, 0.001, CONFIG).mode == "takeoff"
    short = safety.Vehicle(target - [0.0, 0.0, 0.05], 0.0, False)
    assert safety.on_tick(flight, short, 2.0, 0.001, CONFIG).mode == "takeoff"
    holding = safety.Vehicle(target - [0.0, 0.0, 0.005], 0.0, False, np.array([0.0, 0.0, 0.02]))
    assert safety.on_tick(flight, holding, 2.0, 0.001, CONFIG).mode == "flying"


def test_normal_sequence_arm_takeoff_fly_land_disarm() -> None:
    flight = safety.initial_state(GROUND)
    flight, reason = safety.on_request(flight, "arm", GROUND, CONFIG)
    assert reason is None and flight.mode == "armed" and not flight.motors_on
    flight, reason = safety.on_request(flight, "takeoff", GROUND, CONFIG)
    assert reason is None and flight.mode == "takeoff" and flight.motors_on
    flight = safety.on_tick(
        flight, safety.Vehicle(flight.target.position_enu_m, 0.0, False), 3.0, 0.001, CONFIG
    )
    assert flight.mode == "flying" and not flight.offboard
    for t in (3.0, 3.1, 3.2):
        assert safety.setpoint_refusal(flight) is None
        flight = safety.on_setpoint(flight, Target(np.array([1.0, 0, 1.5]), np.zeros(3), 0.0), t, CONFIG)
    assert flight.offboard and flight.target.position_enu_m[0] == 1.0
    flight, reason = safety.on_request(flight, "land", AIR, CONFIG)
    assert reason is None and flight.mode == "landing"
    landed = safety.Vehicle(np.array([0.0, 0.0, 0.21]), 0.0, on_ground=True)
    flight = safety.on_tick(flight, landed, 10.0, 0.001, CONFIG)
    assert flight.mode == "landing"
    flight = safety.on_tick(flight, landed, 10.0 + CONFIG.disarm_after_touchdown_s, 0.001, CONFIG)
    assert flight.mode == "disarmed"


def test_a_single_setpoint_does_not_engage_offboard() -> None:
    flight = safety.FlightState("flying", Target(AIR.position_enu_m.copy(), np.zeros(3), 0.0))
    assert safety.setpoint_refusal(flight) is None
    flight = safety.on_setpoint(flight, Target(np.array([5.0, 0, 2]), np.zeros(3), 0.0), 1.0, CONFIG)
    assert not flight.offboard and flight.target.position_enu_m[0] == 0.0


@pytest.mark.parametrize(
    ("mode", "mode_request", "vehicle"),
    [
        ("disarmed", "takeoff", GROUND),
        ("disarmed", "land", GROUND),
        ("flying", "disarm", AIR),
        ("flying", "arm", AIR),
        ("armed", "hold", GROUND),
        ("landing", "takeoff", AIR),
        ("flying", "resume", AIR),
    ],
)
def test_requests_that_make_no_sense_are_refused_with_a_reason(
    mode: str, mode_request: str, vehicle: safety.Vehicle
) -> None:
    flight = safety.FlightState(mode, Target(vehicle.position_enu_m.copy(), np.zeros(3), 0.0))
    after, refusal = safety.on_request(flight, mode_request, vehicle, CONFIG)
    assert after == flight
    assert refusal is not None and refusal.reason.startswith(f"{mode_request}: ") and refusal.field == ""


@pytest.mark.parametrize(
    ("position", "velocity", "expected", "field"),
    [
        ((0.0, 0.0, 40.0), (0.0, 0.0, 0.0), "geofence", "position_enu_m"),
        ((0.0, -60.0, 2.0), (0.0, 0.0, 0.0), "geofence", "position_enu_m"),
        ((0.0, 0.0, 2.0), (9.0, 0.0, 0.0), "speed", "velocity_enu_mps"),
    ],
)
def test_setpoints_outside_the_fence_or_limits_are_refused_naming_the_field(
    position: tuple[float, ...], velocity: tuple[float, ...], expected: str, field: str
) -> None:
    refusal = safety.check_setpoint(position, velocity, CONFIG)
    assert refusal is not None and expected in refusal.reason and refusal.field == field
    assert refusal.text("cmd/setpoint").startswith(f"cmd/setpoint: field '{field}': refused: ")
    assert safety.check_setpoint((1.0, 2.0, 3.0), (1.0, 0.0, 0.0), CONFIG) is None


def gate_header(seq: int, stamp_ns: int) -> Header:
    return Header(seq, stamp_ns, "operator-host-a", 1)


def test_gate_refuses_stale_future_and_out_of_order_commands() -> None:
    gate = CommandGate(max_age_s=0.5)
    now = 10_000_000_000
    accepted = gate_header(5, now - 1_000_000)
    assert gate.check("cmd/setpoint", accepted, now) is None
    assert gate.check("cmd/setpoint", gate_header(4, now - 2_000_000), now) is None  # nothing taken yet
    gate.take("cmd/setpoint", accepted)
    stale = gate.check("cmd/setpoint", gate_header(6, now - 600_000_000), now)
    assert stale is not None and "stale" in stale.reason and "0.600 s" in stale.reason
    future = gate.check("cmd/setpoint", gate_header(7, now + 700_000_000), now)
    assert future is not None and "future" in future.reason
    older = gate.check("cmd/setpoint", gate_header(4, now - 2_000_000), now)
    assert older is not None and "out of order" in older.reason and "seq 5" in older.reason
    for refusal in (stale, future, older):
        assert refusal.text("cmd/setpoint").startswith("cmd/setpoint: field 'header.stamp_ns': refused: ")
    assert gate.check("cmd/arm", gate_header(1, now - 2_000_000), now) is None  # per key


def test_link_loss_holds_then_lands_then_disarms_and_never_resumes_by_itself() -> None:
    core, hover = airborne()
    rest_height_m = hover[2] - CONFIG.takeoff_altitude_m
    target = hover + np.array([0.5, 0.0, 0.0])
    run(core, 3.0, hover_target(target))
    lost_at_s = core.sim_time_s
    where = core.state.position_enu_m.copy()
    positions: list[np.ndarray] = []
    hold_at: list[float] = []

    def watch(c: object) -> None:
        positions.append(core.state.position_enu_m.copy())
        if core.flight.failsafe == "hold" and not hold_at:
            hold_at.append(core.sim_time_s)

    run(core, 1.5, None, watch)  # the setpoints stop
    assert hold_at and hold_at[0] - lost_at_s <= 1.1
    assert core.flight.mode == "flying" and not core.flight.offboard
    drift_m = max(float(np.linalg.norm(p - where)) for p in positions)
    assert drift_m <= 0.10
    # The stream comes back: refused, the vehicle stays where it holds.
    held = core.state.position_enu_m.copy()
    for _ in range(10):
        refusal = core.setpoint(hover_target(hover + np.array([3.0, 0.0, 0.0])))
        assert refusal is not None and "resume" in refusal.reason
        run(core, 0.02)
    assert np.linalg.norm(core.state.position_enu_m - held) < 0.02
    run(core, CONFIG.hold_before_land_s)
    assert core.flight.mode == "landing" and core.flight.failsafe == "land"
    run(core, 8.0)
    assert core.flight.mode == "disarmed"
    assert abs(core.state.position_enu_m[2] - rest_height_m) < 0.03
    run(core, 1.0)
    assert core.flight.mode == "disarmed" and not core.flight.motors_on


def test_resume_re_engages_the_setpoint_stream_after_a_failsafe() -> None:
    core, hover = airborne()
    run(core, 1.5)  # no setpoints: hold
    assert core.flight.failsafe == "hold"
    assert core.request_mode("resume") is None
    goal = hover + np.array([0.0, 0.5, 0.0])
    run(core, 4.0, hover_target(goal))
    assert core.flight.offboard and core.flight.failsafe == "none"
    assert np.linalg.norm(core.state.position_enu_m - goal) < 0.02


def test_invalid_arm_commands_are_refused_and_change_nothing() -> None:
    core, _ = airborne(settle_s=3.0)
    before = core.arm_command_rad.copy()
    refusal = core.arm_command(np.array([0.0, 1.2, 0.0]), False)
    assert refusal is not None and "arm_pitch" in refusal.reason
    assert refusal.field == "joint_positions_rad[1]"
    refusal = core.arm_command(np.array([0.0, 0.0, -1.5]), True)
    assert refusal is not None and "wrist" in refusal.reason and refusal.field == "joint_positions_rad[2]"
    assert np.array_equal(core.arm_command_rad, before) and not core.gripper_closed


def test_protocol_document_holds_the_generated_state_table() -> None:
    from pathlib import Path

    from sim_host.state_table import generated_table

    readme = (Path(__file__).resolve().parent.parent / "schemas" / "README.md").read_text()
    assert generated_table() in readme, "regenerate the state table: python -m sim_host.state_table"


def test_the_state_table_covers_every_state_and_request_and_names_every_state_reached() -> None:
    from schemas.messages import MODE_REQUESTS
    from sim_host import state_table

    rows = state_table.rows()  # name_of() raises for a state reached that the table does not name
    states = [state_table.name_of(s.state) for s in state_table.situations()]
    assert len(set(states)) == len(states)
    for state in states:
        listed = {event for before, event, _, _ in rows if before == state}
        assert {f"`{r}` request" for r in MODE_REQUESTS} | {"one setpoint"} <= listed, state
    reached = {after.split(" (")[0] for _, _, after, _ in rows} - {"(unchanged)"}
    assert reached <= set(states)
    for _, _, after, refusal in rows:
        assert (after == "(unchanged)") == bool(refusal)
        assert not refusal or refusal.startswith(("cmd/mode: refused: ", "cmd/setpoint: refused: "))


def test_setpoints_streamed_while_armed_take_off_on_the_stream_as_px4_offboard_and_takeoff_is_refused() -> (
    None
):
    """PX4 lets an armed vehicle on the ground enter offboard once setpoints stream: it flies to
    them without a take-off; a take-off request in the air is then refused, with the reason."""
    flight, _ = safety.on_request(safety.initial_state(GROUND), "arm", GROUND, CONFIG)
    goal = Target(np.array([0.0, 0.0, 2.0]), np.zeros(3), 0.0)
    flight = safety.on_setpoint(flight, goal, 1.00, CONFIG)
    flight = safety.on_setpoint(flight, goal, 1.02, CONFIG)
    assert flight.mode == "armed" and not flight.offboard  # taken, not flown on yet
    flight = safety.on_setpoint(flight, goal, 1.04, CONFIG)
    assert flight.mode == "flying" and flight.offboard and flight.target.position_enu_m[2] == 2.0
    after, refusal = safety.on_request(flight, "takeoff", AIR, CONFIG)
    assert after == flight and refusal is not None
    assert refusal.text("cmd/mode") == (
        "cmd/mode: refused: takeoff: vehicle is already flying; a take-off starts armed on the ground"
    )
