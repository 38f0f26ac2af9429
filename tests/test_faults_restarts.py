"""Restarts and frozen peers, with the three hosts as real processes on loopback.

A test peer (Watch) listens on a port of its own: the sim connects to it, and the operator
connects to it as well as to the sim, so it sees the sim's presence, status and poses and the
operator's commands directly, whichever host is down or frozen. It does not gossip, so it never
tells a host where a restarted sim is: each host finds the sim again by its own Zenoh connect
retries, as it would with only the sim to connect to. The sim publishes its status at 50 Hz so
the figures read from it are good to 20 ms. Every figure is measured on this machine's wall
clock (one clock for every process) and printed: `pytest -s` shows them.
"""

from __future__ import annotations

import re
import signal
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path

import numpy as np
import pytest
from conftest import wait_until
from watcher import COMMANDS, STATE, Watch

from avatar_host.overlays import delay_entity
from avatar_host.recording import read_events, read_scalars, stream_chunks
from avatar_host.robot import read_base
from harness.hosts import HostProcess, loopback_flags, start_host
from operator_host.controller import ControllerState, HandState
from operator_host.sources import TraceRecorder
from schemas import ArmCommand, Header, ModeCommand, Setpoint, VehiclePose, VehicleStatus
from schemas.bus import Publisher, Received
from schemas.ports import free_tcp_port
from sim_host.daemon import SimConfig
from sim_host.safety import SafetyConfig

LEASE_S = 1.0  # transport/link/tx/lease in the default config and deploy/zenoh/*.json5
NOTICED_WITHIN_S = 1.5  # a frozen host is noticed within the lease, plus a margin for a busy machine
RECONNECT_WITHIN_S = 2.0
# Hold within 0.1 s of the setpoint timeout after the last setpoint (PX4's COM_OF_LOSS_T).
HOLD_WITHIN_S = SafetyConfig().setpoint_timeout_s + 0.1
MAX_COMMAND_AGE_S = SimConfig().max_command_age_s  # sim-host --max-command-age-s: older ones are stale
TICK_GRACE_S = 0.2  # a command already on its way when the vehicle went away (the loop ticks at 50 Hz)
STARTUP_S = 40.0  # a host's start on a busy 2-core machine
PRESENCE_SKEW_NS = 200_000_000  # how much earlier than this watcher another host may see a token
A_ENU_M = (0.0, 0.0, 1.5)
B_ENU_M = (1.0, 0.0, 1.5)
B_AT_S = 6.0
MISSION = f"""
name = "faults"
[[step]]
at_s = 0.0
mode = "arm"
arm = {{ joint_positions_rad = [0.0, 0.0, 0.0], gripper_closed = false }}
[[step]]
at_s = 0.3
mode = "takeoff"
[[step]]
at_s = 2.5
setpoint = {{ position_enu_m = {list(A_ENU_M)}, yaw_rad = 0.0 }}
[[step]]
at_s = {B_AT_S}
setpoint = {{ position_enu_m = {list(B_ENU_M)}, yaw_rad = 0.0 }}
[[step]]
at_s = 300.0
end = true
"""
WORLD_RECEIVED = "world 'pick-and-place yard' received"
OPERATOR_LOST = "offline: not streaming commands"
OPERATOR_BACK = "online: streaming commands again"
_LOG_STAMP = re.compile(r"^(\d{4}-\d\d-\d\d \d\d:\d\d:\d\d,\d{3}) ")


def log_times_ns(host: HostProcess, pattern: str, after_ns: int = 0) -> list[int]:
    """Wall-clock times (ns, to the ms of the log's stamp) of the host's log lines matching the
    regular expression `pattern`, logged at or after `after_ns`."""
    times: list[int] = []
    for line in host.log_text().splitlines():
        match = _LOG_STAMP.match(line)
        if match is not None and re.search(pattern, line):
            stamp_ns = int(datetime.strptime(match.group(1), "%Y-%m-%d %H:%M:%S,%f").timestamp() * 1e9)
            if stamp_ns >= after_ns - 1_000_000:  # the stamp is truncated to the ms
                times.append(stamp_ns)
    return times


def first_log_ns(host: HostProcess, pattern: str, after_ns: int, timeout_s: float) -> int:
    assert wait_until(lambda: bool(log_times_ns(host, pattern, after_ns)), timeout_s), (
        f"{host.name} did not log '{pattern}' within {timeout_s} s:\n{host.log_text()[-3000:]}"
    )
    return log_times_ns(host, pattern, after_ns)[0]


