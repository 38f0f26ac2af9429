"""sim-host --mavlink with the real MAVSDK (the `mavsdk` package, C++ MAVSDK) and raw pymavlink
traffic: a flight from take-off to landing, bad input while flying, and two commanders at once."""

from __future__ import annotations

import json
import math
import random
import socket
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from conftest import wait_until
from mavsdk.plugins.action.action import ActionError
from mavsdk.plugins.offboard.offboard import PositionNedYaw
from mavsdk.plugins.telemetry.telemetry import FlightMode, LandedState
from mavsdk_drone import Drone
from pymavlink.dialects.v20 import common as mavlink
from watcher import Watch, fly_up

from harness.hosts import HostProcess, loopback_flags, start_host
from schemas import ArmJoints, ModeCommand, Setpoint, VehiclePose, VehicleStatus
from schemas.ports import free_udp_port
from schemas.vehicle_limits import ARM_PITCH_RANGE_RAD
from sim_host.mavlink.frames import ned_of_enu

TAKEOFF_ALTITUDE_M = 2.0  # MIS_TAKEOFF_ALT, set by the test (the sim's default is 1.5)
HOVER_TOLERANCE_M = 0.05


@dataclass
class MavlinkSim:
    process: HostProcess
    api_port: int
    stats: Path
    watch: Watch

    def summary(self) -> dict[str, object]:
        """The run's figures, once the sim has stopped (its --stats-json)."""
        self.process.stop()
        figures: dict[str, object] = json.loads(self.stats.read_text())
        return figures


@pytest.fixture
def mavlink_sim(tmp_path: Path, port: int) -> Iterator[MavlinkSim]:
    api_port, stats = free_udp_port(), tmp_path / "sim-stats.json"
    flags = [
        "--mavlink",
        "--mavlink-api",
        f"127.0.0.1:{api_port}",
        "--mavlink-gcs",
        f"127.0.0.1:{free_udp_port()}",
    ]
    process = start_host(
        "sim-host", [*loopback_flags(port, listen=True), *flags, "--stats-json", str(stats)], tmp_path
    )
    watch = Watch.client(port, (VehiclePose, VehicleStatus, ArmJoints))
    try:
        assert wait_until(watch.update, 30.0), (
            f"no state from the sim: {process.log_path.read_text()[-2000:]}"
        )
        yield MavlinkSim(process, api_port, stats, watch)
    finally:
        watch.close()
        process.stop()


def assert_agrees(drone: Drone, watch: Watch) -> None:
    """MAVSDK's local position (NED) is vehicle/pose's (ENU) after the frame change."""
    watch.take_in()
    ned = np.array(drone.ned())
    assert np.allclose(ned, ned_of_enu(tuple(watch.position)), atol=0.02), (ned, watch.position)


def test_mavsdk_flies_a_square_in_ned_and_its_telemetry_agrees_with_vehicle_pose(
    mavlink_sim: MavlinkSim,
) -> None:
    drone, watch = Drone(mavlink_sim.api_port), mavlink_sim.watch
    try:
        drone.wait_healthy()
        drone.action.set_takeoff_altitude(TAKEOFF_ALTITUDE_M)
        assert drone.param.get_param_float("MIS_TAKEOFF_ALT") == pytest.approx(TAKEOFF_ALTITUDE_M)
        assert_agrees(drone, watch)  # on the ground
        rest_down_m = drone.ned()[2]
        drone.take_off()
        assert drone.telemetry.landed_state() == LandedState.IN_AIR
        altitude_m = rest_down_m - drone.ned()[2]
        assert altitude_m == pytest.approx(TAKEOFF_ALTITUDE_M, abs=0.05)

        down_m = drone.ned()[2]
        drone.offboard.set_position_ned(PositionNedYaw(0.0, 0.0, down_m, 0.0))
        drone.offboard.start()
        drone.wait(lambda: drone.telemetry.flight_mode() == FlightMode.OFFBOARD, 5.0, "offboard")
        for north_m, east_m in ((1.0, 0.0), (1.0, 1.0), (0.0, 1.0), (0.0, 0.0)):
            drone.fly_to(north_m, east_m, down_m)
            assert_agrees(drone, watch)
        status = watch.status
        assert status is not None and status.mode == "flying" and status.offboard
        the_arm_and_gripper_follow_actuator_and_gripper_commands(drone, watch)

        drone.action.hold()
        drone.wait(lambda: drone.telemetry.flight_mode() == FlightMode.HOLD, 5.0, "holding")
        landing_ns = time.time_ns()
        drone.action.land()
        drone.wait(lambda: drone.telemetry.flight_mode() == FlightMode.LAND, 5.0, "landing")
        drone.wait(lambda: not drone.telemetry.armed(), 30.0, "disarmed after the landing")
        assert drone.telemetry.landed_state() == LandedState.ON_GROUND
        assert (
            watch.wait_status(landing_ns, lambda s: s.mode == "disarmed", 5.0, "disarmed").body.accepted[
                "mavlink"
            ]
            > 0
        )
    finally:
        drone.close()
    summary = mavlink_sim.summary()["keys"]
    assert isinstance(summary, dict) and summary["mavlink"]["refused"] == 0, summary["mavlink"]


