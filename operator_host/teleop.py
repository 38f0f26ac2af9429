"""The live operator loop: read the input source, map it, publish commands at a fixed rate.

Every tick (default 50 Hz) it reads the newest controller state, records it (--record), maps it
and publishes cmd/arm, the mode requests of buttons pressed, and cmd/setpoint while the vehicle
flies and accepts setpoints, whether or not the pilot moves, so the vehicle knows the link is
alive. It logs the vehicle's mode, failsafe and refusals as they change and hands them to the
source to show (the WebXR page). Ticks are on a fixed schedule, so a replay at the same ticks
maps the same states to the same commands.
"""

from __future__ import annotations

import logging
import time

from operator_host.controller import ControllerState
from operator_host.frames import yaw_of
from operator_host.link import MAX_LAG_S, CommandLink, timing_log
from operator_host.mapping import CLUTCH_EVENTS, Commands, Mapper, VehicleView
from operator_host.sources import Feedback, InputSource, TraceRecorder
from schemas import ArmJoints, VehiclePose, VehicleStatus
from schemas.bus import Bus
from schemas.runtime import StopSignal, freeze_heap

FEEDBACK_EVERY_TICKS = 2  # 25 Hz at the default rate: the page notices a frozen operator quickly
log = logging.getLogger("operator_host")


class Clock:
    """Seconds since the operator started streaming (monotonic); sources stamp input with it."""

    def __init__(self) -> None:
        self.start = time.monotonic()

    def restart(self) -> None:
        self.start = time.monotonic()

    def __call__(self) -> float:
        return time.monotonic() - self.start


class Teleop(CommandLink):
    def __init__(
        self,
        bus: Bus,
        source: InputSource,
        mapper: Mapper,
        rate_hz: float,
        clock: Clock,
        recorder: TraceRecorder | None = None,
        tick_phase: bool = True,
    ) -> None:
        super().__init__(bus, tick_phase)
        self.source, self.mapper, self.clock, self.recorder = source, mapper, clock, recorder
        self.period_s = 1.0 / rate_hz
        self.status_inbox = bus.inbox(VehicleStatus)
        self.pose_inbox = bus.inbox(VehiclePose)
        self.joints_inbox = bus.inbox(ArmJoints)
        self.status: VehicleStatus | None = None
        self.pose: VehiclePose | None = None
        self.joints: ArmJoints | None = None
        self.published = 0

    def run(self, stop: StopSignal) -> None:
        log.info("streaming commands from --input %s at %.0f Hz", self.source.name, 1.0 / self.period_s)
        freeze_heap()
        self.clock.restart()
        tick = 0
        while not stop.is_set():
            now_s = tick * self.period_s
            if self.source.finished(now_s):
                log.info("input %s finished after %.1f s", self.source.name, now_s)
                return
            self.tick(now_s, tick)
            tick += 1
            lag_s = self.clock() - tick * self.period_s
            if lag_s > MAX_LAG_S:
                skipped = int(lag_s / self.period_s)
                timing_log.warning("operator loop %.0f ms behind: skipping %d ticks", lag_s * 1e3, skipped)
                tick += skipped
            stop.wait(max(0.0, tick * self.period_s + self.phase.delay_s - self.clock()))

    def tick(self, now_s: float, tick: int) -> Commands:
        online = self._watch()
        state: ControllerState | None = self.source.read(now_s)
        if self.recorder is not None:
            self.recorder.record(state)
        commands = self.mapper.update(
            state, now_s, self.period_s, self.vehicle_view() if online else VehicleView()
        )
        for event in commands.events:
            if self.source.tracks_poses or event not in CLUTCH_EVENTS:  # a virtual hand is always held
                log.info("t=%.2f s: %s", now_s, event)
        if online:
            for request in commands.modes:
                log.info("t=%.2f s: request %s", now_s, request.request)
                self.mode_commands.publish(request)
            self.arm_commands.publish(commands.arm)
            if commands.setpoint is not None:
                self.setpoints.publish(commands.setpoint)
                self.published += 1
        elif commands.modes:
            requests = ", ".join(request.request for request in commands.modes)
            log.warning("t=%.2f s: no vehicle online: request %s not sent", now_s, requests)
        if tick % FEEDBACK_EVERY_TICKS == 0:
            self.source.feedback(self.feedback(online, commands))
        return commands

    def vehicle_view(self) -> VehicleView:
        status, pose = self.status, self.pose
        if status is None:
            return VehicleView()
        return VehicleView(
            status.mode,
            status.setpoints_blocked,
            pose.position_enu_m if pose is not None else None,
            yaw_of(pose.orientation_xyzw) if pose is not None else 0.0,
        )

    def feedback(self, online: bool, commands: Commands) -> Feedback:
        status, pose = self.status, self.pose
        return Feedback(
            vehicle_online=online,
            mode=status.mode if status is not None else "",
            failsafe=status.failsafe if status is not None else "",
            setpoints_blocked=status.setpoints_blocked if status is not None else "",
            position_enu_m=tuple(round(v, 3) for v in pose.position_enu_m) if pose is not None else None,
            yaw_rad=yaw_of(pose.orientation_xyzw) if pose is not None else 0.0,
            streaming=commands.setpoint is not None and online,
            clutched=commands.clutched,
            gripper_closed=commands.arm.gripper_closed,
            setpoint_enu_m=commands.setpoint.position_enu_m if commands.setpoint is not None else None,
            setpoint_yaw_rad=commands.setpoint.yaw_rad if commands.setpoint is not None else 0.0,
            latch_tracking_m=self.mapper.latch_position_m,
            tracking=dict(self.mapper.tracking),
            clutch_note=self.mapper.clutch_note,
            arm_joints_rad=tuple(self.joints.positions_rad[:3]) if self.joints is not None else None,
            arm_target_rad=commands.arm.joint_positions_rad,
            refusal=self.refusal,
            refusals=self.refusals,
        )

    def _watch(self) -> bool:
        """Presence and the newest status and pose; what was known of a vehicle that went away is
        forgotten, so nothing is streamed to a returning one from its old pose and mode."""
        online = self.watch_presence()
        status, pose = self.status_inbox.newest(), self.pose_inbox.newest()
        joints = self.joints_inbox.newest()
        if not online:
            self.status = self.pose = self.joints = None
            return False
        self.pose = pose.body if pose is not None else self.pose
        self.joints = joints.body if joints is not None else self.joints
        if status is not None:
            self.status = status.body
            self.log_status(status.body)
        if pose is not None and self.status is not None:
            self.observe_phase(pose.body, self.status)
        return True
