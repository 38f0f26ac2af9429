"""`zenoh-router`: a Zenoh router from a config file (a Python session in router mode is a real router).

Used by the routed and secure layouts (deploy/zenoh/router*.json5), so no separate zenohd binary
is needed. Runs until SIGINT or SIGTERM.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
from collections.abc import Sequence

import zenoh

from schemas.runtime import (
    StartupError,
    StopSignal,
    ZenohOptions,
    add_file_argument,
    open_session,
    setup_logging,
    zenoh_config,
)

log = logging.getLogger("zenoh-router")

READY_MESSAGE = "zenoh router running"


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="zenoh-router", description=__doc__)
    add_file_argument(
        parser,
        "--zenoh-config",
        "Zenoh JSON5 config file, e.g. deploy/zenoh/router-secure.json5 (default: listen on TCP 7447)",
    )
    parser.add_argument(
        "--listen",
        action="append",
        default=[],
        metavar="ENDPOINT",
        help="endpoint to listen on, replacing the file's, e.g. tls/0.0.0.0:7447 (repeatable)",
    )
    parser.add_argument(
        "--connect",
        action="append",
        default=[],
        metavar="ENDPOINT",
        help="another router to connect to (repeatable)",
    )
    parser.add_argument(
        "--log-level",
        default="INFO",
        choices=("DEBUG", "INFO", "WARNING", "ERROR"),
        help="log verbosity (default: %(default)s)",
    )
    return parser


def options(args: argparse.Namespace) -> ZenohOptions:
    listen = tuple(args.listen) or (() if args.zenoh_config else ("tcp/0.0.0.0:7447",))
    return ZenohOptions(
        mode="router",
        connect=tuple(args.connect),
        listen=listen,
        config_file=args.zenoh_config,
        # Without a file: scouting off. With one: the file decides.
        multicast_scouting=args.zenoh_config is not None,
        namespace="",
        host_id="zenoh-router",
        log_level=args.log_level,
    )


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    setup_logging(args.log_level)
    # Zenoh's own warnings (refused TLS handshakes, for example) go to stderr too.
    zenoh.init_log_from_env_or("warn")
    stop = StopSignal()
    router_options = options(args)
    try:
        listen = json.loads(zenoh_config(router_options).get_json("listen/endpoints"))
        session = open_session(router_options)
    except (StartupError, OSError, zenoh.ZError) as error:
        log.error("%s", error)
        return 2
    try:
        log.info("%s: id %s, listening on %s", READY_MESSAGE, session.info.zid(), listen)
        while not stop.wait(1.0):
            pass
    finally:
        session.close()
    log.info("stopped")
    return 0


def cli() -> None:
    sys.exit(main())


if __name__ == "__main__":
    cli()
