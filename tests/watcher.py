"""Records what the sim says (vehicle/status, vehicle/pose) for the fault tests.

In the test process: `Watcher(endpoint)` keeps every status and pose it receives in memory. Inside a
network namespace (run as a script with `ip netns exec`): it writes them as JSON lines to --out, and
`Follower(path)` reads them back as they grow.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import threading
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import zenoh

from schemas import KeySpace, VehiclePose, VehicleStatus
from schemas.bus import Bus
from schemas.runtime import ZenohOptions, zenoh_config


@dataclass
class Seen:
    """Status and pose records: the body's fields plus the header's stamp and the arrival time."""

    status: list[dict[str, Any]] = field(default_factory=list)
    poses: list[dict[str, Any]] = field(default_factory=list)

    def last_status(self) -> dict[str, Any] | None:
        return self.status[-1] if self.status else None


def _record(body: VehiclePose | VehicleStatus, stamp_ns: int, received_ns: int) -> dict[str, Any]:
    return {**asdict(body), "stamp_ns": stamp_ns, "received_ns": received_ns}


def open_session(endpoint: str) -> zenoh.Session:
    return zenoh.open(
        zenoh_config(ZenohOptions(connect=(endpoint,), multicast_scouting=False, host_id="watcher"))
    )


def watch(session: zenoh.Session, stop: threading.Event, sink: Callable[[str, dict[str, Any]], None]) -> None:
    bus = Bus(session, KeySpace(), "test-watcher", "watcher")
    poses, status = bus.inbox(VehiclePose), bus.inbox(VehicleStatus)
    while not stop.is_set():
        for message in status.drain():
            sink("status", _record(message.body, message.header.stamp_ns, message.received_ns))
        for pose in poses.drain():
            sink("pose", _record(pose.body, pose.header.stamp_ns, pose.received_ns))
        stop.wait(0.005)


class Watcher:
    """A Zenoh client on `endpoint` recording status and poses on a thread, until close()."""

    def __init__(self, endpoint: str) -> None:
        self.seen = Seen()
        self._session = open_session(endpoint)
        self._stop = threading.Event()
        self._thread = threading.Thread(
            target=watch, args=(self._session, self._stop, self._keep), daemon=True
        )
        self._thread.start()

    def _keep(self, kind: str, record: dict[str, Any]) -> None:
        (self.seen.status if kind == "status" else self.seen.poses).append(record)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5.0)
        self._session.close()


class Follower:
    """Reads what a watcher script writes to `path`, as it grows (a torn last line waits)."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.seen = Seen()
        self._offset = 0

    def __call__(self) -> Seen:
        if self.path.exists():
            with self.path.open("rb") as file:
                file.seek(self._offset)
                data = file.read()
            complete = data[: data.rfind(b"\n") + 1]
            self._offset += len(complete)
            for line in complete.splitlines():
                kind, record = json.loads(line)
                (self.seen.status if kind == "status" else self.seen.poses).append(record)
        return self.seen


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--connect", required=True)
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args()
    stop = threading.Event()
    with args.out.open("w") as out, open_session(args.connect) as session:

        def write(kind: str, record: dict[str, Any]) -> None:
            out.write(json.dumps([kind, record]) + "\n")
            out.flush()

        with contextlib.suppress(KeyboardInterrupt):
            watch(session, stop, write)


if __name__ == "__main__":
    main()