def received(status: VehicleStatus, key: str) -> int:
    """The commands on `key` the sim took in, accepted or rejected."""
    return status.accepted.get(key, 0) + status.rejected.get(key, 0)


def seconds(later_ns: int, earlier_ns: int) -> float:
    return (later_ns - earlier_ns) * 1e-9


def commands(watch: Watch) -> list[Received[Setpoint] | Received[ArmCommand] | Received[ModeCommand]]:
    return [*watch.setpoints, *watch.of(ArmCommand), *watch.of(ModeCommand)]


def commands_received(watch: Watch, after_ns: int, before_ns: int) -> list[Header]:
    """The headers of the commands that arrived between the two times."""
    return [c.header for c in commands(watch) if after_ns < c.received_ns < before_ns]


def assert_nothing_sent_before_the_vehicle(watch: Watch, sim_started_ns: int, online_ns: int) -> None:
    """No command before the sim process started, and none stamped well before the watch saw its
    token (the operator may see the token a little earlier: presence and data travel apart)."""
    assert commands_received(watch, 0, sim_started_ns) == [], "commands sent before any vehicle"
    early = [h for h in commands_received(watch, 0, online_ns) if h.stamp_ns < online_ns - PRESENCE_SKEW_NS]
    assert early == [], f"commands sent before the vehicle was online: {early}"


def commands_without_vehicle(watch: Watch, lost_ns: int, said_ns: int, back_ns: int) -> int:
    """Commands sent while no vehicle was online (lost at lost_ns, back at back_ns): received
    later than a tick's grace after the loss, or stamped after the operator said it stopped."""
    grace_ns = lost_ns + int(TICK_GRACE_S * 1e9)
    return sum(
        lost_ns < c.received_ns < back_ns and (c.received_ns > grace_ns or c.header.stamp_ns > said_ns)
        for c in commands(watch)
    )


def setpoints_sent_after(watch: Watch, stamp_ns: int) -> list[Received[Setpoint]]:
    return [s for s in list(watch.setpoints) if s.header.stamp_ns > stamp_ns]


def newest_status(watch: Watch) -> VehicleStatus:
    status = watch.status
    assert status is not None, "no vehicle/status yet"
    return status


@dataclass
class Rig:
    """The ports, the watch, and every host started (all stopped at the end, even frozen ones)."""

    log_dir: Path
    sim_port: int
    watch_port: int
    watch: Watch
    resume: Publisher[ModeCommand]  # the watch's own: a pilot asking the held vehicle to resume
    hosts: list[HostProcess] = field(default_factory=list)

    def start(self, executable: str, arguments: list[str], name: str) -> HostProcess:
        host = start_host(executable, arguments, self.log_dir, name=name)
        self.hosts.append(host)
        return host

    def sim(self, name: str, extra: tuple[str, ...] = ()) -> HostProcess:
        flags = [*loopback_flags(self.sim_port, listen=True), "--connect", self.watch_endpoint]
        return self.start("sim-host", [*flags, "--status-rate-hz", "50", *extra], name)

    @property
    def watch_endpoint(self) -> str:
        return f"tcp/127.0.0.1:{self.watch_port}"

    def operator(self, arguments: list[str], name: str = "operator-host") -> HostProcess:
        flags = [*loopback_flags(self.sim_port, listen=False), "--connect", self.watch_endpoint]
        return self.start("operator-host", [*flags, *arguments], name)

    def mission_operator(self) -> HostProcess:
        mission = self.log_dir / "faults.toml"
        mission.write_text(MISSION)
        return self.operator(["--mission", str(mission)])

    def avatar(self, recording: Path, name: str = "avatar-host") -> HostProcess:
        flags = loopback_flags(self.sim_port, listen=False)  # like on the ground: only the sim
        return self.start("avatar-host", [*flags, "--save", str(recording)], name)

    def stop_all(self) -> None:
        for host in reversed(self.hosts):
            if host.process.poll() is None:
                host.process.send_signal(signal.SIGCONT)
                host.stop()


@pytest.fixture
def rig(tmp_path: Path) -> Iterator[Rig]:
    watch_port = free_tcp_port()
    watch = Watch.listening(watch_port, (*STATE, *COMMANDS), presence=True, stamp_arrival=True)
    assert watch.bus is not None
    rig = Rig(tmp_path, free_tcp_port(), watch_port, watch, watch.bus.publisher(ModeCommand))
    try:
        yield rig
    finally:
        rig.stop_all()
        watch.close()


