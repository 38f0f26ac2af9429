"""A layout's processes (deploy/layouts.py) on two sites, the vehicle machine and the ground machine;
a site is a network namespace (harness/netns.py) or, with no namespace, this machine."""

from __future__ import annotations

import json
import subprocess
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

from deploy.check import LinkReport
from deploy.layouts import PORT, Layout
from deploy.router import READY_MESSAGE
from harness.hosts import BIN_DIR, HostProcess, start_host

START_TIMEOUT_S = 30.0


@dataclass(frozen=True, slots=True)
class Site:
    """Where a process runs: in a network namespace, or (namespace None) right here."""

    namespace: str | None = None

    def prefix(self) -> list[str]:
        """The command prefix that runs a program here (`ip netns exec NAMESPACE`, or nothing)."""
        return ["ip", "netns", "exec", self.namespace] if self.namespace else []


@dataclass
class Deployment:
    """A layout's processes on the vehicle and ground sites; stop() stops them newest first."""

    layout: Layout
    configs: dict[str, Path]
    vehicle_site: Site
    ground_site: Site
    vehicle_address: str
    log_dir: Path
    hosts: list[HostProcess] = field(default_factory=list)

    @property
    def ground_endpoint(self) -> str:
        return f"{self.layout.scheme}/{self.vehicle_address}:{PORT}"

    def ground_flags(self, role: str) -> list[str]:
        return ["--zenoh-config", str(self.configs[role]), "--connect", self.ground_endpoint]

    def _start(self, executable: str, arguments: list[str], site: Site, name: str) -> HostProcess:
        host = start_host(executable, arguments, self.log_dir, name=name, prefix=site.prefix())
        self.hosts.append(host)
        return host

    def start_vehicle(self) -> None:
        """The router (if any, and once it listens) and sim-host on the vehicle site."""
        if "router" in self.configs:
            router = self._start(
                "zenoh-router",
                ["--zenoh-config", str(self.configs["router"])],
                self.vehicle_site,
                "zenoh-router",
            )
            if not router.wait_for_log(READY_MESSAGE, START_TIMEOUT_S):
                raise RuntimeError(f"the router did not start:\n{router.log_text()}")
        self._start(
            "sim-host", ["--zenoh-config", str(self.configs["vehicle"])], self.vehicle_site, "sim-host"
        )

    def start_avatar(self, recording: Path, *extra: str) -> HostProcess:
        return self._start(
            "avatar-host",
            [*self.ground_flags("avatar"), "--save", str(recording), *extra],
            self.ground_site,
            "avatar-host",
        )

    def start_operator(self, mission: Path) -> HostProcess:
        return self._start(
            "operator-host",
            [*self.ground_flags("operator"), "--mission", str(mission)],
            self.ground_site,
            "operator-host",
        )

    def check(self, roles: Sequence[str], timeout_s: float = START_TIMEOUT_S) -> tuple[bool, LinkReport]:
        """aerial-avatar-check from the ground site, with the avatar's config (it may read everything)."""
        command = [
            *self.ground_site.prefix(),
            str(BIN_DIR / "aerial-avatar-check"),
            *self.ground_flags("avatar"),
            "--json",
            "--timeout-s",
            str(timeout_s),
            "--log-level",
            "WARNING",
            *(flag for role in roles for flag in ("--wait-for", role)),
        ]
        result = subprocess.run(command, capture_output=True, text=True, timeout=timeout_s + 30.0)
        lines = result.stdout.strip().splitlines()
        if not lines:
            raise RuntimeError(
                f"aerial-avatar-check printed nothing (exit {result.returncode}): {result.stderr}"
            )
        return result.returncode == 0, LinkReport(**json.loads(lines[-1]))

    def wait_online(
        self, roles: Sequence[str], timeout_s: float = START_TIMEOUT_S
    ) -> tuple[bool, LinkReport]:
        """Check again until every role is online. In peer-to-peer a newcomer connects to the peers
        already there, but a peer that was there first may never hear of a later one; a fresh
        check session is always the newcomer."""
        deadline = time.monotonic() + timeout_s
        while True:
            online, report = self.check(roles, timeout_s=min(5.0, timeout_s))
            if online or time.monotonic() >= deadline:
                return online, report

    def fly(self, mission: Path, recording: Path, timeout_s: float) -> int:
        """Start the vehicle and the avatar, wait for them, fly the mission; the operator's exit code."""
        self.start_vehicle()
        self.start_avatar(recording)
        online, report = self.wait_online(["sim-host", "avatar-host"])
        if not online:
            raise RuntimeError(f"sim-host and avatar-host not online: {report.as_text()}\n{self.logs()}")
        operator = self.start_operator(mission)
        try:
            return operator.process.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            return -1

    def logs(self) -> str:
        return "\n".join(f"--- {host.name}\n{host.log_text()[-3000:]}" for host in self.hosts)

    def stop(self) -> dict[str, int]:
        """Stop every process (SIGINT, then SIGKILL); each one's exit code."""
        codes = {host.name: host.stop() for host in reversed(self.hosts)}
        self.hosts.clear()
        return codes
