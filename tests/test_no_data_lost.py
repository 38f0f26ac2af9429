"""No data lost: a 60 s flight at 200 Hz is recorded without a sequence gap per key, and a recording
whose avatar was SIGKILLed still opens and holds everything up to the last second.

Real processes on loopback (sim-host, avatar-host --save, operator-host flying a mission), explicit
endpoints, multicast scouting off; gaps are counted from the recording itself (`seq/<key>`), over
everything published once the avatar was online. The few ms before (the sim taking in the
avatar's subscriptions, where Zenoh 1.10 can drop a message or two: README, "No data lost") are
printed as the set-up figures.
"""

from __future__ import annotations

import json
import re
import signal
import time
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path

import numpy as np
import pytest
import rerun as rr
from conftest import wait_until
from numpy.typing import NDArray
from watcher import Watch

from avatar_host.daemon import RECORDING_FLUSH_PERIOD_S, STATE_KEYS, open_recording
from avatar_host.overlays import at_message, delay_entity, end_message
from avatar_host.recording import (
    complete_rrd_bytes,
    gaps_per_key,
    open_rrd,
    read_seqs,
    read_stamped_seqs,
    sequence_gaps,
)
from avatar_host.robot import ROOT_FRAME, read_base
from avatar_host.world import FRAMES_ENTITY, WORLD_FRAME
from harness.hosts import HostProcess, loopback_flags, start_host, wait_for_hosts
from schemas import ArmCommand, ArmJoints, Setpoint, VehiclePose
from schemas.ports import free_tcp_port

FLIGHT_S = 60.0
STATE_RATE_HZ = 200.0
STATUS_RATE_HZ = 10.0
OBJECTS_RATE_HZ = 50.0
RATES_HZ = {
    VehiclePose.KEY: STATE_RATE_HZ,
    ArmJoints.KEY: STATE_RATE_HZ,
    "vehicle/status": STATUS_RATE_HZ,
    "world/objects": OBJECTS_RATE_HZ,
}
MIN_COUNT_FRACTION = 0.95  # of what the sim published in FLIGHT_S (FLIGHT_S * rate * its real-time factor)
KILL_AFTER_S = 10.0
MUST_HOLD_UP_TO_S_BEFORE_KILL = 1.0
# A 60 s flight: take off, laps of a 1.5 m square at 1.5 m with the arm swinging, land at the end.
SQUARE_ENU_M = ((1.0, 0.5, 1.5), (1.0, -1.0, 1.5), (-0.5, -1.0, 1.5), (-0.5, 0.5, 1.5))
ARM_POSES_RAD = ((0.5, 0.4, 0.8), (-0.5, -0.3, 0.2), (0.0, 0.6, 1.2), (0.3, 0.0, -0.5))
WAYPOINT_PERIOD_S = 4.0
LAND_AT_S = 55.0


def flight_mission_toml(duration_s: float = FLIGHT_S) -> str:
    steps = [
        '[[step]]\nat_s = 0.0\nmode = "arm"\n'
        "arm = { joint_positions_rad = [0.0, 0.0, 0.0], gripper_closed = false }",
        '[[step]]\nat_s = 0.5\nmode = "takeoff"',
    ]
    at_s, index = 3.0, 0
    while at_s < LAND_AT_S:
        x, y, z = SQUARE_ENU_M[index % len(SQUARE_ENU_M)]
        arm = ARM_POSES_RAD[index % len(ARM_POSES_RAD)]
        steps.append(
            f"[[step]]\nat_s = {at_s:.1f}\n"
            f"setpoint = {{ position_enu_m = [{x}, {y}, {z}], yaw_rad = {0.2 * (index % 3):.1f} }}\n"
            f"arm = {{ joint_positions_rad = [{arm[0]}, {arm[1]}, {arm[2]}], "
            f"gripper_closed = {'true' if index % 2 else 'false'} }}"
        )
        at_s, index = at_s + WAYPOINT_PERIOD_S, index + 1
    steps.append(f'[[step]]\nat_s = {LAND_AT_S:.1f}\nmode = "land"')
    steps.append(f"[[step]]\nat_s = {duration_s:.1f}\nend = true")
    return 'name = "sixty-seconds"\n\n' + "\n\n".join(steps) + "\n"


