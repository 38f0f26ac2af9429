"""A test client that watches the vehicle: pose history, newest status and world objects."""

from __future__ import annotations

import numpy as np
import zenoh
from conftest import loopback_options

from schemas import KeySpace, VehiclePose, VehicleStatus, WorldObjects
from schemas.bus import Bus
from schemas.runtime import zenoh_config


class VehicleWatch:
    def __init__(self, port: int) -> None:
        self.session = zenoh.open(zenoh_config(loopback_options(port, listen=False)))
        bus = Bus(self.session, KeySpace(), "test-observer", "vehicle-watch")
        self._poses = bus.inbox(VehiclePose)
        self._status = bus.inbox(VehicleStatus)
        self._objects = bus.inbox(WorldObjects)
        self.poses: list[tuple[int, np.ndarray]] = []  # (publisher stamp ns, position ENU m)
        self.status: VehicleStatus | None = None
        self.objects: WorldObjects | None = None

    def update(self) -> bool:
        """Take in everything waiting; True once a pose and a status have arrived."""
        for received in self._poses.drain():
            self.poses.append((received.header.stamp_ns, np.array(received.body.position_enu_m)))
        status, objects = self._status.newest(), self._objects.newest()
        self.status = status.body if status is not None else self.status
        self.objects = objects.body if objects is not None else self.objects
        return bool(self.poses) and self.status is not None

    def position_at(self, time_ns: int) -> np.ndarray:
        """The newest position published at or before time_ns (wall clock)."""
        before = [p for stamp, p in self.poses if stamp <= time_ns]
        assert before, "no pose published before that time"
        return before[-1]

    @property
    def position(self) -> np.ndarray:
        return self.poses[-1][1]

    def close(self) -> None:
        self.session.close()
