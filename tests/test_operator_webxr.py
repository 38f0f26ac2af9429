"""--input webxr against sim-host: the page in real headless Chromium with an emulated Quest (IWER)
flies the vehicle 0.5 m forward; bad WebSocket input is rejected, counted, and streaming goes on; a
page that falls behind gets the newest state only; without its libraries the page shows its status."""

from __future__ import annotations

import asyncio
import json
import ssl
import time
import urllib.request
from collections.abc import Iterator
from pathlib import Path

import aiohttp
import msgpack
import numpy as np
import pytest
from conftest import wait_until
from pilot_page import PAGE_SIZE, Flight, flight, open_headset, press, skip_without_browser, take_off

from operator_host.webxr import IN_FLIGHT_S
from teleop_bench.headset import Headset

FLOOD_REJECTED = 1000  # of the 2000 flooding messages, at least this many are rejected as a flood


@pytest.fixture(scope="module")
def live(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Flight]:
    with flight(tmp_path_factory.mktemp("webxr")) as running:
        yield running


def test_emulated_headset_moving_the_right_controller_half_a_metre_forward_flies_the_vehicle_there(
    live: Flight,
) -> None:
    skip_without_browser()
    with open_headset(live.url) as headset:
        take_off(headset)
        press(headset, "right", "squeeze", True)
        headset.wait("page.status.clutched")
        clutched = headset.eval("page.status")
        clutched_ns = time.time_ns()
        steps = 25  # forward is -z in WebXR; move like a hand does, over about a second
        for _ in range(steps):
            headset.eval(f"__device.controllers.right.position.z -= {0.5 / steps}")
            time.sleep(0.04)
        x0 = clutched["position_enu_m"][0]
        arrived = f"Math.abs(page.status.position_enu_m[0] - {x0 + 0.5}) < 0.05"
        headset.wait(f"page.status.position_enu_m && {arrived}", 60.0)
        start = live.watch.position_at(clutched_ns) if live.watch.update() else None
        assert start is not None

        def settled() -> bool:
            recent = live.watch.positions_since(time.time_ns() - 500_000_000)
            return len(recent) > 10 and float(np.ptp(np.array(recent)[:, 0])) < 0.01

        assert wait_until(settled, 15.0)
        moved = live.watch.position - start
        press(headset, "right", "squeeze", False)
    assert moved[0] == pytest.approx(0.5, abs=0.05), moved  # forward = east for a pilot facing east
    assert abs(moved[1]) < 0.03 and abs(moved[2]) < 0.05, moved
    assert live.watch.status is not None and live.watch.status.offboard
    assert "clutch engaged" in live.operator.log_text()
    # The emulated headset draws far faster than a real one; the page still keeps under the flood limit.
    assert "rejected WebSocket message" not in live.operator.log_text()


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
        {"type": "ack", "received": -5},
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
        for _ in range(2000):  # a flood, far above the 250 messages/s limit: most are rejected
            await ws.send_str(json.dumps(valid))
        status: dict[str, object] = {}
        deadline = time.monotonic() + 10.0
        received = 0
        while time.monotonic() < deadline:
            # Acknowledge every 50 ms as a page does every frame: acknowledgements dropped as part
            # of the flood are made good by the next ones.
            await ws.send_str(json.dumps({"type": "ack", "received": received}))
            try:
                batch = msgpack.unpackb((await ws.receive(timeout=0.05)).data)
            except TimeoutError:
                continue
            received += 1
            if "operator/status" in batch["frames"]:
                status = batch["frames"]["operator/status"]
                if status["input"]["rejected_by_kind"].get("flood", 0) > FLOOD_REJECTED:
                    break  # (the server may still be working through the flood when a status goes out)
        return status


def test_bad_websocket_input_is_rejected_counted_and_streaming_holds(live: Flight) -> None:
    flight = live
    status = asyncio.run(_send_garbage(flight.url))
    counts = status["input"]["rejected_by_kind"]
    assert counts["not_json"] >= 1 and counts["too_large"] >= 1 and counts["binary"] >= 1
    assert counts["invalid"] >= 7
    assert counts["flood"] > FLOOD_REJECTED
    assert flight.operator.process.poll() is None
    assert "rejected WebSocket message" in flight.operator.log_text()

    def streaming_on() -> bool:
        return flight.watch.status is not None and flight.watch.status.offboard

    assert wait_until(streaming_on, 30.0), flight.operator.log_text()
    assert flight.watch.status is not None
    first_seq = flight.watch.status.last_setpoint_seq
    held = flight.watch.position

    def streamed_for_two_seconds() -> bool:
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


async def _stall_then_read(url: str, stall_s: float) -> tuple[int, float, float]:
    """Connect, read nothing for stall_s, then read what came without acknowledging it; returns how
    many frames came, how old the newest pose in them was (s), and, after one acknowledgement, how
    old the next pose is (s)."""
    async with aiohttp.ClientSession() as session, session.ws_connect(url.replace("http", "ws") + "ws") as ws:
        await asyncio.sleep(stall_s)
        frames, newest_stamp_ns = 0, 0
        while True:
            try:
                message = await ws.receive(timeout=1.0)
            except TimeoutError:
                break
            frames += 1
            pose = msgpack.unpackb(message.data)["frames"].get("vehicle/pose")
            newest_stamp_ns = pose["header"]["stamp_ns"] if pose else newest_stamp_ns
        stale_s = (time.time_ns() - newest_stamp_ns) / 1e9
        await ws.send_str(json.dumps({"type": "ack", "received": frames}))
        while True:
            pose = msgpack.unpackb((await ws.receive(timeout=5.0)).data)["frames"].get("vehicle/pose")
            if pose:
                return frames, stale_s, (time.time_ns() - pose["header"]["stamp_ns"]) / 1e9


def test_a_page_that_falls_behind_gets_only_the_newest_state(live: Flight) -> None:
    """A page that reads nothing for 3 s (a frozen tab) has at most IN_FLIGHT_S (0.25 s) of frames
    waiting for it, not 3 s of them (≈ 1,200 at 200 Hz pose + 200 Hz joints); once it acknowledges
    them, it gets the state of now."""
    frames, stale_s, next_age_s = asyncio.run(_stall_then_read(live.url, 3.0))
    assert 0 < frames <= 2 * IN_FLIGHT_S * 400
    assert stale_s > 2.0  # what waited is from before the stall ...
    assert next_age_s < 0.5  # ... and the next frame is the newest state, not the queue behind it


def test_without_its_libraries_the_page_shows_the_status_view_and_says_how_to_install_them(
    tmp_path: Path,
) -> None:
    skip_without_browser()
    with flight(tmp_path, "--web-modules", str(tmp_path / "empty")) as running:
        assert "run `make setup`" in running.operator.log_text()
        with Headset(running.url, xr=True, size=PAGE_SIZE) as headset:
            headset.wait("page.status && page.status.vehicle_online && page.avatarError")
            assert headset.eval("window.__avatar === undefined")
            assert headset.eval("document.getElementById('mode').textContent") == "disarmed"
            headset.enter_vr()  # the headset view is the link state's colour
            headset.wait("page.sent > 10")
