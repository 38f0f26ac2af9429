"""operator-host: streams the pilot's commands (headset, gamepad, keyboard, mission, replay)."""

from __future__ import annotations

import argparse
import logging
import math
import time
from collections.abc import Sequence

import numpy as np

from operator_host.config import OperatorConfig
from operator_host.frames import yaw_of
from operator_host.limits import Limits, ShapedSetpoint
from operator_host.link import MAX_LAG_S, CommandLink, run_when_vehicle_online, timing_log
from operator_host.mapping import Mapper
from operator_host.mission import Mission, MissionError, load_mission
from operator_host.options import add_input_arguments, make_source, mapping_config
from operator_host.relay import StateRelay
from operator_host.sources import TraceError, TraceRecorder
from operator_host.teleop import Clock, Teleop
from schemas import Setpoint, VehiclePose, VehicleStatus, runtime
from schemas.bus import Bus
from schemas.runtime import StopSignal, ZenohOptions

ROLE = "operator-host"
log = logging.getLogger("operator_host")


class MissionPlayer(CommandLink):
    """Plays a mission against the wall clock, streaming the current commands at a fixed rate.

    The mission's clock runs on while no vehicle is online; nothing is sent then, and when a
    vehicle is back it gets the commands of the mission's time at that moment."""

    def __init__(
        self,
        bus: Bus,
        mission: Mission,
        rate_hz: float,
        limits: Limits | None = None,
        tick_phase: bool = True,
    ) -> None:
        self.bus = bus
        self.mission = mission
        super().__init__(bus, tick_phase)
        self.period_s = 1.0 / rate_hz
        self.limits = limits or Limits()
        self.status = bus.inbox(VehicleStatus)
        self.pose = bus.inbox(VehiclePose)
        self._newest_pose: VehiclePose | None = None
        self._newest_status: VehicleStatus | None = None
        # The mission's setpoints are shaped as the pilot's are (fence, speed, acceleration): a
        # waypoint is flown to, not jumped to. None while the mission streams no setpoint.
        self.shaped: ShapedSetpoint | None = None

    def _watch(self) -> bool:
        online = self.watch_presence()
        if not online:  # a vehicle that comes back is flown on from its own pose, not the old one
            self.shaped, self._newest_pose, self._newest_status = None, None, None
        status, pose = self.status.newest(), self.vehicle_pose() if online else None
        if online and status is not None:
            self._newest_status = status.body
            self.log_status(status.body)
        if online and pose is not None and self._newest_status is not None:
            self.observe_phase(pose, self._newest_status)
        return online

    def play(self, stop: StopSignal) -> None:
        mission = self.mission
        log.info(
            "flying mission '%s' (%.1f s, %d steps)",
            mission.name,
            mission.duration_s,
            len(mission.steps),
        )
        start = time.monotonic()
        previous_s = -math.inf
        next_tick = start
        while not stop.is_set():
            now_s = time.monotonic() - start
            if now_s >= mission.duration_s:
                log.info("mission '%s' complete", mission.name)
                return
            if self._watch():
                self._send(previous_s, now_s)
            previous_s = now_s
            next_tick = self._next_tick(next_tick)
            stop.wait(max(0.0, next_tick + self.phase.delay_s - time.monotonic()))

    def _shaped(self, waypoint: Setpoint) -> Setpoint:
        """One period on towards the mission's waypoint, from the vehicle's pose when the stream
        (re)starts (from the waypoint itself if no pose has come)."""
        if self.shaped is None:
            self.shaped = ShapedSetpoint()
            pose = self.vehicle_pose()
            start = waypoint.position_enu_m if pose is None else pose.position_enu_m
            yaw_rad = waypoint.yaw_rad if pose is None else yaw_of(pose.orientation_xyzw)
            self.shaped.reset(np.array(start), yaw_rad, self.limits)
        self.shaped.step_towards(
            np.array(waypoint.position_enu_m), waypoint.yaw_rad, self.period_s, self.limits
        )
        return self.shaped.as_setpoint()

    def vehicle_pose(self) -> VehiclePose | None:
        """The newest vehicle/pose received (None before the first)."""
        received = self.pose.newest()
        if received is not None:
            self._newest_pose = received.body
        return self._newest_pose

    def _next_tick(self, scheduled: float) -> float:
        """The next tick's time; far behind the schedule (the host stalled), it restarts from now."""
        now = time.monotonic()
        lag_s = now - scheduled
        if lag_s > MAX_LAG_S:
            timing_log.warning(
                "mission loop %.0f ms behind: skipping %d ticks", lag_s * 1e3, int(lag_s / self.period_s)
            )
            return now + self.period_s
        return scheduled + self.period_s

    def _send(self, previous_s: float, now_s: float) -> None:
        for request in self.mission.modes_between(previous_s, now_s):
            log.info("t=%.2f s: request %s", now_s, request.request)
            self.mode_commands.publish(request)
        setpoint = self.mission.setpoint_at(now_s)
        if setpoint is None:
            self.shaped = None
        else:
            self.setpoints.publish(self._shaped(setpoint))
        arm = self.mission.arm_at(now_s)
        if arm is not None:
            self.arm_commands.publish(arm)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="operator-host",
        description="Operator station: maps pilot input to cmd/setpoint, cmd/arm and cmd/mode, "
        "streamed at a fixed rate.",
    )
    defaults = OperatorConfig()
    add_input_arguments(parser)
    runtime.add_number_arguments(
        parser,
        ("--rate-hz", defaults.rate_hz, "command stream rate, Hz"),
        (
            "--wait-for-vehicle-s",
            defaults.wait_for_vehicle_s,
            "how long to wait for a vehicle before giving up, s",
        ),
    )
    runtime.add_switch_argument(
        parser,
        "--own-schedule",
        defaults.own_schedule,
        "send on this host's own schedule, not timed to land just before the sim's tick takes the "
        "commands in (operator_host/phase.py)",
    )
    runtime.add_common_arguments(parser, ROLE)
    return parser


