"""Input sources: controller JSON validation, traces (record → replay, deterministic), keyboard
and gamepad rigs, the WebSocket gate, and the mission/replay flights against sim-host."""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from conftest import wait_until
from watcher import Watch

from harness.hosts import loopback_flags, start_host
from operator_host.controller import ControllerState, HandState, InputError, parse_controller_state
from operator_host.frames import yaw_quaternion_tracking
from operator_host.gamepad import GamepadLayout, PadSnapshot, apply_gamepad
from operator_host.ingest import GateLimits, InputGate, PageMessage
from operator_host.keyboard import ARM_STEP_RAD, KeyboardRig, not_taken_reason, split_keys
from operator_host.mapping import Commands, Mapper, MappingConfig, VehicleView
from operator_host.pilot_screen import PilotView, render
from operator_host.sources import Feedback, ReplaySource, TraceError, TraceRecorder, load_trace
from operator_host.virtual import VirtualRig
from schemas import VehiclePose, VehicleStatus, WorldObjects
from schemas.ports import free_tcp_port

PICK_AND_PLACE = Path(__file__).resolve().parent.parent / "operator_host" / "missions" / "pick_and_place.toml"
FLYING = VehicleView("flying", "", (0.0, 0.0, 1.5), 0.0)
DT_S = 0.02


def _hand(position: tuple[float, float, float], grip: float, yaw_rad: float = 0.0) -> HandState:
    return HandState(position, yaw_quaternion_tracking(yaw_rad), 0.0, grip, (False,) * 6, (0.0, 0.0))


def test_controller_json_rejects_absurd_values_naming_the_field_and_treats_nan_as_untracked() -> None:
    good = {"t_s": 1.0, "right": {"position_m": [0, 1, 0], "orientation_xyzw": [0, 0, 0, 1], "grip": 1}}
    assert parse_controller_state(good).right == HandState((0.0, 1.0, 0.0), (0.0, 0.0, 0.0, 1.0), 0.0, 1.0)
    lost = parse_controller_state({"t_s": 1.0, "right": {"position_m": [math.nan, 1, 0], "grip": 1}})
    assert lost.right is not None and not lost.right.tracked
    for bad, field in [
        ({"right": {"position_m": [1e9, 0, 0]}}, "right.position_m[0]"),
        ({"right": {"orientation_xyzw": [0, 0, 0, 3], "position_m": [0, 0, 0]}}, "right.orientation_xyzw"),
        ({"left": {"trigger": 7}}, "left.trigger"),
        ({"left": {"grip": True}}, "left.grip"),
        ({"left": {"buttons": ["yes"]}}, "left.buttons"),
        ({"left": {"thumbstick": [0, math.inf]}}, "left.thumbstick[1]"),
        ({"left": {"elbow": 1}}, "left"),
        ({"left": "hand"}, "left"),
    ]:
        with pytest.raises(InputError, match=field.replace("[", r"\[").replace("]", r"\]")):
            parse_controller_state({"t_s": 0.0, **bad})


def test_gate_counts_each_kind_of_bad_message_and_limits_a_flood() -> None:
    gate = InputGate(GateLimits(max_messages_per_s=100.0, burst_messages=10.0))
    bucket = gate.bucket()
    valid = json.dumps({"type": "controllers", "left": None, "right": None, "received": 3})
    offered = gate.offer(valid, 0.0, bucket)
    assert offered is not None and isinstance(offered.state, ControllerState)
    assert offered.received_batches == 3
    bad_acks = [{"type": "ack", "received": -1}, {"type": "ack", "received": True}]
    for bad in ["{", "[1]", json.dumps({"type": "nope"}), "x" * 20_000, *map(json.dumps, bad_acks)]:
        assert gate.offer(bad, 0.0, bucket) is None
    assert "received: must be an integer" in gate.stats.last_rejection
    assert gate.offer(b"\x00", 0.0, bucket) is None

    def state(offered: PageMessage | None) -> bool:
        return offered is not None and isinstance(offered.state, ControllerState)

    accepted = sum(state(gate.offer(valid, 0.0, bucket)) for _ in range(100))
    assert accepted == 2  # the burst of 10 less the 8 above; the rest is a flood
    assert state(gate.offer(valid, 0.1, bucket))  # refilled at 100/s
    view = gate.offer(json.dumps({"type": "ack", "received": 9}), 0.1, bucket)
    assert view is not None and view.kind == "ack" and view.state is None and view.received_batches == 9
    kinds = gate.stats.rejected_by_kind
    assert kinds == {"not_json": 1, "invalid": 4, "too_large": 1, "binary": 1, "flood": 98}


