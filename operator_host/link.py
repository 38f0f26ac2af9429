"""The operator's side of the link: command publishers, and waiting for a vehicle to listen."""

from __future__ import annotations

import logging
import time
from collections.abc import Callable

from schemas import ArmCommand, ModeCommand, Setpoint
from schemas.bus import Bus
from schemas.cli import StopSignal

VEHICLE_ROLE = "sim-host"
log = logging.getLogger("operator_host")


class CommandLink:
    """Declares the command publishers and watches the vehicle's presence (base of every input loop)."""

    def __init__(self, bus: Bus) -> None:
        self.setpoints = bus.publisher(Setpoint)
        self.arm_commands = bus.publisher(ArmCommand)
        self.mode_commands = bus.publisher(ModeCommand)
        self.presence = bus.presence()

    def wait_for_vehicle(self, stop: StopSignal, timeout_s: float) -> bool:
        """Until a vehicle is online and subscribed to every command key (or stop, or timeout)."""
        deadline = time.monotonic() + timeout_s
        log.info("waiting up to %.0f s for a vehicle (%s) to come online", timeout_s, VEHICLE_ROLE)
        while not stop.is_set() and time.monotonic() < deadline:
            if self.presence.wait_for(VEHICLE_ROLE, 0.1):
                remaining = max(0.1, deadline - time.monotonic())
                publishers = (self.setpoints, self.arm_commands, self.mode_commands)
                if all(p.wait_matched(remaining) for p in publishers):
                    return True
        return False


def run_when_vehicle_online(
    link: CommandLink, stop: StopSignal, timeout_s: float, run: Callable[[StopSignal], None]
) -> int:
    """Exit code: 0 when `run` ended (or a stop came first), 1 when no vehicle came in time."""
    if not link.wait_for_vehicle(stop, timeout_s):
        if stop.is_set():
            return 0
        log.error("no vehicle came online within %.0f s", timeout_s)
        return 1
    run(stop)
    return 0
