"""Mission files: parsing, the command timeline, and errors that name the step and field."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from operator_host.mission import MissionError, load_mission, parse_mission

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
