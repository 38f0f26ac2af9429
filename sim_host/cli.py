"""Simulated aerial manipulator: PyBullet physics, rotor model, SE(3) control, arm, grasping and
failsafe. Subscribes cmd/setpoint, cmd/arm, cmd/mode; publishes vehicle/pose, arm/joints,
vehicle/status, world/objects; answers queries on vehicle/model and world/description."""

from __future__ import annotations

import argparse
import json
import logging
import sys
import time
from collections.abc import Sequence

from schemas import runtime
from schemas.runtime import StartupError
from sim_host.core import CoreConfig
from sim_host.daemon import ROLE, SimConfig, SimHost
from sim_host.mavlink.frames import parse_home
from sim_host.mavlink.link import MavlinkConfig, parse_address
from sim_host.physics import default_urdf
from sim_host.realtime import MAX_PRIORITY
from sim_host.safety import SafetyConfig
from sim_host.scenarios import SCENARIOS
from sim_host.world import WorldError, default_world_path, load_world

log = logging.getLogger("sim_host")


def build_parser() -> argparse.ArgumentParser:
    """The flags; every default is read from SimConfig (and the CoreConfig and SafetyConfig in it)."""
    parser = argparse.ArgumentParser(prog="sim-host", description=__doc__)
    defaults = SimConfig()
    _add_rate_arguments(parser, defaults)
    _add_run_arguments(parser, defaults)
    _add_world_arguments(parser, defaults.core)
    _add_safety_arguments(parser, defaults)
    _add_mavlink_arguments(parser, defaults)
    runtime.add_file_argument(
        parser,
        "--stats-json",
        "on exit, write the run's figures (loop timing, accepted/invalid/refused per command key)",
    )
    runtime.add_common_arguments(parser, ROLE)
    return parser


def _add_rate_arguments(parser: argparse.ArgumentParser, defaults: SimConfig) -> None:
    runtime.add_number_arguments(
        parser,
        ("--physics-rate-hz", defaults.core.physics_rate_hz, "physics and control rate, Hz"),
        ("--state-rate-hz", defaults.state_rate_hz, "vehicle/pose and arm/joints publish rate, Hz"),
        ("--status-rate-hz", defaults.status_rate_hz, "vehicle/status publish rate, Hz"),
        ("--objects-rate-hz", defaults.objects_rate_hz, "world/objects publish rate, Hz"),
    )


def _add_run_arguments(parser: argparse.ArgumentParser, defaults: SimConfig) -> None:
    runtime.add_switch_argument(
        parser,
        "--fast",
        defaults.fast,
        "step as fast as possible instead of in real time (tests, benchmarks)",
    )
    parser.add_argument(
        "--scenario",
        choices=sorted(SCENARIOS),
        default=defaults.scenario,
        help="fly this scripted flight (take off, then hover 10 s / a 1 m step / the pick and place) "
        "instead of taking commands, publishing as usual, and exit when it ends; with --fast, a batch "
        "run (commands sent meanwhile are refused, with the reason)",
    )
    runtime.add_number_arguments(
        parser,
        (
            "--realtime-priority",
            defaults.realtime_priority,
            "run the tick thread under SCHED_FIFO at priority N (1-99; needs root or CAP_SYS_NICE), as an "
            "autopilot runs its control loop: far fewer late ticks on a busy machine. Not with --fast (it "
            "never sleeps, and would hold a core). 0: the normal policy",
            "N",
        ),
    )
    parser.add_argument(
        "--duration",
        type=float,
        default=defaults.duration_s,
        metavar="S",
        help="exit after S simulated seconds (default: run until stopped)",
    )


def _add_world_arguments(parser: argparse.ArgumentParser, core: CoreConfig) -> None:
    parser.add_argument(
        "--start-position",
        type=float,
        nargs=3,
        default=list(core.start_position_enu_m),
        metavar=("X_M", "Y_M", "Z_M"),
        help="initial base position, world ENU, m; it settles onto its legs (default: %(default)s)",
    )
    runtime.add_file_argument(
        parser, "--world", "world file (TOML; default: the shipped pick-and-place yard)"
    )
    runtime.add_file_argument(parser, "--urdf", f"robot model (default: the shipped {core.urdf_path.name})")


def _add_safety_arguments(parser: argparse.ArgumentParser, defaults: SimConfig) -> None:
    safety = defaults.core.safety
    runtime.add_number_arguments(
        parser,
        (
            "--max-command-age-s",
            defaults.max_command_age_s,
            "refuse commands stamped longer ago than this, s",
        ),
        (
            "--command-budget-s",
            defaults.command_budget_s,
            "CPU time a tick that started behind may spend checking setpoints and arm commands: it looks at "
            "the newest it pays for and drops the older ones unread (counted), s",
        ),
        (
            "--setpoint-timeout-s",
            safety.setpoint_timeout_s,
            "no setpoint for this long → hold (PX4 COM_OF_LOSS_T), s",
        ),
        (
            "--hold-before-land-s",
            safety.hold_before_land_s,
            "hold this long before landing (PX4 COM_FAIL_ACT_T), s",
        ),
        (
            "--disarm-after-touchdown-s",
            safety.disarm_after_touchdown_s,
            "disarm this long after touchdown (PX4 COM_DISARM_LAND; touchdown is the land detector's: "
            "not descending, thrust well below hover), s",
        ),
    )
    runtime.add_geofence_argument(
        parser, safety.geofence_min_enu_m, safety.geofence_max_enu_m, "box setpoints must stay in"
    )


