"""px4-bridge against sim-host --mavlink standing in for PX4 (its Zenoh keys under a namespace of
their own, so the ground hosts see only the bridge): the operator's mission through the bridge
flies the sim and the avatar records it; the operator going silent stops the stream and the
vehicle fails safe; teleop-bench attach measures the bridge's hop. And the bridge's pure parts."""

from __future__ import annotations

import json
import math
import subprocess
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from conftest import wait_until
from pymavlink.dialects.v20 import common as mavlink
from watcher import Watch

from avatar_host.robot import read_base
from harness.hosts import BIN_DIR, HostProcess, loopback_flags, start_host, wait_for_hosts
from operator_host.mission import load_mission
from px4_bridge import convert
from px4_bridge.bridge import _joint_refusal
from px4_bridge.cli import mavutil_device
from schemas import ArmJoints, KeySpace, Setpoint, VehiclePose, VehicleStatus
from schemas.ports import free_tcp_port, free_udp_port
from schemas.runtime import StartupError
from sim_host.mavlink import arm_array, px4
from sim_host.mavlink.frames import quaternion_ned_frd

SIM_NAMESPACE = "px4sim"  # the stand-in PX4's own Zenoh keys, apart from the bridge's
MISSION = Path(__file__).resolve().parent / "missions" / "short.toml"


@dataclass
class Bridged:
    sim: HostProcess
    bridge: HostProcess
    sim_port: int  # the stand-in's Zenoh (namespace SIM_NAMESPACE)
    port: int  # the bridge's Zenoh, where the ground hosts connect
    logs: Path


@pytest.fixture
def bridged(tmp_path: Path) -> Iterator[Bridged]:
    sim_port, port, api_port = free_tcp_port(), free_tcp_port(), free_udp_port()
    sim_flags = [
        "--namespace",
        SIM_NAMESPACE,
        "--mavlink",
        "--mavlink-api",
        f"127.0.0.1:{api_port}",
        "--mavlink-gcs",
        "off",
    ]
    sim = start_host("sim-host", [*loopback_flags(sim_port, listen=True), *sim_flags], tmp_path)
    bridge = start_host(
        "px4-bridge", [*loopback_flags(port, listen=True), "--px4", f"udpin://127.0.0.1:{api_port}"], tmp_path
    )
    try:
        yield Bridged(sim, bridge, sim_port, port, tmp_path)
    finally:
        for host in (bridge, sim):
            host.stop()


def test_the_operators_mission_through_the_bridge_flies_the_sim_and_the_avatar_records_it(
    bridged: Bridged,
) -> None:
    recording = bridged.logs / "bridged.rrd"
    avatar = start_host(
        "avatar-host", [*loopback_flags(bridged.port, listen=False), "--save", str(recording)], bridged.logs
    )
    vehicle = Watch.client(bridged.sim_port, keys=KeySpace(SIM_NAMESPACE))
    ground = Watch.client(bridged.port, (VehiclePose, VehicleStatus, ArmJoints))
    try:
        assert wait_for_hosts(bridged.port, ["px4-bridge", "avatar-host"], 30.0)
        assert wait_until(ground.update, 20.0), (
            f"no state from the bridge: {bridged.bridge.log_path.read_text()}"
        )
        operator = start_host(
            "operator-host",
            [*loopback_flags(bridged.port, listen=False), "--mission", str(MISSION)],
            bridged.logs,
        )
        assert operator.process.wait(timeout=60.0) == 0, operator.log_path.read_text()
        target = np.array(load_mission(MISSION).setpoints()[0].position_enu_m)
        vehicle.take_in()
        assert np.linalg.norm(vehicle.position - target) < 0.05, vehicle.position  # the sim itself flew it
        status = vehicle.status
        assert status is not None and status.offboard and status.accepted["mavlink"] > 0
        ground.take_in()
        assert np.linalg.norm(ground.position - vehicle.position) < 0.02  # the bridge's pose is the sim's
        arm = ground.of(ArmJoints)[-1].body  # the arm too, through DEBUG_FLOAT_ARRAY 'arm'
        commanded = load_mission(MISSION).steps[2].arm
        assert commanded is not None and arm.gripper_closed == commanded.gripper_closed
        assert np.allclose(arm.positions_rad, commanded.joint_positions_rad, atol=0.05), arm.positions_rad
        assert arm.reflects is not None and arm.reflects.source.startswith("operator-host")

        # The operator has gone: the bridge stops streaming, and the vehicle fails safe by itself.
        held = vehicle.wait_status(0, lambda s: s.failsafe == "hold", 5.0, "holding after the stream stopped")
        assert not held.body.offboard
        assert ground.wait_status(0, lambda s: "PX4 left OFFBOARD" in s.setpoints_blocked, 5.0, "blocked")
    finally:
        vehicle.close()
        ground.close()
        avatar.stop()
    stamps_ns, positions_m, _ = read_base(recording)
    assert len(stamps_ns) > 100 and np.all(np.diff(stamps_ns) > 0)
    assert positions_m[0, 2] < 0.35 and np.linalg.norm(positions_m - target, axis=1).min() < 0.05