def the_arm_and_gripper_follow_actuator_and_gripper_commands(drone: Drone, watch: Watch) -> None:
    """DO_SET_ACTUATOR's first three are the joints, -1..1 of each range (MAVSDK: 1-based index);
    DO_GRIPPER grabs and releases."""
    low, high = ARM_PITCH_RANGE_RAD
    drone.action.set_actuator(2, 0.5)  # arm_pitch to three quarters of its range
    wanted_rad = low + 0.75 * (high - low)

    def pitched() -> bool:
        watch.take_in()
        joints = watch.of(ArmJoints)
        return bool(joints) and abs(joints[-1].body.positions_rad[1] - wanted_rad) < 0.02

    drone.wait(pitched, 10.0, f"arm_pitch at {wanted_rad:.3f} rad")
    drone.gripper.grab(1)
    drone.wait(lambda: watch.update() and watch.of(ArmJoints)[-1].body.gripper_closed, 5.0, "gripper closed")
    with pytest.raises(ActionError):
        drone.action.set_actuator(7, 0.0)  # another actuator set: unsupported
    drone.gripper.release(1)


def packed(message: mavlink.MAVLink_message, system_id: int = 245) -> bytes:
    encoder = mavlink.MAVLink(None, system_id, 190)
    data: bytes = message.pack(encoder)
    return data


def setpoint(x: float, y: float, z: float) -> mavlink.MAVLink_message:
    return mavlink.MAVLink_set_position_target_local_ned_message(
        0, 1, 1, mavlink.MAV_FRAME_LOCAL_NED, 0x9F8, x, y, z, 0, 0, 0, 0, 0, 0, 0.0, 0
    )


def command(number: int, *params: float) -> mavlink.MAVLink_message:
    full = (*params, *[0.0] * (7 - len(params)))
    return mavlink.MAVLink_command_long_message(1, 1, number, 0, *full)


class Intruder:
    """A MAVLink peer on the offboard-API port: learns the sim's socket from its first datagram."""

    def __init__(self, port: int) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", port))
        self.sock.settimeout(10.0)
        _, self.sim = self.sock.recvfrom(65535)
        self.sock.settimeout(0.0)
        self.parser = mavlink.MAVLink(None)
        self.seen: list[str] = []

    def send(self, data: bytes) -> None:
        self.sock.sendto(data, self.sim)

    def received(self, kind: str) -> list[mavlink.MAVLink_message]:
        got = []
        while True:
            try:
                data, _ = self.sock.recvfrom(65535)
            except BlockingIOError:
                return got
            messages = self.parser.parse_buffer(data) or []
            self.seen += [m.get_type() for m in messages]
            got += [m for m in messages if m.get_type() == kind]

    def close(self) -> None:
        self.sock.close()


