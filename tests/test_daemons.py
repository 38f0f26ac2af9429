"""The three hosts as separate processes on loopback: a mission flown end to end, bad input, shutdown."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

import msgpack
import numpy as np
import psutil
import pytest
import zenoh
from conftest import loopback_options, wait_until
from watcher import Watch

from avatar_host.overlays import JOINTS_PLOT, delay_entity
from avatar_host.recording import read_scalars
from avatar_host.robot import read_base
from harness.demo import fly
from harness.hosts import BIN_DIR, HostProcess, loopback_flags, start_host, wait_for_hosts
from operator_host.mission import load_mission
from schemas import SCHEMA_VERSION, Header, KeySpace, Setpoint, VehiclePose, encode
from schemas.bus import Bus
from schemas.runtime import zenoh_config

SHORT_MISSION = Path(__file__).resolve().parent / "missions" / "short.toml"


@pytest.fixture(scope="module")
def flown(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """Fly the short mission once through all three daemons; return (mission file, recording)."""
    out = tmp_path_factory.mktemp("flight")
    recording = out / "flight.rrd"
    assert fly(SHORT_MISSION, out, recording) == 0, (out / "logs").glob("*.log")
    return SHORT_MISSION, recording


def test_mission_flown_end_to_end_moves_the_vehicle_to_the_setpoint(
    flown: tuple[Path, Path],
) -> None:
    mission_path, recording = flown
    target = np.array(load_mission(mission_path).setpoints()[0].position_enu_m)
    stamps_ns, positions_m, quaternions = read_base(recording)
    assert len(stamps_ns) > 500  # 200 Hz for several seconds
    assert np.all(np.diff(stamps_ns) > 0)
    assert positions_m[0, 2] < 0.3  # starts on its legs
    assert np.linalg.norm(positions_m[-1] - target) < 0.05
    assert np.allclose(np.linalg.norm(quaternions, axis=1), 1.0, atol=1e-5)


def test_recording_holds_arm_joints_and_positive_delays(flown: tuple[Path, Path]) -> None:
    _, recording = flown
    _, joints_rad = read_scalars(recording, f"/{JOINTS_PLOT}")
    assert joints_rad.shape[1] == 3
    assert np.allclose(joints_rad[-1], [0.4, 0.3, 0.6], atol=0.02)
    for key in ("vehicle/pose", "arm/joints", "vehicle/status"):
        _, delays_ms = read_scalars(recording, f"/{delay_entity(key)}")
        assert len(delays_ms) > 0, key
        assert np.all(delays_ms > 0) and np.median(delays_ms) < 100.0, key


def test_garbage_setpoints_are_rejected_counted_and_do_not_move_the_vehicle(
    tmp_path: Path, port: int
) -> None:
    sim = start_host("sim-host", loopback_flags(port, listen=True), tmp_path)
    observer = Watch.client(port)
    try:
        assert wait_until(observer.update, 30.0), sim.log_text()
        start_m = observer.position
        assert observer.session is not None
        raw = observer.session.declare_publisher("cmd/setpoint")
        assert wait_until(lambda: bool(getattr(raw.matching_status, "matching", False)), 5.0)
        nan_setpoint = {
            "header": {"seq": 1, "stamp_ns": 1, "source": "x", "version": 1},
            "position_enu_m": [float("nan"), 0.0, 2.0],
            "velocity_enu_mps": [0, 0, 0],
            "yaw_rad": 0.0,
        }
        stale = encode(
            Setpoint((0.0, 0.0, 2.0), (0.0, 0.0, 0.0), 0.0),
            Header(3, time.time_ns() - 5_000_000_000, "operator-host-old", SCHEMA_VERSION),
        )
        garbage = [b"\x00garbage", msgpack.packb([1, 2]), msgpack.packb(nan_setpoint), b"\xff" * 100, stale]
        for payload in garbage * 5:
            raw.put(payload)

        def all_counted() -> bool:
            assert observer.status is not None
            return observer.status.rejected.get("cmd/setpoint", 0) >= len(garbage) * 5

        assert wait_until(all_counted, 5.0)
        assert observer.status is not None
        assert observer.status.accepted["cmd/setpoint"] == 0  # the stale ones decode, then are refused
        assert observer.status.rejected["cmd/setpoint"] == len(garbage) * 5  # each counted once
        assert observer.status.last_setpoint_seq == -1
        # The newest reason: the last payload sent, a refusal naming its key and field.
        assert observer.status.last_rejection.startswith("cmd/setpoint: field 'header.stamp_ns': refused: ")
        assert "stale" in observer.status.last_rejection
        assert observer.status.mode == "disarmed"
        assert sim.process.poll() is None
        assert np.linalg.norm(observer.position - start_m) < 0.005
    finally:
        observer.close()
        assert sim.stop(timeout_s=5.0) == 0, sim.log_text()


def _ready_hosts(port: int, tmp_path: Path) -> list[HostProcess]:
    sim = start_host("sim-host", loopback_flags(port, listen=True), tmp_path)
    avatar = start_host(
        "avatar-host",
        [*loopback_flags(port, listen=False), "--save", str(tmp_path / "a.rrd")],
        tmp_path,
    )
    operator = start_host(
        "operator-host", [*loopback_flags(port, listen=False), "--mission", str(SHORT_MISSION)], tmp_path
    )
    assert wait_for_hosts(port, ["sim-host", "avatar-host", "operator-host"], 20.0)
    return [sim, avatar, operator]


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_each_daemon_exits_within_two_seconds_of_a_signal(tmp_path: Path, port: int, signum: int) -> None:
    hosts = _ready_hosts(port, tmp_path)
    for host in reversed(hosts):  # operator first, the sim (which the others connect to) last
        pid = host.process.pid
        host.process.send_signal(signum)
        try:
            code = host.process.wait(timeout=2.0)
        except subprocess.TimeoutExpired:
            for other in hosts:
                other.process.kill()
            pytest.fail(f"{host.name} still running 2 s after {signal.Signals(signum).name}")
        assert code == 0, host.log_text()
        assert not psutil.pid_exists(pid) or psutil.Process(pid).status() == psutil.STATUS_ZOMBIE
        assert "Traceback" not in host.log_text()


@pytest.mark.parametrize("executable", ["sim-host", "operator-host", "avatar-host", "px4-bridge"])
def test_help_describes_every_flag(executable: str) -> None:
    result = subprocess.run([str(BIN_DIR / executable), "--help"], capture_output=True, text=True, check=True)
    for flag in (
        "--connect",
        "--listen",
        "--mode",
        "--zenoh-config",
        "--namespace",
        "--no-multicast-scouting",
        "--log-level",
        "--host-id",
    ):
        assert flag in result.stdout, flag
    parser_flags = {
        "sim-host": (
            "--physics-rate-hz",
            "--state-rate-hz",
            "--status-rate-hz",
            "--start-position",
            "--urdf",
            "--mavlink",
            "--mavlink-api",
            "--home",
        ),
        "px4-bridge": ("--px4", "--setpoint-rate-hz", "--operator-timeout-s", "--urdf", "--world"),
        "operator-host": ("--input", "--mission", "--rate-hz", "--wait-for-vehicle-s"),
        "avatar-host": ("--save", "--spawn"),
    }[executable]
    for flag in parser_flags:
        assert flag in result.stdout, flag


def test_avatar_without_a_sink_says_how_to_add_one() -> None:
    result = subprocess.run([str(BIN_DIR / "avatar-host")], capture_output=True, text=True, timeout=30)
    assert result.returncode == 2
    assert "--save" in result.stderr


def test_operator_with_a_broken_mission_names_the_step(tmp_path: Path) -> None:
    mission = tmp_path / "broken.toml"
    mission.write_text("[[step]]\nat_s = 0.0\nsetpoint = { position_enu_m = [0, 0] }\n")
    result = subprocess.run(
        [str(BIN_DIR / "operator-host"), "--mission", str(mission), "--no-multicast-scouting"],
        capture_output=True,
        text=True,
        timeout=30,
    )
    assert result.returncode == 2
    assert "step 1" in result.stderr and "position_enu_m" in result.stderr


def test_sim_in_a_namespace_publishes_under_it(tmp_path: Path, port: int) -> None:
    sim = start_host("sim-host", [*loopback_flags(port, listen=True), "--namespace", "fleet/v7"], tmp_path)
    session = zenoh.open(zenoh_config(loopback_options(port, listen=False)))
    try:
        inside = Bus(session, KeySpace("fleet/v7"), "test-observer", "o").inbox(VehiclePose)
        assert wait_until(lambda: inside.newest() is not None, 15.0), sim.log_text()
    finally:
        session.close()
        assert sim.stop() == 0
    assert sys.executable  # the hosts ran from this interpreter's environment


def test_sim_serves_its_model_and_world_and_publishes_object_poses(tmp_path: Path, port: int) -> None:
    from schemas import RobotModel, WorldDescription, WorldObjects

    sim = start_host("sim-host", loopback_flags(port, listen=True), tmp_path)
    session = zenoh.open(zenoh_config(loopback_options(port, listen=False)))
    try:
        bus = Bus(session, KeySpace(), "test-observer", "o")
        objects = bus.inbox(WorldObjects)
        assert wait_until(lambda: objects.newest() is not None or objects.stats.accepted > 0, 20.0), (
            sim.log_text()
        )
        model = bus.query(RobotModel, timeout_s=5.0)
        assert model is not None and "<robot" in model.body.urdf_xml and "rotor_5" in model.body.urdf_xml
        world = bus.query(WorldDescription, timeout_s=5.0)
        assert world is not None
        names = {body.name for body in world.body.bodies}
        assert {"table", "payload"} <= names
        assert [zone.name for zone in world.body.zones] == ["drop_zone"]
        payload = next(b for b in world.body.bodies if b.name == "payload")
        assert payload.mass_kg == 0.16
    finally:
        session.close()
        assert sim.stop() == 0, sim.log_text()


def test_fast_sim_with_a_duration_exits_by_itself(tmp_path: Path, port: int) -> None:
    result = subprocess.run(
        [str(BIN_DIR / "sim-host"), *loopback_flags(port, listen=True), "--fast", "--duration", "2"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert result.returncode == 0, result.stderr
    assert "stopped after 2.0 s simulated" in result.stderr


@pytest.mark.parametrize(
    ("flags", "expected"),
    [
        (["--physics-rate-hz", "0"], "--physics-rate-hz must be positive"),
        (["--geofence", "0", "0", "0", "-1", "1", "1"], "--geofence"),
        (["--world", "/nonexistent/world.toml"], "cannot read world file"),
    ],
)
def test_sim_refuses_bad_flags_with_a_clear_error(tmp_path: Path, flags: list[str], expected: str) -> None:
    result = subprocess.run(
        [str(BIN_DIR / "sim-host"), "--no-multicast-scouting", *flags],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert result.returncode == 2
    assert expected in result.stderr
