"""The robot's avatar: asks the sim for its model and world, subscribes to the state and command
streams and logs the live scene, plots and per-key delays to Rerun. Give at least one of --save,
--spawn, --serve-web, or --connect with a viewer URL."""

from __future__ import annotations

import argparse
import ipaddress
import logging
import sys
from collections.abc import Sequence

import rerun as rr

from avatar_host.daemon import ROLE, AvatarConfig, AvatarHost, open_recording
from avatar_host.web_viewer import (
    START_TIMEOUT_S,
    WEB_AVATAR,
    Child,
    WebViewerConfig,
    WebViewerError,
    local_address,
    page_url,
    web_avatar_command,
)
from schemas import runtime
from schemas.runtime import StopSignal, ZenohOptions

log = logging.getLogger("avatar_host")
WATCH_PERIOD_S = 0.2


def build_parser() -> argparse.ArgumentParser:
    """The flags; every default is read from AvatarConfig and WebViewerConfig."""
    parser = argparse.ArgumentParser(prog="avatar-host", description=__doc__)
    runtime.add_file_argument(
        parser, "--save", "write the recording to this file (every state message is kept)", "FILE.rrd"
    )
    parser.add_argument(
        "--spawn", action="store_true", help="start the native Rerun viewer here and stream to it"
    )
    web = parser.add_argument_group(
        "web viewer", "no authentication: whoever reaches its two ports sees the flight"
    )
    _add_web_arguments(web, WebViewerConfig())
    _add_scene_arguments(parser, AvatarConfig())
    runtime.add_file_argument(
        parser, "--stats-json", "on exit, write delay, processing and CPU figures to this JSON file"
    )
    runtime.add_common_arguments(
        parser,
        ROLE,
        connect_help="a Zenoh endpoint (tcp/192.168.1.10:7447) to connect to, or a Rerun viewer URL "
        "(rerun+http://127.0.0.1:9876/proxy) to stream to; tell them apart by '://' (repeatable)",
    )
    return parser


def _add_web_arguments(web: argparse._ArgumentGroup, defaults: WebViewerConfig) -> None:
    web.add_argument(
        "--serve-web",
        type=int,
        nargs="?",
        const=defaults.port,
        default=None,
        metavar="PORT",
        help=f"serve Rerun's web viewer on PORT (default {defaults.port}) and its data over gRPC on "
        "PORT+1, fed by a second avatar in a child process, so a slow or frozen browser cannot hold up "
        "this one or its --save; the URL to open is logged",
    )
    web.add_argument(
        "--web-host",
        type=ip_address_text,
        default=defaults.host,
        metavar="ADDRESS",
        help="address both ports listen on; 0.0.0.0 opens them to the LAN, and the logged URL then "
        "holds this machine's address (default: %(default)s, this machine only)",
    )
    web.add_argument(
        "--web-memory-limit",
        default=defaults.memory_limit,
        metavar="SIZE",
        help="history the server keeps for viewers that connect later, e.g. 64MiB or 1GiB; past it the "
        "oldest flight data is dropped, so a late viewer gets the robot, the world, the layout and only "
        "the newest part of the flight (default: %(default)s, about 6 min)",
    )
    runtime.add_number_arguments(
        web,
        (
            "--web-draw-rate-hz",
            defaults.draw_rate_hz,
            "the web viewer shows the newest state this often rather than every message (all are "
            "still received and counted; --save keeps every one)",
            "HZ",
        ),
    )


def _add_scene_arguments(parser: argparse.ArgumentParser, defaults: AvatarConfig) -> None:
    runtime.add_number_arguments(
        parser,
        (
            "--stale-after-s",
            defaults.stale_after_s,
            "mark the avatar stale when no state arrives for this long, s",
        ),
        ("--trail-points", defaults.trail_points, "points in the fading trail of the vehicle's path"),
        (
            "--log-window-ms",
            defaults.log_window_s * 1e3,
            "send the 3-D scene's transforms to Rerun once a sim tick's state is in (its arm/joints), or "
            "once their oldest row has waited this long, ms; 0: at the end of the pass that took it in",
        ),
        (
            "--plot-window-ms",
            defaults.plot_window_s * 1e3,
            "send the plots and delay series to Rerun once their oldest row has waited this long, ms: "
            "how late the time series may reach the viewer",
        ),
    )