def test_bad_mavlink_is_dropped_and_counted_while_the_vehicle_keeps_flying(mavlink_sim: MavlinkSim) -> None:
    watch = mavlink_sim.watch
    fly_up(watch)
    hover = watch.position
    intruder = Intruder(mavlink_sim.api_port)
    rng = random.Random(7)
    try:
        land = packed(command(mavlink.MAV_CMD_NAV_LAND))
        for _ in range(100):  # paced, so that the sim's socket buffer never overflows (UDP would drop)
            time.sleep(0.002)
            intruder.send(bytes(rng.randrange(256) for _ in range(rng.randrange(1, 300))))  # garbage
            corrupt = bytearray(land)
            corrupt[-3] ^= 0xFF  # the payload's last byte: the CRC no longer matches
            intruder.send(bytes(corrupt))
            intruder.send(packed(setpoint(math.nan, 0.0, -2.0)))  # NaN north
            intruder.send(
                packed(command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0.5))
            )  # neither arm nor disarm
        unknown = bytearray(packed(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3)))
        unknown[7:10] = (0xFE, 0xFF, 0x00)  # a message id no dialect here knows
        for _ in range(50):
            time.sleep(0.002)
            intruder.send(bytes(unknown))
        flood = packed(setpoint(math.nan, math.nan, math.nan))
        started = time.monotonic()
        sent = 0
        while time.monotonic() - started < 2.0:  # 10,000 a second, in bursts of 100
            for _ in range(100):
                intruder.send(flood)
            sent += 100
            time.sleep(max(0.0, started + sent / 10_000 - time.monotonic()))
        assert wait_until(
            lambda: (
                watch.update() and watch.status is not None and watch.status.rejected.get("mavlink", 0) > 300
            ),
            10.0,
        )
        status = watch.status
        assert status is not None and status.mode == "flying" and status.armed, status
        assert np.linalg.norm(watch.position - hover) < HOVER_TOLERANCE_M, (watch.position, hover)
        intruder.received("SYS_STATUS")  # what came during the flood
        errors: list[int] = []

        def counted_on_mavlink() -> bool:  # a SYS_STATUS since, its errors_comm counting the bad input
            errors.extend(m.errors_comm for m in intruder.received("SYS_STATUS"))
            return bool(errors) and max(errors) > 0

        assert wait_until(counted_on_mavlink, 5.0), (errors, intruder.seen[-50:])
    finally:
        intruder.close()
    link = mavlink_sim.summary()["keys"]["mavlink"]  # type: ignore[index]
    assert link["bad_data"] >= 200 and link["unknown"] >= 50 and link["malformed"] >= 200, link
    assert link["flooded"] > 0 and link["accepted"] == 0, link


def test_one_commander_at_a_time_the_other_is_refused_with_the_reason(mavlink_sim: MavlinkSim) -> None:
    watch = mavlink_sim.watch
    drone = Drone(mavlink_sim.api_port)
    try:
        drone.wait_healthy()
        fly_up(watch)  # the Zenoh operator arms and takes off: it commands
        with pytest.raises(ActionError):
            drone.action.land()
        drone.wait(lambda: drone.said("the Zenoh operator commands the vehicle"), 5.0, "told why")
        assert (
            watch.wait_status(0, lambda s: "mavlink" in s.last_rejection, 5.0, "the refusal").body.mode
            == "flying"
        )

        assert watch.bus is not None
        modes, setpoints = watch.bus.publisher(ModeCommand), watch.bus.publisher(Setpoint)
        modes.publish(ModeCommand("land"))
        drone.wait(lambda: not drone.telemetry.armed(), 30.0, "the Zenoh operator's landing")
        drone.take_off()  # disarmed: command is free, and MAVSDK takes it
        hold = watch.position
        after_ns = time.time_ns()
        for _ in range(20):
            setpoints.publish(Setpoint((hold[0] + 1.0, hold[1], hold[2]), (0.0, 0.0, 0.0), 0.0))
            time.sleep(0.05)
        refused = watch.wait_status(
            after_ns,
            lambda s: (
                s.last_rejection.startswith("cmd/setpoint") and "MAVLink system 245" in s.last_rejection
            ),
            5.0,
            "the Zenoh operator's setpoints refused",
        )
        assert refused.body.mode == "flying" and not refused.body.offboard
        drone.wait(lambda: drone.said("refused the Zenoh operator's commands"), 5.0, "told on MAVLink too")
        assert np.linalg.norm(watch.position - hold) < HOVER_TOLERANCE_M, (
            "the Zenoh operator's setpoints moved it"
        )
        drone.action.land()
        drone.wait(lambda: drone.telemetry.flight_mode() == FlightMode.LAND, 5.0, "MAVSDK's landing")
    finally:
        drone.close()
