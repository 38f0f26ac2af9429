"""avatar-host against the real sim and operator: what its recording holds, restarts, screenshots."""

from __future__ import annotations

import ctypes.util
import json
import signal
import threading
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest
import zenoh
from conftest import loopback_options, wait_until
from PIL import Image

from avatar_host.overlays import JOINTS_PLOT, delay_entity
from avatar_host.recording import read_scalars, read_transforms, stream_chunks
from avatar_host.robot import read_base
from avatar_host.screenshot import screenshots
from avatar_host.world import FRAMES_ENTITY, object_frame
from harness.hosts import loopback_flags, start_host, wait_for_hosts
from schemas import ArmJoints, KeySpace, VehiclePose, WorldObjects
from schemas.bus import Bus
from schemas.ports import free_tcp_port
from schemas.runtime import zenoh_config

MISSION = Path(__file__).resolve().parent.parent / "operator_host" / "missions" / "pick_and_place.toml"


@dataclass
class Observed:
    """Everything the sim published, as a second, independent subscriber saw it."""

    poses: list[tuple[int, VehiclePose]] = field(default_factory=list)  # (header.stamp_ns, body)
    joints: list[tuple[int, ArmJoints]] = field(default_factory=list)
    objects: list[tuple[int, WorldObjects]] = field(default_factory=list)
    gaps: int = 0


@dataclass
class Flight:
    recording: Path
    stats: dict[str, object]
    observed: Observed
    logs: Path


def _observe(port: int, observed: Observed, stop: threading.Event) -> None:
    with zenoh.open(zenoh_config(loopback_options(port, listen=False))) as session:
        bus = Bus(session, KeySpace(), "test-observer", "observer")
        poses, joints, objects = bus.inbox(VehiclePose), bus.inbox(ArmJoints), bus.inbox(WorldObjects)

        def drain() -> None:
            observed.poses.extend((m.header.stamp_ns, m.body) for m in poses.drain())
            observed.joints.extend((m.header.stamp_ns, m.body) for m in joints.drain())
            observed.objects.extend((m.header.stamp_ns, m.body) for m in objects.drain())

        while not stop.is_set():
            drain()
            stop.wait(0.005)
        drain()
        observed.gaps = poses.stats.gaps + joints.stats.gaps + objects.stats.gaps


@pytest.fixture(scope="module")
def flight(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Flight]:
    """The pick-and-place mission flown through sim, operator and avatar, with an observer."""
    out = tmp_path_factory.mktemp("avatar")
    port = free_tcp_port()
    recording, stats_path = out / "avatar.rrd", out / "stats.json"
    sim = start_host("sim-host", loopback_flags(port, listen=True), out)
    avatar = start_host(
        "avatar-host",
        [*loopback_flags(port, listen=False), "--save", str(recording), "--stats-json", str(stats_path)],
        out,
    )
    observed, stop = Observed(), threading.Event()
    observer = threading.Thread(target=_observe, args=(port, observed, stop))
    try:
        assert wait_for_hosts(port, ["sim-host", "avatar-host"], 30.0), sim.log_text() + avatar.log_text()
        observer.start()
        assert wait_until(lambda: len(observed.poses) > 0, 10.0)
        operator = start_host(
            "operator-host", [*loopback_flags(port, listen=False), "--mission", str(MISSION)], out
        )
        assert operator.process.wait(timeout=120) == 0, operator.log_text()
    finally:
        for host in (avatar, sim):  # the avatar first, so it sees every message the sim sent
            host.stop()
        stop.set()
        if observer.is_alive():
            observer.join(timeout=10)
    yield Flight(recording, json.loads(stats_path.read_text()), observed, out)


def _entities(recording: Path) -> set[str]:
    return {chunk.entity_path for chunk in stream_chunks(recording)}


def test_recording_holds_the_urdf_links_and_the_static_world(flight: Flight) -> None:
    entities = _entities(flight.recording)
    for link in (
        "base_link",
        "arm_upper_link",
        "gripper_base_link",
        "finger_left_link",
        "finger_right_link",
        "rotor_0",
        "leg_left",
    ):
        assert any(e.startswith(f"/robot/aerial_manipulator/visual_geometries/{link}") for e in entities), (
            link
        )
    for body in (
        "/world/scenery/table",
        "/world/scenery/building_north",
        "/world/zones/drop_zone",
        "/world/objects/payload",
    ):
        assert body in entities, body


