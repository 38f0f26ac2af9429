"""operator-host's input and mapping flags, and the input source they choose."""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable
from pathlib import Path

from operator_host.config import INPUTS, OperatorConfig, WebConfig
from operator_host.limits import Limits
from operator_host.mapping import MappingConfig
from operator_host.sources import InputSource, ReplaySource, load_trace
from schemas.runtime import add_geofence_argument, add_number_arguments, add_switch_argument, from_flags
from schemas.vehicle_limits import MAX_SPEED_MPS


def add_input_arguments(parser: argparse.ArgumentParser) -> None:
    """The input and mapping flags; every default is read from OperatorConfig (and the MappingConfig,
    Limits and WebConfig in it)."""
    defaults = OperatorConfig()
    _add_source_arguments(parser, defaults)
    _add_web_arguments(parser.add_argument_group("webxr page"), defaults.web)
    parser.add_argument(
        "--gamepad-index",
        type=int,
        default=defaults.gamepad_index,
        help="which gamepad (default: %(default)s)",
    )
    mapping = parser.add_argument_group("mapping")
    _add_mapping_arguments(mapping, defaults.mapping)
    _add_limit_arguments(mapping, defaults.mapping.limits)


def _add_source_arguments(parser: argparse.ArgumentParser, defaults: OperatorConfig) -> None:
    parser.add_argument(
        "--input",
        choices=INPUTS,
        default=defaults.input,
        help="input source: 'script' plays --mission, 'webxr' serves the headset page, 'gamepad' "
        "(pygame), 'keyboard' (this terminal), 'replay' plays --trace (default: %(default)s)",
    )
    files = (
        ("--mission", "mission file (TOML) for --input script; see operator_host/missions/"),
        ("--trace", "controller trace (JSON lines) for --input replay"),
        ("--record", "record the controller trace of a live input to FILE (JSON lines)"),
    )
    for flag, text in files:
        parser.add_argument(flag, type=Path, default=None, metavar="FILE", help=text)


def _add_web_arguments(web: argparse._ArgumentGroup, defaults: WebConfig) -> None:
    web.add_argument(
        "--web-host",
        default=defaults.host,
        help="address to serve the page on; 0.0.0.0 for a headset on the LAN (default: %(default)s)",
    )
    web.add_argument(
        "--web-port", type=int, default=defaults.port, help="port, 0 for any free one (default: %(default)s)"
    )
    add_switch_argument(
        web,
        "--https",
        defaults.https,
        "serve https (needed off localhost) with --certificate, or a self-signed one made once",
    )
    web.add_argument(
        "--certificate", type=Path, default=None, metavar="PEM", help="TLS certificate for --https"
    )
    web.add_argument("--private-key", type=Path, default=None, metavar="PEM", help="its private key")
    web.add_argument(
        "--web-modules",
        type=Path,
        default=defaults.modules,
        metavar="DIR",
        help="node_modules holding three.js and urdf-loader for the page's avatar "
        "(default: ./node_modules, else the source checkout's, as `make setup` installs them)",
    )


def _add_mapping_arguments(mapping: argparse._ArgumentGroup, defaults: MappingConfig) -> None:
    add_number_arguments(
        mapping,
        ("--scale", defaults.translation_scale, "vehicle metres per controller metre"),
        (
            "--pilot-heading-deg",
            math.degrees(defaults.pilot_heading_rad),
            "world direction the pilot faces, deg, 0 = east, 90 = north",
        ),
    )
    mapping.add_argument(
        "--no-controller-yaw",
        action="store_false",
        dest="controller_yaw",
        default=defaults.yaw_from_controller,
        help="turn the vehicle with the thumbstick only, not with the controller's heading",
    )
    add_number_arguments(
        mapping,
        (
            "--input-stale-s",
            defaults.stale_after_s,
            "no new controller input for S seconds: the hands are lost and the vehicle holds",
            "S",
        ),
    )


def _add_limit_arguments(mapping: argparse._ArgumentGroup, defaults: Limits) -> None:
    add_number_arguments(
        mapping,
        (
            "--max-speed-mps",
            defaults.max_speed_mps,
            f"setpoint speed limit, m/s; the vehicle refuses above {MAX_SPEED_MPS:g}",
        ),
        ("--max-acceleration-mps2", defaults.max_acceleration_mps2, "setpoint acceleration limit, m/s²"),
    )
    add_geofence_argument(
        mapping,
        defaults.geofence_min_enu_m,
        defaults.geofence_max_enu_m,
        "setpoints are clamped into this box",
    )


def mapping_config(args: argparse.Namespace) -> MappingConfig:
    """The mapping's configuration from the flags; ValueError names the bad flag."""
    if not args.scale > 0:
        raise ValueError("--scale must be positive")
    if not args.input_stale_s > 0:
        raise ValueError("--input-stale-s must be positive")
    if args.max_speed_mps > MAX_SPEED_MPS:
        raise ValueError(
            f"--max-speed-mps above {MAX_SPEED_MPS:g} m/s: the vehicle refuses setpoints that fast"
        )
    fence = args.geofence
    try:
        limits = from_flags(
            Limits,
            args,
            geofence_min_enu_m=(fence[0], fence[1], fence[2]),
            geofence_max_enu_m=(fence[3], fence[4], fence[5]),
        )
    except ValueError as error:
        raise ValueError(f"--max-speed-mps/--max-acceleration-mps2/--geofence: {error}") from None
    return MappingConfig(
        translation_scale=args.scale,
        pilot_heading_rad=math.radians(args.pilot_heading_deg),
        yaw_from_controller=args.controller_yaw,
        stale_after_s=args.input_stale_s,
        frozen_pose_s=MappingConfig().frozen_pose_s if args.input == "webxr" else None,
        limits=limits,
    )


def page_settings(mapping: MappingConfig) -> dict[str, object]:
    """What the headset page needs of the mapping to draw its aids (where forward is, the fence)."""
    limits = mapping.limits
    return {
        "pilot_heading_rad": mapping.pilot_heading_rad,
        "translation_scale": mapping.translation_scale,
        "geofence_min_enu_m": list(limits.geofence_min_enu_m),
        "geofence_max_enu_m": list(limits.geofence_max_enu_m),
    }


def make_source(args: argparse.Namespace, clock: Callable[[], float], mapping: MappingConfig) -> InputSource:
    """The chosen live or replayed source (not connected yet); ValueError names what is missing."""
    if args.input == "replay":
        if args.trace is None:
            raise ValueError("--input replay needs --trace FILE")
        if args.record is not None:
            raise ValueError("--record records a live input, not a replay")
        return ReplaySource(load_trace(args.trace))
    if args.input == "webxr":
        from operator_host.webxr import WebXRSource

        if (args.certificate is None) != (args.private_key is None):
            raise ValueError("--certificate and --private-key go together")
        config = WebConfig(
            args.web_host,
            args.web_port,
            args.https,
            args.certificate,
            args.private_key,
            modules=args.web_modules,
            page_settings=page_settings(mapping),
        )
        return WebXRSource(config, clock)
    if args.input == "gamepad":
        from operator_host.gamepad import GamepadSource

        return GamepadSource(index=args.gamepad_index)
    if args.input == "keyboard":
        from operator_host.keyboard import KeyboardSource

        return KeyboardSource(mapping, 1.0 / args.rate_hz)
    raise ValueError(f"--input {args.input} is not a live source")
