"""Late joiners: an avatar's state inboxes, opened 15 times on a real sim-host that is already
streaming while two CPU hogs load both cores, lose nothing from their first message on and get the
newest state at once (the sim's advanced publishers keep a cache; the inboxes ask it for history,
recover what they miss, and count what they cannot as `missed`).

Each late start is what avatar-host does at start-up: a new Zenoh session connecting to the sim
(loopback, explicit endpoint, scouting off) and one arrival-stamped inbox per state key.
"""

from __future__ import annotations

import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest
import zenoh
from conftest import loopback_options, wait_until

from harness.hosts import HOG_CODE, HostProcess, loopback_flags, start_host, wait_for_hosts
from schemas import ArmJoints, KeySpace, VehiclePose, VehicleStatus, WorldObjects
from schemas.bus import Bus, Inbox, Received
from schemas.messages import STATE_TYPES
from schemas.ports import free_tcp_port
from schemas.runtime import zenoh_config

LATE_STARTS = 15
STARTUP_S = 40.0  # a sim's start on a busy 2-core machine
# Each start listens until every key has brought this many messages: well past the first ≈ 30 ms
# where joiners used to lose messages (200 Hz pose and joints, 10 Hz status, 50 Hz objects).
ENOUGH = {VehiclePose.KEY: 40, ArmJoints.KEY: 40, VehicleStatus.KEY: 3, WorldObjects.KEY: 10}
LISTEN_DEADLINE_S = 10.0
# The time from joining to each key's first message is printed, not asserted: the newest status
# comes from the sim's cache (a few ms on an idle machine, where the next 10 Hz status would take
# 50 ms on average), but with both cores loaded it varies from ms to a second.


@dataclass(frozen=True)
class Start:
    """What one late joiner saw, per key: messages, gaps by seq, misses Zenoh reported, time to first."""

    counts: dict[str, int]
    gaps: dict[str, int]
    missed: dict[str, int]
    first_s: dict[str, float]

    def lost(self) -> int:
        return sum(self.gaps.values()) + sum(self.missed.values())


@pytest.fixture
def streaming_sim(tmp_path: Path) -> Iterator[int]:
    """A sim-host streaming on a free loopback port, and two CPU hogs beside it (both cores busy)."""
    port = free_tcp_port()
    sim: HostProcess = start_host("sim-host", loopback_flags(port, listen=True), tmp_path)
    hogs: list[subprocess.Popen[bytes]] = []
    try:
        assert wait_for_hosts(port, ["sim-host"], STARTUP_S), sim.log_text()
        hogs = [subprocess.Popen([sys.executable, "-c", HOG_CODE]) for _ in range(2)]
        yield port
        assert sim.process.poll() is None, sim.log_text()
    finally:
        for hog in hogs:
            hog.kill()
            hog.wait()
        sim.stop()


def join_late(port: int, index: int) -> Start:
    session = zenoh.open(zenoh_config(loopback_options(port, listen=False)))
    bus = Bus(session, KeySpace(), "avatar-host", f"late-joiner-{index}")
    try:
        joined_ns = time.time_ns()
        inboxes: dict[str, Inbox[VehiclePose] | Inbox[ArmJoints] | Inbox[VehicleStatus] | Inbox[WorldObjects]]
        inboxes = {t.KEY: bus.inbox(t, stamp_arrival=True) for t in STATE_TYPES}
        received: dict[str, list[Received[object]]] = {key: [] for key in inboxes}

        def enough() -> bool:
            bus.wait_for_messages(0.01)
            for key, inbox in inboxes.items():
                received[key].extend(inbox.drain())
            return all(len(received[key]) >= ENOUGH[key] for key in inboxes)

        assert wait_until(enough, LISTEN_DEADLINE_S, poll_s=0.0), {k: len(v) for k, v in received.items()}
        for inbox in inboxes.values():
            inbox.close()
        return Start(
            counts={key: len(messages) for key, messages in received.items()},
            gaps={key: inbox.stats.gaps for key, inbox in inboxes.items()},
            missed={key: inbox.stats.missed for key, inbox in inboxes.items()},
            first_s={key: (messages[0].received_ns - joined_ns) * 1e-9 for key, messages in received.items()},
        )
    finally:
        bus.close()
        session.close()


def test_15_late_joiners_under_load_lose_nothing_from_their_first_message(streaming_sim: int) -> None:
    starts = [join_late(streaming_sim, index) for index in range(LATE_STARTS)]
    lossy = [(index, start.gaps, start.missed) for index, start in enumerate(starts) if start.lost()]
    firsts_s = {key: sorted(start.first_s[key] for start in starts) for key in ENOUGH}
    print(
        f"\n{LATE_STARTS} late joiners, both cores loaded: {len(lossy)} lost messages {lossy}; first "
        "message per key after joining, median / slowest: "
        + ", ".join(f"{key} {f[len(f) // 2] * 1e3:.0f} / {f[-1] * 1e3:.0f} ms" for key, f in firsts_s.items())
    )
    assert not lossy, f"late joiners that lost messages (index, gaps, missed): {lossy}"
