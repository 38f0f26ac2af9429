"""The MAVLink link's pure parts: ENU ↔ NED and geodetic frames, what a message asks (field by
field), PX4's modes and parameters, and who commands."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from sim_host.commander import ZENOH_OPERATOR, Commander, mavlink_client
from sim_host.mavlink import commands, frames, params, px4
from sim_host.mavlink.commands import Malformed, ModeRequest, PositionTarget, Unsupported
from sim_host.rotation import matrix_from_quaternion
from sim_host.safety import SafetyConfig

NAN = math.nan


def test_positions_and_velocities_swap_north_east_and_flip_up() -> None:
    assert frames.ned_of_enu((1.0, 2.0, 3.0)) == (2.0, 1.0, -3.0)
    assert frames.enu_of_ned(frames.ned_of_enu((1.0, -2.0, 0.5))) == (1.0, -2.0, 0.5)


@pytest.mark.parametrize(
    ("yaw_enu", "yaw_ned"),
    [(0.0, math.pi / 2), (math.pi / 2, 0.0), (math.pi, -math.pi / 2), (-math.pi / 2, math.pi)],
)
def test_headings_turn_from_east_anticlockwise_to_north_clockwise(yaw_enu: float, yaw_ned: float) -> None:
    assert frames.yaw_ned_of_enu(yaw_enu) == pytest.approx(yaw_ned)
    assert frames.yaw_enu_of_ned(yaw_ned) == pytest.approx(frames.wrap_angle(yaw_enu))


def _xyzw(roll: float, pitch: float, yaw: float) -> tuple[float, float, float, float]:
    """The ENU-FLU quaternion [x, y, z, w] of Z-Y-X angles."""
    cr, sr, cp, sp, cy, sy = (f(a / 2) for a in (roll, pitch, yaw) for f in (math.cos, math.sin))
    return (
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
        cr * cp * cy + sr * sp * sy,
    )


@pytest.mark.parametrize("angles", [(0.0, 0.0, 0.0), (0.1, 0.0, 0.0), (0.0, 0.2, 0.0), (0.05, -0.1, 1.2)])
def test_the_attitude_in_ned_frd_maps_the_same_body_axes(angles: tuple[float, float, float]) -> None:
    """Each body axis, rotated into the world by the ENU attitude and mapped to NED, is the FRD
    axis rotated by the NED attitude."""
    q_enu = _xyzw(*angles)
    w, x, y, z = frames.quaternion_ned_frd(q_enu)
    enu_rotation = matrix_from_quaternion(np.array(q_enu))
    ned_rotation = matrix_from_quaternion(np.array([x, y, z, w]))
    for flu_axis in np.eye(3):
        frd_axis = np.array(frames.frd_of_flu(tuple(flu_axis)))
        world_enu = enu_rotation @ flu_axis
        assert np.allclose(frames.ned_of_enu(tuple(world_enu)), ned_rotation @ frd_axis)
    roll, pitch, yaw = frames.euler_of((w, x, y, z))
    assert (roll, pitch) == pytest.approx((angles[0], -angles[1]))  # FLU pitch up is FRD pitch up: -y
    assert yaw == pytest.approx(frames.yaw_ned_of_enu(angles[2]))


def test_local_and_geodetic_positions_round_trip_about_home() -> None:
    home = frames.Home(47.397742, 8.545594, 488.0)
    latitude, longitude, altitude = home.geodetic((10.0, -20.0, -3.0))
    assert latitude > home.latitude_deg and longitude < home.longitude_deg and altitude == 491.0
    metres_per_degree = math.radians(1.0) * frames.EARTH_RADIUS_M
    assert (latitude - home.latitude_deg) * metres_per_degree == pytest.approx(10.0)
    east_scale = metres_per_degree * math.cos(math.radians(home.latitude_deg))
    assert (longitude - home.longitude_deg) * east_scale == pytest.approx(-20.0)


@pytest.mark.parametrize(
    ("text", "expected"), [("1,2", "LAT,LON,ALT"), ("95,0,0", "±89°"), ("nan,0,0", "finite")]
)
def test_a_bad_home_is_refused_with_what_is_wrong(text: str, expected: str) -> None:
    with pytest.raises(ValueError, match=expected):
        frames.parse_home(text)


def _command(number: int, *params: float) -> commands.Interpreted:
    return commands.command("COMMAND_LONG", number, (*params, *[NAN] * (7 - len(params))))


def test_commands_become_the_sims_requests_and_bad_params_name_the_field() -> None:
    assert _command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0) == ModeRequest("arm")
    assert _command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0.0, 21196.0) == ModeRequest("disarm")
    bad = _command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0.5)
    assert isinstance(bad, Malformed) and bad.field == "param1" and "0.5" in bad.text()
    assert _command(mavlink.MAV_CMD_NAV_TAKEOFF) == ModeRequest("takeoff")
    assert isinstance(_command(mavlink.MAV_CMD_NAV_TAKEOFF, *[NAN] * 6, 500.0), Unsupported)
    assert _command(mavlink.MAV_CMD_NAV_LAND) == ModeRequest("land")
    assert isinstance(_command(mavlink.MAV_CMD_DO_REPOSITION), Unsupported)


@pytest.mark.parametrize(
    ("main", "sub", "expected"),
    [(6, 0, "offboard"), (4, 3, "hold"), (4, 2, "takeoff"), (4, 6, "land"), (3, 0, None), (4, 4, None)],
)
def test_px4_modes_asked_for_become_requests(main: int, sub: int, expected: str | None) -> None:
    asked = _command(mavlink.MAV_CMD_DO_SET_MODE, 1.0, float(main), float(sub))
    assert asked == ModeRequest(expected) if expected else isinstance(asked, Unsupported)
    assert isinstance(_command(mavlink.MAV_CMD_DO_SET_MODE, 1.0, NAN, 0.0), Malformed)


def test_the_arm_and_the_gripper_take_actuator_and_gripper_commands() -> None:
    assert _command(mavlink.MAV_CMD_DO_SET_ACTUATOR, 0.5, NAN, -1.0) == commands.ArmTargets((0.5, None, -1.0))
    bad = _command(mavlink.MAV_CMD_DO_SET_ACTUATOR, 0.0, 1.5)
    assert isinstance(bad, Malformed) and bad.field == "param2"
    assert _command(mavlink.MAV_CMD_DO_GRIPPER, 1.0, 1.0) == commands.Gripper(True)
    assert _command(mavlink.MAV_CMD_DO_GRIPPER, 1.0, 0.0) == commands.Gripper(False)
    assert isinstance(_command(mavlink.MAV_CMD_DO_GRIPPER, 1.0, 2.0), Malformed)


def _target(**fields: float) -> mavlink.MAVLink_set_position_target_local_ned_message:
    values = {"x": 1.0, "y": 2.0, "z": -1.5, "vx": 0.0, "vy": 0.0, "vz": 0.0, "yaw": 0.0} | fields
    mask = int(fields.pop("type_mask", 0x9F8))
    frame = int(fields.pop("coordinate_frame", mavlink.MAV_FRAME_LOCAL_NED))
    v = {k: values[k] for k in ("x", "y", "z", "vx", "vy", "vz", "yaw")}
    return mavlink.MAVLink_set_position_target_local_ned_message(
        0, 1, 1, frame, mask, v["x"], v["y"], v["z"], v["vx"], v["vy"], v["vz"], 0, 0, 0, v["yaw"], 0
    )


def test_a_position_target_in_ned_is_a_setpoint_in_enu() -> None:
    target = commands.position_target(_target(yaw=0.0))
    assert target == PositionTarget((2.0, 1.0, 1.5), (0.0, 0.0, 0.0), math.pi / 2)
    with_velocity = commands.position_target(_target(vx=0.5, type_mask=0x9C0))
    assert isinstance(with_velocity, PositionTarget) and with_velocity.velocity_enu_mps == (0.0, 0.5, 0.0)
    keep_heading = commands.position_target(_target(type_mask=0x9F8 | commands.IGNORE_YAW))
    assert isinstance(keep_heading, PositionTarget) and keep_heading.yaw_enu_rad is None


@pytest.mark.parametrize(
    ("fields", "field"),
    [
        ({"x": NAN}, "x"),
        ({"z": math.inf}, "z"),
        ({"yaw": NAN}, "yaw"),
        ({"vy": NAN, "type_mask": 0x9C0}, "vy"),
        ({"coordinate_frame": 8.0}, "coordinate_frame"),
        ({"y": 1e9}, "y"),
    ],
)
def test_a_bad_position_target_names_its_field_and_is_not_a_setpoint(
    fields: dict[str, float], field: str
) -> None:
    outcome = commands.position_target(_target(**fields))
    assert isinstance(outcome, Malformed) and outcome.field == field, outcome


def test_velocity_only_and_acceleration_targets_are_unsupported() -> None:
    assert isinstance(commands.position_target(_target(type_mask=0x9C7)), Unsupported)
    assert isinstance(commands.position_target(_target(type_mask=0x838)), Unsupported)


def test_modes_are_shown_as_px4_custom_modes() -> None:
    assert px4.shown_mode("takeoff", False) == 0x02040000
    assert px4.shown_mode("flying", True) == 0x00060000
    assert px4.shown_mode("flying", False) == px4.shown_mode("disarmed", False) == 0x03040000
    assert px4.shown_mode("landing", False) == 0x06040000


def test_parameters_read_and_set_the_safety_config_within_their_ranges() -> None:
    config = SafetyConfig()
    takeoff = params.BY_NAME["MIS_TAKEOFF_ALT"]
    assert takeoff.read(config) == config.takeoff_altitude_m
    assert takeoff.write is not None and takeoff.read(takeoff.write(config, 2.5)) == 2.5
    assert takeoff.refusal(NAN) and takeoff.refusal(100.0) and takeoff.refusal(2.0) is None
    assert params.BY_NAME["COM_OF_LOSS_T"].read(config) == config.setpoint_timeout_s
    assert params.BY_NAME["COM_OBL_RC_ACT"].refusal(5) is not None  # read only: set with sim-host's flags
    assert params.BY_NAME["GF_MAX_VER_DIST"].read(config) == config.geofence_max_enu_m[2]


def test_integer_parameters_travel_bytewise_in_the_float() -> None:
    value, kind = commands.encoded_value(5, integer=True)
    assert kind == mavlink.MAV_PARAM_TYPE_INT32 and value != 5.0
    assert commands.decoded_value(value, kind) == 5.0
    assert commands.encoded_value(1.5, integer=False) == (1.5, mavlink.MAV_PARAM_TYPE_REAL32)


def test_one_commander_at_a_time_until_it_disarms_or_goes_silent() -> None:
    commander = Commander(silence_s=10.0)
    ground = mavlink_client(245, 190)
    assert commander.refusal(ground, 0.0, armed=False) is None
    commander.take(ground, 0.0)
    refusal = commander.refusal(ZENOH_OPERATOR, 1.0, armed=True)
    assert refusal is not None and ground in refusal.reason
    commander.heard(ground, 9.0)
    assert commander.refusal(ZENOH_OPERATOR, 18.0, armed=True) is not None  # heard 9 s ago
    assert commander.refusal(ZENOH_OPERATOR, 19.5, armed=True) is None  # silent 10.5 s
    assert commander.refusal(ZENOH_OPERATOR, 1.0, armed=False) is None  # disarmed: anyone may take it
    commander.heard(ZENOH_OPERATOR, 30.0)  # not the holder: changes nothing
    assert commander.heard_s == 9.0


@pytest.mark.parametrize("parameter", params.PARAMETERS, ids=lambda p: p.name)
def test_every_parameter_reads_the_config_and_a_writable_one_sets_it(parameter: params.Parameter) -> None:
    config = SafetyConfig()
    value = parameter.read(config)
    assert math.isfinite(value)
    if parameter.write is not None:
        changed = min(parameter.high, value + 0.5)
        assert (
            parameter.refusal(changed) is None and parameter.read(parameter.write(config, changed)) == changed
        )
