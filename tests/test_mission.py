"""Mission files: parsing, the command timeline, and errors that name the step and field."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import zenoh
from conftest import wait_until

from operator_host.daemon import MissionPlayer
from operator_host.limits import Limits
from operator_host.mission import MissionError, load_mission, parse_mission
from schemas import KeySpace, Setpoint, VehiclePose
from schemas.bus import Bus

DEMO = Path(__file__).resolve().parent.parent / "operator_host" / "missions" / "demo.toml"


def test_shipped_demo_mission_parses() -> None:
    mission = load_mission(DEMO)
    assert mission.name == "demo"
    assert mission.duration_s == 18.0
    assert [m.request for m in mission.modes_between(-math.inf, mission.duration_s)] == [
        "arm",
        "takeoff",
        "land",
    ]


def test_setpoint_holds_until_the_next_and_stops_after_land() -> None:
    mission = load_mission(DEMO)
    assert mission.setpoint_at(3.9) is None
    first = mission.setpoint_at(4.0)
    assert first is not None and first.position_enu_m == (1.0, 0.5, 1.5) and first.yaw_rad == 0.5
    assert mission.setpoint_at(8.9) == first
    later = mission.setpoint_at(12.9)
    assert later is not None and later.position_enu_m == (0.0, 0.0, 1.0)
    assert mission.setpoint_at(13.0) is None  # landing: the stream stops


def test_setpoint_velocity_defaults_to_zero() -> None:
    mission = parse_mission("[[step]]\nat_s = 1\nsetpoint = { position_enu_m = [1, 2, 3] }\n")
    setpoint = mission.setpoint_at(1.0)
    assert setpoint is not None and setpoint.velocity_enu_mps == (0.0, 0.0, 0.0)
    assert mission.duration_s == 2.0  # no end step: one second after the last


def test_mode_requests_are_due_once_in_their_interval() -> None:
    mission = load_mission(DEMO)
    assert [m.request for m in mission.modes_between(-math.inf, 0.0)] == ["arm"]
    assert mission.modes_between(0.0, 0.49) == []
    assert [m.request for m in mission.modes_between(0.49, 0.5)] == ["takeoff"]


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("name = 'x'\n", "no [[step]]"),
        ("[[step]]\nat_s = -1\n", "step 1: at_s"),
        ("[[step]]\nat_s = 2\n[[step]]\nat_s = 1\n", "step 2: at_s 1 is earlier"),
        ("[[step]]\nat_s = 0\nsetpiont = {}\n", "unknown field(s) ['setpiont']"),
        ("[[step]]\nat_s = 0\nmode = 'fly'\n", "step 1: request"),
        (
            "[[step]]\nat_s = 0\narm = { joint_positions_rad = [0, 0, 0] }\n",
            "gripper_closed: missing",
        ),
        ("[[step]]\nat_s = 0\nsetpoint = { position_enu_m = [0, 0, 'up'] }\n", "position_enu_m[2]"),
        ("[[step]\n", "not valid TOML"),
    ],
)
def test_bad_missions_are_refused_with_the_step_and_field(text: str, expected: str) -> None:
    with pytest.raises(MissionError, match=None) as caught:
        parse_mission(text, "m.toml")
    assert expected in str(caught.value)


def test_missing_file_is_a_mission_error(tmp_path: Path) -> None:
    with pytest.raises(MissionError, match="cannot read"):
        load_mission(tmp_path / "nope.toml")


def test_a_missions_waypoints_are_shaped_as_the_pilots_setpoints(
    session_pair: tuple[zenoh.Session, zenoh.Session],
) -> None:
    """One path for every source: the mission player streams its waypoint through the operator's
    shaping, from the vehicle's pose: within the speed and acceleration limits and the fence, and
    on to the waypoint itself."""
    vehicle_session, operator_session = session_pair
    vehicle = Bus(vehicle_session, KeySpace(), "sim-host", "vehicle")
    setpoints = vehicle.inbox(Setpoint)
    pose_out = vehicle.publisher(VehiclePose)
    mission = parse_mission(
        "[[step]]\nat_s = 0.0\nsetpoint = { position_enu_m = [2.0, 0.0, 1.0], yaw_rad = 0.0 }\n"
        "[[step]]\nat_s = 10.0\nend = true\n"
    )
    limits = Limits(max_speed_mps=1.0, max_acceleration_mps2=2.0)
    player = MissionPlayer(Bus(operator_session, KeySpace(), "operator-host", "op"), mission, 50.0, limits)
    assert wait_until(lambda: pose_out.wait_matched(0.05), timeout_s=5.0)
    pose_out.publish(VehiclePose((0.0, 0.0, 1.0), (0.0, 0.0, 0.0, 1.0), (0.0,) * 3, (0.0,) * 3, 0.0, None))
    assert wait_until(lambda: player.vehicle_pose() is not None, timeout_s=5.0)
    ticks = 150  # 3 s at 50 Hz: enough to cover the 2 m
    for tick in range(ticks):
        player._send(tick * player.period_s - 1e-9 if tick else -math.inf, tick * player.period_s)
    received: list[Setpoint] = []
    assert wait_until(
        lambda: bool(received.extend(m.body for m in setpoints.drain())) or len(received) >= ticks, 5.0
    )
    x_m = np.array([s.position_enu_m[0] for s in received])
    assert x_m[0] == pytest.approx(0.0, abs=0.01)  # from the vehicle's pose, not a jump to the waypoint
    speeds = np.diff(x_m) / player.period_s
    assert speeds.max() <= limits.max_speed_mps + 1e-9
    assert np.abs(np.diff(speeds)).max() / player.period_s <= limits.max_acceleration_mps2 + 1e-6
    assert x_m[-1] == pytest.approx(2.0, abs=1e-6)
