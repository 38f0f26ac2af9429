"""The tests' one bus observer (Watch), and the one way they fly the sim up (fly_up).

A Watch keeps every message of the kinds it was given (by default the sim's vehicle/pose and
vehicle/status), each as a `Received` with its arrival time here, and, if asked, the hosts'
presence; a thread takes them in until close(). Its source is a Zenoh session: its own, a client
of an endpoint (`Watch.client`) or listening on a port (`Watch.listening`), or one given. Inside a
network namespace this module runs as a script (with `ip netns exec`): it writes each message to
--out as a JSON line, and `Watch.following(path)` reads them back as the file grows.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import threading
import time
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any, TextIO, cast

import numpy as np
import zenoh

from schemas import (
    ArmCommand,
    ArmJoints,
    KeySpace,
    ModeCommand,
    Setpoint,
    VehiclePose,
    VehicleStatus,
    WorldObjects,
    decode,
)
from schemas.bus import Bus, Inbox, Presence, PresenceEvent, Received
from schemas.codec import M
from schemas.runtime import ZenohOptions, zenoh_config

STATE = (VehiclePose, VehicleStatus)
COMMANDS = (Setpoint, ArmCommand, ModeCommand)
KINDS: dict[str, type[Any]] = {
    kind.KEY: kind for kind in (*STATE, *COMMANDS, WorldObjects, ArmJoints)
}  # what a followed file may hold
POLL_S = 0.005


def wait_until(condition: Callable[[], bool], timeout_s: float) -> bool:
    """conftest's, imported when first needed: run as a script, this module does without pytest."""
    from conftest import wait_until

    return wait_until(condition, timeout_s)


def client_options(endpoint: str) -> ZenohOptions:
    return ZenohOptions(connect=(endpoint,), multicast_scouting=False, host_id="watch")