def test_a_clock_that_steps_back_does_not_turn_a_page_s_messages_into_a_flood() -> None:
    """operator-host restarts its clock when it starts streaming; a page connected before (its
    bucket stamped 60 s on the old clock) must go on being accepted at its normal rate."""
    gate = InputGate(GateLimits(max_messages_per_s=100.0, burst_messages=10.0))
    bucket = gate.bucket()
    ack = json.dumps({"type": "ack", "received": 0})
    assert gate.offer(ack, 60.0, bucket) is not None
    accepted = sum(gate.offer(ack, 0.02 * i, bucket) is not None for i in range(50))  # 50 a second
    assert accepted == 50 and gate.stats.rejected == 0


def _recorded_trace(path: Path) -> None:
    """A short session: grip, move forward and up, turn, release, a tracking drop, re-grip."""
    recorder = TraceRecorder(path, "test")
    for tick in range(150):
        t_s = tick * DT_S
        if 60 <= tick < 70:
            continue  # no input: a gap in the trace
        grip = 1.0 if tick < 100 or tick >= 120 else 0.0
        progress = min(tick, 80) / 80
        position = (0.0, 1.2 + 0.3 * progress, -0.8 * progress) if tick != 90 else (math.nan, 0.0, 0.0)
        hand = _hand(position, grip, 0.4 * progress) if tick != 90 else HandState(None, None, 0.0, grip)
        recorder.record(ControllerState(t_s, None, hand))
    recorder.close()


def _commands(states: list[ControllerState]) -> list[tuple[object, ...]]:
    source, mapper = ReplaySource(states), Mapper(MappingConfig(frozen_pose_s=None))
    out = []
    tick = 0
    while not source.finished(tick * DT_S):
        commands = mapper.update(source.read(tick * DT_S), tick * DT_S, DT_S, FLYING)
        out.append((commands.setpoint, commands.arm, commands.modes))
        tick += 1
    return out


def test_a_recorded_trace_replays_to_the_same_command_stream_twice(tmp_path: Path) -> None:
    trace = tmp_path / "session.jsonl"
    _recorded_trace(trace)
    lines = trace.read_text().splitlines()
    assert json.loads(lines[0]) == {"trace": "aerial-avatar controller trace", "version": 1, "source": "test"}
    assert len(lines) == 1 + 140
    first, second = _commands(load_trace(trace)), _commands(load_trace(trace))
    assert first == second
    final = first[-1][0]
    assert final is not None
    # Forward and up, then held where the setpoint was when tracking dropped (short of the hand).
    assert 0.7 < final.position_enu_m[0] <= 0.8 and 1.7 < final.position_enu_m[2] <= 1.8
    assert len({commands[0] for commands in first[-40:]}) == 1


def test_a_broken_trace_names_the_line(tmp_path: Path) -> None:
    trace = tmp_path / "bad.jsonl"
    trace.write_text('{"trace": "aerial-avatar controller trace", "version": 1}\n{"t_s": 0, "left": 3}\n')
    with pytest.raises(TraceError, match=r"bad.jsonl:2: left"):
        load_trace(trace)


class VirtualPilot:
    """A mapper stepped at 50 Hz on a virtual rig (or a keyboard's), as the daemon does."""

    def __init__(self, rig: VirtualRig | KeyboardRig) -> None:
        self.rig, self.mapper, self.tick = rig, Mapper(MappingConfig(frozen_pose_s=None)), 0
        self.commands: Commands | None = None

    def fly(self, ticks: int) -> tuple[float, ...]:
        for _ in range(ticks):
            t_s = self.tick * DT_S
            self.commands = self.mapper.update(self.rig.state(t_s), t_s, DT_S, FLYING)
            self.tick += 1
        assert self.commands is not None and self.commands.setpoint is not None
        return self.commands.setpoint.position_enu_m

    @property
    def arm_rad(self) -> np.ndarray:
        assert self.commands is not None
        return np.array(self.commands.arm.joint_positions_rad)


def test_keyboard_keys_step_the_vehicle_forward_up_and_turn() -> None:
    keys = KeyboardRig()
    pilot = VirtualPilot(keys)
    assert np.allclose(pilot.fly(5), FLYING.position_enu_m)  # streaming, clutch latched
    for key in split_keys("wwwrrq"):
        assert keys.press(key) is not None
    assert keys.press("z") is None
    assert split_keys("\x1b[Aq") == ["up", "q"]
    assert np.allclose(pilot.fly(150), (0.3, 0.0, 1.7), atol=1e-3)
    setpoint = pilot.mapper.update(keys.state(10.0), 10.0, DT_S, FLYING).setpoint
    assert setpoint is not None and math.isclose(setpoint.yaw_rad, math.radians(10.0), abs_tol=1e-6)