# --- the pure parts and the reader, on real Rerun files -------------------------------------------


def test_sequence_gaps_count_missing_messages_not_restarts() -> None:
    assert sequence_gaps(np.arange(10, dtype=np.int64)) == 0
    assert sequence_gaps(np.array([0, 1, 2, 5, 6, 9], dtype=np.int64)) == 4
    assert sequence_gaps(np.array([7, 8, 9, 0, 1, 2], dtype=np.int64)) == 0  # a restarted publisher
    assert sequence_gaps(np.zeros(0, dtype=np.int64)) == 0
    assert gaps_per_key({"a": np.array([0, 2], dtype=np.int64), "b": np.array([3], dtype=np.int64)}) == {
        "a": 1,
        "b": 0,
    }


def _write_avatar_like_recording(path: Path, messages: int, per_flush: int) -> None:
    """Poses logged the way the avatar logs them (the avatar's own sinks and batcher), flushed
    every `per_flush` messages so the file holds many messages."""
    rec = open_recording(path, spawn=False, viewer_urls=[])
    for seq in range(messages):
        at_message(rec, VehiclePose.KEY, 1_000_000_000 + seq * 5_000_000, seq)
        pose = rr.Transform3D(
            translation=[seq * 0.01, 0.0, 1.0], parent_frame=WORLD_FRAME, child_frame=ROOT_FRAME
        )
        rec.log(FRAMES_ENTITY, pose)
        rec.log(delay_entity(VehiclePose.KEY), rr.Scalars([0.5]))
        end_message(rec, VehiclePose.KEY)
        at_message(rec, Setpoint.KEY, 1_000_000_000 + seq * 5_000_000, seq // 4)  # a second key
        end_message(rec, Setpoint.KEY)
        if seq % per_flush == per_flush - 1:
            rec.flush(timeout_sec=5.0)
    rec.flush(timeout_sec=5.0)
    rec.disconnect()


def test_a_recording_cut_off_mid_message_reads_every_message_before_the_cut(tmp_path: Path) -> None:
    whole = tmp_path / "whole.rrd"
    _write_avatar_like_recording(whole, messages=400, per_flush=20)
    seqs = read_seqs(whole)
    assert np.array_equal(seqs[VehiclePose.KEY], np.arange(400)), seqs
    data = whole.read_bytes()
    cut = tmp_path / "cut.rrd"
    previous = 0
    for size_bytes in np.linspace(len(data) * 0.2, len(data) - 1, 12).astype(int):
        cut.write_bytes(data[:size_bytes])
        complete_bytes = complete_rrd_bytes(cut)
        assert complete_bytes <= size_bytes
        if complete_bytes < size_bytes:  # a torn last message: Rerun's own reader gives up on the file
            # (how depends on where the cut falls: in a chunk, or before the store's info is whole)
            refused = r"exceeds file size|too small|No recording store"
            with pytest.raises((RuntimeError, ValueError), match=refused):
                list(open_rrd(cut).stream())
        poses = read_seqs(cut).get(VehiclePose.KEY, np.zeros(0, dtype=np.int64))
        # Everything before the cut, in order, without a hole; more the later the cut.
        assert np.array_equal(poses, np.arange(len(poses))), (size_bytes, poses)
        assert len(poses) >= previous
        previous = len(poses)
    assert previous > 300
    assert cut.stat().st_size == len(data) - 1  # the reader never changes the file it reads


# --- the real hosts ----------------------------------------------------------------------------------


@dataclass(frozen=True)
class Hosts:
    sim: HostProcess
    avatar: HostProcess
    online_ns: int  # when the test saw both hosts' tokens: the avatar's subscriptions are all in place


def _start_sim_and_avatar(out: Path, port: int, recording: Path) -> Hosts:
    rates = ["--state-rate-hz", str(STATE_RATE_HZ), "--status-rate-hz", str(STATUS_RATE_HZ)]
    sim = start_host("sim-host", [*loopback_flags(port, listen=True), *rates], out)
    avatar = start_host(
        "avatar-host",
        [
            *loopback_flags(port, listen=False),
            "--save",
            str(recording),
            "--stats-json",
            str(out / "avatar-stats.json"),
        ],
        out,
    )
    assert wait_for_hosts(port, ["sim-host", "avatar-host"], 30.0), sim.log_text() + avatar.log_text()
    return Hosts(sim, avatar, time.time_ns())


def _start_operator(out: Path, port: int) -> HostProcess:
    mission = out / "sixty_seconds.toml"
    mission.write_text(flight_mission_toml())
    return start_host("operator-host", [*loopback_flags(port, listen=False), "--mission", str(mission)], out)


_LOG_LINE = re.compile(r"^(\d{4}-\d\d-\d\d \d\d:\d\d:\d\d,\d{3}) \w+ sim_host: (.*)$", re.MULTILINE)


def sim_real_time_factor(sim_log: str) -> float:
    """Simulated s per wall-clock s over the sim's run, from its log (≤ 1: on a busy, shared machine
    the 1 kHz loop falls behind and publishes less than 200 Hz of wall-clock time)."""
    lines = {text.split(" ")[0]: stamp for stamp, text in _LOG_LINE.findall(sim_log)}
    simulated = re.search(r"stopped after ([\d.]+) s simulated", sim_log)
    assert "running" in lines and "stopped" in lines and simulated is not None, sim_log[-2000:]
    wall_s = (_log_time(lines["stopped"]) - _log_time(lines["running"])).total_seconds()
    return min(1.0, float(simulated.group(1)) / wall_s)


def _log_time(stamp: str) -> datetime:
    return datetime.strptime(stamp, "%Y-%m-%d %H:%M:%S,%f")


@dataclass(frozen=True)
class Figures:
    """Per key, the seqs recorded since the avatar was online and the gaps among them, and the gaps
    in its set-up (from its first message until it was online; printed, not asserted: see
    README, 'No data lost')."""

    seqs: dict[str, NDArray[np.int64]]
    gaps: dict[str, int]
    setup_gaps: dict[str, int]

    @staticmethod
    def of(recording: Path, online_ns: int) -> Figures:
        stamped = read_stamped_seqs(recording)
        since = {key: pairs[pairs[:, 0] >= online_ns, 1] for key, pairs in stamped.items()}
        setup = {key: pairs[pairs[:, 0] < online_ns, 1] for key, pairs in stamped.items()}
        return Figures(since, gaps_per_key(since), gaps_per_key(setup))

    def __str__(self) -> str:
        return "; ".join(
            f"{key}: {len(values)} messages (seq {values.min()}…{values.max()}), {self.gaps[key]} gaps"
            f" (set-up: {self.setup_gaps[key]})"
            for key, values in self.seqs.items()
            if len(values)
        )


def test_a_60_s_flight_at_200_hz_is_recorded_with_zero_sequence_gaps_per_key(tmp_path: Path) -> None:
    port, recording = free_tcp_port(), tmp_path / "flight.rrd"
    hosts = _start_sim_and_avatar(tmp_path, port, recording)
    operator: HostProcess | None = None
    try:
        operator = _start_operator(tmp_path, port)
        assert operator.process.wait(timeout=FLIGHT_S + 60.0) == 0, operator.log_text()
        assert hosts.avatar.stop(timeout_s=10.0) == 0, hosts.avatar.log_text()  # clean: all flushed
    finally:
        for host in (operator, hosts.avatar, hosts.sim):
            if host is not None:
                host.stop()
    figures = Figures.of(recording, hosts.online_ns)
    real_time_factor = sim_real_time_factor(hosts.sim.log_text())
    report = f"{figures}; sim real-time factor {real_time_factor:.2f}"
    print(f"\n60 s flight recording: {report}")
    for key in (*STATE_KEYS, Setpoint.KEY, ArmCommand.KEY):
        assert len(figures.seqs.get(key, ())) > 0, f"no seq/{key} timeline in the recording: {report}"
        assert figures.gaps[key] == 0, f"sequence gaps in the recording: {report}"
    for key, rate_hz in RATES_HZ.items():
        count, published = len(figures.seqs[key]), FLIGHT_S * rate_hz * real_time_factor
        assert count >= MIN_COUNT_FRACTION * published, (
            f"{key}: {count} messages recorded ({count / (FLIGHT_S * rate_hz):.1%} of {FLIGHT_S:.0f} s "
            f"at {rate_hz:.0f} Hz), expected ≥ {MIN_COUNT_FRACTION:.0%} of the {published:.0f} the sim "
            f"published in {FLIGHT_S:.0f} s: {report}"
        )
    keys = json.loads((tmp_path / "avatar-stats.json").read_text())["keys"]
    received = {key: keys[key]["accepted"] for key in STATE_KEYS}
    recorded = {key: len(read_seqs(recording)[key]) for key in STATE_KEYS}
    assert received == recorded, f"taken in {received}, recorded {recorded}"  # the file has all it took in
    _, positions_m, _ = read_base(recording)
    airborne_s = np.count_nonzero(positions_m[:, 2] > 1.0) / (STATE_RATE_HZ * real_time_factor)
    assert airborne_s > 0.75 * LAND_AT_S, f"the vehicle flew above 1 m for only {airborne_s:.1f} s"


def test_a_sigkilled_avatar_s_recording_opens_and_holds_everything_up_to_the_last_second(
    tmp_path: Path,
) -> None:
    port, recording = free_tcp_port(), tmp_path / "killed.rrd"
    hosts = _start_sim_and_avatar(tmp_path, port, recording)
    observer: Watch | None = None  # a second, independent subscriber
    operator: HostProcess | None = None
    try:
        observer = watch = Watch.client(port, (VehiclePose, ArmJoints))
        assert wait_until(lambda: bool(watch.poses), 10.0)
        operator = _start_operator(tmp_path, port)
        kill_at_ns = time.time_ns() + int(KILL_AFTER_S * 1e9)
        assert wait_until(lambda: watch.poses[-1].header.stamp_ns >= kill_at_ns, KILL_AFTER_S + 30.0)
        assert hosts.avatar.process.poll() is None, hosts.avatar.log_text()
        killed_ns = time.time_ns()
        hosts.avatar.process.send_signal(signal.SIGKILL)
        hosts.avatar.process.wait()
    finally:
        for host in (operator, hosts.avatar, hosts.sim):
            if host is not None:
                host.stop()
        if observer is not None:
            observer.close()
    size_bytes, complete_bytes = recording.stat().st_size, complete_rrd_bytes(recording)
    figures = Figures.of(recording, hosts.online_ns)  # opens without error, torn or not
    rtf = sim_real_time_factor(hosts.sim.log_text())
    report = [
        f"file {size_bytes} B, {size_bytes - complete_bytes} B torn at the end; {figures}; "
        f"sim real-time factor {rtf:.2f}"
    ]
    cutoff_ns = killed_ns - int(MUST_HOLD_UP_TO_S_BEFORE_KILL * 1e9)
    for kind in (VehiclePose, ArmJoints):
        key, observed = kind.KEY, [(m.header.seq, m.header.stamp_ns) for m in watch.of(kind)]
        recorded, seen = figures.seqs[key], np.array(observed, dtype=np.int64)
        published = seen[seen[:, 1] >= hosts.online_ns]
        due = published[published[:, 1] <= cutoff_ns, 0]
        missing_due = np.setdiff1d(due, recorded)
        before_kill = published[published[:, 1] <= killed_ns]
        tail_missing = np.setdiff1d(before_kill[:, 0], recorded)
        tail_ms = (killed_ns - before_kill[np.isin(before_kill[:, 0], recorded), 1].max()) * 1e-6
        report.append(
            f"{key}: {len(due)} published up to 1 s before the kill, {len(missing_due)} of them missing; "
            f"{len(tail_missing)} missing from the last second (the newest recorded {tail_ms:.0f} ms "
            f"before the kill)"
        )
        assert len(missing_due) == 0, f"{key}: lost before the last second: {missing_due[:20]}; {report}"
        # A flight's worth was published (the factor is the whole run's; it dips while hosts start).
        assert len(due) > 0.7 * (KILL_AFTER_S - MUST_HOLD_UP_TO_S_BEFORE_KILL) * STATE_RATE_HZ * rtf, report
        assert figures.gaps[key] == 0, report
    print("\nSIGKILL after flying: " + "; ".join(report))
    assert RECORDING_FLUSH_PERIOD_S <= 0.5