def wait_streaming(rig: Rig) -> None:
    """Until the sim flies offboard on the mission's setpoints, at A."""

    def at_a() -> bool:
        status = rig.watch.first_status(0, lambda s: s.offboard and s.failsafe == "none")
        return status is not None and bool(np.linalg.norm(rig.watch.position - A_ENU_M) < 0.15)

    assert wait_until(at_a, STARTUP_S), rig.watch.statuses[-1].body if rig.watch.statuses else "no status"


def test_a_restarted_sim_gets_commands_and_is_drawn_again_within_2_s(rig: Rig) -> None:
    """The operator (a mission) and the avatar start first, then the sim; it is killed and restarted
    on the same port: both find the new sim by themselves."""
    avatar = rig.avatar(rig.log_dir / "avatar.rrd")
    operator = rig.mission_operator()
    first_log_ns(operator, "no vehicle online yet: sending no commands", 0, STARTUP_S)
    sim_started_ns = time.time_ns()
    sim = rig.sim("sim-1")
    first_online_ns = rig.watch.wait_presence("sim-host", True, 0, STARTUP_S)
    assert_nothing_sent_before_the_vehicle(rig.watch, sim_started_ns, first_online_ns)
    wait_streaming(rig)
    first_log_ns(avatar, WORLD_RECEIVED, 0, STARTUP_S)

    lost_ns = time.time_ns()
    sim.process.send_signal(signal.SIGKILL)
    sim.process.wait()
    watch_lost_ns = rig.watch.wait_presence("sim-host", False, first_online_ns, 5.0)
    operator_lost_ns = first_log_ns(operator, OPERATOR_LOST, lost_ns, 5.0)
    avatar_lost_ns = first_log_ns(avatar, "sim-host .* offline", lost_ns, 5.0)
    first_log_ns(avatar, "STALE", lost_ns, 5.0)
    sim = rig.sim("sim-2")
    announced_ns = rig.watch.wait_presence("sim-host", True, lost_ns, STARTUP_S)
    reached = rig.watch.wait_status(
        announced_ns,
        lambda s: received(s, "cmd/setpoint") > 0,  # a new sim is disarmed: they are refused
        10.0,
        "counting the operator's setpoints",
    )
    # The operator and the avatar may see the new sim before this test's own peer does: their
    # reactions are looked for from the kill on, and measured from the announcement.
    operator_back_ns = first_log_ns(operator, OPERATOR_BACK, lost_ns, 5.0)
    live_ns = first_log_ns(avatar, "live again", lost_ns, 10.0)
    assert wait_until(lambda: avatar.log_text().count(WORLD_RECEIVED) == 2, 10.0), avatar.log_text()
    assert wait_until(lambda: rig.watch.poses_after(live_ns) > 200, 10.0)
    # The new sim's seqs start from 0 again under a new epoch: the avatar tells a restart, not a loss.
    first_log_ns(avatar, "vehicle/pose: the publisher restarted", lost_ns, 5.0)
    assert avatar.stop() == 0, avatar.log_text()
    pose_summary = r"vehicle/pose\b.*sequence gaps (\d+), missed (\d+), restarts (\d+)"
    summary = re.search(pose_summary, avatar.log_text())
    assert summary is not None and summary.group(3) == "1", avatar.log_text()[-3000:]

    stream_s = seconds(reached.received_ns, announced_ns)
    back_ns = min(announced_ns, operator_back_ns)
    unwanted = commands_without_vehicle(rig.watch, lost_ns, operator_lost_ns, back_ns)
    print(
        f"\nsim killed: operator noticed in {seconds(operator_lost_ns, lost_ns) * 1e3:.0f} ms, "
        f"avatar in {seconds(avatar_lost_ns, lost_ns) * 1e3:.0f} ms, test peer in "
        f"{seconds(watch_lost_ns, lost_ns) * 1e3:.0f} ms; new sim announced: "
        f"its status counts the operator's setpoints after {stream_s:.2f} s "
        f"(the operator says it is back after {seconds(operator_back_ns, announced_ns):.2f} s)"
    )
    assert stream_s <= RECONNECT_WITHIN_S, f"operator streams to the new sim after {stream_s:.2f} s"
    assert unwanted == 0, f"{unwanted} commands sent while no vehicle was online"
    assert operator.log_text().count(OPERATOR_LOST) == 1, operator.log_text()
    assert operator.log_text().count(OPERATOR_BACK) == 1, operator.log_text()
    assert sim.process.poll() is None and operator.process.poll() is None
    avatar_figures(rig.log_dir / "avatar.rrd", lost_ns, announced_ns)


