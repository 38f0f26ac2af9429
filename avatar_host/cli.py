"""avatar-host's command line: flags, sinks, and the daemon's entry point."""

from __future__ import annotations

import argparse
import logging
import sys
from collections.abc import Sequence
from pathlib import Path

from avatar_host.daemon import ROLE, AvatarConfig, AvatarHost, open_recording
from schemas.bus import Bus
from schemas.cli import (
    StopSignal,
    add_common_arguments,
    keyspace,
    open_session,
    options_from,
    run_host,
    setup_logging,
)

log = logging.getLogger("avatar_host")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="avatar-host",
        description="The robot's avatar: asks the sim for its model and world, subscribes to the state "
        "and command streams and logs the live scene, plots and per-key delays to Rerun. Give at least "
        "one of --save, --spawn, --serve-web, or --connect with a viewer URL.",
    )
    parser.add_argument(
        "--save",
        type=Path,
        default=None,
        metavar="FILE.rrd",
        help="write the recording to this file (every state message is kept)",
    )
    parser.add_argument(
        "--spawn", action="store_true", help="start the native Rerun viewer here and stream to it"
    )
    parser.add_argument(
        "--serve-web",
        type=int,
        nargs="?",
        const=9090,
        default=None,
        metavar="PORT",
        help="serve the web viewer on PORT (default 9090) and its data on PORT+1",
    )
    parser.add_argument(
        "--stale-after-s",
        type=float,
        default=0.5,
        help="mark the avatar stale when no state arrives for this long, s (default: %(default)s)",
    )
    parser.add_argument(
        "--trail-points",
        type=int,
        default=300,
        help="points in the fading trail of the vehicle's path (default: %(default)s)",
    )
    parser.add_argument(
        "--stats-json",
        type=Path,
        default=None,
        metavar="FILE",
        help="on exit, write delay, processing and CPU figures to this JSON file",
    )
    add_common_arguments(
        parser,
        ROLE,
        connect_help="a Zenoh endpoint (tcp/192.168.1.10:7447) to connect to, or a Rerun viewer URL "
        "(rerun+http://127.0.0.1:9876/proxy) to stream to; tell them apart by '://' (repeatable)",
    )
    return parser


def split_connect(targets: Sequence[str]) -> tuple[list[str], list[str]]:
    """Zenoh endpoints look like proto/address; Rerun viewer URLs have a scheme (rerun+http://)."""
    viewers = [target for target in targets if "://" in target]
    return [target for target in targets if "://" not in target], viewers


def main(args: argparse.Namespace) -> int:
    args.connect, viewer_urls = split_connect(args.connect)
    options = options_from(args)
    setup_logging(options.log_level)
    sys.setswitchinterval(0.0005)  # the arrival callbacks wait less for the GIL behind Rerun logging
    if args.save is None and not args.spawn and not viewer_urls and args.serve_web is None:
        log.error(
            "no Rerun sink: give --save FILE.rrd, --spawn, --serve-web or --connect rerun+http://HOST:PORT/proxy"
        )
        return 2
    config = AvatarConfig(args.stale_after_s, args.trail_points, stats_json=args.stats_json)
    stop = StopSignal()
    rec = open_recording(args.save, args.spawn, viewer_urls, args.serve_web)
    try:
        with open_session(options) as session:
            bus = Bus(session, keyspace(options), ROLE, options.host_id)
            AvatarHost(bus, rec, config).run(stop)
            bus.close()
    finally:
        rec.flush(timeout_sec=5.0)
        rec.disconnect()
    log.info("stopped")
    return 0


def cli(argv: Sequence[str] | None = None) -> None:
    run_host(main, build_parser(), argv)


if __name__ == "__main__":
    cli()
