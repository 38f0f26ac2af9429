"""Two network namespaces joined by a veth pair, as two machines on one cable (needs root and `ip`).

A "vehicle" and a "ground" namespace, each with only its own loopback and its end of the link
(10.77.0.1 <-> 10.77.0.2). The tests and teleop-bench two-hosts run the hosts in them; as the
`aerial-avatar-netns` command it tries a deploy/ layout:

    aerial-avatar-netns fly --layout secure   # set up, fly a mission, print a summary, tear down
    aerial-avatar-netns up                    # set up and print the commands to run by hand
    aerial-avatar-netns down                  # tear down what `up` made

Presence across the cable relies on Zenoh's gossip (on by default; keep it on): the ground peers
each connect to the sim only, and a peer that was there first hears of a later one (its liveliness
token) only because the sim gossips the newcomer's locators and the two then connect directly. With
gossip off, a session in the ground namespace that connected before avatar-host never sees it. A
fresh session is always the newcomer, which is why harness/deployment.py checks with new ones.
"""

from __future__ import annotations

import argparse
import os
import re
import secrets
import shutil
import subprocess
import sys
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

from deploy import certs
from deploy.layouts import LAYOUTS, config_files
from harness.demo import default_mission, summarise
from harness.deployment import Deployment, Site
from operator_host.mission import load_mission

SUBNET = "10.77.0"
VEHICLE_ADDRESS = f"{SUBNET}.1"
GROUND_ADDRESS = f"{SUBNET}.2"
VEHICLE_LINK = "to-ground"  # the link's end in the vehicle namespace (`ip -n NS link` says which way)
GROUND_LINK = "to-vehicle"
PREFIX_LENGTH = 24
DEFAULT_PREFIX = "aerial-avatar"  # `up` and `down`, by hand
_OWNED = re.compile(r"^aa(\d+)x[0-9a-f]+-(?:vehicle|ground)$")  # unique_prefix()'s, with its owner's pid


class NamespaceError(RuntimeError):
    """The namespaces cannot be made; the message says why and what to do."""


@dataclass(frozen=True, slots=True)
class NamespacePair:
    vehicle: str
    ground: str
    vehicle_address: str = VEHICLE_ADDRESS
    ground_address: str = GROUND_ADDRESS
    vehicle_link: str = VEHICLE_LINK
    ground_link: str = GROUND_LINK

    def prefix(self, namespace: str) -> list[str]:
        """The command prefix that runs a program inside `namespace`."""
        return Site(namespace).prefix()

    def delete(self) -> None:
        """Remove both namespaces (the veth link goes with them); missing ones are fine."""
        for namespace in (self.vehicle, self.ground):
            _ip("netns", "delete", namespace, check=False)


def _ip(*arguments: str, check: bool = True) -> subprocess.CompletedProcess[str]:
    result = subprocess.run(["ip", *arguments], capture_output=True, text=True, check=False)
    if check and result.returncode != 0:
        raise NamespaceError(f"'ip {' '.join(arguments)}' failed: {result.stderr.strip()}")
    return result


def requirements_missing() -> str | None:
    """Why namespaces cannot be made here (None when they can)."""
    if shutil.which("ip") is None:
        return "needs the 'ip' command to make network namespaces (Debian package iproute2)"
    if os.geteuid() != 0:
        return "needs root: it makes two network namespaces and a veth pair (run it with sudo)"
    return None


def check_can_create() -> None:
    missing = requirements_missing()
    if missing is not None:
        raise NamespaceError(missing)


def unique_prefix() -> str:
    """A namespace prefix no other run on this machine uses at the same time (tests run in parallel)."""
    return f"aa{os.getpid()}x{secrets.token_hex(3)}"


def listed() -> list[str]:
    """The network namespaces on this machine."""
    lines = _ip("netns", "list", check=False).stdout.splitlines()
    return [line.split()[0] for line in lines if line.split()]


def owner(name: str) -> int | None:
    """The pid of the process that made namespace `name` with a unique prefix (None: not one of those)."""
    match = _OWNED.match(name)
    return int(match.group(1)) if match else None


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def stale() -> list[str]:
    """Namespaces left by runs whose process is gone (e.g. killed with SIGKILL)."""
    return [name for name in listed() if (pid := owner(name)) is not None and not _alive(pid)]


