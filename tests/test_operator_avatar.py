"""The avatar on the pilot's page, in real headless Chromium with an emulated Quest 3 (IWER) and in a
flat tab, against a real sim-host and operator-host: the robot and every link where the newest
vehicle/pose and arm/joints put them, captured frames that show the robot and follow it, the
viewpoint and clutch buttons with their haptics, the wrist rule of the mapping, and STALE within
0.5 s of a frozen operator."""

from __future__ import annotations

import json
import os
import signal
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from conftest import wait_until
from pilot_page import (
    FLAT_QUERY,
    JITTER_JS,
    PAGE_SIZE,
    Flight,
    flight,
    link_frames,
    open_headset,
    png_pixels,
    press,
    robot_seen,
    rotation_angle_rad,
    skip_without_browser,
    take_off,
)

from operator_host.frames import quaternion_matrix
from teleop_bench.headset import Headset

SNAPSHOT_JS = """(() => { const a = __avatar, d = a.drawnWith;
  return JSON.parse(JSON.stringify({ pose: d.pose, joints: d.joints, extrapolated_s: d.extrapolated_s,
    age_ms: d.age_ms, frame_ms: d.frame_ms,
    links: a.linkTransforms(), urdf: a.latest['vehicle/model'].urdf_xml })); })()"""


@pytest.fixture(scope="module")
def live(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[Flight, Headset]]:
    skip_without_browser()
    with flight(tmp_path_factory.mktemp("avatar")) as running:
        headset = open_headset(running.url)
        try:
            take_off(headset)
            yield running, headset
        finally:
            headset.close()


def _snapshot(headset: Headset) -> dict[str, object]:
    """What the page drew in its newest frame, with extrapolation off (so it is the newest state)."""
    headset.eval("__avatar.extrapolate = false")
    headset.wait("__avatar.drawnWith && __avatar.drawnWith.extrapolated_s === 0")
    frames = headset.eval("__avatar.stats.drawn")
    headset.wait(f"__avatar.stats.drawn > {frames}")  # a whole frame drawn with it off
    snapshot: dict[str, object] = headset.eval(SNAPSHOT_JS)
    headset.eval("__avatar.extrapolate = true")
    return snapshot


def test_every_link_is_drawn_where_the_newest_pose_and_joints_put_it(live: tuple[Flight, Headset]) -> None:
    running, headset = live
    # Move the arm and the wrist with the sticks, so every joint is away from zero (the open fingers are).
    headset.eval("__device.controllers.left.updateAxes('thumbstick', 0.9, -0.9)")
    headset.eval("__device.controllers.right.updateAxes('thumbstick', 0, -0.9)")
    headset.wait("Math.abs(__avatar.latest['arm/joints'].positions_rad[0]) > 0.4", 20.0)
    headset.eval("__device.controllers.left.updateAxes('thumbstick', 0, 0)")
    headset.eval("__device.controllers.right.updateAxes('thumbstick', 0, 0)")
    headset.wait(
        "__avatar.latest['arm/joints'].velocities_rps.every((v) => Math.abs(v) < 0.01) && "
        "Math.hypot(...__avatar.latest['vehicle/pose'].velocity_enu_mps) < 0.002",
        30.0,
    )
    snapshot = _snapshot(headset)
    pose, joints = snapshot["pose"], snapshot["joints"]
    assert isinstance(pose, dict) and isinstance(joints, dict)
    # The drawn pose is one the sim published (the watch sees every pose; JavaScript numbers keep
    # the stamp to within a microsecond), and within 1 mm of the newest one published before that
    # frame was drawn (the vehicle hovers; how old it was is the benchmark's figure, not a test's).
    running.watch.update()
    stamps = np.array([p.header.stamp_ns for p in running.watch.poses], dtype=float)
    nearest = int(np.argmin(np.abs(stamps - pose["header"]["stamp_ns"])))
    assert abs(stamps[nearest] - pose["header"]["stamp_ns"]) < 1e3
    assert np.allclose(running.watch.poses[nearest].body.position_enu_m, pose["position_enu_m"], atol=1e-9)
    newest = running.watch.position_at(int(float(str(snapshot["frame_ms"])) * 1e6))
    assert np.linalg.norm(newest - np.array(pose["position_enu_m"])) < 1e-3
    assert 0 <= float(str(snapshot["age_ms"])) < 2000

    values = dict(zip(("arm_yaw", "arm_pitch", "wrist"), joints["positions_rad"], strict=True))
    values.update(zip(("finger_left", "finger_right"), joints["finger_positions_m"], strict=True))
    assert min(abs(v) for v in values.values()) > 0.001, values
    expected = link_frames(str(snapshot["urdf"]), pose["position_enu_m"], pose["orientation_xyzw"], values)
    drawn = snapshot["links"]
    assert isinstance(drawn, dict) and set(drawn) == set(expected)
    for name, (position, rotation) in expected.items():
        page_position = np.array(drawn[name]["position_enu_m"])
        page_rotation = quaternion_matrix(tuple(drawn[name]["orientation_xyzw"]))
        assert np.linalg.norm(page_position - position) < 1e-3, (name, page_position, position)
        assert rotation_angle_rad(page_rotation, rotation) < 0.01, name