def avatar_figures(recording: Path, lost_ns: int, announced_ns: int) -> None:
    """From the avatar's recording: how long after the new sim announced itself the avatar saw it,
    had its model and world again, and took in its first pose (all ≤ 2 s; events are looked for
    from the kill on, as the avatar may see the new sim before the test's peer does)."""
    events = [(stamp, text) for stamp, text in read_events(recording) if stamp > lost_ns]
    online = next(stamp for stamp, text in events if text.startswith("sim-host") and "online" in text)
    model = next(stamp for stamp, text in events if text.startswith("robot model"))
    world = next(stamp for stamp, text in events if text.startswith("world '"))
    pose_ns = first_pose_arrival_ns(recording, announced_ns)
    times_ns = {"presence": online, "model": model, "world": world, "first pose": pose_ns}
    figures = {name: seconds(at_ns, announced_ns) for name, at_ns in times_ns.items()}
    print(
        "avatar after the new sim announced itself: "
        + ", ".join(f"{k} {v:.2f} s" for k, v in figures.items())
    )
    for name, figure_s in figures.items():
        assert figure_s <= RECONNECT_WITHIN_S, f"avatar: {name} {figure_s:.2f} s after the new sim announced"


def first_pose_arrival_ns(recording: Path, published_after_ns: int) -> int:
    """When the avatar took in the first pose published after `published_after_ns` (its stamp plus
    the delay the avatar recorded for it); at least 100 such poses must be in the recording."""
    stamps_ns, _, _ = read_base(recording)
    delay_stamps_ns, delays_ms = read_scalars(recording, f"/{delay_entity(VehiclePose.KEY)}")
    assert np.array_equal(stamps_ns, delay_stamps_ns)
    after = np.flatnonzero(stamps_ns > published_after_ns)
    assert len(after) > 100, f"only {len(after)} poses published since are in the recording"
    return int(stamps_ns[after[0]] + delays_ms[after[0], 0] * 1e6)


URDF_LINKS = ("base_link", "arm_upper_link", "gripper_base_link", "finger_left_link", "rotor_0", "leg_left")
WORLD_BODIES = ("/world/scenery/table", "/world/scenery/building_north", "/world/zones/drop_zone")


def test_a_restarted_avatar_rebuilds_the_scene_in_its_new_recording(rig: Rig) -> None:
    sim = rig.sim("sim-host")
    operator = rig.mission_operator()
    avatar = rig.avatar(rig.log_dir / "first.rrd", name="avatar-1")
    wait_streaming(rig)
    first_log_ns(avatar, WORLD_RECEIVED, 0, STARTUP_S)
    avatar.process.send_signal(signal.SIGKILL)
    avatar.process.wait()
    killed_ns = time.time_ns()
    first_log_ns(sim, "avatar-host .* offline", killed_ns, 5.0)  # the sim saw it go

    recording = rig.log_dir / "second.rrd"
    avatar = rig.avatar(recording, name="avatar-2")
    started_ns = time.time_ns()
    world_ns = first_log_ns(avatar, WORLD_RECEIVED, started_ns, STARTUP_S)
    model_ns = first_log_ns(avatar, "robot model 'aerial_manipulator' received", started_ns, 1.0)
    assert wait_until(lambda: rig.watch.poses_after(world_ns) >= 200, 10.0)  # a second of poses since
    assert avatar.stop() == 0, avatar.log_text()

    entities = {chunk.entity_path for chunk in stream_chunks(recording)}
    for link in URDF_LINKS:
        prefix = f"/robot/aerial_manipulator/visual_geometries/{link}"
        assert any(e.startswith(prefix) for e in entities), f"URDF link {link} missing from the new recording"
    for body in WORLD_BODIES:
        assert body in entities, f"{body} missing from the new recording"
    stamps_ns, positions_m, _ = read_base(recording)
    assert len(stamps_ns) >= 150 and stamps_ns[0] > killed_ns, f"{len(stamps_ns)} poses in the new recording"
    published = {p.header.stamp_ns: p.body.position_enu_m for p in rig.watch.poses}
    matched = [i for i, stamp in enumerate(stamps_ns) if int(stamp) in published]
    assert len(matched) >= 0.9 * len(stamps_ns), "the recorded poses are not the ones the sim published"
    expected_m = np.array([published[int(stamps_ns[i])] for i in matched])
    assert np.allclose(positions_m[matched], expected_m, atol=1e-5)
    print(
        f"\navatar restarted: model after {seconds(model_ns, started_ns):.2f} s, world after "
        f"{seconds(world_ns, started_ns):.2f} s (process start included), {len(stamps_ns)} poses recorded"
    )
    assert newest_status(rig.watch).failsafe == "none" and sim.process.poll() is None  # nobody else noticed
    assert operator.process.poll() is None