def _add_mavlink_arguments(parser: argparse.ArgumentParser, sim: SimConfig) -> None:
    defaults = sim.mavlink or MavlinkConfig()
    home = defaults.home
    group = parser.add_argument_group("MAVLink (QGroundControl, MAVSDK, MAVROS)")
    runtime.add_switch_argument(
        group,
        "--mavlink",
        sim.mavlink is not None,
        "speak MAVLink 2 as PX4 SITL does: telemetry, parameters, commands and offboard setpoints, under the "
        "same safety rules as the Zenoh commands; one commander at a time",
    )
    for flag, default, metavar, what in (
        (
            "--mavlink-api",
            defaults.api_address,
            "HOST:PORT",
            "where the offboard API listens (MAVSDK, MAVROS)",
        ),
        (
            "--mavlink-gcs",
            defaults.gcs_address,
            "HOST:PORT",
            "where the ground station listens (QGroundControl)",
        ),
        (
            "--home",
            f"{home.latitude_deg},{home.longitude_deg},{home.altitude_m}",
            "LAT,LON,ALT",
            "the world origin on the earth: degrees, degrees, metres above sea level (PX4 SITL's)",
        ),
    ):
        off = "; 'off': none" if metavar == "HOST:PORT" else ""
        group.add_argument(flag, default=default, metavar=metavar, help=f"{what}{off} (default: %(default)s)")
    runtime.add_number_arguments(
        group,
        (
            "--commander-silence-s",
            sim.core.safety.commander_silence_s,
            "a commander (the Zenoh operator or a MAVLink client) silent this long loses command to whoever "
            "commands next (PX4 COM_DL_LOSS_T), s",
        ),
    )


def mavlink_config(args: argparse.Namespace) -> MavlinkConfig | None:
    if not args.mavlink:
        return None
    try:
        for flag, text in (("--mavlink-api", args.mavlink_api), ("--mavlink-gcs", args.mavlink_gcs)):
            try:
                parse_address(text)
            except ValueError as error:
                raise StartupError(f"{flag}: {error}") from None
        home = parse_home(args.home)
    except ValueError as error:
        raise StartupError(f"--home: {error}") from None
    return MavlinkConfig(args.mavlink_api, args.mavlink_gcs, home)


def config_from(args: argparse.Namespace) -> SimConfig:
    rates = ("physics_rate_hz", "state_rate_hz", "status_rate_hz", "objects_rate_hz")
    runtime.require_positive(args, *rates, "max_command_age_s", "command_budget_s", "setpoint_timeout_s")
    runtime.require_positive(args, "commander_silence_s")
    if not 0 <= args.realtime_priority <= MAX_PRIORITY:
        raise StartupError(f"--realtime-priority must be 0 (off) to {MAX_PRIORITY}")
    if args.realtime_priority and args.fast:
        raise StartupError("--realtime-priority with --fast: a loop that never sleeps would hold a core")
    low, high = args.geofence[:3], args.geofence[3:]
    if any(lo >= hi for lo, hi in zip(low, high, strict=True)):
        raise StartupError("--geofence: each minimum must be below its maximum")
    world_path = args.world or default_world_path()
    try:
        load_world(world_path)
    except WorldError as error:
        raise StartupError(str(error)) from None
    urdf_path = args.urdf or default_urdf()
    if not urdf_path.is_file():
        raise StartupError(f"--urdf: {urdf_path} does not exist")
    safety = runtime.from_flags(
        SafetyConfig, args, geofence_min_enu_m=tuple(low), geofence_max_enu_m=tuple(high)
    )
    core = runtime.from_flags(
        CoreConfig,
        args,
        start_position_enu_m=tuple(args.start_position),
        urdf_path=urdf_path,
        world_path=world_path,
        safety=safety,
    )
    mavlink = mavlink_config(args)
    return runtime.from_flags(SimConfig, args, core=core, duration_s=args.duration, mavlink=mavlink)


def main(args: argparse.Namespace) -> int:
    options = runtime.host_options(args)
    sys.setswitchinterval(0.0005)  # Zenoh callbacks wait less behind the physics thread
    config = config_from(args)
    stop = runtime.StopSignal()
    with runtime.open_bus(options, ROLE) as bus:
        host = SimHost(bus, config)
        started_s = time.monotonic()
        try:
            host.run(stop)
        finally:
            bus.close()  # off the network before the teardown (open_bus closing it again is a no-op)
            host.close()
            if args.stats_json is not None:
                summary = host.summary(time.monotonic() - started_s)
                args.stats_json.write_text(json.dumps(summary, indent=2))
    log.info("stopped after %.1f s simulated, %d overruns", host.core.sim_time_s, host.loop_overruns)
    return 1 if host.scenario_failure else 0


def cli(argv: Sequence[str] | None = None) -> None:
    runtime.run_host(main, build_parser(), argv)


if __name__ == "__main__":
    cli()