def test_each_frame_extrapolates_the_newest_pose_by_its_age_capped_at_50_ms(
    live: tuple[Flight, Headset],
) -> None:
    _, headset = live
    samples = headset.eval("""new Promise((resolve) => { const out = []; const a = __avatar;
      const f = a.frame.bind(a); a.frame = (x) => { f(x); const d = a.drawnWith;
        out.push({ dt: d.extrapolated_s, age: d.age_ms, p: d.pose.position_enu_m, v: d.pose.velocity_enu_mps,
                   drawn: a.robot.position.toArray() });
        if (out.length === 20) { a.frame = f; resolve(out); } }; })""")
    for sample in samples:
        assert 0.0 <= sample["dt"] <= 0.05
        assert sample["dt"] == pytest.approx(min(max(sample["age"] / 1e3, 0.0), 0.05), abs=1e-6)
        expected = np.array(sample["p"]) + np.array(sample["v"]) * sample["dt"]
        assert np.allclose(sample["drawn"], expected, atol=1e-6)


def _capture(headset: Headset, enu: list[float]) -> dict[str, object]:
    capture: dict[str, object] = headset.eval(
        f"__avatar.captureXR({json.dumps(enu)}).then((c) => ({{ png: c.png, pixel: c.pixel }}))"
    )
    return capture


def _fly_north(running: Flight, headset: Headset, metres: float) -> float:
    """Clutch, move the right controller `metres` to the left (north for a pilot facing east), let go;
    returns the vehicle's y when it has arrived."""
    running.watch.update()
    start_y = float(running.watch.position[1])
    press(headset, "right", "squeeze", True)
    headset.wait("page.status.clutched")
    steps = 25
    for _ in range(steps):
        headset.eval(f"__device.controllers.right.position.x -= {metres / steps}")
        time.sleep(0.04)
    headset.wait(f"Math.abs(page.status.position_enu_m[1] - {start_y + metres}) < 0.03", 30.0)
    press(headset, "right", "squeeze", False)
    headset.wait("!page.status.clutched")
    return start_y + metres


def test_captured_headset_frame_shows_the_robot_and_its_projection_follows_it(
    live: tuple[Flight, Headset], tmp_path: Path
) -> None:
    running, headset = live
    headset.wait("__avatar.view === 'chase'")
    base = headset.eval("__avatar.robot.position.toArray()")
    capture = _capture(headset, base)
    pixels = png_pixels(str(capture["png"]))
    assert len(np.unique(pixels.reshape(-1, 3), axis=0)) > 50, "one colour: the scene is not drawn"
    headset.eval("__avatar.robot.visible = false")
    without = png_pixels(str(_capture(headset, base)["png"]))
    headset.eval("__avatar.robot.visible = true")
    centre = capture["pixel"]
    assert isinstance(centre, list)
    assert robot_seen(pixels, without, centre), "no robot where the base projects"

    # In the world-in-miniature view the world stays put: flying 1 m north moves the robot's image.
    press(headset, "right", "thumbstick", True)
    headset.wait("__avatar.view === 'miniature'")
    press(headset, "right", "thumbstick", False)
    before = _capture(headset, headset.eval("__avatar.robot.position.toArray()"))["pixel"]
    _fly_north(running, headset, 1.0)
    after = _capture(headset, headset.eval("__avatar.robot.position.toArray()"))["pixel"]
    assert isinstance(before, list) and isinstance(after, list)
    assert float(np.hypot(after[0] - before[0], after[1] - before[1])) > 5.0, (before, after)
    press(headset, "right", "thumbstick", True)  # → onboard: chase, with the nose camera's panel
    headset.wait("__avatar.view === 'onboard' && __avatar.onboardPanel.visible")
    press(headset, "right", "thumbstick", False)
    press(headset, "right", "thumbstick", True)
    headset.wait("__avatar.view === 'chase' && !__avatar.onboardPanel.visible")
    press(headset, "right", "thumbstick", False)


def test_clutch_pulses_and_a_frozen_hand_drops_it_with_a_note_and_a_pulse(
    live: tuple[Flight, Headset],
) -> None:
    running, headset = live
    headset.eval("__avatar.haptics = []")
    press(headset, "right", "squeeze", True)
    headset.wait("page.status.clutched && page.status.latch_tracking_m && __avatar.latch.visible")
    headset.wait("__avatar.haptics.some((h) => h.why === 'clutch engaged')")
    headset.eval("clearInterval(window.__jitter)")  # the hand now reports one frozen pose
    headset.wait("!page.status.clutched && page.status.clutch_note.includes('frozen')", 10.0)
    headset.wait("__avatar.haptics.some((h) => h.why === 'right tracking frozen')")
    assert "frozen" in str(headset.eval("__avatar.hudLines().find(([k]) => k === 'clutch')[1]"))
    press(headset, "right", "squeeze", False)
    headset.eval(JITTER_JS)
    headset.wait("page.status.tracking.right === 'ok'")
    assert "right controller tracking lost (frozen): holding" in running.operator.log_text()


