"""The operator's side of the link: command publishers, the vehicle's presence and status.

Commands go out only while a vehicle holds its presence token. The vehicle going away (a crash,
a restart, a frozen host noticed after the Zenoh lease) and coming back are each logged once,
saying what it means for the command stream; so are the vehicle's mode, failsafe and refusals.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass

from operator_host.phase import MARGIN_S, TickPhase
from schemas import ArmCommand, ModeCommand, Setpoint, VehiclePose, VehicleStatus
from schemas.bus import Bus
from schemas.keys import VEHICLE_ROLES
from schemas.runtime import StopSignal

MAX_LAG_S = 0.2  # further behind the schedule than this: skip ahead rather than catch up in a burst
log = logging.getLogger("operator_host")
timing_log = logging.getLogger("operator_host.timing")  # the loops' lateness (a screen counts it)


@dataclass(slots=True)
class _Seen:
    """What was last logged of the vehicle's status, so each change is logged once. The first
    status's refusal is from before this operator (or this vehicle) came: it is not news."""

    status: tuple[object, ...] = ()
    rejection: str | None = None  # None until the first status


class CommandLink:
    """Declares the command publishers and watches the vehicle's presence (base of every input loop)."""

    def __init__(self, bus: Bus, tick_phase: bool = True) -> None:
        self.setpoints = bus.publisher(Setpoint)
        self.arm_commands = bus.publisher(ArmCommand)
        self.mode_commands = bus.publisher(ModeCommand)
        self.presence = bus.presence()
        self._seen = _Seen()
        self.refusal = ""  # the newest refusal logged, for the pilot's screen
        self.refusals = 0
        # The schedule's delay that lands commands just before the sim's tick (operator_host/phase.py).
        self.phase = TickPhase(self.setpoints.source, tick_phase)

    def observe_phase(self, pose: VehiclePose, status: VehicleStatus) -> None:
        """Learn from a state message when this operator's commands reach the sim's tick; the first
        change of the schedule is logged, the later ones (tracking) on the timing log."""
        if self.phase.observe(pose.reflects, status.physics_rate_hz):
            first = self.phase.corrections == 1
            (log.info if first else timing_log.debug)(
                "commands sent %.2f ms later in their schedule, to reach the sim %.2f ms before its tick",
                self.phase.delay_s * 1e3,
                MARGIN_S * 1e3,
            )

    def wait_for_vehicle(self, stop: StopSignal, timeout_s: float) -> bool:
        """Until a vehicle is online and subscribed to every command key (or stop, or timeout)."""
        deadline = time.monotonic() + timeout_s
        log.info(
            "no vehicle online yet: sending no commands, waiting up to %.0f s for one (%s)",
            timeout_s,
            " or ".join(VEHICLE_ROLES),
        )
        while not stop.is_set() and time.monotonic() < deadline:
            if any(self.presence.wait_for(role, 0.1 / len(VEHICLE_ROLES)) for role in VEHICLE_ROLES):
                remaining = max(0.1, deadline - time.monotonic())
                publishers = (self.setpoints, self.arm_commands, self.mode_commands)
                if all(p.wait_matched(remaining) for p in publishers):
                    log.info("vehicle online: streaming commands")
                    return True
        return False

    def watch_presence(self) -> bool:
        """Log the hosts coming and going and whether a vehicle is online now (commands may go out).

        Each presence event is one change, so the vehicle leaving and coming back are said once."""
        for event in self.presence.drain():
            if event.role not in VEHICLE_ROLES:
                log.info("%s %s %s", event.role, event.host_id, "online" if event.online else "offline")
            elif event.online:
                log.info("vehicle %s online: streaming commands again", event.host_id)
            else:
                log.warning(
                    "vehicle %s offline: not streaming commands until a vehicle is back", event.host_id
                )
                self._seen = _Seen()  # a vehicle that comes back has its mode logged afresh
        return any(self.presence.is_online(role) for role in VEHICLE_ROLES)

    def log_status(self, status: VehicleStatus) -> None:
        """Log the vehicle's mode, failsafe and refusals when they change."""
        summary = (status.mode, status.failsafe, status.offboard, status.setpoints_blocked)
        if summary != self._seen.status:
            self._seen.status = summary
            level = logging.WARNING if status.failsafe != "none" else logging.INFO
            log.log(
                level,
                "vehicle mode: %s, failsafe: %s, offboard: %s%s",
                status.mode,
                status.failsafe,
                "yes" if status.offboard else "no",
                f", setpoints refused ({status.setpoints_blocked}) until a 'resume' request"
                if status.setpoints_blocked
                else "",
            )
        if self._seen.rejection is None:
            self._seen.rejection = status.last_rejection
        elif status.last_rejection and status.last_rejection != self._seen.rejection:
            self._seen.rejection = status.last_rejection
            self.refusal = status.last_rejection
            self.refusals += 1
            log.warning("vehicle refused a command: %s", status.last_rejection)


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
