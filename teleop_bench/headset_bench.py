"""`teleop-bench headset`: how old the state is when the pilot's page draws it, and the page's frame
time, in headless Chromium with an emulated Quest 3 (IWER) and in a flat tab.

It starts sim-host and operator-host --input webxr on loopback, opens the page, takes off with the
emulated controller's A button, and (with --circle) flies the vehicle on a circle with the clutch
while it measures. Per frame the page records *state age at draw*: the drawn vehicle/pose's
publish stamp → the frame (the page's clock, set against operator-host's by the minimum of
arrival - send over the last 256 frames), and the frame time; per pose, its age on arrival.
A bare WebSocket client (no browser) takes the same frames first, as the control: what operator-host
and the link add. Headless Chromium renders with SwiftShader (software) on the CPUs the sim uses,
so frame times here say little about a headset's GPU, and a frame that takes long also delays the
messages the page's main thread takes in.
"""

from __future__ import annotations

import argparse
import asyncio
import base64
import json
import math
import tempfile
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import aiohttp
import msgpack

from harness.hosts import loopback_flags, start_host
from schemas.ports import free_tcp_port
from schemas.runtime import add_number_arguments
from teleop_bench.headset import Headset, missing_browser_parts
from teleop_bench.stats import delay_stats

PAGE_SIZE = (480, 270)  # small, no antialiasing, 1/4 of the headset's pixels: SwiftShader
XR_QUERY = "?xr-scale=0.25&antialias=0"  # renders in software here, by the pixel
FLAT_QUERY = "?antialias=0"
SCREENSHOT_SIZE = (1280, 720)
FRAME_GOAL_MS = 1000.0 / 90.0 + 5.0  # one 90 Hz frame + 5 ms
CIRCLE_RADIUS_M = 0.2
CIRCLE_PERIOD_S = 8.0


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_number_arguments(parser, ("--duration", 10.0, "measure S seconds", "S"))
    parser.add_argument(
        "--view",
        choices=("xr", "flat", "both"),
        default="both",
        help="the emulated headset, a flat tab, or one after the other (default: %(default)s)",
    )
    parser.add_argument(
        "--circle",
        action="store_true",
        help="fly a 0.2 m circle with the clutch while measuring (else hover)",
    )
    parser.add_argument("--json", type=Path, metavar="FILE", help="write the figures as JSON")
    parser.add_argument(
        "--screenshots",
        type=Path,
        metavar="DIR",
        help="also save, full size, a headset frame of each viewpoint and the flat view as PNGs in DIR",
    )


@contextmanager
def _hosts(logs: Path) -> Iterator[str]:
    port, web_port = free_tcp_port(), free_tcp_port()
    sim = start_host("sim-host", loopback_flags(port, listen=True), logs)
    flags = [*loopback_flags(port, listen=False), "--input", "webxr", "--web-port", str(web_port)]
    operator = start_host("operator-host", flags, logs)
    try:
        if not operator.wait_for_log("WebXR page: open", 30.0):
            raise RuntimeError(f"operator-host did not serve the page:\n{operator.log_text()[-2000:]}")
        yield f"http://localhost:{web_port}/"
    finally:
        operator.stop()
        sim.stop()


def _fly(headset: Headset, circle: bool) -> None:
    """Take off with A; with `circle`, hold the clutch (the circle's moves come from _circle_step)."""
    headset.eval("__device.controllers.right.position.set(0.2, 1.2, -0.3)")
    headset.wait("page.status && page.status.vehicle_online && __avatar.robot", 60.0)
    headset.eval("__device.controllers.right.updateButtonValue('a-button', 1)")
    headset.wait("['takeoff', 'flying'].includes(page.status.mode)", 60.0)
    headset.eval("__device.controllers.right.updateButtonValue('a-button', 0)")
    headset.wait("page.status.streaming && page.status.mode === 'flying'", 60.0)
    if circle:
        headset.eval("__device.controllers.right.updateButtonValue('squeeze', 1)")
        headset.wait("page.status.clutched")


def _measure(headset: Headset, duration_s: float, circle: bool, xr: bool) -> dict[str, Any]:
    headset.eval("__avatar.stats.agesMs = []; __avatar.stats.frameMs = []; __avatar.stats.arrivalMs = []")
    start = time.monotonic()
    while (elapsed := time.monotonic() - start) < duration_s:
        if circle and xr:  # the hand on a circle in the horizontal plane, from the latch point
            angle = 2 * math.pi * elapsed / CIRCLE_PERIOD_S
            x = 0.2 + CIRCLE_RADIUS_M * (math.cos(angle) - 1.0)
            z = -0.3 + CIRCLE_RADIUS_M * math.sin(angle)
            headset.eval(f"__device.controllers.right.position.set({x}, 1.2, {z})")
        time.sleep(0.02)
    stats: dict[str, list[float]] = headset.eval(
        "({ ages: __avatar.stats.agesMs, frames: __avatar.stats.frameMs, "
        "arrivals: __avatar.stats.arrivalMs })"
    )
    return {
        "published_to_page_ms": delay_stats(stats["arrivals"]),
        "published_to_drawn_ms": delay_stats(stats["ages"]),
        "frame_ms": delay_stats(stats["frames"]),
    }