def _overlap(recorded_ns: np.ndarray, observed_ns: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Indices of the observer's messages stamped within the recording's span, and where each
    stands in the recording; every one of them must be there (nothing missing)."""
    inside = np.flatnonzero((observed_ns >= recorded_ns[0]) & (observed_ns <= recorded_ns[-1]))
    where = np.searchsorted(recorded_ns, observed_ns[inside])
    assert np.array_equal(recorded_ns[where], observed_ns[inside]), "a published message is missing"
    return inside, where


def test_every_pose_the_sim_published_is_in_the_recording_with_the_same_values(flight: Flight) -> None:
    stamps_ns, positions_m, quaternions = read_base(flight.recording)
    keys = flight.stats["keys"]
    assert isinstance(keys, dict)
    assert keys["vehicle/pose"]["gaps"] == 0 and keys["arm/joints"]["gaps"] == 0
    assert len(stamps_ns) == keys["vehicle/pose"]["accepted"] > 3000
    observed_ns = np.array([stamp for stamp, _ in flight.observed.poses])
    inside, where = _overlap(stamps_ns, observed_ns)
    assert len(inside) > 3000
    expected_m = np.array([flight.observed.poses[i][1].position_enu_m for i in inside])
    assert np.allclose(positions_m[where], expected_m, atol=1e-5)
    expected_q = np.array([flight.observed.poses[i][1].orientation_xyzw for i in inside])
    assert np.allclose(np.abs(np.sum(quaternions[where] * expected_q, axis=1)), 1.0, atol=1e-5)


def test_joint_transforms_follow_arm_joints(flight: Flight) -> None:
    # arm_pitch moves arm_upper_link (sim_host/model/aerial_manipulator.urdf)
    stamps_ns, _, pitch_q = read_transforms(flight.recording, f"/{FRAMES_ENTITY}", "arm_upper_link")
    plot_ns, joints_rad = read_scalars(flight.recording, f"/{JOINTS_PLOT}")
    assert np.array_equal(stamps_ns, plot_ns) and len(stamps_ns) > 3000
    # arm_pitch turns about x: its rotation is [sin(q/2), 0, 0, cos(q/2)].
    angles = 2 * np.arctan2(pitch_q[:, 0], pitch_q[:, 3])
    assert np.allclose(angles, joints_rad[:, 1], atol=1e-4)
    observed_ns = np.array([stamp for stamp, _ in flight.observed.joints])
    inside, where = _overlap(stamps_ns, observed_ns)
    expected = np.array([flight.observed.joints[i][1].positions_rad for i in inside])
    assert np.allclose(joints_rad[where], expected, atol=1e-5)


def test_the_carried_object_is_drawn_at_the_gripper_and_ends_in_the_zone(flight: Flight) -> None:
    object_ns, object_m, _ = read_transforms(flight.recording, f"/{FRAMES_ENTITY}", object_frame("payload"))
    base_ns, base_m, _ = read_base(flight.recording)
    carried = [o for _, message in flight.observed.objects for o in message.objects if o.grasped]
    assert carried, "the sim never reported the payload grasped"
    lifted = object_m[:, 2] > 0.9  # off the table (0.77) and carried
    assert lifted.sum() > 20
    nearest = np.clip(np.searchsorted(base_ns, object_ns[lifted]), 0, len(base_ns) - 1)
    distance_m = np.linalg.norm(object_m[lifted] - base_m[nearest], axis=1)
    assert np.all(np.abs(distance_m - 0.35) < 0.05)  # between the fingertips, 0.35 m below the base
    final = object_m[-1]
    assert abs(final[0] - 0.0) <= 0.4 and abs(final[1] - 2.0) <= 0.4 and final[2] < 0.1


def test_delay_series_are_positive_and_plausible(flight: Flight) -> None:
    for key in ("vehicle/pose", "arm/joints", "vehicle/status", "world/objects"):
        _, delays_ms = read_scalars(flight.recording, f"/{delay_entity(key)}")
        assert len(delays_ms) > 10, key
        assert np.all(delays_ms > 0), key
        assert np.median(delays_ms) < 20.0 and np.max(delays_ms) < 2000.0, key


def test_avatar_processing_figures_are_reported(flight: Flight) -> None:
    processing = flight.stats["processing"]
    assert isinstance(processing, dict)
    assert processing["count"] > 2000 and 0 < processing["p50_ms"] <= processing["p99_ms"]
    share = flight.stats["cpu_share"]
    assert isinstance(share, float) and 0 < share < 1.5


def test_avatar_redraws_model_and_world_after_the_sim_restarts(tmp_path: Path) -> None:
    port = free_tcp_port()
    recording = tmp_path / "restart.rrd"
    sim = start_host("sim-host", loopback_flags(port, listen=True), tmp_path, name="sim-1")
    avatar = start_host(
        "avatar-host", [*loopback_flags(port, listen=False), "--save", str(recording)], tmp_path
    )
    try:
        world_received = "world 'pick-and-place yard' received"
        assert wait_until(lambda: avatar.log_text().count(world_received) == 1, 30.0), avatar.log_text()
        assert avatar.log_text().count("robot model") == 1
        sim.process.send_signal(signal.SIGKILL)
        sim.process.wait()
        assert wait_until(lambda: "sim-host" in avatar.log_text() and "offline" in avatar.log_text(), 15.0)
        assert wait_until(lambda: "STALE" in avatar.log_text(), 10.0), avatar.log_text()
        sim = start_host("sim-host", loopback_flags(port, listen=True), tmp_path, name="sim-2")
        assert wait_until(lambda: avatar.log_text().count("robot model") == 2, 40.0), avatar.log_text()
        assert wait_until(lambda: avatar.log_text().count(world_received) == 2, 10.0)
        assert wait_until(lambda: "live again" in avatar.log_text(), 10.0)
        assert avatar.process.poll() is None
    finally:
        avatar.stop()
        sim.stop()
    _, texts = _event_texts(recording)
    assert any("offline" in t for t in texts) and sum("robot model" in t for t in texts) == 2


def _event_texts(recording: Path) -> tuple[int, list[str]]:
    texts: list[str] = []
    for chunk in stream_chunks(recording, "/events"):
        batch = chunk.to_record_batch()
        if "TextLog:text" in batch.schema.names:
            texts.extend(str(row[0]) for row in batch.column("TextLog:text").to_pylist())
    return len(texts), texts


VULKAN = ctypes.util.find_library("vulkan") is not None


@pytest.mark.skipif(
    not VULKAN, reason="no Vulkan driver: install mesa-vulkan-drivers (make system-deps as root)"
)
def test_a_real_viewer_renders_every_view_without_error(flight: Flight, tmp_path: Path) -> None:
    reports = screenshots(flight.recording, tmp_path, at_fraction=0.42)
    assert {"World", "Onboard camera", "Following the vehicle", "Events"} <= set(reports)
    assert all(errors == [] for errors in reports.values()), reports
    for name in ("viewer.png", "world.png", "onboard_camera.png", "following.png"):
        with Image.open(tmp_path / name) as image:
            colours = image.convert("RGB").getcolors(maxcolors=1 << 20)
        assert colours is not None and len(colours) >= 5, f"{name} is blank"


def test_serve_web_serves_the_web_viewer(tmp_path: Path) -> None:
    import urllib.request

    web_port = free_tcp_port()
    avatar = start_host(
        "avatar-host",
        [*loopback_flags(free_tcp_port(), listen=False), "--serve-web", str(web_port)],
        tmp_path,
    )
    pages: list[bytes] = []

    def page_served() -> bool:
        try:
            with urllib.request.urlopen(f"http://127.0.0.1:{web_port}/", timeout=2) as response:
                pages.append(response.read())
            return True
        except OSError:
            return False

    try:
        assert wait_until(page_served, 20.0, poll_s=0.2), avatar.log_text()
        assert b"Rerun" in pages[-1] and b"<html" in pages[-1]
    finally:
        assert avatar.stop() == 0, avatar.log_text()