def write_replay_trace(path: Path, duration_s: float) -> None:
    """A pilot who presses A (arm + take off) at 0.5 s, then holds the controller still (tracked)."""
    recorder = TraceRecorder(path, "test")
    period_s = 0.02
    for tick in range(int(duration_s / period_s)):
        t_s = tick * period_s
        buttons = tuple(i == 4 and 0.5 <= t_s < 0.8 for i in range(6))
        hand = HandState((0.001 * (tick % 2), 1.2, 0.0), (0.0, 0.0, 0.0, 1.0), 0.0, 0.0, buttons)
        recorder.record(ControllerState(t_s, None, hand))
    recorder.close()


def test_live_input_sends_nothing_without_a_vehicle_and_says_so_once(rig: Rig) -> None:
    """Live input (a replayed controller): nothing is sent before a vehicle comes, nor while the
    vehicle is gone; each change is said once; streaming resumes when a vehicle is back."""
    trace = rig.log_dir / "pilot.jsonl"
    write_replay_trace(trace, 120.0)
    operator = rig.operator(["--input", "replay", "--trace", str(trace)])
    first_log_ns(operator, "no vehicle online yet: sending no commands", 0, STARTUP_S)
    sim_started_ns = time.time_ns()
    sim = rig.sim("sim-1")
    online_ns = rig.watch.wait_presence("sim-host", True, 0, STARTUP_S)
    flying = rig.watch.wait_status(online_ns, lambda s: s.offboard, STARTUP_S, "offboard (streaming motion)")
    assert_nothing_sent_before_the_vehicle(rig.watch, sim_started_ns, online_ns)

    lost_ns = time.time_ns()
    sim.process.send_signal(signal.SIGKILL)
    sim.process.wait()
    rig.watch.wait_presence("sim-host", False, flying.received_ns, 5.0)
    operator_lost_ns = first_log_ns(operator, OPERATOR_LOST, lost_ns, 5.0)
    sim = rig.sim("sim-2")
    announced_ns = rig.watch.wait_presence("sim-host", True, lost_ns, STARTUP_S)
    reached = rig.watch.wait_status(
        announced_ns, lambda s: received(s, "cmd/arm") > 0, 10.0, "counting the operator's arm commands"
    )
    back_ns = first_log_ns(operator, OPERATOR_BACK, lost_ns, 5.0)  # it may see the sim before the test's peer
    first_log_ns(operator, "vehicle mode: disarmed", lost_ns, 5.0)

    unwanted = commands_without_vehicle(rig.watch, lost_ns, operator_lost_ns, min(announced_ns, back_ns))
    stream_s = seconds(reached.received_ns, announced_ns)
    print(
        f"\nlive input: vehicle gone for {seconds(announced_ns, lost_ns):.1f} s, noticed in "
        f"{seconds(operator_lost_ns, lost_ns) * 1e3:.0f} ms, "
        f"commands reach the new sim after {stream_s:.2f} s"
    )
    assert unwanted == 0, f"{unwanted} commands sent while no vehicle was online"
    assert stream_s <= RECONNECT_WITHIN_S, f"commands reach the new sim after {stream_s:.2f} s"
    text = operator.log_text()
    assert text.count(OPERATOR_LOST) == 1 and text.count(OPERATOR_BACK) == 1, text
    assert text.count("setpoints paused") == 1, text  # the mapping stopped streaming motion once
    setpoints_after = [s for s in rig.watch.setpoints if s.received_ns > announced_ns]
    assert setpoints_after == [], "motion streamed to a disarmed vehicle"  # it needs A (arm) again
    assert sim.process.poll() is None


