"""Link loss against the real hosts: the operator SIGKILLed, and the cable between two network
namespaces cut for 5 s. The vehicle holds within 1.1 s, lands and disarms as specified, does not
move for a returning operator until 'resume', and never applies a command older than the limit."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from conftest import wait_until
from watcher import Watch

from harness.hosts import HostProcess, loopback_flags, start_host
from harness.netns import NamespacePair, namespace_pair, requirements_missing
from schemas import VehicleStatus
from schemas.bus import Received
from sim_host.core import CoreConfig
from sim_host.daemon import SimConfig

ON_ITS_LEGS_M = CoreConfig().start_position_enu_m[2]  # it starts there and settles below

SETPOINT_TIMEOUT_S = CoreConfig().safety.setpoint_timeout_s  # the sim runs with its defaults
HOLD_WITHIN_S = SETPOINT_TIMEOUT_S + 0.1
HOLD_BEFORE_LAND_S = CoreConfig().safety.hold_before_land_s
MAX_COMMAND_AGE_S = SimConfig().max_command_age_s
WATCHER = Path(__file__).with_name("watcher.py")
FLY_TO_A_M = (1.0, 0.0, 1.5)
FLY_TO_B_M = (0.0, 1.0, 1.5)


def mission(name: str, lines: str) -> str:
    return f'name = "{name}"\n{lines}\n[[step]]\nat_s = 300.0\nend = true\n'


def step(at_s: float, body: str) -> str:
    return f"[[step]]\nat_s = {at_s}\n{body}\n"


def setpoint(position_m: tuple[float, float, float]) -> str:
    return f"setpoint = {{ position_enu_m = {list(position_m)}, yaw_rad = 0.0 }}"


TAKE_OFF_TO_A = mission(
    "take off to A",
    step(0.0, 'mode = "arm"') + step(0.3, 'mode = "takeoff"') + step(2.5, setpoint(FLY_TO_A_M)),
)
# A returning operator streams a new setpoint at once and asks to resume a few times (a request
# sent while the link is still down is simply not sent).
RESUME_TO_B = mission(
    "resume to B",
    step(0.0, setpoint(FLY_TO_B_M)) + "".join(step(t, 'mode = "resume"') for t in (4.0, 6.0, 8.0)),
)


# Flies to A; the test cuts the cable once it is there (about 8 s in) for 5 s. From 20 s it streams
# B and asks to resume every 2 s: the vehicle must hold, refusing B, until the first resume arrives.
CUT_MISSION = mission(
    "cut",
    step(0.0, 'mode = "arm"')
    + step(0.3, 'mode = "takeoff"')
    + step(2.5, setpoint(FLY_TO_A_M))
    + step(20.0, setpoint(FLY_TO_B_M))
    + "".join(step(t, 'mode = "resume"') for t in range(22, 60, 2)),
)


def _until(watch: Watch, condition: Callable[[Watch], bool], timeout_s: float, what: str) -> Watch:
    assert wait_until(lambda: condition(watch), timeout_s, poll_s=0.05), f"{what}: {watch.status}"
    return watch


def _status_since(watch: Watch, stamp_ns: int) -> list[Received[VehicleStatus]]:
    return [s for s in list(watch.statuses) if s.header.stamp_ns >= stamp_ns]


def _first(
    watch: Watch, since_ns: int, condition: Callable[[VehicleStatus], bool]
) -> Received[VehicleStatus] | None:
    return next((s for s in _status_since(watch, since_ns) if condition(s.body)), None)


def _wait_status(
    watch: Watch,
    since_ns: int,
    condition: Callable[[VehicleStatus], bool],
    timeout_s: float,
    what: str,
) -> tuple[Watch, Received[VehicleStatus]]:
    """Wait for the first status stamped at or after since_ns that meets `condition`."""
    now = _until(watch, lambda s: _first(s, since_ns, condition) is not None, timeout_s, what)
    status = _first(now, since_ns, condition)
    assert status is not None
    return now, status


def _near(watch: Watch, target_m: tuple[float, float, float], tolerance_m: float = 0.05) -> bool:
    return bool(watch.poses) and _distance_m(watch.poses[-1].body.position_enu_m, target_m) < tolerance_m


def _distance_m(a_m: Any, b_m: Any) -> float:
    return float(np.linalg.norm(np.array(a_m) - np.array(b_m)))


def _last_setpoint_sim_s(watch: Watch, before_ns: int) -> float:
    """Simulated time at which the sim applied its last setpoint before `before_ns` (to a pose period)."""
    applied = [
        (p.body.reflects, p.body.sim_time_s) for p in list(watch.poses) if p.header.stamp_ns < before_ns
    ]
    refs = [(ref, sim_s) for ref, sim_s in applied if ref is not None]
    last_seq = refs[-1][0].seq
    return float(next(sim_s for ref, sim_s in refs if ref.seq == last_seq))


def _assert_no_stale_command_applied(watch: Watch) -> None:
    refs = [p.body.reflects for p in list(watch.poses) if p.body.reflects]
    ages_s = [(r.received_ns - r.stamp_ns) * 1e-9 for r in refs]
    assert ages_s and max(ages_s) <= MAX_COMMAND_AGE_S, f"oldest command applied: {max(ages_s):.3f} s"


def _hold(watch: Watch, lost_ns: int) -> tuple[Received[VehicleStatus], float]:
    """Wait for the hold after the link was lost at lost_ns; return it and how long after the last
    applied setpoint it came."""
    now, hold = _wait_status(watch, lost_ns, lambda x: x.failsafe == "hold", 10.0, "no hold")
    # The autopilot's timers run on simulated time, which a loaded machine can slow below wall time.
    after_last_setpoint_s = hold.body.sim_time_s - _last_setpoint_sim_s(now, hold.header.stamp_ns)
    assert after_last_setpoint_s <= HOLD_WITHIN_S, (
        f"hold {after_last_setpoint_s:.3f} s after the last setpoint"
    )
    assert hold.body.setpoints_blocked, hold.body
    return hold, after_last_setpoint_s


def _stays_put_until_resumed(watch: Watch, hold: Received[VehicleStatus]) -> float:
    """The returning operator's setpoints are refused and the vehicle holds until 'resume' comes;
    then it flies to B. Returns how far it drifted while holding, m."""
    held_ns = hold.header.stamp_ns
    resumed_at, resumed = _wait_status(watch, held_ns, lambda x: x.failsafe == "none", 30.0, "no resume")
    resumed_ns = resumed.header.stamp_ns
    refused = [s.body for s in _status_since(resumed_at, held_ns) if s.header.stamp_ns < resumed_ns]
    assert any("resume" in s.last_rejection for s in refused), (
        "the returning operator's setpoints were not refused"
    )
    held = [
        p.body.position_enu_m for p in list(resumed_at.poses) if held_ns <= p.header.stamp_ns < resumed_ns
    ]
    drift_m = max(_distance_m(position, held[0]) for position in held)
    assert drift_m < 0.05, f"moved {drift_m:.3f} m before 'resume'"
    _until(watch, lambda s: _near(s, FLY_TO_B_M), 20.0, "did not fly to B after resume")
    return drift_m


def test_operator_killed_hold_then_land_then_disarm_and_a_restarted_one_waits_for_resume(
    tmp_path: Path, port: int
) -> None:
    sim = start_host("sim-host", loopback_flags(port, listen=True), tmp_path)
    watch = Watch.client(f"tcp/127.0.0.1:{port}")
    hosts: list[HostProcess] = [sim]
    try:

        def fly(name: str, text: str) -> HostProcess:
            path = tmp_path / f"{name}.toml"
            path.write_text(text)
            host = start_host(
                "operator-host", [*loopback_flags(port, False), "--mission", str(path)], tmp_path, name
            )
            hosts.insert(0, host)
            return host

        first = fly("operator-a", TAKE_OFF_TO_A)
        _until(watch, lambda s: _near(s, FLY_TO_A_M), 40.0, "did not reach A")
        killed_ns = time.time_ns()
        first.process.send_signal(signal.SIGKILL)
        hold, hold_s = _hold(watch, killed_ns)

        fly("operator-b", RESUME_TO_B)
        drift_m = _stays_put_until_resumed(watch, hold)

        killed_ns = time.time_ns()
        hosts[0].process.send_signal(signal.SIGKILL)
        second_hold, second_hold_s = _hold(watch, killed_ns)
        landed, disarmed = _wait_status(
            watch,
            second_hold.header.stamp_ns,
            lambda x: x.mode == "disarmed",
            30.0,
            "did not land and disarm",
        )
        landing = _first(landed, second_hold.header.stamp_ns, lambda x: x.mode == "landing")
        assert landing is not None
        land_after_hold_s = landing.body.sim_time_s - second_hold.body.sim_time_s
        assert HOLD_BEFORE_LAND_S - 0.1 <= land_after_hold_s <= HOLD_BEFORE_LAND_S + 0.5, land_after_hold_s
        assert landing.body.failsafe == "land" and disarmed.body.failsafe == "land"
        assert landed.poses[-1].body.position_enu_m[2] < ON_ITS_LEGS_M
        _assert_no_stale_command_applied(landed)
        print(
            f"SIGKILL: hold {hold_s:.3f} s and {second_hold_s:.3f} s after the last setpoint; "
            f"drift before resume {drift_m * 1000:.1f} mm; land {land_after_hold_s:.2f} s after hold; "
            f"disarmed {disarmed.body.sim_time_s - landing.body.sim_time_s:.2f} s after landing began "
            "(sim time)"
        )
    finally:
        watch.close()
        for host in hosts:
            host.stop()
    assert sim.process.returncode == 0, sim.log_text()


def _setpoints_counted(status: Received[VehicleStatus]) -> int:
    """Setpoints the sim took in, accepted or refused (they are refused until 'resume')."""
    return int(status.body.accepted.get("cmd/setpoint", 0) + status.body.rejected.get("cmd/setpoint", 0))


def _commands_flow_again_s(watch: Watch, back_ns: int) -> float:
    """Wall time from `back_ns` to the first status counting a setpoint that arrived after it."""
    after = _status_since(watch, back_ns)
    first = next(s for s in after if _setpoints_counted(s) > _setpoints_counted(after[0]))
    return float(first.header.stamp_ns - back_ns) * 1e-9


def _set_link(pair: NamespacePair, up: bool) -> None:
    state = "up" if up else "down"
    subprocess.run(["ip", "-n", pair.vehicle, "link", "set", pair.vehicle_link, state], check=True)


@pytest.mark.skipif(requirements_missing() is not None, reason=str(requirements_missing()))
def test_cable_cut_for_five_seconds_hold_then_recovery_with_no_stale_command(tmp_path: Path) -> None:
    with namespace_pair() as pair:
        vehicle, ground = ["ip", "netns", "exec", pair.vehicle], ["ip", "netns", "exec", pair.ground]
        sim_flags = ["--listen", f"tcp/{pair.vehicle_address}:7447", "--listen", "tcp/127.0.0.1:7448"]
        # A longer hold than the default, so the vehicle is still holding when the cable is back.
        sim_flags += ["--no-multicast-scouting", "--hold-before-land-s", "20"]
        sim = start_host("sim-host", sim_flags, tmp_path, prefix=vehicle)
        record = tmp_path / "watch.jsonl"
        watcher = subprocess.Popen(
            [*vehicle, sys.executable, str(WATCHER), "--connect", "tcp/127.0.0.1:7448", "--out", str(record)]
        )
        hosts: list[HostProcess] = [sim]
        watch = Watch.following(record)
        try:
            operator_flags = ["--connect", f"tcp/{pair.vehicle_address}:7447", "--no-multicast-scouting"]
            path = tmp_path / "mission.toml"
            path.write_text(CUT_MISSION)
            operator = start_host(
                "operator-host", [*operator_flags, "--mission", str(path)], tmp_path, prefix=ground
            )
            hosts.insert(0, operator)
            _until(watch, lambda s: _near(s, FLY_TO_A_M), 40.0, "did not reach A")
            cut_ns = time.time_ns()
            _set_link(pair, up=False)
            hold, hold_s = _hold(watch, cut_ns)
            _until(watch, lambda s: time.time_ns() - cut_ns > 5e9, 10.0, "")
            _set_link(pair, up=True)
            back_ns = time.time_ns()
            drift_m = _stays_put_until_resumed(watch, hold)
            _assert_no_stale_command_applied(watch)
            reconnect_s = _commands_flow_again_s(watch, back_ns)
            assert reconnect_s < 10.0, (
                f"commands reached the sim again {reconnect_s:.2f} s after the link returned"
            )
            stale = [s for s in _status_since(watch, back_ns) if "stale" in s.body.last_rejection]
            print(
                f"cable cut 5 s: hold {hold_s:.3f} s after the last setpoint; drift {drift_m * 1000:.1f} mm; "
                f"commands reach the sim again {reconnect_s:.2f} s after the link returns; "
                f"status reports naming a refused stale command: {len(stale)}"
            )
        finally:
            for host in hosts:
                host.stop()
            watcher.terminate()
            watcher.wait(timeout=10)
            watch.close()
        assert sim.process.returncode == 0, sim.log_text()
