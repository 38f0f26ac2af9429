"""sim-host's command line: flags, their checks, and the daemon's entry point."""

from __future__ import annotations

import argparse
import json
import logging
import sys
import time
from collections.abc import Sequence
from pathlib import Path

from schemas.bus import Bus
from schemas.cli import (
    StartupError,
    StopSignal,
    add_common_arguments,
    keyspace,
    open_session,
    options_from,
    run_host,
    setup_logging,
)
from sim_host.core import CoreConfig
from sim_host.daemon import ROLE, SimConfig, SimHost
from sim_host.physics import default_urdf
from sim_host.realtime import MAX_PRIORITY
from sim_host.safety import SafetyConfig
from sim_host.scenarios import SCENARIOS
from sim_host.world import WorldError, default_world_path, load_world

log = logging.getLogger("sim_host")


def build_parser() -> argparse.ArgumentParser:
    core, safety = CoreConfig(), SafetyConfig()
    parser = argparse.ArgumentParser(
        prog="sim-host",
        description="Simulated aerial manipulator: PyBullet physics, rotor model, SE(3) control, arm, "
        "grasping and failsafe. Subscribes cmd/setpoint, cmd/arm, cmd/mode; publishes vehicle/pose, "
        "arm/joints, vehicle/status, world/objects; answers queries on vehicle/model and world/description.",
    )
    parser.add_argument(
        "--physics-rate-hz",
        type=float,
        default=1000.0,
        help="physics and control rate, Hz (default: %(default)s)",
    )
    parser.add_argument(
        "--state-rate-hz",
        type=float,
        default=200.0,
        help="vehicle/pose and arm/joints publish rate, Hz (default: %(default)s)",
    )
    parser.add_argument(
        "--status-rate-hz",
        type=float,
        default=10.0,
        help="vehicle/status publish rate, Hz (default: %(default)s)",
    )
    parser.add_argument(
        "--objects-rate-hz",
        type=float,
        default=50.0,
        help="world/objects publish rate, Hz (default: %(default)s)",
    )
    parser.add_argument(
        "--fast",
        action="store_true",
        help="step as fast as possible instead of in real time (tests, benchmarks)",
    )
    parser.add_argument(
        "--scenario",
        choices=sorted(SCENARIOS),
        default=None,
        help="fly this scripted flight (take off, then hover 10 s / a 1 m step / the pick and place) "
        "instead of taking commands, publishing as usual, and exit when it ends; with --fast, a batch "
        "run (commands sent meanwhile are refused, with the reason)",
    )
    parser.add_argument(
        "--realtime-priority",
        type=int,
        default=0,
        metavar="N",
        help="run the tick thread under SCHED_FIFO at priority N (1-99; needs root or CAP_SYS_NICE), as "
        "an autopilot runs its control loop: far fewer late ticks on a busy machine. Not with --fast (it "
        "never sleeps, and would hold a core). Default: %(default)s, the normal policy",
    )
    parser.add_argument(
        "--duration",
        type=float,
        default=None,
        metavar="S",
        help="exit after S simulated seconds (default: run until stopped)",
    )
    parser.add_argument(
        "--start-position",
        type=float,
        nargs=3,
        default=list(core.start_position_enu_m),
        metavar=("X_M", "Y_M", "Z_M"),
        help="initial base position, world ENU, m; it settles onto its legs (default: %(default)s)",
    )
    parser.add_argument(
        "--world",
        type=Path,
        default=None,
        metavar="FILE",
        help="world file (TOML; default: the shipped pick-and-place yard)",
    )
    parser.add_argument(
        "--urdf",
        type=Path,
        default=None,
        metavar="FILE",
        help="robot model (default: the shipped aerial_manipulator.urdf)",
    )
    parser.add_argument(
        "--max-command-age-s",
        type=float,
        default=0.5,
        help="refuse commands stamped longer ago than this, s (default: %(default)s)",
    )
    parser.add_argument(
        "--setpoint-timeout-s",
        type=float,
        default=safety.setpoint_timeout_s,
        help="no setpoint for this long → hold (PX4 COM_OF_LOSS_T), s (default: %(default)s)",
    )
    parser.add_argument(
        "--hold-before-land-s",
        type=float,
        default=safety.hold_before_land_s,
        help="hold this long before landing (PX4 COM_FAIL_ACT_T), s (default: %(default)s)",
    )
    parser.add_argument(
        "--disarm-after-touchdown-s",
        type=float,
        default=safety.disarm_after_touchdown_s,
        help="disarm this long after touchdown (PX4 COM_DISARM_LAND; touchdown is the land detector's: "
        "not descending, thrust well below hover), s (default: %(default)s)",
    )
    parser.add_argument(
        "--geofence",
        type=float,
        nargs=6,
        default=[-50.0, -50.0, 0.0, 50.0, 50.0, 30.0],
        metavar=("X0", "Y0", "Z0", "X1", "Y1", "Z1"),
        help="box setpoints must stay in, world ENU, m (default: -50 -50 0 50 50 30)",
    )
    parser.add_argument(
        "--stats-json",
        type=Path,
        default=None,
        metavar="FILE",
        help="on exit, write the run's figures (loop timing, accepted/invalid/refused per command key)",
    )
    add_common_arguments(parser, ROLE)
    return parser


def config_from(args: argparse.Namespace) -> SimConfig:
    for name in (
        "physics_rate_hz",
        "state_rate_hz",
        "status_rate_hz",
        "objects_rate_hz",
        "max_command_age_s",
        "setpoint_timeout_s",
    ):
        if getattr(args, name) <= 0:
            raise StartupError(f"--{name.replace('_', '-')} must be positive")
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
    safety = SafetyConfig(
        setpoint_timeout_s=args.setpoint_timeout_s,
        hold_before_land_s=args.hold_before_land_s,
        disarm_after_touchdown_s=args.disarm_after_touchdown_s,
        geofence_min_enu_m=tuple(low),
        geofence_max_enu_m=tuple(high),
    )
    core = CoreConfig(
        physics_rate_hz=args.physics_rate_hz,
        start_position_enu_m=tuple(args.start_position),
        urdf_path=urdf_path,
        world_path=world_path,
        safety=safety,
    )
    return SimConfig(
        core,
        args.state_rate_hz,
        args.status_rate_hz,
        args.objects_rate_hz,
        args.fast,
        args.duration,
        args.max_command_age_s,
        args.realtime_priority,
        args.scenario,
    )


def main(args: argparse.Namespace) -> int:
    options = options_from(args)
    setup_logging(options.log_level)
    sys.setswitchinterval(0.0005)  # Zenoh callbacks wait less behind the physics thread
    config = config_from(args)
    stop = StopSignal()
    with open_session(options) as session:
        bus = Bus(session, keyspace(options), ROLE, options.host_id)
        host = SimHost(bus, config)
        started_s = time.monotonic()
        try:
            host.run(stop)
        finally:
            bus.close()
            host.core.close()
            if args.stats_json is not None:
                summary = host.summary(time.monotonic() - started_s)
                args.stats_json.write_text(json.dumps(summary, indent=2))
    log.info("stopped after %.1f s simulated, %d overruns", host.core.sim_time_s, host.loop_overruns)
    return 1 if host.scenario_failure else 0


def cli(argv: Sequence[str] | None = None) -> None:
    run_host(main, build_parser(), argv)


if __name__ == "__main__":
    cli()