@pytest.mark.parametrize("pause_ticks", [0, 1, 30])
def test_each_arm_key_press_is_one_exact_step_however_quick_the_taps(pause_ticks: int) -> None:
    """Three taps of up, two of left, one of ] give 3, 2 and 1 steps, whether pressed within one
    tick, a tick apart or slowly (before: a press held the stick 0.15 s from the *last* press)."""
    keys = KeyboardRig(MappingConfig(), DT_S)
    pilot = VirtualPilot(keys)
    pilot.fly(2)
    for key in ["up", "up", "up", "left", "left", "]"]:
        assert keys.press(key) is not None
        pilot.fly(pause_ticks)
    pilot.fly(60)  # everything queued has been delivered
    assert np.allclose(pilot.arm_rad, [2 * ARM_STEP_RAD, 3 * ARM_STEP_RAD, ARM_STEP_RAD], atol=1e-9)
    keys.press("right")
    keys.press("down")
    keys.press("[")
    pilot.fly(60)
    assert np.allclose(pilot.arm_rad, [ARM_STEP_RAD, 2 * ARM_STEP_RAD, 0.0], atol=1e-9)


def test_moves_are_not_taken_while_setpoints_do_not_stream_and_the_pilot_is_told_why() -> None:
    keys = KeyboardRig()
    before = list(keys.rig.position_m)
    result = keys.press("w", streaming=False)
    assert result is not None and not result.taken and keys.rig.position_m == before
    holding = Feedback(True, "flying", "none", "pilot hold", (0.0, 0.0, 1.5), 0.0, False, False, False)
    assert "c resumes" in not_taken_reason(holding)
    landed = Feedback(True, "disarmed", "none", "", (0.0, 0.0, 0.2), 0.0, False, False, False)
    assert "t takes off" in not_taken_reason(landed)
    assert not_taken_reason(None) == "no vehicle online"
    arm = keys.press("up", streaming=False)  # the arm and the buttons work on the ground too
    assert arm is not None and arm.taken


def test_a_hold_or_land_request_stops_the_setpoints_at_once_so_none_is_refused() -> None:
    """The request and the next setpoint used to race: the vehicle, holding by then, refused the
    setpoint and the operator warned of a refusal it had caused itself."""
    keys = KeyboardRig()
    pilot = VirtualPilot(keys)
    pilot.fly(5)
    keys.press("h")
    t_s = pilot.tick * DT_S
    commands = pilot.mapper.update(keys.state(t_s), t_s, DT_S, FLYING)  # the status still says flying
    assert [m.request for m in commands.modes] == ["hold"] and commands.setpoint is None
    still_flying = pilot.mapper.update(keys.state(t_s + DT_S), t_s + DT_S, DT_S, FLYING)
    assert still_flying.setpoint is None  # the vehicle has not taken the request in yet
    held = VehicleView("flying", "pilot hold", (0.0, 0.0, 1.5), 0.0)
    assert pilot.mapper.update(keys.state(t_s + 2 * DT_S), t_s + 2 * DT_S, DT_S, held).setpoint is None
    resumed = pilot.mapper.update(keys.state(t_s + 3 * DT_S), t_s + 3 * DT_S, DT_S, FLYING)
    assert resumed.setpoint is not None  # 'resume' taken: it streams again from the pose
    keys.press("h")
    later_s = t_s + 4 * DT_S
    pilot.mapper.update(keys.state(later_s), later_s, DT_S, FLYING)
    never_held = pilot.mapper.update(keys.state(later_s + 1.0), later_s + 1.0, DT_S, FLYING)
    assert never_held.setpoint is not None  # a request the vehicle never took: streaming again


def test_the_pilot_screen_shows_the_vehicle_target_arm_link_refusal_and_last_key() -> None:
    feedback = Feedback(
        True, "flying", "none", "", (1.0, -2.0, 1.5), math.radians(30.0), True, True, False,
        setpoint_enu_m=(1.1, -2.0, 1.5), setpoint_yaw_rad=math.radians(30.0),
        arm_joints_rad=(0.1, -0.2, 0.0), arm_target_rad=(0.0873, -0.2, 0.0),
        refusal="cmd/setpoint: refused: vehicle is disarmed", refusals=2,
    )  # fmt: skip
    view = PilotView("keys: ...", feedback, last_key="w: forward 0.1 m", late_ticks=3, worst_late_ms=221.0)
    text = "\n".join(render(view))
    for expected in (
        "vehicle online · streaming setpoints", "mode      flying", "E  +1.00  N  -2.00  U  1.50 m",
        "heading   +30°", "E  +1.10", "pitch  -11.5°", "yaw   +5.0°", "refused   cmd/setpoint: refused",
        "(2 this session)", "last key  w: forward 0.1 m", "fell behind 3 times (worst 221 ms)", "keys: ...",
    ):  # fmt: skip
        assert expected in text, f"{expected!r} not in\n{text}"
    offline = "\n".join(render(PilotView("k", replace(feedback, vehicle_online=False, streaming=False))))
    assert "NO VEHICLE" in offline and "setpoints paused" in offline