def test_a_frozen_sim_is_noticed_within_the_lease_and_recovers_on_sigcont(rig: Rig) -> None:
    sim = rig.sim("sim-host")
    avatar = rig.avatar(rig.log_dir / "avatar.rrd")
    operator = rig.mission_operator()
    wait_streaming(rig)
    first_log_ns(avatar, WORLD_RECEIVED, 0, STARTUP_S)

    stopped_ns = time.time_ns()
    sim.process.send_signal(signal.SIGSTOP)
    operator_ns = first_log_ns(operator, OPERATOR_LOST, stopped_ns, 5.0)
    avatar_ns = first_log_ns(avatar, "sim-host .* offline", stopped_ns, 5.0)
    stale_ns = first_log_ns(avatar, "STALE", stopped_ns, 5.0)
    watch_ns = rig.watch.wait_presence("sim-host", False, stopped_ns, 5.0)
    last_setpoint_ns = max(s.received_ns for s in rig.watch.setpoints)
    figures = {
        "operator": seconds(operator_ns, stopped_ns),
        "operator's last setpoint": seconds(last_setpoint_ns, stopped_ns),
        "avatar": seconds(avatar_ns, stopped_ns),
        "test peer": seconds(watch_ns, stopped_ns),
    }
    print(
        "\nsim frozen, noticed after: "
        + ", ".join(f"{k} {v:.2f} s" for k, v in figures.items())
        + f"; avatar STALE after {seconds(stale_ns, stopped_ns):.2f} s"
    )
    for name, figure_s in figures.items():
        assert figure_s <= NOTICED_WITHIN_S, f"{name}: frozen sim noticed after {figure_s:.2f} s"

    refused_before = sum(newest_status(rig.watch).rejected.values())
    continued_ns = time.time_ns()
    sim.process.send_signal(signal.SIGCONT)
    operator_back_ns = first_log_ns(operator, OPERATOR_BACK, continued_ns, 10.0)
    assert wait_until(lambda: bool(setpoints_sent_after(rig.watch, operator_back_ns)), 5.0), "no setpoints"
    seq = setpoints_sent_after(rig.watch, operator_back_ns)[0].header.seq
    acted_on = rig.watch.wait_status(
        continued_ns, lambda s: s.last_setpoint_seq >= seq, 5.0, "acting on a setpoint sent after SIGCONT"
    )
    live_ns = first_log_ns(avatar, "live again", continued_ns, 10.0)
    recovery = {
        "operator streams again": seconds(acted_on.received_ns, continued_ns),
        "avatar live again": seconds(live_ns, continued_ns),
    }
    # Commands sent while the sim was frozen may still wait in its socket when it wakes up: those
    # older than 0.5 s are refused by its command gate (counted in vehicle/status, logged as stale);
    # whether any are left depends on which the sim's Zenoh notices first, the data or the lease.
    refused = sum(acted_on.body.rejected.values()) - refused_before
    stale = len(log_times_ns(sim, "is stale", continued_ns))
    ages_s = applied_setpoint_ages_s(rig.watch, continued_ns)
    print(
        "after SIGCONT: "
        + ", ".join(f"{k} {v:.2f} s" for k, v in recovery.items())
        + f"; {refused} buffered commands refused ({stale} logged as stale); the oldest setpoint "
        f"applied was {max(ages_s) * 1e3:.0f} ms old"
    )
    for name, figure_s in recovery.items():
        assert figure_s <= RECONNECT_WITHIN_S, f"{name} {figure_s:.2f} s after SIGCONT"
    assert max(ages_s) <= MAX_COMMAND_AGE_S, f"a setpoint {max(ages_s):.3f} s old was applied"
    assert acted_on.body.failsafe == "none", acted_on.body  # back before the 1 s setpoint timeout
    assert operator.log_text().count(OPERATOR_LOST) == 1, operator.log_text()


def applied_setpoint_ages_s(watch: Watch, taken_in_after_ns: int) -> list[float]:
    """How old each setpoint the sim applied after `taken_in_after_ns` was when it took it in (the
    poses' `reflects`: the operator's stamp and the sim's intake time, one clock here)."""
    refs = {p.body.reflects for p in list(watch.poses) if p.body.reflects is not None}
    return [seconds(r.received_ns, r.stamp_ns) for r in refs if r.received_ns > taken_in_after_ns]