def _save_png(data_url: str, path: Path) -> None:
    path.write_bytes(base64.b64decode(data_url.split(",", 1)[1]))


def _save_screenshots(headset: Headset, xr: bool, folder: Path) -> list[Path]:
    """A headset frame of each viewpoint (left eye), or the flat view; returns the files."""
    folder.mkdir(parents=True, exist_ok=True)
    if not xr:
        return [headset.screenshot(folder / "flat-view.png")]
    saved = []
    for _ in range(3):  # chase, miniature, onboard, and back to chase
        view = headset.eval("__avatar.view")
        drawn = headset.eval("__avatar.stats.drawn")
        headset.wait(f"__avatar.stats.drawn > {drawn + 2}")  # the view settled: panels drawn
        capture = headset.eval("__avatar.captureXR([0, 0, 0]).then((c) => c.png)")
        _save_png(capture, folder / f"headset-{view}.png")
        saved.append(folder / f"headset-{view}.png")
        headset.eval("__avatar.nextView()")
    return saved


async def _socket_ages(url: str, duration_s: float) -> list[float]:
    """The control: a bare WebSocket client taking the page's frames (no browser), acknowledging
    every 20 ms as the page does; the age of each vehicle/pose it receives, ms."""
    ages: list[float] = []
    received = 0
    end = time.monotonic() + duration_s
    acked_at = 0.0
    async with aiohttp.ClientSession() as session, session.ws_connect(url.replace("http", "ws") + "ws") as ws:
        while (now := time.monotonic()) < end:
            if now - acked_at >= 0.02:
                await ws.send_str(json.dumps({"type": "ack", "received": received}))
                acked_at = now
            try:
                message = await ws.receive(timeout=0.02)
            except TimeoutError:
                continue
            if message.type != aiohttp.WSMsgType.BINARY:
                break
            received += 1
            pose = msgpack.unpackb(message.data)["frames"].get("vehicle/pose")
            if pose is not None:
                ages.append((time.time_ns() - pose["header"]["stamp_ns"]) / 1e6)
    return ages


def _run_socket(url: str, duration_s: float) -> dict[str, Any]:
    return {"published_to_socket_ms": delay_stats(asyncio.run(_socket_ages(url, duration_s)))}


def _run_view(url: str, view: str, args: argparse.Namespace) -> dict[str, Any]:
    xr = view == "xr"
    full = args.screenshots is not None
    query = "" if full else XR_QUERY if xr else FLAT_QUERY
    with Headset(url + query, xr=xr, size=SCREENSHOT_SIZE if full else PAGE_SIZE) as headset:
        if xr:
            headset.enter_vr()
            _fly(headset, args.circle)
        else:
            headset.wait("window.__avatar && __avatar.robot && __avatar.drawnWith", 60.0)
        figures = _measure(headset, args.duration, args.circle, xr)
        if full:
            for path in _save_screenshots(headset, xr, args.screenshots):
                print(f"saved {path}")
        return figures


def _print(view: str, figures: dict[str, Any]) -> None:
    size = f", {PAGE_SIZE[0]}x{PAGE_SIZE[1]}"
    titles = {"xr": f"emulated Quest 3 (IWER){size}", "flat": f"flat tab{size}"}
    title = titles.get(view, "bare WebSocket client")
    print(f"\n{title}:")
    print(f"  {'':28} {'p50 ms':>8} {'p90 ms':>8} {'p99 ms':>8} {'max ms':>8} {'count':>7}")
    names = {
        "published_to_socket_ms": "vehicle/pose published→client",
        "published_to_page_ms": "vehicle/pose published→page",
        "published_to_drawn_ms": "state published→drawn",
        "frame_ms": "frame time",
    }
    for key, name in names.items():
        if key not in figures:
            continue
        s = figures[key]
        columns = " ".join(f"{s[column]:8.2f}" for column in ("p50_ms", "p90_ms", "p99_ms", "max_ms"))
        print(f"  {name:28} {columns} {s['count']:7d}")
    if "published_to_drawn_ms" not in figures:
        return
    p99 = figures["published_to_drawn_ms"]["p99_ms"]
    verdict = "met" if p99 <= FRAME_GOAL_MS else "not met"
    print(f"  goal: published→drawn p99 ≤ {FRAME_GOAL_MS:.1f} ms (one 90 Hz frame + 5 ms): {verdict}")


def main(args: argparse.Namespace) -> int:
    missing = missing_browser_parts()
    if missing:
        print(f"teleop-bench headset: {missing}")
        return 2
    views = ("socket", "xr", "flat") if args.view == "both" else ("socket", args.view)
    results: dict[str, Any] = {"page_size": list(PAGE_SIZE), "circle": args.circle, "views": {}}
    with tempfile.TemporaryDirectory(prefix="headset-bench-") as logs, _hosts(Path(logs)) as url:
        for view in views:
            figures = _run_socket(url, args.duration) if view == "socket" else _run_view(url, view, args)
            results["views"][view] = figures
            _print(view, figures)
    if args.json is not None:
        args.json.write_text(json.dumps(results, indent=2), encoding="utf-8")
    return 0