class Watch:
    """A test client that keeps what it sees on the bus, taken in on a thread until close().

    `kinds`: the message types kept, each in its own list (`of(kind)`, or `poses`, `statuses`, ...).
    `presence`: also keep each host's token appearing or going, with when it was seen here.
    `stamp_arrival`: received_ns is when a message arrived in this process (otherwise when the thread
    took it in, within POLL_S). `on_message`: called with each message kept (the script mode writes
    it out); `on_poll`: called once per poll of the thread (to sample something alongside).
    """

    def __init__(
        self,
        session: zenoh.Session | None,
        kinds: Iterable[type[Any]] = STATE,
        *,
        keys: KeySpace | None = None,
        role: str = "test-watch",
        host_id: str = "watch",
        presence: bool = False,
        stamp_arrival: bool = False,
        on_message: Callable[[Received[Any]], None] | None = None,
        on_poll: Callable[[], None] | None = None,
        owns_session: bool = False,
        follow: Path | None = None,
    ) -> None:
        self.session = session
        self.received: dict[type[Any], list[Received[Any]]] = {kind: [] for kind in kinds}
        self.presence: list[tuple[int, PresenceEvent]] = []  # (seen here, wall clock ns; event)
        self._on_message, self._on_poll = on_message, on_poll
        self._owns_session = owns_session
        self._inboxes: list[tuple[type[Any], Inbox[Any]]] = []
        self._follow, self._offset = follow, 0
        self.bus: Bus | None = None
        self._presence: Presence | None = None
        if session is not None:
            self.bus = Bus(session, keys or KeySpace(), role, host_id)
            self._inboxes = [
                (kind, self.bus.inbox(kind, stamp_arrival=stamp_arrival)) for kind in self.received
            ]
            self._presence = self.bus.presence() if presence else None
        self._stamped = stamp_arrival
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="watch", daemon=True)
        self._thread.start()

    @classmethod
    def client(cls, endpoint: str | int, kinds: Iterable[type[Any]] = STATE, **options: Any) -> Watch:
        """A Watch with a session of its own (closed by close()), a client of `endpoint`: a Zenoh
        endpoint, or a port on loopback."""
        if isinstance(endpoint, int):
            endpoint = f"tcp/127.0.0.1:{endpoint}"
        session = zenoh.open(zenoh_config(client_options(endpoint)))
        return cls(session, kinds, owns_session=True, **options)

    @classmethod
    def listening(cls, port: int, kinds: Iterable[type[Any]] = STATE, **options: Any) -> Watch:
        """A Watch listening on loopback `port` for the hosts to connect to; it does not gossip, so it
        never tells a host where another one is."""
        endpoint = f"tcp/127.0.0.1:{port}"
        config = zenoh_config(ZenohOptions(listen=(endpoint,), multicast_scouting=False, host_id="watch"))
        config.insert_json5("scouting/gossip/enabled", "false")
        return cls(zenoh.open(config), kinds, owns_session=True, **options)

    @classmethod
    def following(cls, path: Path, kinds: Iterable[type[Any]] = STATE) -> Watch:
        """A Watch of what this module, run as a script, writes to `path` (a torn last line waits)."""
        return cls(None, kinds, follow=path)

    # --- taking in ---------------------------------------------------------------------------------

    def _run(self) -> None:
        while not self._stop.is_set():
            if self._stamped and self.bus is not None:
                self.bus.wait_for_messages(POLL_S)
            else:
                self._stop.wait(POLL_S)
            self.take_in()

    def take_in(self) -> None:
        """Keep everything waiting now (the thread does this every POLL_S)."""
        with self._lock:
            if self._presence is not None:
                now_ns = time.time_ns()
                self.presence.extend((now_ns, event) for event in self._presence.drain())
            for kind, inbox in self._inboxes:
                self._keep(kind, inbox.drain())
            if self._follow is not None:
                self._read_followed()
            if self._on_poll is not None:
                self._on_poll()

    def _keep(self, kind: type[Any], messages: list[Received[Any]]) -> None:
        self.received[kind].extend(messages)
        if self._on_message is not None:
            for message in messages:
                self._on_message(message)

    def _read_followed(self) -> None:
        assert self._follow is not None
        if not self._follow.exists():
            return
        with self._follow.open("rb") as file:
            file.seek(self._offset)
            data = file.read()
        complete = data[: data.rfind(b"\n") + 1]
        self._offset += len(complete)
        for line in complete.splitlines():
            record = json.loads(line)
            kind = KINDS[record["key"]]
            if kind in self.received:
                payload = bytes.fromhex(record["payload"])
                envelope = decode(kind, payload, kind.KEY)
                times_ns = record["received_ns"], record["taken_ns"]
                self._keep(kind, [Received(envelope.header, envelope.body, *times_ns, payload)])

    def close(self) -> None:
        """Stop the thread, keep what is still waiting, and close the session if it is the Watch's."""
        self._stop.set()
        self._thread.join(timeout=5.0)
        if self.session is not None:
            self.take_in()
            if self._owns_session:
                self.session.close()

    # --- what it saw --------------------------------------------------------------------------------

    def of(self, kind: type[M]) -> list[Received[M]]:
        return cast(list[Received[M]], self.received[kind])

    @property
    def poses(self) -> list[Received[VehiclePose]]:
        return self.of(VehiclePose)

    @property
    def statuses(self) -> list[Received[VehicleStatus]]:
        return self.of(VehicleStatus)

    @property
    def setpoints(self) -> list[Received[Setpoint]]:
        return self.of(Setpoint)

    @property
    def status(self) -> VehicleStatus | None:
        """The newest vehicle/status, if one came."""
        statuses = self.statuses
        return statuses[-1].body if statuses else None

    @property
    def objects(self) -> WorldObjects | None:
        """The newest world/objects, if one came."""
        objects = self.of(WorldObjects)
        return objects[-1].body if objects else None

    def update(self) -> bool:
        """Take in everything waiting now; True once a pose and a status have come."""
        self.take_in()
        return bool(self.poses) and bool(self.statuses)

    @property
    def position(self) -> np.ndarray:
        """The newest position, ENU m."""
        poses = self.poses
        assert poses, "no vehicle/pose yet"
        return np.array(poses[-1].body.position_enu_m)

    def position_at(self, time_ns: int) -> np.ndarray:
        """The newest position published at or before time_ns (wall clock)."""
        before = [p for p in list(self.poses) if p.header.stamp_ns <= time_ns]
        assert before, "no pose published before that time"
        return np.array(before[-1].body.position_enu_m)

    def positions_since(self, stamp_ns: int) -> list[np.ndarray]:
        """The positions published after stamp_ns (wall clock), oldest first."""
        return [np.array(p.body.position_enu_m) for p in list(self.poses) if p.header.stamp_ns > stamp_ns]

    def poses_after(self, received_ns: int) -> int:
        return sum(p.received_ns > received_ns for p in list(self.poses))

    def first_status(
        self, after_ns: int, condition: Callable[[VehicleStatus], bool]
    ) -> Received[VehicleStatus] | None:
        """The first status received here after `after_ns` that meets `condition`."""
        return next((s for s in list(self.statuses) if s.received_ns > after_ns and condition(s.body)), None)

    def wait_status(
        self, after_ns: int, condition: Callable[[VehicleStatus], bool], timeout_s: float, what: str
    ) -> Received[VehicleStatus]:
        assert wait_until(lambda: self.first_status(after_ns, condition) is not None, timeout_s), (
            f"no vehicle/status {what} within {timeout_s} s; newest: {self.status}"
        )
        status = self.first_status(after_ns, condition)
        assert status is not None
        return status

    def presence_change(self, role: str, online: bool, after_ns: int) -> int | None:
        """When this Watch first saw a host of `role` go online (or offline) after `after_ns`."""
        for at_ns, event in list(self.presence):
            if at_ns > after_ns and event.role == role and event.online == online:
                return at_ns
        return None

    def wait_presence(self, role: str, online: bool, after_ns: int, timeout_s: float) -> int:
        assert wait_until(lambda: self.presence_change(role, online, after_ns) is not None, timeout_s), (
            f"{role} did not go {'online' if online else 'offline'} within {timeout_s} s"
        )
        at_ns = self.presence_change(role, online, after_ns)
        assert at_ns is not None
        return at_ns


def fly_up(watch: Watch, timeout_s: float = 20.0) -> None:
    """Arm and take off from the Watch's own session; return once its statuses say 'flying'."""
    assert watch.bus is not None, "a Watch that follows a file cannot command"
    modes = watch.bus.publisher(ModeCommand)
    assert modes.wait_matched(10.0)
    for request in ("arm", "takeoff"):
        modes.publish(ModeCommand(request))
    assert wait_until(lambda: watch.status is not None and watch.status.mode == "flying", timeout_s), (
        watch.status or "no status"
    )


def _write(out: TextIO) -> Callable[[Received[Any]], None]:
    def write(message: Received[Any]) -> None:
        record = {"key": type(message.body).KEY, "received_ns": message.received_ns,
                  "taken_ns": message.taken_ns, "payload": message.payload.hex()}  # fmt: skip
        out.write(json.dumps(record) + "\n")
        out.flush()

    return write


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--connect", required=True)
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args()
    stop = threading.Event()
    with args.out.open("w") as out:
        watch = Watch.client(args.connect, on_message=_write(out))
        with contextlib.suppress(KeyboardInterrupt):
            stop.wait()
        watch.close()


if __name__ == "__main__":
    main()