def _setpoint(headset: Headset) -> tuple[np.ndarray, float]:
    status = headset.eval("page.status")
    return np.array(status["setpoint_enu_m"]), float(status["setpoint_yaw_rad"])


def _settled_setpoint(headset: Headset) -> tuple[np.ndarray, float]:
    """The setpoint once it has stopped moving (the shaping limits the yaw rate to 1 rad/s)."""
    last, still = _setpoint(headset), 0
    deadline = time.monotonic() + 15.0
    while time.monotonic() < deadline:
        time.sleep(0.5)
        now = _setpoint(headset)
        moved = np.linalg.norm(now[0] - last[0]) >= 1e-3 or abs(now[1] - last[1]) >= 1e-3
        still = 0 if moved else still + 1
        if still == 2:  # unchanged for a second
            return now
        last = now
    raise AssertionError(f"the setpoint did not settle: {last}")


def _turn(headset: Headset, axis: str, degrees: float) -> None:
    """Rotate the right controller about its own x (pitch), z (roll) or the vertical y (yaw)."""
    half = np.radians(degrees) / 2
    q = {"x": (np.sin(half), 0, 0), "y": (0, np.sin(half), 0), "z": (0, 0, np.sin(half))}[axis]
    headset.eval(f"__device.controllers.right.quaternion.set({q[0]}, {q[1]}, {q[2]}, {np.cos(half)})")


def test_wrist_roll_and_pitch_do_not_turn_the_vehicle_a_turn_about_the_vertical_does(
    live: tuple[Flight, Headset],
) -> None:
    _, headset = live
    _turn(headset, "z", 0)
    press(headset, "right", "squeeze", True)
    headset.wait("page.status.clutched")
    start = _settled_setpoint(headset)
    for axis, degrees in (("z", 30.0), ("x", 40.0)):  # roll, then pitch up
        _turn(headset, axis, degrees)
        turned = _settled_setpoint(headset)
        assert abs(np.degrees(turned[1] - start[1])) <= 3.0, (axis, turned, start)
        assert np.linalg.norm(turned[0] - start[0]) <= 0.015, (axis, turned, start)
    _turn(headset, "y", 30.0)
    # On a loaded machine the page's next pose may be a while coming: wait for the turn, then settle.
    wait_until(lambda: abs(np.degrees(_setpoint(headset)[1] - start[1]) - 30.0) <= 3.0, 15.0)
    turned = _settled_setpoint(headset)
    assert np.degrees(turned[1] - start[1]) == pytest.approx(30.0, abs=3.0)
    press(headset, "right", "squeeze", False)
    _turn(headset, "z", 0)


def test_flat_view_draws_the_robot_where_it_is(live: tuple[Flight, Headset], tmp_path: Path) -> None:
    running, _ = live
    with Headset(running.url + FLAT_QUERY, xr=False, size=PAGE_SIZE) as flat:
        flat.wait("window.__avatar && __avatar.robot && __avatar.drawnWith")
        base = flat.eval("__avatar.robot.position.toArray()")
        centre = flat.eval(f"__avatar.projectFlat({json.dumps(base)})")
        shot = png_pixels(flat.screenshot(tmp_path / "flat.png"))
        flat.eval("__avatar.robot.visible = false")
        flat.wait(f"__avatar.stats.drawn > {flat.eval('__avatar.stats.drawn') + 1}")
        hidden = png_pixels(flat.screenshot(tmp_path / "flat-hidden.png"))
        assert len(np.unique(shot.reshape(-1, 3), axis=0)) > 50
        assert robot_seen(shot, hidden, centre), "no robot where the base projects"
        flat.wait("page.banner === '' && document.getElementById('mode').textContent === 'flying'")


def test_a_frozen_operator_shows_stale_within_half_a_second(live: tuple[Flight, Headset]) -> None:
    running, headset = live
    headset.wait("page.banner === ''")
    stopped_ms = time.time() * 1e3
    os.kill(running.operator.process.pid, signal.SIGSTOP)
    try:
        headset.wait("page.banner === 'STALE'", 5.0)
        shown_ms = float(headset.eval("page.bannerSinceMs"))
        headset.wait("__avatar.bannerMesh.visible")  # in the headset too, from its next frame
    finally:
        os.kill(running.operator.process.pid, signal.SIGCONT)
    assert shown_ms - stopped_ms <= 500.0, shown_ms - stopped_ms
    headset.wait("page.banner === ''", 10.0)
