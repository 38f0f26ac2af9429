"""A runaway operator: 10,000 valid setpoints a second for 10 s against the real sim-host."""

from __future__ import annotations

import itertools
import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import psutil
from conftest import wait_until
from sprayer import flood_position_m
from watcher import Watch, fly_up

from harness.hosts import loopback_flags, start_host
from schemas import VehiclePose, VehicleStatus
from schemas.bus import Received

FLOOD_RATE_HZ = 10_000.0
FLOOD_S = 10.0
CONTROL_S = 5.0  # the same spray on a key the sim ignores: what the sprayer's own CPU costs the sim
SPRAYER = Path(__file__).resolve().parent / "sprayer.py"
MIB = 1 << 20


class MemorySampler:
    """The sim's resident memory, sampled every half second (called on each poll of a Watch)."""

    def __init__(self, pid: int) -> None:
        self.process = psutil.Process(pid)
        self.rss_bytes: list[tuple[float, int]] = []  # (wall clock s, bytes)
        self._next_sample_s = 0.0

    def __call__(self) -> None:
        now_s = time.time()
        if now_s >= self._next_sample_s:
            self.rss_bytes.append((now_s, self.process.memory_info().rss))
            self._next_sample_s = now_s + 0.5


def test_a_flood_of_valid_setpoints_keeps_the_physics_rate_and_flies_on_the_newest(
    tmp_path: Path, port: int
) -> None:
    stats_path = tmp_path / "sim-stats.json"
    flags = [*loopback_flags(port, listen=True), "--stats-json", str(stats_path)]
    sim = start_host("sim-host", flags, tmp_path)
    memory = MemorySampler(sim.process.pid)
    watch = Watch.client(port, on_poll=memory)
    try:
        fly_up(watch)
        control_started_s = time.time()
        _spray(port, CONTROL_S, "spray/control")
        control_ended_s = started_s = time.time()
        sprayer = _spray(port, FLOOD_S)
        ended_s = time.time()
        report = json.loads(sprayer.stdout)
        final_m = np.array(flood_position_m(report["last_seq"], FLOOD_RATE_HZ))
        # A sim that fell behind (a loaded machine) still has setpoints waiting: let it take
        # them in, up to the flood's last 10 ms, before its counts are read.
        wait_until(lambda: _newest_applied_seq(watch) >= report["last_seq"] - 100, 60.0)
        wait_until(lambda: bool(watch.poses) and _distance_m(watch.poses[-1], final_m) < 0.03, 10.0)
    finally:
        watch.close()
    assert sim.process.poll() is None, sim.log_text()
    assert sim.stop() == 0, sim.log_text()
    stats = json.loads(stats_path.read_text())

    # The flood really was 10,000 a second, and the sim accounted for every setpoint: it checked each
    # one its tick's budget paid for, and dropped the older ones unread (counted); commands are sent
    # drop-when-congested (only the newest matters), and each one Zenoh dropped on the way, or the
    # sim dropped unread, shows as a sequence gap.
    assert report["rate_hz"] > 0.95 * FLOOD_RATE_HZ, report
    setpoints = stats["keys"]["cmd/setpoint"]
    assert setpoints["invalid"] == 0, setpoints
    # The physics rate holds: simulated time advances with wall time during the flood, as it does
    # while the same spray goes to a key the sim ignores (on 2 vCPUs the sprayer itself takes a
    # core: that control tells what the machine allows, the flood what taking it in costs).
    control = _sim_rate(watch.statuses, control_started_s + 1.0, control_ended_s)
    rate = _sim_rate(watch.statuses, started_s + 1.0, ended_s)
    rate_note = f"simulated/wall time during the flood {rate:.3f}, control {control:.3f}"
    rate_holds = rate > min(0.97, control - 0.03)

    # Each setpoint that arrived is accepted, refused (stale, out of order) or dropped unread; what
    # is left is the flood's tail still in flight (at most its last 10 ms).
    unaccounted = report["sent"] - setpoints["accepted"] - setpoints["refused"] - setpoints["gaps"]
    assert unaccounted >= 0, (setpoints, report)
    assert unaccounted <= 100, (setpoints, report)

    # It flies on the newest setpoint: the applied one is never older than a few ticks, and the
    # vehicle ends where the last one points.
    applied = [(p.header.stamp_ns, p.body.reflects) for p in watch.poses if p.body.reflects is not None]
    refs = [ref for _, ref in applied if ref.source == "sprayer"]
    assert all(b.seq >= a.seq for a, b in itertools.pairwise(refs)), "an older setpoint applied after a newer"
    last_sent_ns = max(ref.stamp_ns for ref in refs)
    ages_ms = np.array(
        [(stamp_ns - ref.stamp_ns) * 1e-6 for stamp_ns, ref in applied if stamp_ns <= last_sent_ns]
    )
    p50, p99 = np.percentile(ages_ms, [50, 99])
    assert _distance_m(watch.poses[-1], final_m) < 0.03

    # Memory stays flat once the flood is under way.
    rss = [(t, r) for t, r in memory.rss_bytes if started_s + 2.0 <= t <= ended_s]
    growth_mib = (max(r for _, r in rss) - rss[0][1]) / MIB
    assert growth_mib < 8.0, f"sim-host RSS grew {growth_mib:.1f} MiB during the flood"
    dropped = setpoints["dropped_unread"]
    print(
        f"flood {report['rate_hz']:.0f}/s for {report['wall_s']:.1f} s: sim/wall time {rate:.3f} "
        f"(control {control:.3f}), applied setpoint age p50 {p50:.2f} ms p99 {p99:.2f} ms, "
        f"RSS growth {growth_mib:.1f} MiB, checked {setpoints['accepted'] + setpoints['refused']}, "
        f"dropped unread {dropped}, lost on the way {max(0, setpoints['gaps'] - dropped)}, "
        f"overruns {stats['loop_overruns']} in {stats['ticks']} ticks, "
        f"a command's check {stats['command_cost_ms'] * 1e3:.0f} us"
    )
    # The physics rate holds: each tick checks no more setpoints than its budget pays for (before
    # that budget, 10,000 setpoints a second ran the sim at 0.05-0.5 of real time on this VM).
    assert rate_holds, rate_note
    assert p99 < 20.0, f"age of the applied setpoint p50 {p50:.2f} ms, p99 {p99:.2f} ms"


