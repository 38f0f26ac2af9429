"""--input webxr against sim-host: the page in real headless Chromium with an emulated Quest (IWER)
flies the vehicle 0.5 m forward; bad WebSocket input is rejected, counted, and streaming goes on."""

from __future__ import annotations

import asyncio
import json
import os
import shutil
import ssl
import subprocess
import time
import urllib.request
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import aiohttp
import numpy as np
import pytest
from conftest import wait_until
from vehicle_watch import VehicleWatch

from deploy.launch import HostProcess, free_tcp_port, loopback_flags, start_host

WEBXR_DIR = Path(__file__).resolve().parent / "webxr"
CHROMIUM = Path(os.environ.get("CHROMIUM", "/usr/bin/chromium"))


@dataclass
class Flight:
    sim: HostProcess
    operator: HostProcess
    watch: VehicleWatch
    url: str


@pytest.fixture(scope="module")
def flight(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Flight]:
    """sim-host and operator-host --input webxr on loopback, and a client watching the vehicle."""
    logs = tmp_path_factory.mktemp("webxr")
    port, web_port = free_tcp_port(), free_tcp_port()
    sim = start_host("sim-host", loopback_flags(port, listen=True), logs)
    operator = start_host(
        "operator-host",
        [*loopback_flags(port, listen=False), "--input", "webxr", "--web-port", str(web_port)],
        logs,
    )
    watch = VehicleWatch(port)
    try:
        assert operator.wait_for_log("WebXR page: open", 30.0), operator.log_text()
        assert wait_until(watch.update, 30.0), sim.log_text()
        yield Flight(sim, operator, watch, f"http://localhost:{web_port}/")
    finally:
        watch.close()
        for host in (operator, sim):
            assert host.stop() == 0, host.log_text()
        assert "Traceback" not in operator.log_text(), operator.log_text()


def _browser_missing() -> str | None:
    if shutil.which("node") is None:
        return "node is not installed (make system-deps installs it as root)"
    if not CHROMIUM.exists():
        return f"{CHROMIUM} is missing (make system-deps installs Debian's chromium as root)"
    if not (WEBXR_DIR / "node_modules" / "iwer" / "build" / "iwer.min.js").exists():
        return "tests/webxr/node_modules is missing: run `make test` (npm ci in tests/webxr)"
    return None


def test_emulated_headset_moving_the_right_controller_half_a_metre_forward_flies_the_vehicle_there(
    flight: Flight,
) -> None:
    missing = _browser_missing()
    if missing:
        pytest.skip(missing)
    driver = subprocess.Popen(
        ["node", str(WEBXR_DIR / "fly_forward.mjs"), flight.url, "0.5"],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=WEBXR_DIR,
    )
    events: dict[str, dict[str, object]] = {}
    try:
        assert driver.stdout is not None
        for line in driver.stdout:
            flight.watch.update()
            event = json.loads(line)
            events[event["event"]] = event
            if event["event"] == "driven":
                break
        assert "arrived" in events, (
            events,
            driver.stderr.read() if driver.stderr else "",
            flight.operator.log_text(),
        )
        # Let the vehicle settle on the setpoint, then compare with where it was at the latch.
        clutched_ns = int(float(str(events["clutched"]["time_ms"])) * 1e6)
        start = flight.watch.position_at(clutched_ns)

        def settled() -> bool:
            flight.watch.update()
            recent = [p for stamp, p in flight.watch.poses if stamp > time.time_ns() - 500_000_000]
            return len(recent) > 10 and float(np.ptp(np.array(recent)[:, 0])) < 0.01

        assert wait_until(settled, 15.0)
        moved = flight.watch.position - start
    finally:
        if driver.stdin is not None:
            driver.stdin.close()
        driver.wait(30)
    assert moved[0] == pytest.approx(0.5, abs=0.05), moved  # forward = east for a pilot facing east
    assert abs(moved[1]) < 0.03 and abs(moved[2]) < 0.05, moved
    assert flight.watch.status is not None and flight.watch.status.offboard
    assert "clutch engaged" in flight.operator.log_text()


