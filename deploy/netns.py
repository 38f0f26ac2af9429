"""`aerial-avatar-netns`: the two-machine layout on one machine, in two network namespaces (needs root).

A "vehicle" and a "ground" namespace joined by a veth pair (10.77.0.1 ↔ 10.77.0.2), each with
only its own loopback and that link, as two machines on one cable would be.

    aerial-avatar-netns fly --layout secure   # set up, fly a mission, print a summary, tear down
    aerial-avatar-netns up                    # set up and print the commands to run by hand
    aerial-avatar-netns down                  # tear down what `up` made
"""

from __future__ import annotations

import argparse
import os
import secrets
import shutil
import subprocess
import sys
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

from deploy import certs
from deploy.demo import default_mission, summarise
from deploy.layouts import LAYOUTS, Deployment, Site, config_files
from operator_host.mission import load_mission

VEHICLE_ADDRESS = "10.77.0.1"
GROUND_ADDRESS = "10.77.0.2"
PREFIX_LENGTH = 24
DEFAULT_PREFIX = "aerial-avatar"


@dataclass(frozen=True, slots=True)
class NamespacePair:
    vehicle: str
    ground: str
    vehicle_address: str = VEHICLE_ADDRESS
    ground_address: str = GROUND_ADDRESS


def unique_prefix() -> str:
    """A namespace prefix no other run on this machine uses at the same time (tests run in parallel)."""
    return f"aa{os.getpid()}{secrets.token_hex(3)}"


def _ip(*arguments: str) -> None:
    result = subprocess.run(["ip", *arguments], capture_output=True, text=True)
    if result.returncode != 0:
        raise RuntimeError(f"'ip {' '.join(arguments)}' failed: {result.stderr.strip()}")


def requirements_missing() -> str | None:
    """Why namespaces cannot be made here (None when they can)."""
    if shutil.which("ip") is None:
        return "the 'ip' command (Debian package iproute2) is not installed"
    if os.geteuid() != 0:
        return "network namespaces need root"
    return None


def create_pair(prefix: str) -> NamespacePair:
    """Two namespaces, PREFIX-vehicle and PREFIX-ground, joined by one veth link, loopback up."""
    if len(prefix) > PREFIX_LENGTH:
        raise ValueError(f"namespace prefix '{prefix}' is longer than {PREFIX_LENGTH} characters")
    pair = NamespacePair(f"{prefix}-vehicle", f"{prefix}-ground")
    try:
        _ip("netns", "add", pair.vehicle)
        _ip("netns", "add", pair.ground)
        # Made inside the namespaces, so the interface names cannot clash with another run's.
        _ip(
            "-n",
            pair.vehicle,
            "link",
            "add",
            "eth0",
            "type",
            "veth",
            "peer",
            "name",
            "eth0",
            "netns",
            pair.ground,
        )
        for namespace, address in ((pair.vehicle, pair.vehicle_address), (pair.ground, pair.ground_address)):
            _ip("-n", namespace, "addr", "add", f"{address}/24", "dev", "eth0")
            _ip("-n", namespace, "link", "set", "eth0", "up")
            _ip("-n", namespace, "link", "set", "lo", "up")
    except RuntimeError:
        delete_pair(pair)
        raise
    return pair


def delete_pair(pair: NamespacePair) -> None:
    """Remove both namespaces (the veth link goes with them); missing ones are fine."""
    for namespace in (pair.vehicle, pair.ground):
        subprocess.run(["ip", "netns", "delete", namespace], capture_output=True)


@contextmanager
def namespace_pair(prefix: str | None = None) -> Iterator[NamespacePair]:
    pair = create_pair(prefix or unique_prefix())
    try:
        yield pair
    finally:
        delete_pair(pair)


def make_certificates(directory: Path, router_address: str) -> Path:
    """A fresh CA and the host certificates for a trial, the router's valid for router_address."""
    certs.create_all(directory, [router_address])
    return directory


def fly(layout_name: str, mission: Path, out_dir: Path) -> int:
    """Set up the namespaces, fly `mission` in the layout, summarise, always tear down; 0 = flown."""
    layout = LAYOUTS[layout_name]
    out_dir.mkdir(parents=True, exist_ok=True)
    certs_dir = None
    if layout.scheme == "tls":
        certs_dir = out_dir / "certs"
        shutil.rmtree(certs_dir, ignore_errors=True)
        make_certificates(certs_dir, VEHICLE_ADDRESS)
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
    delete_pair(NamespacePair(f"{args.prefix}-vehicle", f"{args.prefix}-ground"))
    print(f"removed {args.prefix}-vehicle and {args.prefix}-ground")
    return 0


def cli() -> None:
    sys.exit(main())


if __name__ == "__main__":
    cli()
