"""The avatar's batched (columnar) logging: real Zenoh messages in, a real recording out and read back."""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import pytest
import rerun.urdf as rru
import zenoh
from conftest import wait_until
from samples import SAMPLES

from avatar_host.daemon import AvatarConfig, AvatarHost, open_recording
from avatar_host.overlays import ATTITUDE_PLOT, JOINTS_PLOT, POSITION_PLOT, attitude_deg, delay_entity
from avatar_host.recording import read_scalars, read_seqs, read_stamped_seqs, read_transforms, stream_chunks
from avatar_host.robot import MovingJoint, RobotView, read_base
from avatar_host.world import FRAMES_ENTITY
from schemas import ArmJoints, Header, KeySpace, VehiclePose
from schemas.bus import Bus
from schemas.runtime import StopSignal

URDF = Path(__file__).resolve().parent.parent / "sim_host" / "model" / "aerial_manipulator.urdf"
MESSAGES = 300


@dataclass
class Running:
    host: AvatarHost
    sender: Bus
    recording: Path
    stop: StopSignal
    thread: threading.Thread

    def close(self) -> None:
        self.stop.set()
        self.thread.join(timeout=10)
        self.host.rec.flush(timeout_sec=5.0)
        self.host.rec.disconnect()


def _start(pair: tuple[zenoh.Session, zenoh.Session], folder: Path, config: AvatarConfig) -> Running:
    recording = folder / "columns.rrd"
    rec = open_recording(recording, spawn=False, viewer_urls=[])
    host = AvatarHost(Bus(pair[1], KeySpace(), "avatar-host", "avatar"), rec, config)
    host.robot = RobotView(rec, URDF.read_text(), "aerial_manipulator")
    host.root_frame = host.robot.root_frame
    stop = StopSignal(signals=())
    thread = threading.Thread(target=host.run, args=(stop,))
    thread.start()
    return Running(host, Bus(pair[0], KeySpace(), "sim-host", "sim"), recording, stop, thread)


@pytest.fixture
def running(session_pair: tuple[zenoh.Session, zenoh.Session], tmp_path: Path) -> Iterator[Running]:
    avatar = _start(session_pair, tmp_path, AvatarConfig())
    try:
        yield avatar
    finally:
        avatar.close()


def _pose(index: int) -> VehiclePose:
    yaw_rad = 0.01 * index
    quaternion = (0.0, 0.0, math.sin(yaw_rad / 2), math.cos(yaw_rad / 2))
    position_m = (0.001 * index, -0.002 * index, 1.0 + 0.0005 * index)
    return replace(SAMPLES[VehiclePose], position_enu_m=position_m, orientation_xyzw=quaternion)  # type: ignore[type-var]


def _joints(index: int) -> ArmJoints:
    angles_rad = (0.002 * index, -0.001 * index, 0.5 - 0.001 * index)
    return replace(SAMPLES[ArmJoints], positions_rad=angles_rad)  # type: ignore[type-var]


def _publish(sender: Bus, joints_first: bool = False) -> tuple[list[Header], list[Header]]:
    """A tick's pose and joints (the same sim time) for each of MESSAGES ticks, in the order asked."""
    poses, joints = sender.publisher(VehiclePose), sender.publisher(ArmJoints)
    assert poses.wait_matched(5.0) and joints.wait_matched(5.0)
    pose_headers, joint_headers = [], []
    for index in range(MESSAGES):
        sim_time_s = 0.001 * index
        pose, arm = (
            replace(_pose(index), sim_time_s=sim_time_s),
            replace(_joints(index), sim_time_s=sim_time_s),
        )
        if joints_first:
            joint_headers.append(joints.publish(arm))
        pose_headers.append(poses.publish(pose))
        if not joints_first:
            joint_headers.append(joints.publish(arm))
        time.sleep(0.001)  # about 1 kHz, as a fast sim would publish
    return pose_headers, joint_headers


def _frames_chunks(recording: Path) -> int:
    return sum(1 for _ in stream_chunks(recording, f"/{FRAMES_ENTITY}"))