def main(args: argparse.Namespace) -> int:
    options = runtime.host_options(args)
    if args.rate_hz <= 0:
        log.error("--rate-hz must be positive")
        return 2
    if args.input == "script":
        return _fly_mission(args, options)
    return _teleoperate(args, options)


def _fly_mission(args: argparse.Namespace, options: ZenohOptions) -> int:
    if args.mission is None:
        log.error("--input script needs --mission FILE")
        return 2
    try:
        mission = load_mission(args.mission)
    except MissionError as error:
        log.error("%s", error)
        return 2
    stop = StopSignal()
    with runtime.open_bus(options, ROLE) as bus:
        limits = mapping_config(args).limits
        player = MissionPlayer(bus, mission, args.rate_hz, limits, tick_phase=not args.own_schedule)
        bus.announce()
        return run_when_vehicle_online(player, stop, args.wait_for_vehicle_s, player.play)


def _teleoperate(args: argparse.Namespace, options: ZenohOptions) -> int:
    clock = Clock()
    try:
        config = mapping_config(args)
        source = make_source(args, clock, config)
    except (ValueError, TraceError) as error:
        log.error("%s", error)
        return 2
    stop = StopSignal()
    recorder = None
    try:
        source.connect()
    except RuntimeError as error:
        log.error("%s", error)
        return 2
    try:
        if args.record is not None:
            recorder = TraceRecorder(args.record, source.name)
            log.info("recording the controller trace to %s", args.record)
        with runtime.open_bus(options, ROLE) as bus:
            mapper = Mapper(config)
            teleop = Teleop(bus, source, mapper, args.rate_hz, clock, recorder, not args.own_schedule)
            relay = StateRelay(bus, source.show_state) if source.draws_state else None
            bus.announce()
            if relay is not None:
                relay.start()
            try:
                return run_when_vehicle_online(teleop, stop, args.wait_for_vehicle_s, teleop.run)
            finally:
                if relay is not None:
                    relay.close()
    finally:
        source.close()
        if recorder is not None:
            recorder.close()
    return 0


def cli(argv: Sequence[str] | None = None) -> None:
    runtime.run_host(main, build_parser(), argv)


if __name__ == "__main__":
    cli()