def ip_address_text(text: str) -> str:
    """An IPv4 or IPv6 address, as given (the server binds to an address, not a name)."""
    try:
        return str(ipaddress.ip_address(text))
    except ValueError as error:
        raise argparse.ArgumentTypeError(f"not an IP address: {text!r}") from error


def split_connect(targets: Sequence[str]) -> tuple[list[str], list[str]]:
    """Zenoh endpoints look like proto/address; Rerun viewer URLs have a scheme (rerun+http://)."""
    viewers = [target for target in targets if "://" in target]
    return [target for target in targets if "://" not in target], viewers


def avatar_config(args: argparse.Namespace) -> AvatarConfig:
    return runtime.from_flags(
        AvatarConfig, args, log_window_s=args.log_window_ms * 1e-3, plot_window_s=args.plot_window_ms * 1e-3
    )


def main(args: argparse.Namespace) -> int:
    args.connect, viewer_urls = split_connect(args.connect)
    options = runtime.host_options(args)
    sys.setswitchinterval(0.0005)  # the arrival callbacks wait less for the GIL behind Rerun logging
    if args.save is None and not args.spawn and not viewer_urls and args.serve_web is None:
        log.error(
            "no Rerun sink: give --save FILE.rrd, --spawn, --serve-web or --connect rerun+http://HOST:PORT/proxy"
        )
        return 2
    config = avatar_config(args)
    stop = StopSignal()
    web = None
    if args.serve_web is not None:
        try:  # first, while this process has no other threads (it forks)
            viewer = WebViewerConfig(
                args.serve_web, args.web_host, args.web_memory_limit, args.web_draw_rate_hz
            )
            web = serve_web(viewer, options, config)
        except WebViewerError as error:
            log.error("%s", error)
            return 1
    try:
        if args.save is None and not args.spawn and not viewer_urls:
            assert web is not None
            code = watch_web(web, stop)  # the web avatar is the only one needed
        else:
            run_avatar(options, open_recording(args.save, args.spawn, viewer_urls), config, stop)
            code = 0
    finally:
        if web is not None:
            web.stop()
    log.info("stopped")
    return code


def serve_web(web: WebViewerConfig, options: ZenohOptions, config: AvatarConfig) -> Child:
    """Start the web viewer's avatar (which starts the server) and log the URL to open."""
    child = Child(WEB_AVATAR, web_avatar_command(web, options, config))
    child.wait_for_ports(local_address(web), (web.port, web.data_port), START_TIMEOUT_S)
    log.info(
        "web viewer: open %s (data on gRPC port %d; listening on %s, no authentication)",
        page_url(web),
        web.data_port,
        web.host,
    )
    return child


def watch_web(web: Child, stop: StopSignal) -> int:
    """Until stopped (0), or until the web viewer's avatar exits on its own (1: it logged why)."""
    while not stop.wait(WATCH_PERIOD_S):
        if web.process.poll() is not None:
            return 1
    return 0


def run_avatar(
    options: ZenohOptions, rec: rr.RecordingStream, config: AvatarConfig, stop: StopSignal
) -> None:
    try:
        with runtime.open_bus(options, ROLE) as bus:
            AvatarHost(bus, rec, config).run(stop)
    finally:
        rec.flush(timeout_sec=5.0)
        rec.disconnect()


def cli(argv: Sequence[str] | None = None) -> None:
    runtime.run_host(main, build_parser(), argv)


if __name__ == "__main__":
    cli()
