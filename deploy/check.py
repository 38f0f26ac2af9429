"""`aerial-avatar-check`: check the link from any machine: which hosts are online, and the vehicle's state.

Connects with the same flags and config files as the hosts (in the secure layout, use a certificate
that may read state, e.g. the avatar's config), waits for the hosts asked for, then prints who is
online, the vehicle's mode and position, and the sim's per-key accepted/rejected counters.
Exits 0 when every host asked for is online (and, when sim-host is asked for, its state arrived).
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import zenoh

from schemas import VehiclePose, VehicleStatus
from schemas.bus import Bus
from schemas.runtime import (
    StartupError,
    add_common_arguments,
    keyspace,
    open_session,
    options_from,
    setup_logging,
)

ROLES = ("sim-host", "operator-host", "avatar-host", "avatar-web")
log = logging.getLogger("aerial-avatar-check")


@dataclass
class LinkReport:
    online: dict[str, list[str]] = field(default_factory=dict)
    mode: str | None = None
    position_enu_m: list[float] | None = None
    accepted: dict[str, int] = field(default_factory=dict)
    rejected: dict[str, int] = field(default_factory=dict)
    last_rejection: str = ""

    def as_json(self) -> str:
        return json.dumps(self.__dict__, sort_keys=True)

    def as_text(self) -> str:
        hosts = [f"{role} ({', '.join(ids)})" for role, ids in self.online.items()]
        lines = [f"online: {', '.join(hosts) or 'nobody'}"]
        if self.mode is not None:
            position = ", ".join(f"{x:.2f}" for x in self.position_enu_m or [])
            lines.append(f"vehicle: mode {self.mode}, position ENU [{position}] m")
            lines.append(f"sim accepted: {self.accepted}, rejected: {self.rejected}")
            if self.last_rejection:
                lines.append(f"last rejection: {self.last_rejection}")
        return "\n".join(lines)


def check(bus: Bus, roles: Sequence[str], timeout_s: float) -> tuple[bool, LinkReport]:
    """Wait until every role is online (and the vehicle's state arrived, if sim-host is one)."""
    presence = bus.presence()
    statuses = bus.inbox(VehicleStatus, capacity=64)
    poses = bus.inbox(VehiclePose, capacity=1024)
    report = LinkReport()
    deadline = time.monotonic() + timeout_s
    while True:
        presence.drain()
        status, pose = statuses.newest(), poses.newest()
        if status is not None:
            report.mode = status.body.mode
            report.accepted = dict(status.body.accepted)
            report.rejected = dict(status.body.rejected)
            report.last_rejection = status.body.last_rejection
        if pose is not None:
            report.position_enu_m = list(pose.body.position_enu_m)
        state_needed = "sim-host" in roles
        ok = all(presence.is_online(role) for role in roles) and (
            not state_needed or (report.mode is not None and report.position_enu_m is not None)
        )
        if ok or time.monotonic() >= deadline:
            report.online = {role: sorted(ids) for role, ids in presence.online.items() if ids}
            return ok, report
        time.sleep(0.02)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="aerial-avatar-check", description=__doc__)
    parser.add_argument(
        "--wait-for",
        action="append",
        choices=ROLES,
        default=[],
        metavar="ROLE",
        help=f"a host that must be online, one of {', '.join(ROLES)} (repeatable; default: sim-host)",
    )
    parser.add_argument("--timeout-s", type=float, default=10.0, help="how long to wait, s (default: 10)")
    parser.add_argument("--json", action="store_true", help="print the report as one JSON line")
    add_common_arguments(parser, "aerial-avatar-check")
    args = parser.parse_args(argv)
    setup_logging(args.log_level)
    zenoh.init_log_from_env_or("warn")  # Zenoh's own reasons: a refused certificate, a closed port
    options = options_from(args)
    roles = args.wait_for or ["sim-host"]
    try:
        keys = keyspace(options)
        session = open_session(options)
    except StartupError as error:
        log.error("%s", error)
        return 2
    try:
        bus = Bus(session, keys, "aerial-avatar-check", options.host_id)
        ok, report = check(bus, roles, args.timeout_s)
    finally:
        session.close()
    print(report.as_json() if args.json else report.as_text())
    if not ok:
        log.error("not online within %.0f s: %s", args.timeout_s, ", ".join(roles))
    return 0 if ok else 1


def cli() -> None:
    sys.exit(main())


if __name__ == "__main__":
    cli()
