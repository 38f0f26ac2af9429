"""px4-bridge: the operator and the avatar on a PX4 vehicle (SITL or real). Connects to the autopilot
over MAVLink and is the vehicle on the Zenoh bus: publishes vehicle/pose, vehicle/status and
arm/joints from its telemetry, serves vehicle/model (and world/description), and flies cmd/setpoint
and cmd/mode as offboard setpoints and commands (cmd/arm as DO_SET_ACTUATOR and DO_GRIPPER)."""

from __future__ import annotations

import argparse
import os
from collections.abc import Sequence
from importlib import resources
from pathlib import Path
from typing import Any

from px4_bridge.bridge import ROLE, Bridge, BridgeConfig
from schemas import RobotModel, WorldDescription, runtime
from schemas.runtime import StartupError
from sim_host.world import WorldError, load_world
from sim_host.world_wire import world_message

# pymavlink's mavutil speaks MAVLink 1 unless told otherwise, and PX4 speaks 2.
os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil

SHIPPED_URDF = "aerial_manipulator.urdf"


def mavutil_device(url: str) -> tuple[str, int]:
    """A MAVSDK-style URL (udpin://HOST:PORT, udp://:PORT, udpout://HOST:PORT, tcp://HOST:PORT,
    serial:///dev/ttyACM0:57600) as mavutil's device and baud rate."""
    scheme, sep, rest = url.partition("://")
    if not sep:
        raise StartupError(f"--px4 '{url}': expected SCHEME://ADDRESS, e.g. udpin://0.0.0.0:14540")
    if scheme in ("udp", "udpin"):
        host, _, port = rest.rpartition(":")
        return f"udpin:{host or '0.0.0.0'}:{port}", 0
    if scheme in ("udpout", "tcp"):
        return f"{scheme}:{rest}", 0
    if scheme == "serial":
        device, _, baud = rest.rpartition(":")
        if not device or not baud.isdigit():
            raise StartupError(f"--px4 '{url}': expected serial:///dev/DEVICE:BAUD")
        return device, int(baud)
    raise StartupError(f"--px4 '{url}': the scheme is one of udp, udpin, udpout, tcp, serial")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog=ROLE, description=__doc__)
    defaults = BridgeConfig()
    parser.add_argument(
        "--px4",
        dest="px4_url",
        default=defaults.px4_url,
        metavar="URL",
        help="the autopilot's MAVLink link: udpin://HOST:PORT (PX4 SITL's offboard API), udpout://, tcp://, "
        "serial:///dev/ttyACM0:57600 (default: %(default)s)",
    )
    runtime.add_number_arguments(
        parser,
        (
            "--setpoint-rate-hz",
            defaults.setpoint_rate_hz,
            "setpoints to PX4 while the operator's are live, Hz",
        ),
        (
            "--operator-timeout-s",
            defaults.operator_timeout_s,
            "no setpoint from the operator for this long: stop streaming (PX4 then fails safe), s",
        ),
        (
            "--telemetry-rate-hz",
            defaults.telemetry_rate_hz,
            "PX4's pose streams asked for (vehicle/pose's rate), Hz",
        ),
        ("--status-rate-hz", defaults.status_rate_hz, "vehicle/status publish rate, Hz"),
        ("--max-command-age-s", defaults.max_command_age_s, "refuse commands stamped longer ago, s"),
    )
    runtime.add_file_argument(
        parser, "--urdf", f"the vehicle's robot model, served on vehicle/model (default: {SHIPPED_URDF})"
    )
    runtime.add_file_argument(
        parser, "--world", "a world file (TOML) served on world/description (default: none)"
    )
    runtime.add_common_arguments(parser, ROLE)
    return parser


def _model(path: Path | None) -> RobotModel:
    if path is None:
        text = resources.files("sim_host").joinpath("model", SHIPPED_URDF).read_text(encoding="utf-8")
        return RobotModel("aerial_manipulator", text)
    if not path.is_file():
        raise StartupError(f"--urdf: {path} does not exist")
    return RobotModel(path.stem[:64], path.read_text(encoding="utf-8"))


def _world(path: Path | None) -> WorldDescription:
    if path is None:
        return WorldDescription("px4 vehicle", (), ())
    try:
        return world_message(load_world(path))
    except WorldError as error:
        raise StartupError(str(error)) from None


def main(args: argparse.Namespace) -> int:
    options = runtime.host_options(args)
    rates = ("setpoint_rate_hz", "telemetry_rate_hz", "status_rate_hz")
    runtime.require_positive(args, *rates, "operator_timeout_s", "max_command_age_s")
    config = runtime.from_flags(BridgeConfig, args)
    device, baud = mavutil_device(config.px4_url)
    model, world = _model(args.urdf), _world(args.world)
    connection: Any = mavutil.mavlink_connection(
        device, baud=baud or 57600, dialect="common", source_system=245, source_component=191
    )
    connection.mav.robust_parsing = True
    stop = runtime.StopSignal()
    try:
        with runtime.open_bus(options, ROLE) as bus:
            Bridge(bus, connection, config, model, world).run(stop)
    finally:
        connection.close()
    return 0


def cli(argv: Sequence[str] | None = None) -> None:
    runtime.run_host(main, build_parser(), argv)


if __name__ == "__main__":
    cli()
