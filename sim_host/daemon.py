"""sim-host: steps the physics at a fixed rate, obeys commands, publishes the vehicle's state."""

from __future__ import annotations

import argparse
import logging
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from schemas import (
    ArmCommand,
    ArmJoints,
    CommandRef,
    ModeCommand,
    Setpoint,
    VehiclePose,
    VehicleStatus,
)
from schemas.bus import Bus, Inbox, Received
from schemas.cli import (
    StopSignal,
    add_common_arguments,
    keyspace,
    open_session,
    options_from,
    run_host,
    setup_logging,
)
from sim_host import modes
from sim_host.control import Gains, Target, control_wrench
from sim_host.physics import PhysicsWorld, default_urdf
from sim_host.rotation import yaw_of

ROLE = "sim-host"
log = logging.getLogger("sim_host")


@dataclass(frozen=True, slots=True)
class SimConfig:
    physics_rate_hz: float
    state_rate_hz: float
    status_rate_hz: float
    start_position_enu_m: tuple[float, float, float]
    urdf_path: Path


def command_ref(message: Received[Setpoint] | Received[ArmCommand]) -> CommandRef:
    header = message.header
    return CommandRef(header.seq, header.stamp_ns, header.source, message.received_ns)


class SimHost:
    """The daemon's state between ticks: physics, flight mode, the newest commands, counters."""

    def __init__(self, bus: Bus, config: SimConfig) -> None:
        self.bus = bus
        self.config = config
        self.world = PhysicsWorld(
            config.urdf_path, config.physics_rate_hz, np.array(config.start_position_enu_m)
        )
        start = self.world.base_state()
        self.ground_height_m = float(start.position_enu_m[2])
        self.flight = modes.initial_state(start.position_enu_m, yaw_of(start.orientation_xyzw))
        self.arm_targets_rad = np.zeros(3)
        self.gripper_closed = False
        self.setpoint_ref: CommandRef | None = None
        self.arm_ref: CommandRef | None = None
        self.last_setpoint_seq = -1
        self.refused: dict[str, int] = {}
        self.last_rejection = ""
        self.loop_overruns = 0
        self.setpoints = bus.inbox(Setpoint)
        self.arm_commands = bus.inbox(ArmCommand)
        self.mode_commands = bus.inbox(ModeCommand, capacity=256)
        self.presence = bus.presence()
        self.pose_out = bus.publisher(VehiclePose)
        self.joints_out = bus.publisher(ArmJoints)
        self.status_out = bus.publisher(VehicleStatus)

    def _refuse(self, key: str, reason: str) -> None:
        self.refused[key] = self.refused.get(key, 0) + 1
        self.last_rejection = reason
        log.warning("refused %s: %s", key, reason)

    def take_commands(self) -> None:
        state = self.world.base_state()
        for request in self.mode_commands.drain():
            before = self.flight.mode
            self.flight, reason = modes.on_request(
                self.flight,
                request.body.request,
                state.position_enu_m,
                yaw_of(state.orientation_xyzw),
            )
            if reason is not None:
                self._refuse(ModeCommand.KEY, reason)
            elif self.flight.mode != before:
                log.info("mode %s → %s (%s)", before, self.flight.mode, request.body.request)
        setpoint = self.setpoints.newest()
        if setpoint is not None:
            body = setpoint.body
            target = Target(np.array(body.position_enu_m), np.array(body.velocity_enu_mps), body.yaw_rad)
            self.flight, reason = modes.on_setpoint(self.flight, target)
            if reason is not None:
                self._refuse(Setpoint.KEY, reason)
            else:
                self.setpoint_ref = command_ref(setpoint)
                self.last_setpoint_seq = setpoint.header.seq
        arm = self.arm_commands.newest()
        if arm is not None:
            self.arm_targets_rad = np.array(arm.body.joint_positions_rad)
            self.gripper_closed = arm.body.gripper_closed
            self.arm_ref = command_ref(arm)

    def step_physics(self) -> None:
        state = self.world.base_state()
        self.flight = modes.on_tick(
            self.flight,
            state.position_enu_m,
            self.ground_height_m,
            self.world.sim_time_s,
            self.world.dt_s,
        )
        if self.flight.motors_on:
            self.world.apply_wrench(
                control_wrench(
                    state,
                    self.flight.target,
                    self.world.mass_kg,
                    self.world.base_inertia_kgm2,
                    Gains(),
                )
            )
        self.world.command_arm(self.arm_targets_rad, self.gripper_closed)
        self.world.step()

    def publish_state(self) -> None:
        state = self.world.base_state()
        sim_time_s = self.world.sim_time_s
        self.pose_out.publish(
            VehiclePose(
                tuple(state.position_enu_m),
                tuple(state.orientation_xyzw),
                tuple(state.velocity_enu_mps),
                tuple(state.angular_velocity_flu_rps),
                sim_time_s,
                self.setpoint_ref,
            )
        )
        joints = self.world.joints()
        self.joints_out.publish(
            ArmJoints(
                tuple(joints.arm_positions_rad),
                tuple(joints.arm_velocities_rps),
                joints.gripper_opening_m,
                self.gripper_closed,
                sim_time_s,
                self.arm_ref,
            )
        )

    def inboxes(self) -> tuple[Inbox[Setpoint], Inbox[ArmCommand], Inbox[ModeCommand]]:
        return self.setpoints, self.arm_commands, self.mode_commands

    def publish_status(self) -> None:
        accepted = {inbox.key: inbox.stats.accepted for inbox in self.inboxes()}
        rejected = {
            inbox.key: inbox.stats.rejected + self.refused.get(inbox.key, 0) for inbox in self.inboxes()
        }
        newest_invalid = next(
            (inbox.stats.last_rejection for inbox in self.inboxes() if inbox.stats.last_rejection),
            "",
        )
        self.status_out.publish(
            VehicleStatus(
                self.flight.mode,
                self.flight.armed,
                self.last_setpoint_seq,
                accepted,
                rejected,
                (self.last_rejection or newest_invalid)[:500],
                self.loop_overruns,
                self.config.physics_rate_hz,
                self.world.sim_time_s,
            )
        )

    def log_presence(self) -> None:
        for event in self.presence.drain():
            log.info("%s %s %s", event.role, event.host_id, "online" if event.online else "offline")

    def run(self, stop: StopSignal) -> None:
        """Tick at the physics rate against the wall clock; publish state and status at their rates."""
        config = self.config
        tick_s = 1.0 / config.physics_rate_hz
        ticks_per_state = max(1, round(config.physics_rate_hz / config.state_rate_hz))
        ticks_per_status = max(1, round(config.physics_rate_hz / config.status_rate_hz))
        self.bus.announce()
        log.info(
            "running: physics %.0f Hz, state %.0f Hz, mass %.3f kg",
            config.physics_rate_hz,
            config.state_rate_hz,
            self.world.mass_kg,
        )
        next_tick = time.monotonic()
        tick = 0
        while not stop.is_set():
            self.take_commands()
            self.step_physics()
            tick += 1
            if tick % ticks_per_state == 0:
                self.publish_state()
            if tick % ticks_per_status == 0:
                self.publish_status()
                self.log_presence()
            next_tick += tick_s
            lag_s = time.monotonic() - next_tick
            if lag_s > tick_s:
                self.loop_overruns += 1
                if lag_s > 0.1:  # far behind (machine stalled): resynchronise, do not sprint
                    next_tick = time.monotonic()
            else:
                time.sleep(max(0.0, -lag_s))
        self.world.close()


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="sim-host",
        description="Simulated aerial manipulator: PyBullet physics, flight modes and control. "
        "Subscribes cmd/setpoint, cmd/arm, cmd/mode; publishes vehicle/pose, arm/joints, vehicle/status.",
    )
    parser.add_argument(
        "--physics-rate-hz",
        type=float,
        default=1000.0,
        help="physics and control rate, Hz (default: %(default)s)",
    )
    parser.add_argument(
        "--state-rate-hz",
        type=float,
        default=200.0,
        help="vehicle/pose and arm/joints publish rate, Hz (default: %(default)s)",
    )
    parser.add_argument(
        "--status-rate-hz",
        type=float,
        default=10.0,
        help="vehicle/status publish rate, Hz (default: %(default)s)",
    )
    parser.add_argument(
        "--start-position",
        type=float,
        nargs=3,
        default=[0.0, 0.0, 0.3],
        metavar=("X_M", "Y_M", "Z_M"),
        help="initial base position, world ENU, m (default: 0 0 0.3, drops onto its legs)",
    )
    parser.add_argument(
        "--urdf",
        type=Path,
        default=None,
        help="robot model (default: the shipped aerial_manipulator.urdf)",
    )
    add_common_arguments(parser, ROLE)
    return parser


def main(options_args: argparse.Namespace) -> int:
    options = options_from(options_args)
    setup_logging(options.log_level)
    sys.setswitchinterval(0.0005)  # Zenoh callbacks wait less behind the physics thread
    for name in ("physics_rate_hz", "state_rate_hz", "status_rate_hz"):
        if getattr(options_args, name) <= 0:
            log.error("--%s must be positive", name.replace("_", "-"))
            return 2
    config = SimConfig(
        options_args.physics_rate_hz,
        options_args.state_rate_hz,
        options_args.status_rate_hz,
        tuple(options_args.start_position),
        options_args.urdf or default_urdf(),
    )
    stop = StopSignal()
    with open_session(options) as session:
        bus = Bus(session, keyspace(options), ROLE, options.host_id)
        host = SimHost(bus, config)
        host.run(stop)
        bus.close()
    log.info("stopped")
    return 0


def cli(argv: Sequence[str] | None = None) -> None:
    run_host(main, build_parser(), argv)


if __name__ == "__main__":
    cli()