def _spray(port: int, duration_s: float, key: str | None = None) -> subprocess.CompletedProcess[str]:
    command = [sys.executable, str(SPRAYER), "flood", "--connect", f"tcp/127.0.0.1:{port}",
               "--rate-hz", str(FLOOD_RATE_HZ), "--duration-s", str(duration_s)]  # fmt: skip
    if key is not None:
        command += ["--key", key]
    done = subprocess.run(command, capture_output=True, text=True, timeout=duration_s + 60.0, check=False)
    assert done.returncode == 0, done.stderr
    return done


def _sim_rate(statuses: list[Received[VehicleStatus]], from_s: float, to_s: float) -> float:
    """Simulated seconds per wall second between the first and last status received in the window."""
    during = [s for s in statuses if from_s <= s.received_ns * 1e-9 <= to_s]
    # Two are enough for the rate; a sim far behind under the flood publishes its 10 Hz of
    # simulated time as a status every few wall seconds.
    assert len(during) >= 2, f"{len(during)} statuses from the sim in {to_s - from_s:.1f} s"
    first, last = during[0], during[-1]
    wall_s = (last.header.stamp_ns - first.header.stamp_ns) * 1e-9
    return (last.body.sim_time_s - first.body.sim_time_s) / wall_s


def _newest_applied_seq(watch: Watch) -> int:
    for pose in reversed(watch.poses[-50:]):
        if pose.body.reflects is not None and pose.body.reflects.source == "sprayer":
            return pose.body.reflects.seq
    return -1


def _distance_m(pose: Received[VehiclePose], target_m: np.ndarray) -> float:
    return float(np.linalg.norm(np.array(pose.body.position_enu_m) - target_m))