def test_teleop_bench_attach_measures_the_hop_through_the_bridge(bridged: Bridged, tmp_path: Path) -> None:
    mission = tmp_path / "hover.toml"
    mission.write_text(MISSION.read_text().replace("at_s = 7.0", "at_s = 16.0"))
    assert wait_for_hosts(bridged.port, ["px4-bridge"], 30.0)
    operator = start_host(
        "operator-host",
        [*loopback_flags(bridged.port, listen=False), "--mission", str(mission)],
        bridged.logs,
    )
    figures = tmp_path / "bench.json"
    try:
        assert wait_until(lambda: "offboard: yes" in operator.log_path.read_text(), 30.0), (
            operator.log_path.read_text()
        )
        flags = [
            *loopback_flags(bridged.port, listen=False),
            "--json",
            str(figures),
            "--out",
            str(tmp_path / "b"),
        ]
        bench = subprocess.run(
            [
                str(BIN_DIR / "teleop-bench"),
                "attach",
                "--vehicle-role",
                "px4-bridge",
                "--duration",
                "4",
                *flags,
            ],
            capture_output=True,
            text=True,
            timeout=120,
        )
        assert bench.returncode == 0, bench.stdout + bench.stderr
    finally:
        operator.stop()
    hops = json.loads(figures.read_text())["hops"]
    assert hops["cmd/setpoint"]["count"] > 20 and hops["vehicle/pose"]["count"] > 100, hops
    assert 0 < hops["cmd/setpoint tick wait"]["p50_ms"] < 20.0, hops[
        "cmd/setpoint tick wait"
    ]  # in the bridge


def _heartbeat(custom_mode: int, armed: bool) -> mavlink.MAVLink_heartbeat_message:
    base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (mavlink.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0)
    return mavlink.MAVLink_heartbeat_message(13, 12, base, custom_mode, 4, 3)


@pytest.mark.parametrize(
    ("mode", "armed", "landed", "expected"),
    [
        (px4.LOITER, False, mavlink.MAV_LANDED_STATE_ON_GROUND, ("disarmed", False)),
        (px4.LOITER, True, mavlink.MAV_LANDED_STATE_ON_GROUND, ("armed", False)),
        (px4.TAKEOFF, True, mavlink.MAV_LANDED_STATE_TAKEOFF, ("takeoff", False)),
        (px4.LOITER, True, mavlink.MAV_LANDED_STATE_IN_AIR, ("flying", False)),
        (px4.OFFBOARD, True, mavlink.MAV_LANDED_STATE_IN_AIR, ("flying", True)),
        (px4.LAND, True, mavlink.MAV_LANDED_STATE_LANDING, ("landing", False)),
    ],
)
def test_px4_modes_are_the_buses_modes(
    mode: int, armed: bool, landed: int, expected: tuple[str, bool]
) -> None:
    flight = convert.flight(_heartbeat(mode, armed), landed)
    assert (flight.mode, flight.offboard) == expected


def test_attitudes_that_are_not_rotations_are_refused() -> None:
    q = quaternion_ned_frd((0.0, 0.0, math.sin(0.3), math.cos(0.3)))
    good = mavlink.MAVLink_attitude_quaternion_message(0, *q, 0.1, 0.2, 0.3, [0.0] * 4)
    assert isinstance(convert.attitude(good), convert.Attitude)
    for bad in ((math.nan, 0.0, 0.0, 1.0), (0.5, 0.0, 0.0, 0.5)):
        message = mavlink.MAVLink_attitude_quaternion_message(0, *bad, 0.0, 0.0, 0.0, [0.0] * 4)
        assert isinstance(convert.attitude(message), str)


def test_a_setpoint_goes_to_px4_in_ned_with_its_heading() -> None:
    target = convert.position_target(Setpoint((1.0, 2.0, 3.0), (0.5, 0.0, 0.0), 0.0), 1234)
    assert (target.x, target.y, target.z) == (2.0, 1.0, -3.0)
    assert (target.vx, target.vy, target.vz) == (0.0, 0.5, -0.0)
    assert target.yaw == pytest.approx(math.pi / 2) and target.coordinate_frame == mavlink.MAV_FRAME_LOCAL_NED
    assert convert.mode_request("resume") is None
    hold = convert.mode_request("hold")
    assert hold is not None and (hold.param2, hold.param3) == (px4.MAIN_AUTO, px4.SUB_LOITER)


@pytest.mark.parametrize(
    ("url", "device"),
    [
        ("udpin://0.0.0.0:14540", ("udpin:0.0.0.0:14540", 0)),
        ("udp://:14540", ("udpin:0.0.0.0:14540", 0)),
        ("serial:///dev/ttyACM0:57600", ("/dev/ttyACM0", 57600)),
        ("tcp://10.0.0.2:5760", ("tcp:10.0.0.2:5760", 0)),
    ],
)
def test_px4_urls_name_mavutils_devices(url: str, device: tuple[str, int]) -> None:
    assert mavutil_device(url) == device


def test_a_bad_px4_url_says_what_is_expected() -> None:
    with pytest.raises(StartupError, match="scheme"):
        mavutil_device("ftp://x")


def test_the_arm_travels_as_one_float_array_and_a_bad_one_is_refused() -> None:
    state = arm_array.ArmState((0.1, -0.2, 0.3), (0.0, 0.5, -0.5), 0.04, (0.01, -0.01), True)
    data = arm_array.pack(state)
    assert len(data) == 58 and arm_array.unpack(data) == state
    assert isinstance(arm_array.unpack(data[:5]), str)
    assert isinstance(arm_array.unpack([math.nan, *data[1:]]), str)
    assert "data[9]" in str(arm_array.unpack([*data[:9], 0.5, *data[10:]]))
    assert arm_array.is_arm("arm\x00\x00") and not arm_array.is_arm("other")


def test_arm_targets_outside_their_ranges_are_refused_not_clamped() -> None:
    assert _joint_refusal((0.0, 0.3, 0.6)) is None
    refusal = _joint_refusal((0.0, 1.2, 0.6))
    assert refusal is not None and refusal.field == "joint_positions_rad[1]" and "arm_pitch" in refusal.reason