def test_a_frozen_operator_is_noticed_the_vehicle_holds_and_stays_until_resume(rig: Rig) -> None:
    """The mission moves the vehicle from A to B while the operator is frozen: when it wakes up and
    streams B, the vehicle holds where it was until 'resume'. (The hold lasts 20 s here, not 5 s,
    so it does not start landing meanwhile; test_sim_safety covers the landing.)"""
    sim = rig.sim("sim-host", ("--hold-before-land-s", "20"))
    operator = rig.mission_operator()
    wait_streaming(rig)
    mission_start_ns = log_times_ns(operator, "flying mission")[0]
    frozen_at_s = seconds(time.time_ns(), mission_start_ns)
    assert frozen_at_s < B_AT_S - 2.0, f"at A only {frozen_at_s:.1f} s into the mission: too late to freeze"

    stopped_ns = time.time_ns()
    operator.process.send_signal(signal.SIGSTOP)
    hold = rig.watch.wait_status(stopped_ns, lambda s: s.failsafe == "hold", 5.0, "in failsafe hold")
    noticed_ns = first_log_ns(sim, "operator-host .* offline", stopped_ns, 5.0)
    last = max(rig.watch.setpoints, key=lambda s: s.header.seq)
    hold_s = hold_delay_s(rig.watch, last.header.seq, hold)
    print(
        f"\noperator frozen: the sim saw its presence vanish after {seconds(noticed_ns, stopped_ns):.2f} s; "
        f"hold {hold_s:.3f} s (sim time) after the last setpoint took effect "
        f"({seconds(hold.received_ns, last.received_ns):.2f} s wall clock)"
    )
    assert seconds(noticed_ns, stopped_ns) <= NOTICED_WITHIN_S, "the sim did not notice the frozen operator"
    assert hold_s <= HOLD_WITHIN_S, f"hold {hold_s:.3f} s after the last setpoint"
    assert hold.body.mode == "flying" and hold.body.setpoints_blocked, hold.body

    # Let the mission's clock pass B, so the operator commands a move when it wakes up.
    assert wait_until(lambda: seconds(time.time_ns(), mission_start_ns) > B_AT_S + 0.2, B_AT_S + 5.0)
    held_m = rig.watch.position
    before = newest_status(rig.watch)
    continued_ns = time.time_ns()
    operator.process.send_signal(signal.SIGCONT)
    refused_before = before.rejected.get("cmd/setpoint", 0)
    late = rig.watch.wait_status(
        continued_ns,
        lambda s: s.rejected.get("cmd/setpoint", 0) >= refused_before + 25,
        10.0,
        "refusing the operator's setpoints",
    )
    moved_m = max(
        float(np.linalg.norm(np.array(p.body.position_enu_m) - held_m))
        for p in list(rig.watch.poses) if p.received_ns > continued_ns
    )  # fmt: skip
    stale = len(log_times_ns(sim, "is stale", continued_ns))
    print(
        f"after SIGCONT: {late.body.rejected['cmd/setpoint'] - before.rejected['cmd/setpoint']} setpoints "
        f"refused ({stale} of them as stale), last: '{late.body.last_rejection}'; "
        f"moved {moved_m * 1e3:.0f} mm"
    )
    # The operator flies on towards B, shaped as every setpoint is (from where it was, at most
    # --max-speed-mps), and the sim refuses every one of them.
    sent = sorted(setpoints_sent_after(rig.watch, continued_ns), key=lambda s: s.header.seq)
    commanded = [s.body.position_enu_m for s in sent]
    towards_b = all(abs(p[1] - B_ENU_M[1]) < 0.05 and abs(p[2] - B_ENU_M[2]) < 0.05 for p in commanded)
    xs = [p[0] for p in commanded]
    assert commanded and towards_b and xs[-1] > xs[0] and xs == sorted(xs), f"not towards B: {commanded}"
    assert late.body.last_setpoint_seq == before.last_setpoint_seq, "a setpoint was acted on before resume"
    assert late.body.failsafe == "hold", late.body
    assert "resume" in late.body.last_rejection or "stale" in late.body.last_rejection, late.body
    assert moved_m < 0.05, f"the vehicle moved {moved_m:.3f} m before resume"

    resumed_ns = time.time_ns()
    rig.resume.publish(ModeCommand("resume"))
    assert wait_until(lambda: rig.watch.position[0] - held_m[0] > 0.3, 10.0), rig.watch.position
    print(f"after resume: 0.3 m towards B within {seconds(time.time_ns(), resumed_ns):.1f} s")


def hold_delay_s(watch: Watch, last_seq: int, hold: Received[VehicleStatus]) -> float:
    """Sim time from the last setpoint taking effect to the hold, an upper bound: from the last pose
    still reflecting an older setpoint (200 Hz) to the first status in hold (50 Hz)."""
    poses = [p.body for p in watch.poses if p.received_ns <= hold.received_ns]
    older = [p.sim_time_s for p in poses if p.reflects is None or p.reflects.seq < last_seq]
    assert any(p.reflects is not None and p.reflects.seq == last_seq for p in poses), (
        "last setpoint not applied"
    )
    return hold.body.sim_time_s - max(older)


