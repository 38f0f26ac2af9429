"""Two network namespaces joined by a veth pair, so every message crosses a real interface (root)."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
from dataclasses import dataclass

_NAME_PATTERN = re.compile(r"^tbench(\d+)[vg]$")
SUBNET = "10.213.0"


class NamespaceError(RuntimeError):
    """The namespaces cannot be made; the message says why and what to do."""


def _ip(*arguments: str, check: bool = True) -> subprocess.CompletedProcess[str]:
    result = subprocess.run(["ip", *arguments], capture_output=True, text=True, check=False)
    if check and result.returncode != 0:
        raise NamespaceError(f"'ip {' '.join(arguments)}' failed: {result.stderr.strip()}")
    return result


def check_can_create() -> None:
    if os.geteuid() != 0:
        raise NamespaceError(
            "two-hosts mode needs root: it creates two network namespaces and a veth pair "
            "(run it as root, e.g. sudo .venv/bin/teleop-bench two-hosts)"
        )
    if shutil.which("ip") is None:
        raise NamespaceError("two-hosts mode needs the 'ip' command (Debian/Ubuntu: apt install iproute2)")


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def remove_stale() -> list[str]:
    """Delete namespaces left by earlier runs whose process is gone (e.g. killed with SIGKILL)."""
    removed = []
    for line in _ip("netns", "list", check=False).stdout.splitlines():
        name = line.split()[0] if line.split() else ""
        match = _NAME_PATTERN.match(name)
        if match and not _alive(int(match.group(1))):
            _ip("netns", "del", name, check=False)
            removed.append(name)
    return removed


@dataclass(frozen=True, slots=True)
class NamespacePair:
    """`vehicle` holds the sim's side of the link at VEHICLE_ADDRESS, `ground` the other side."""

    vehicle: str
    ground: str
    vehicle_address: str = f"{SUBNET}.1"
    ground_address: str = f"{SUBNET}.2"

    def prefix(self, namespace: str) -> list[str]:
        """The command prefix that runs a program inside `namespace`."""
        return ["ip", "netns", "exec", namespace]

    def delete(self) -> None:
        for name in (self.vehicle, self.ground):
            _ip("netns", "del", name, check=False)  # deleting a namespace deletes its veth end


def create_pair() -> NamespacePair:
    check_can_create()
    remove_stale()
    pid = os.getpid()
    pair = NamespacePair(f"tbench{pid}v", f"tbench{pid}g")
    vehicle_link, ground_link = f"tbv{pid}", f"tbg{pid}"
    try:
        _ip("netns", "add", pair.vehicle)
        _ip("netns", "add", pair.ground)
        _ip("link", "add", vehicle_link, "type", "veth", "peer", "name", ground_link)
        for link, namespace, address in (
            (vehicle_link, pair.vehicle, pair.vehicle_address),
            (ground_link, pair.ground, pair.ground_address),
        ):
            _ip("link", "set", link, "netns", namespace)
            _ip("-n", namespace, "addr", "add", f"{address}/24", "dev", link)
            _ip("-n", namespace, "link", "set", link, "up")
            _ip("-n", namespace, "link", "set", "lo", "up")
    except NamespaceError:
        pair.delete()
        _ip("link", "del", vehicle_link, check=False)
        raise
    return pair


def exists(name: str) -> bool:
    return any(line.split()[:1] == [name] for line in _ip("netns", "list", check=False).stdout.splitlines())