def test_gamepad_mode_2_right_stick_flies_forward_left_stick_climbs() -> None:
    rig, layout = VirtualRig(), GamepadLayout()
    pushed = PadSnapshot(axes=(0.0, -1.0, 0.0, 0.0, -1.0, -1.0), buttons=(False,) * 8)  # both sticks up
    for tick in range(25):  # 0.5 s at full stick, 1 m/s
        apply_gamepad(rig, pushed, None, tick * DT_S, DT_S, layout)
    assert np.allclose(rig.position_m, (0.0, 1.2 + 0.5, -0.5))
    press_a = PadSnapshot(axes=(0.0,) * 6, buttons=(True,) + (False,) * 7)
    apply_gamepad(rig, press_a, None, 0.0, DT_S, layout)
    right = rig.state(0.0).right
    assert right is not None and right.buttons[4]


def test_shipped_pick_and_place_mission_drops_the_object_in_the_zone(tmp_path: Path) -> None:
    port = free_tcp_port()
    sim = start_host("sim-host", loopback_flags(port, listen=True), tmp_path)
    watch = Watch.client(port, (VehiclePose, VehicleStatus, WorldObjects))
    operator = None
    try:
        assert wait_until(lambda: watch.update() and watch.objects is not None, 30.0), sim.log_text()
        operator = start_host(
            "operator-host", [*loopback_flags(port, listen=False), "--mission", str(PICK_AND_PLACE)], tmp_path
        )
        grasped = False

        def mission_over() -> bool:
            nonlocal grasped
            grasped |= bool(watch.status and watch.status.grasped_object == "payload")
            return operator is not None and operator.process.poll() is not None

        assert wait_until(mission_over, 120.0, poll_s=0.05), operator.log_text()
        assert operator.process.returncode == 0, operator.log_text()
        assert grasped
        assert watch.objects is not None
        payload = next(o for o in watch.objects.objects if o.name == "payload")
        x, y, z = payload.position_enu_m
        assert abs(x - 0.0) < 0.4 and abs(y - 2.0) < 0.4, payload  # inside the 0.8 m drop zone
        assert z < 0.1 and not payload.grasped, payload  # on the ground, released
    finally:
        watch.close()
        for host in (operator, sim):
            if host is not None:
                assert host.stop() == 0, host.log_text()


def test_operator_replaying_a_trace_flies_it_against_the_sim(tmp_path: Path) -> None:
    """A trace pressing A (arm + take off), then gripping and moving the hand 0.3 m forward."""
    trace = tmp_path / "forward.jsonl"
    recorder = TraceRecorder(trace, "test")
    for tick in range(int(12.0 / DT_S)):
        t_s = tick * DT_S
        buttons = tuple(i == 4 and 0.5 <= t_s < 0.8 for i in range(6))
        forward_m = 0.3 * min(1.0, max(0.0, t_s - 7.0))
        hand = HandState(
            (0.001 * (tick % 2), 1.2, -forward_m), (0.0, 0.0, 0.0, 1.0), 0.0, float(t_s >= 6.0), buttons
        )
        recorder.record(ControllerState(t_s, None, hand))
    recorder.close()
    port = free_tcp_port()
    sim = start_host("sim-host", loopback_flags(port, listen=True), tmp_path)
    watch = Watch.client(port)
    operator = None
    try:
        assert wait_until(watch.update, 30.0), sim.log_text()
        start = watch.position
        operator = start_host(
            "operator-host",
            [*loopback_flags(port, listen=False), "--input", "replay", "--trace", str(trace)],
            tmp_path,
        )
        assert wait_until(lambda: operator.process.poll() is not None, 60.0), operator.log_text()
        assert operator.process.returncode == 0, operator.log_text()
        assert wait_until(lambda: watch.position[0] - start[0] > 0.28, 10.0), watch.position
        assert "clutch engaged" in operator.log_text() and "input replay finished" in operator.log_text()
    finally:
        watch.close()
        for host in (operator, sim):
            if host is not None:
                assert host.stop() == 0, host.log_text()