def test_a_frozen_avatar_does_not_stall_the_sim_and_continues_on_sigcont(rig: Rig) -> None:
    sim = rig.sim("sim-host")
    recording = rig.log_dir / "avatar.rrd"
    avatar = rig.avatar(recording)
    first_log_ns(avatar, WORLD_RECEIVED, 0, STARTUP_S)
    assert wait_until(lambda: len(rig.watch.poses) > 400, 10.0)

    stopped_ns = time.time_ns()
    avatar.process.send_signal(signal.SIGSTOP)
    noticed_ns = first_log_ns(sim, "avatar-host .* offline", stopped_ns, 5.0)
    frozen_until_ns = noticed_ns + int(1.5e9)
    assert wait_until(lambda: rig.watch.poses[-1].received_ns > frozen_until_ns, 10.0), "the sim stalled"
    continued_ns = time.time_ns()
    avatar.process.send_signal(signal.SIGCONT)
    world_ns = first_log_ns(avatar, WORLD_RECEIVED, continued_ns, 10.0)  # it asked the sim again
    assert wait_until(lambda: rig.watch.poses_after(world_ns) > 200, 10.0)
    assert avatar.stop() == 0, avatar.log_text()
    continues_s = seconds(first_pose_arrival_ns(recording, continued_ns), continued_ns)

    before = stream_figures([p for p in rig.watch.poses if p.header.stamp_ns < stopped_ns][-400:])
    during = stream_figures([p for p in rig.watch.poses if stopped_ns < p.header.stamp_ns < continued_ns])
    print(
        f"\navatar frozen {seconds(continued_ns, stopped_ns):.1f} s, the sim saw it go after "
        f"{seconds(noticed_ns, stopped_ns):.2f} s; the sim's pose stream before / while frozen: {before} / "
        f"{during}; after SIGCONT the avatar has the model and world again after "
        f"{seconds(world_ns, continued_ns):.2f} s and new poses after {continues_s:.2f} s"
    )
    assert seconds(noticed_ns, stopped_ns) <= NOTICED_WITHIN_S, "the sim did not notice the frozen avatar"
    # A sim blocked by its frozen subscriber would stop until the lease closes that link (1 s): a
    # gap of about a second, and that much simulated time missing from the ~2.5 s frozen window.
    # The bounds sit between that and what a busy machine does to a healthy sim (printed above).
    assert during.largest_gap_s < LEASE_S / 2, f"the sim stopped publishing for {during.largest_gap_s:.2f} s"
    assert during.real_time_factor > 0.8, f"the sim ran at {during.real_time_factor:.2f} x real time"
    assert during.received > 0.9, f"the test peer got {during.received:.0%} of the poses published"
    assert continues_s <= RECONNECT_WITHIN_S, (
        f"the avatar takes poses in again {continues_s:.2f} s after SIGCONT"
    )
    assert sim.process.poll() is None


@dataclass(frozen=True, slots=True)
class StreamFigures:
    """A stretch of the sim's pose stream, by its own stamps: pace, rate, largest gap, losses."""

    real_time_factor: float
    rate_hz: float
    largest_gap_s: float
    lost: int
    received: float  # share of the poses published in the stretch that reached the test peer

    def __str__(self) -> str:
        return (
            f"{self.real_time_factor:.2f} x real time, {self.rate_hz:.0f} Hz, largest gap "
            f"{self.largest_gap_s * 1e3:.0f} ms, {self.lost} lost"
        )


def stream_figures(poses: list[Received[VehiclePose]]) -> StreamFigures:
    assert len(poses) > 100, f"only {len(poses)} poses"
    stamps_s = np.array([p.header.stamp_ns for p in poses]) * 1e-9
    wall_s = stamps_s[-1] - stamps_s[0]
    sim_s = poses[-1].body.sim_time_s - poses[0].body.sim_time_s
    lost = int(np.sum(np.diff([p.header.seq for p in poses]) - 1))
    gap_s = float(np.max(np.diff(stamps_s)))
    return StreamFigures(
        sim_s / wall_s, (len(poses) - 1) / wall_s, gap_s, lost, len(poses) / (len(poses) + lost)
    )
