"""What the pilot's page draws, taken off the bus and handed to the page as it arrives.

The sim's state (`vehicle/pose`, `arm/joints`, `world/objects`, `vehicle/status`) is validated
here like any message (a bad one is counted, logged and never forwarded) and handed on as the
payload that came, without encoding it again; the robot model and the world are asked for at
start-up and again whenever a sim comes online, so the page follows a restarted sim. The relay
runs on its own thread, woken by each arrival, so a state message never waits for the operator's
50 Hz command tick.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable

from schemas import ArmJoints, RobotModel, VehiclePose, VehicleStatus, WorldDescription, WorldObjects
from schemas.bus import Bus, Inbox, Presence
from schemas.keys import VEHICLE_ROLES
from schemas.messages import Message

STATE_TYPES: tuple[type[Message], ...] = (VehiclePose, ArmJoints, WorldObjects, VehicleStatus)
QUERY_TYPES: tuple[type[Message], ...] = (RobotModel, WorldDescription)
QUERY_TIMEOUT_S = 2.0
IDLE_WAKE_S = 0.1  # with no message, look at presence this often
RETRY_S = 0.5  # a sim that has just come online may not answer yet: ask again this often
log = logging.getLogger("operator_host")

Show = Callable[[str, bytes], None]  # (key without namespace, the message's msgpack payload)


class StateRelay:
    """Forwards every valid state message, the model and the world to `show`, on its own thread."""

    def __init__(self, bus: Bus, show: Show) -> None:
        self.bus = bus
        self.show = show
        self.inboxes: list[Inbox[Message]] = [
            bus.inbox(message_type, capacity=1024, stamp_arrival=True) for message_type in STATE_TYPES
        ]
        self.presence: Presence = bus.presence()
        self._unanswered: set[type[Message]] = set()
        self._next_try_s = 0.0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="state-relay", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def close(self) -> None:
        self._stop.set()
        self._thread.join(5.0)
        for inbox in self.inboxes:
            inbox.close()
        self.presence.close()

    def _run(self) -> None:
        while not self._stop.is_set():
            self.bus.wait_for_messages(IDLE_WAKE_S)
            if any(e.role in VEHICLE_ROLES and e.online for e in self.presence.drain()):
                self._unanswered = set(QUERY_TYPES)  # (again: a restarted sim may have another world)
                self._next_try_s = 0.0
            for inbox in self.inboxes:
                newest = inbox.newest()  # older ones waiting are superseded: the page draws the newest
                if newest is not None:
                    self.show(inbox.key, newest.payload)
            if self._unanswered and time.monotonic() >= self._next_try_s:
                self._ask()

    def _ask(self) -> None:
        for message_type in sorted(self._unanswered, key=lambda t: t.KEY):
            answer = self.bus.query(message_type, QUERY_TIMEOUT_S)
            if answer is not None:
                self._unanswered.discard(message_type)
                self.show(message_type.KEY, answer.payload)
                log.info("page: %s received from %s", message_type.KEY, answer.header.source)
        self._next_try_s = time.monotonic() + RETRY_S