async def _send_garbage(url: str) -> dict[str, object]:
    """Press A (arm + take off) with valid frames, then send bad input; return the last status."""
    valid = {
        "type": "controllers",
        "left": None,
        "right": {
            "position_m": [0.0, 1.2, 0.0],
            "orientation_xyzw": [0, 0, 0, 1],
            "trigger": 0.0,
            "grip": 0.0,
            "buttons": [False] * 4 + [True],
            "thumbstick": [0.0, 0.0],
        },
    }
    absurd = [
        {**valid, "right": {**valid["right"], "position_m": [1e9, 0.0, 0.0]}},
        {**valid, "right": {**valid["right"], "trigger": 7.0}},
        {**valid, "right": {**valid["right"], "orientation_xyzw": [0, 0, 0, 3]}},
        {**valid, "right": {**valid["right"], "buttons": ["yes"]}},
        {"type": "controllers", "left": "hand"},
        [1, 2, 3],
    ]
    async with aiohttp.ClientSession() as session, session.ws_connect(url.replace("http", "ws") + "ws") as ws:
        for _ in range(10):
            await ws.send_str(json.dumps(valid))
            await asyncio.sleep(0.03)
        await ws.send_str("{not json")
        await ws.send_str("x" * 20_000)
        await ws.send_bytes(b"\x00\x01")
        for message in absurd:
            await ws.send_str(json.dumps(message))
        for _ in range(2000):  # a flood, far above the 250 messages/s limit
            await ws.send_str(json.dumps(valid))
        status: dict[str, object] = {}
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline:
            received = json.loads((await ws.receive(timeout=5.0)).data)
            if received.get("type") == "status":
                status = received
                if status["input"]["rejected_by_kind"].get("flood", 0) > 0:
                    break
        return status


def test_bad_websocket_input_is_rejected_counted_and_streaming_holds(flight: Flight) -> None:
    status = asyncio.run(_send_garbage(flight.url))
    counts = status["input"]["rejected_by_kind"]
    assert counts["not_json"] >= 1 and counts["too_large"] >= 1 and counts["binary"] >= 1
    assert counts["invalid"] >= 6
    assert counts["flood"] > 1000
    assert flight.operator.process.poll() is None
    assert "rejected WebSocket message" in flight.operator.log_text()

    def streaming_on() -> bool:
        flight.watch.update()
        return flight.watch.status is not None and flight.watch.status.offboard

    assert wait_until(streaming_on, 30.0), flight.operator.log_text()
    assert flight.watch.status is not None
    first_seq = flight.watch.status.last_setpoint_seq
    held = flight.watch.position.copy()

    def streamed_for_two_seconds() -> bool:
        flight.watch.update()
        assert flight.watch.status is not None
        return flight.watch.status.last_setpoint_seq >= first_seq + 50

    assert wait_until(streamed_for_two_seconds, 10.0)  # the input went stale: setpoints still stream
    assert flight.watch.status.failsafe == "none" and flight.watch.status.offboard
    assert np.linalg.norm(flight.watch.position - held) < 0.05  # holding, not moving


def test_https_serves_the_page_with_a_self_signed_certificate_made_once(tmp_path: Path) -> None:
    from operator_host.webxr import WebConfig, WebXRSource

    for attempt in range(2):
        source = WebXRSource(WebConfig(port=0, https=True, tls_directory=tmp_path), clock=time.monotonic)
        source.connect()
        try:
            assert source.url.startswith("https://localhost:")
            context = ssl.create_default_context(cafile=str(tmp_path / "webxr.pem"))
            with urllib.request.urlopen(source.url, context=context, timeout=10) as response:
                assert b"Enter VR" in response.read()
        finally:
            source.close()
        if attempt == 0:
            made = (tmp_path / "webxr.pem").read_bytes()
    assert (tmp_path / "webxr.pem").read_bytes() == made  # reused, not made again
    assert (tmp_path / "webxr-key.pem").stat().st_mode & 0o077 == 0