def test_every_message_is_in_the_batched_recording_with_its_seq_stamp_and_values(running: Running) -> None:
    pose_headers, joint_headers = _publish(running.sender)
    host = running.host
    assert wait_until(lambda: host.processing.count == 2 * MESSAGES, 10.0), host.processing.count
    running.close()
    seqs = read_seqs(running.recording)
    assert np.array_equal(seqs[VehiclePose.KEY], np.arange(MESSAGES))
    assert np.array_equal(seqs[ArmJoints.KEY], np.arange(MESSAGES))
    stamped = read_stamped_seqs(running.recording)
    assert np.array_equal(stamped[VehiclePose.KEY][:, 0], [h.stamp_ns for h in pose_headers])
    assert np.array_equal(stamped[ArmJoints.KEY][:, 0], [h.stamp_ns for h in joint_headers])

    stamps_ns, translations_m, quaternions = read_base(running.recording)
    assert np.array_equal(stamps_ns, [h.stamp_ns for h in pose_headers])
    expected = [_pose(i) for i in range(MESSAGES)]
    assert np.allclose(translations_m, [p.position_enu_m for p in expected], atol=1e-5)
    assert np.allclose(quaternions, [p.orientation_xyzw for p in expected], atol=1e-6)
    _, positions_m = read_scalars(running.recording, f"/{POSITION_PLOT}")
    assert np.allclose(positions_m, [p.position_enu_m for p in expected])
    _, attitudes_deg = read_scalars(running.recording, f"/{ATTITUDE_PLOT}")
    assert np.allclose(attitudes_deg, [attitude_deg(p.orientation_xyzw) for p in expected])
    for key in (VehiclePose.KEY, ArmJoints.KEY):
        delay_ns, delays_ms = read_scalars(running.recording, f"/{delay_entity(key)}")
        assert len(delay_ns) == MESSAGES and np.all(delays_ms > 0), key
    _, joints_rad = read_scalars(running.recording, f"/{JOINTS_PLOT}")
    assert np.allclose(joints_rad, [_joints(i).positions_rad for i in range(MESSAGES)])
    # One chunk a tick: the pose's and the joints' rows go together once the joints are in (the
    # rows of one entity; a message a chunk would make 2 * MESSAGES).
    assert _frames_chunks(running.recording) <= 1.1 * MESSAGES, _frames_chunks(running.recording)
    pitch_ns, _, pitch_q = read_transforms(running.recording, f"/{FRAMES_ENTITY}", "arm_upper_link")
    assert np.array_equal(pitch_ns, [h.stamp_ns for h in joint_headers])  # one row per message
    angles_rad = 2 * np.arctan2(pitch_q[:, 0], pitch_q[:, 3])  # arm_pitch turns about x
    assert np.allclose(angles_rad, [_joints(i).positions_rad[1] for i in range(MESSAGES)], atol=1e-5)


def test_a_tick_is_one_chunk_whichever_of_its_pose_and_joints_comes_first(
    session_pair: tuple[zenoh.Session, zenoh.Session], tmp_path: Path
) -> None:
    """The pair is matched by sim time, not by arrival order (two keys may arrive either way round):
    a tick's joints taken in before its pose wait for it, and the tick still goes as one chunk. (The
    window is long, so that only the pairing, not the clock, can send the joints before the pose.)"""
    running = _start(session_pair, tmp_path, AvatarConfig(log_window_s=0.5))
    poses, joints = running.sender.publisher(VehiclePose), running.sender.publisher(ArmJoints)
    assert poses.wait_matched(5.0) and joints.wait_matched(5.0)
    host, ticks, pose_stamps_ns = running.host, 40, []
    try:
        for index in range(ticks):
            sim_time_s = 0.005 * index
            joints.publish(replace(_joints(index), sim_time_s=sim_time_s))
            assert wait_until(lambda i=index: host.joints.stats.accepted == i + 1, 5.0, poll_s=0.0005)
            pose_stamps_ns.append(poses.publish(replace(_pose(index), sim_time_s=sim_time_s)).stamp_ns)
            assert wait_until(lambda i=index: host.processing.count == 2 * (i + 1), 5.0, poll_s=0.0005)
    finally:
        running.close()
    assert np.array_equal(read_base(running.recording)[0], pose_stamps_ns)
    assert _frames_chunks(running.recording) == ticks  # not a chunk of joints, then one of the pose


def test_a_lone_message_is_sent_within_the_window_without_more_traffic(
    session_pair: tuple[zenoh.Session, zenoh.Session], tmp_path: Path
) -> None:
    window_s = 0.2
    avatar = _start(session_pair, tmp_path, AvatarConfig(log_window_s=window_s, plot_window_s=0.3))
    try:
        poses = avatar.sender.publisher(VehiclePose)
        assert poses.wait_matched(5.0)
        poses.publish(_pose(1))
        assert wait_until(lambda: avatar.host.poses.stats.accepted == 1, 5.0)
        # Taken in but not yet sent: it waits for the window, and then goes with no other message.
        assert wait_until(lambda: avatar.host.processing.count == 1, window_s + 5.0)
        assert avatar.host.scene.rows == 0
        held_ms = avatar.host.processing.summary_ms()["max_ms"]
        assert held_ms >= window_s * 1e3  # it was held for the window (a lower bound, not a timing)
        # Its plot rows follow on their own (longer) window, still with no other message.
        assert wait_until(lambda: avatar.host.plots.rows == 0, 5.0)
    finally:
        avatar.close()
    stamps_ns, _, _ = read_base(avatar.recording)
    assert len(stamps_ns) == 1
    assert len(read_scalars(avatar.recording, f"/{delay_entity(VehiclePose.KEY)}")[0]) == 1


def test_joint_pose_matches_rerun_urdf_transforms() -> None:
    tree = rru.UrdfTree.from_file_path(URDF, entity_path_prefix="robot")
    for joint in tree.joints():
        for value in np.linspace(-1.2, 1.2, 7):
            if joint.joint_type not in ("continuous", "fixed"):
                value = min(max(value, joint.limit_lower), joint.limit_upper)
            reference = joint.compute_transform(float(value))
            translation = np.ravel(reference.translation.as_arrow_array().to_pylist())  # type: ignore[union-attr]
            quaternion = np.ravel(reference.quaternion.as_arrow_array().to_pylist())  # type: ignore[union-attr]
            mine = np.array(MovingJoint.of(joint).pose(float(value)))
            assert np.allclose(mine[:3], translation, atol=1e-6), joint.name
            assert np.isclose(abs(np.dot(mine[3:], quaternion)), 1.0, atol=1e-9), joint.name
