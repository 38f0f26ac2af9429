"""The web viewer's own avatar (started by `avatar-host --serve-web`, see avatar_host.web_viewer):
the same scene, streamed only to the `rerun --serve-web` it starts, so a slow viewer holds up this
process alone."""

from __future__ import annotations

import argparse
import logging
from collections.abc import Sequence

from avatar_host.daemon import AvatarConfig, AvatarHost, open_recording
from avatar_host.web_viewer import (
    RERUN_SERVER,
    START_TIMEOUT_S,
    WEB_AVATAR_ROLE,
    Child,
    WebViewerConfig,
    WebViewerError,
    local_address,
    rerun_command,
    sdk_url,
)
from schemas import runtime

log = logging.getLogger("avatar_host")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="avatar-web", description=__doc__)
    parser.add_argument("--port", type=int, required=True, help="the page's port; its data on the next")
    parser.add_argument("--web-host", required=True, help="the address both ports listen on")
    parser.add_argument("--web-memory-limit", required=True, help="the server's history, e.g. 16MiB")
    parser.add_argument("--draw-rate-hz", type=float, required=True, help="draw the newest state this often")
    parser.add_argument("--stale-after-s", type=float, required=True)
    parser.add_argument("--trail-points", type=int, required=True)
    runtime.add_common_arguments(parser, WEB_AVATAR_ROLE)
    return parser


def main(args: argparse.Namespace) -> int:
    options = runtime.host_options(args)
    config = WebViewerConfig(args.port, args.web_host, args.web_memory_limit, args.draw_rate_hz)
    stop = runtime.StopSignal()
    # First, while no other thread runs (it forks). Without its server this avatar has no purpose.
    server = Child(RERUN_SERVER, rerun_command(config), on_exit=stop.set)
    try:
        server.wait_for_ports(local_address(config), (config.port, config.data_port), START_TIMEOUT_S)
        rec = open_recording(None, False, [sdk_url(config)])
        with runtime.open_bus(options, WEB_AVATAR_ROLE) as bus:
            avatar = AvatarConfig(args.stale_after_s, args.trail_points, draw_rate_hz=config.draw_rate_hz)
            AvatarHost(bus, rec, avatar).run(stop)
        rec.disconnect()  # no flush: a frozen viewer would hold it up, and nothing here is kept
    except WebViewerError as error:
        log.error("%s", error)
        return 1
    finally:
        lost = server.process.poll() is not None and not server.stopping
        server.stop()
    return 1 if lost else 0


def cli(argv: Sequence[str] | None = None) -> None:
    runtime.run_host(main, build_parser(), argv)


if __name__ == "__main__":
    cli()