def create_pair(prefix: str | None = None) -> NamespacePair:
    """PREFIX-vehicle and PREFIX-ground (a unique prefix by default), joined by one veth link,
    loopback up; first removes the namespaces of runs that died without removing theirs."""
    check_can_create()
    prefix = prefix or unique_prefix()
    if len(prefix) > PREFIX_LENGTH:
        raise ValueError(f"namespace prefix '{prefix}' is longer than {PREFIX_LENGTH} characters")
    for name in stale():
        _ip("netns", "delete", name, check=False)
    pair = NamespacePair(f"{prefix}-vehicle", f"{prefix}-ground")
    try:
        _ip("netns", "add", pair.vehicle)
        _ip("netns", "add", pair.ground)
        # Made inside the namespaces, so the interface names cannot clash with another run's.
        _ip("-n", pair.vehicle, "link", "add", pair.vehicle_link, "type", "veth",
            "peer", "name", pair.ground_link, "netns", pair.ground)  # fmt: skip
        for namespace, link, address in (
            (pair.vehicle, pair.vehicle_link, pair.vehicle_address),
            (pair.ground, pair.ground_link, pair.ground_address),
        ):
            _ip("-n", namespace, "addr", "add", f"{address}/24", "dev", link)
            _ip("-n", namespace, "link", "set", link, "up")
            _ip("-n", namespace, "link", "set", "lo", "up")
    except NamespaceError:
        pair.delete()
        raise
    return pair


@contextmanager
def namespace_pair(prefix: str | None = None) -> Iterator[NamespacePair]:
    pair = create_pair(prefix)
    try:
        yield pair
    finally:
        pair.delete()


def fly(layout_name: str, mission: Path, out_dir: Path) -> int:
    """Set up the namespaces, fly `mission` in the layout, summarise, always tear down; 0 = flown."""
    layout = LAYOUTS[layout_name]
    out_dir.mkdir(parents=True, exist_ok=True)
    certs_dir = None
    if layout.scheme == "tls":
        certs_dir = out_dir / "certs"
        shutil.rmtree(certs_dir, ignore_errors=True)
        certs.create_all(certs_dir, [VEHICLE_ADDRESS])  # the router's valid for the vehicle's address
    configs = config_files(layout, out_dir / "zenoh", certs_dir)
    recording = out_dir / f"{layout_name}.rrd"
    recording.unlink(missing_ok=True)
    with namespace_pair() as pair:
        print(f"namespaces {pair.vehicle} ({pair.vehicle_address}) and {pair.ground} ({pair.ground_address})")
        deployment = Deployment(
            layout, configs, Site(pair.vehicle), Site(pair.ground), pair.vehicle_address, out_dir / "logs"
        )
        try:
            code = deployment.fly(mission, recording, load_mission(mission).duration_s + 60.0)
        finally:
            deployment.stop()
    print(f"layout {layout_name}: operator exit code {code}; logs in {out_dir / 'logs'}")
    if code != 0:
        return 1
    return 0 if summarise(load_mission(mission), recording) else 1


def up(prefix: str) -> int:
    """Make the namespaces and print the commands of the plain layout, to run from the repository."""
    pair = create_pair(prefix)
    vehicle, ground = f"ip netns exec {pair.vehicle} .venv/bin", f"ip netns exec {pair.ground} .venv/bin"
    flags = f"--zenoh-config deploy/zenoh/ground.json5 --connect tcp/{pair.vehicle_address}:7447"
    lines = [
        f"namespaces {pair.vehicle} ({pair.vehicle_address}) and {pair.ground} ({pair.ground_address})",
        "the plain layout, one command per shell:",
        f"  {vehicle}/sim-host --zenoh-config deploy/zenoh/vehicle.json5",
        f"  {ground}/avatar-host {flags} --save flight.rrd",
        f"  {ground}/operator-host {flags} --mission operator_host/missions/demo.toml",
        f"check the link: {ground}/aerial-avatar-check {flags} --wait-for avatar-host",
        f"tear down: .venv/bin/aerial-avatar-netns down --prefix {prefix}",
    ]
    print("\n".join(lines))
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="aerial-avatar-netns", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    commands = parser.add_subparsers(dest="command", required=True)
    fly_parser = commands.add_parser("fly", help="set up, fly a mission in a layout, tear down")
    fly_parser.add_argument("--layout", choices=sorted(LAYOUTS), default="secure")
    fly_parser.add_argument("--mission", type=Path, default=default_mission(), help="mission file (TOML)")
    fly_parser.add_argument("--out", type=Path, default=Path("netns-output"), help="logs, configs, recording")
    for name in ("up", "down"):
        sub = commands.add_parser(name, help=f"{name}: the namespaces PREFIX-vehicle and PREFIX-ground")
        sub.add_argument(
            "--prefix", default=DEFAULT_PREFIX, help="namespace name prefix (default: %(default)s)"
        )
    args = parser.parse_args(argv)
    missing = requirements_missing()
    if missing is not None:
        print(f"aerial-avatar-netns: {missing}", file=sys.stderr)
        return 2
    try:
        if args.command == "fly":
            return fly(args.layout, args.mission, args.out)
        if args.command == "up":
            return up(args.prefix)
    except RuntimeError as error:
        print(f"aerial-avatar-netns: {error}", file=sys.stderr)
        return 1
    NamespacePair(f"{args.prefix}-vehicle", f"{args.prefix}-ground").delete()
    print(f"removed {args.prefix}-vehicle and {args.prefix}-ground")
    return 0


def cli() -> None:
    sys.exit(main())


if __name__ == "__main__":
    cli()
