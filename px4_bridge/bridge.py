"""The bridge's loop: PX4's MAVLink telemetry out as vehicle/pose, vehicle/status and arm/joints, the
operator's cmd/setpoint, cmd/mode and cmd/arm in as offboard setpoints and commands.

The bus's rules hold as on the sim (schemas/README.md): setpoints fly the vehicle once they stream
(the bridge then asks PX4 for OFFBOARD), a hold or a landing blocks them until 'resume', and PX4
leaving OFFBOARD by itself (its own failsafe) blocks them too. Setpoints go to PX4 at a fixed rate
(PX4's offboard mode needs ≥ 2 Hz; MAVSDK and this default stream 20 Hz), and each new one at
once, while the operator's are live; when the operator goes silent for `operator_timeout_s` the
bridge stops streaming, and PX4 fails safe by its own COM_OF_LOSS_T. Every message from either side
is checked before it is acted on or published (the codec for the bus; field checks, then the codec,
for MAVLink).
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from px4_bridge import convert
from schemas import (
    ArmCommand,
    ArmJoints,
    CommandRef,
    ModeCommand,
    RobotModel,
    Setpoint,
    VehiclePose,
    VehicleStatus,
    WorldDescription,
    decode,
    encode,
)
from schemas.bus import Bus, Publisher, Received
from schemas.fields import MessageError
from schemas.messages import SCHEMA_VERSION, Header
from schemas.runtime import StopSignal
from schemas.vehicle_limits import ARM_JOINTS, ARM_PITCH_RANGE_RAD, WRIST_RANGE_RAD
from sim_host.gate import CommandGate
from sim_host.mavlink import arm_array, px4
from sim_host.refusal import Refusal

ROLE = "px4-bridge"
log = logging.getLogger("px4_bridge")
PX4_LOST_S = 3.0  # no heartbeat for this long: the autopilot's link is down (MAVSDK's own limit)
MAX_WAIT_S = 0.05  # the loop's longest sleep (it wakes for MAVLink, commands and what is due)
ACK_TIMEOUT_S = 1.5  # MAVSDK waits 0.5 s and resends three times
MIN_SEND_INTERVAL_S = 0.01  # new setpoints go to PX4 as they come, at most 100 a second
ENGAGE_EVERY_S = 1.0  # OFFBOARD asked for at most this often until PX4 shows it
ENGAGE_AFTER_S = 0.3  # ... and only once the setpoints have streamed to PX4 this long
ARM_EVERY_S = 0.1  # a changed arm command goes to PX4 at most this often
ARM_RANGES_RAD = ((-math.pi, math.pi), ARM_PITCH_RANGE_RAD, WRIST_RANGE_RAD)  # arm_yaw turns freely
POSE_STREAMS = (mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION)
LANDED_STATE_RATE_HZ = 5.0  # EXTENDED_SYS_STATE, asked for too
# The bridge's own heartbeat, as a companion computer's: PX4 then knows its offboard peer is there.
HEARTBEAT = mavlink.MAVLink_heartbeat_message(
    mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, mavlink.MAV_STATE_ACTIVE, 3
)
ROTORS_UNKNOWN = (0.0,) * 6  # vehicle/status' rotor speeds: PX4 does not send them as rad/s
COMMAND_KEYS = (Setpoint.KEY, ModeCommand.KEY, ArmCommand.KEY)


@dataclass(frozen=True, slots=True)
class BridgeConfig:
    px4_url: str = "udpin://0.0.0.0:14540"  # where PX4 SITL sends its offboard-API link
    setpoint_rate_hz: float = 20.0
    # LOCAL_POSITION_NED and ATTITUDE_QUATERNION asked of PX4: vehicle/pose's rate. Each waits for the
    # next one, so this sets most of the command → pose delay; 50 Hz suits a 921,600 baud serial link.
    telemetry_rate_hz: float = 50.0
    operator_timeout_s: float = 0.5  # no setpoint for this long: stop streaming (PX4 then fails safe)
    status_rate_hz: float = 10.0
    max_command_age_s: float = 0.5  # the sim's default: older commands are refused as stale


@dataclass(slots=True)
class Pending:
    """A command sent to PX4, waiting for its COMMAND_ACK."""

    key: str
    what: str
    sent_s: float


@dataclass(slots=True)
class Counts:
    accepted: dict[str, int] = field(default_factory=lambda: dict.fromkeys(COMMAND_KEYS, 0))
    refused: dict[str, int] = field(default_factory=lambda: dict.fromkeys(COMMAND_KEYS, 0))
    bad_mavlink: int = 0
    last_rejection: str = ""


class Bridge:
    def __init__(
        self, bus: Bus, connection: Any, config: BridgeConfig, model: RobotModel, world: WorldDescription
    ) -> None:
        self.bus, self.px4, self.config = bus, connection, config
        self.gate = CommandGate(config.max_command_age_s)
        self.setpoints = bus.inbox(Setpoint, capacity=4096, stamp_arrival=True)
        self.modes = bus.inbox(ModeCommand, capacity=256, stamp_arrival=True)
        self.arm_commands = bus.inbox(ArmCommand, capacity=4096, stamp_arrival=True)
        self._from_px4: deque[mavlink.MAVLink_message] = deque(maxlen=4096)
        self.pose_out = bus.publisher(VehiclePose)
        self.joints_out = bus.publisher(ArmJoints)
        self.status_out = bus.publisher(VehicleStatus)
        bus.serve(RobotModel, model)
        bus.serve(WorldDescription, world)
        self.counts = Counts()
        self.flight = convert.Flight("disarmed", False, False, "unknown")
        self.landed_state = mavlink.MAV_LANDED_STATE_UNDEFINED
        self.attitude: convert.Attitude | None = None
        self.boot_ms = 0
        self.heard_s = -math.inf  # PX4's last heartbeat (monotonic)
        self.setpoint: Received[Setpoint] | None = None
        self.reflects: CommandRef | None = None  # the newest setpoint streamed to PX4
        self.streaming_since_s: float | None = None
        self.blocked = ""  # why setpoints are refused until 'resume'
        self.pending: dict[int, Pending] = {}
        self.arm_wanted: Received[ArmCommand] | None = None
        self.arm_ref: CommandRef | None = None  # the newest cmd/arm sent to PX4
        self.arm_sent: tuple[tuple[float, ...], bool] | None = None
        self.px4_text = ""  # PX4's newest STATUSTEXT (why it refused a command, mostly)
        self._sent_s = -math.inf  # when a setpoint last went to PX4 (monotonic)
        self._due = {"setpoint": 0.0, "status": 0.0, "heartbeat": 0.0, "engage": 0.0, "arm": 0.0}
        self._header_check = Header(0, 0, bus.host_id, SCHEMA_VERSION, bus.epoch_ns)

    # --- the loop ---

    def run(self, stop: StopSignal) -> None:
        """Wait for PX4's first heartbeat, then come online on the bus (the ground hosts then know
        a vehicle is there) and bridge until stopped. A thread reads MAVLink; it and the bus's
        inboxes ring one doorbell, so the loop wakes for whatever comes first."""
        reader = threading.Thread(target=self._read_px4, args=(stop,), name="mavlink-read", daemon=True)
        reader.start()
        try:
            log.info("waiting for PX4's heartbeat on %s", self.config.px4_url)
            while not stop.is_set() and self.heard_s == -math.inf:
                self.bus.wait_for_messages(MAX_WAIT_S)
                self.take_px4()
            self.bus.announce()
            log.info("bridging PX4 at %s to the bus as %s", self.config.px4_url, ROLE)
            while not stop.is_set():
                self.bus.wait_for_messages(self._sleep_s())
                self.pass_once()
        finally:
            stop.set()
            reader.join(timeout=2.0)

    def pass_once(self) -> None:
        """What a wake-up does: PX4's messages in, the bus's commands in, what is due out."""
        self.take_px4()
        self.take_commands()
        now_s = time.monotonic()
        self.stream(now_s)
        self.expire_acks(now_s)
        if now_s >= self._due["status"]:
            self._due["status"] = now_s + 1.0 / self.config.status_rate_hz
            self.publish_status()
        if now_s >= self._due["heartbeat"]:
            self._due["heartbeat"] = now_s + 1.0
            self.send(HEARTBEAT)

    def _sleep_s(self) -> float:
        """Until the next thing due: the status, the heartbeat, the setpoint's keep-alive (while
        streaming); at most MAX_WAIT_S (commands waiting for an answer expire on that beat)."""
        due = [self._due["status"], self._due["heartbeat"]]
        if self.streaming_since_s is not None:
            due.append(self._due["setpoint"])
        return max(0.0, min(min(due) - time.monotonic(), MAX_WAIT_S))

    def send(self, message: mavlink.MAVLink_message) -> None:
        try:
            self.px4.mav.send(message)
        except OSError as error:  # no peer yet (udpin before PX4's first datagram), or a lost link
            log.debug("MAVLink send failed: %s", error)

    def _read_px4(self, stop: StopSignal) -> None:
        """The reader thread: each MAVLink message from PX4 queued for the loop, which it wakes."""
        while not stop.is_set():
            message = self.px4.recv_match(blocking=True, timeout=MAX_WAIT_S)
            if message is not None:
                self._from_px4.append(message)
                self.bus.doorbell.set()

    def take_px4(self) -> None:
        while self._from_px4:
            message = self._from_px4.popleft()
            try:
                self.on_mavlink(message)
            except Exception as error:  # a field no check foresaw: dropped, counted, never acted on
                self._bad_mavlink(f"{message.get_type()}: {error!r}")

    def _bad_mavlink(self, why: str) -> None:
        self.counts.bad_mavlink += 1
        if self.counts.bad_mavlink <= 10 or self.counts.bad_mavlink % 100 == 0:
            log.warning("MAVLink from PX4 dropped (#%d): %s", self.counts.bad_mavlink, why)

    def on_mavlink(self, message: mavlink.MAVLink_message) -> None:
        kind = message.get_type()
        if kind == "BAD_DATA" or kind.startswith("UNKNOWN"):
            self._bad_mavlink(kind)
            return
        if message.get_srcSystem() != px4.SYSTEM_ID or message.get_srcComponent() != px4.COMPONENT_ID:
            return  # another component's (a camera, a gimbal) or a ground station's
        if kind == "HEARTBEAT":
            self.on_heartbeat(message)
        elif kind == "EXTENDED_SYS_STATE":
            self.landed_state = message.landed_state
        elif kind == "ATTITUDE_QUATERNION":
            attitude = convert.attitude(message)
            if isinstance(attitude, str):
                self._bad_mavlink(attitude)
            else:
                self.attitude = attitude
        elif kind == "LOCAL_POSITION_NED":
            self.publish_pose(message)
        elif kind == "COMMAND_ACK":
            self.on_ack(message)
        elif kind == "DEBUG_FLOAT_ARRAY" and arm_array.is_arm(message.name):
            self.publish_joints(message)
        elif kind == "STATUSTEXT":
            log.info("PX4: %s", message.text)
            self.px4_text = str(message.text)

    def on_heartbeat(self, message: mavlink.MAVLink_message) -> None:
        first = self.heard_s == -math.inf
        self.heard_s = time.monotonic()
        if first:
            log.info("PX4 found (system %d): asking for its streams", message.get_srcSystem())
            rates_hz = dict.fromkeys(POSE_STREAMS, self.config.telemetry_rate_hz)
            rates_hz[mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE] = LANDED_STATE_RATE_HZ
            for message_id, rate_hz in rates_hz.items():
                interval_us = 1e6 / rate_hz
                self.send(
                    convert.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, float(message_id), interval_us)
                )
        before = self.flight
        self.flight = convert.flight(message, self.landed_state)
        if self.flight != before:
            log.info(
                "PX4 %s: %s",
                self.flight.px4_mode,
                self.flight.mode + (" (offboard)" if self.flight.offboard else ""),
            )
            if before.offboard and not self.flight.offboard and self.flight.armed and not self.blocked:
                self.blocked = f"PX4 left OFFBOARD for {self.flight.px4_mode}"
                log.warning("setpoints blocked: %s; send 'resume' to re-engage", self.blocked)
            self.publish_status()

    def publish_pose(self, local: mavlink.MAVLink_message) -> None:
        if self.attitude is None:
            return
        self.boot_ms = local.time_boot_ms
        self._publish_checked(
            self.pose_out, convert.pose(local, self.attitude, self.reflects), "LOCAL_POSITION_NED"
        )

    def publish_joints(self, array: mavlink.MAVLink_message) -> None:
        """The arm's DEBUG_FLOAT_ARRAY 'arm' (sim_host/mavlink/arm_array.py) as arm/joints."""
        state = arm_array.unpack(list(array.data))
        if isinstance(state, str):
            self._bad_mavlink(state)
            return
        body = ArmJoints(
            state.positions_rad, state.velocities_rps, state.gripper_opening_m, state.finger_positions_m,
            state.gripper_closed, array.time_usec * 1e-6, self.arm_ref,
        )  # fmt: skip
        self._publish_checked(self.joints_out, body, "DEBUG_FLOAT_ARRAY 'arm'")

    def _publish_checked(self, publisher: Publisher[Any], body: Any, source: str) -> None:
        """Publish what the codec's own checks pass: it is decoded as a receiver would decode it."""
        try:
            decode(type(body), encode(body, self._header_check), type(body).KEY)
        except MessageError as error:
            self._bad_mavlink(f"{source} as {type(body).KEY}: {error}")
            return
        publisher.publish(body)

    # --- commands from the bus ---

    def take_commands(self) -> None:
        for request in self.modes.drain():
            self.on_mode(request)
        for setpoint in self.setpoints.drain():
            refusal = self._gate(Setpoint.KEY, setpoint) or self._setpoint_refusal()
            if self._settle(Setpoint.KEY, setpoint, refusal):
                self.setpoint = setpoint
        for command in self.arm_commands.drain():
            refusal = self._gate(ArmCommand.KEY, command) or _joint_refusal(command.body.joint_positions_rad)
            if self._settle(ArmCommand.KEY, command, refusal):
                self.arm_wanted = command

    def _gate(self, key: str, message: Received[Any]) -> Refusal | None:
        silent_s = time.monotonic() - self.heard_s
        if silent_s > PX4_LOST_S:
            return Refusal(f"no heartbeat from PX4 for {silent_s:.1f} s: the link to the autopilot is down")
        return self.gate.check(key, message.header, message.received_ns)

    def _setpoint_refusal(self) -> Refusal | None:
        if self.blocked:
            return Refusal(
                f"setpoints blocked: {self.blocked} ({self.flight.mode}); send 'resume' to re-engage"
            )
        if self.flight.mode in ("disarmed", "landing"):
            return Refusal(f"vehicle is {self.flight.mode}")
        return None

    def _settle(self, key: str, message: Received[Any], refusal: Refusal | None) -> bool:
        if refusal is not None:
            self._refused(key, refusal.text(key))
            return False
        self.gate.take(key, message.header)
        if key != ModeCommand.KEY:  # a mode request counts once PX4 has answered it
            self.counts.accepted[key] += 1
        return True

    def _refused(self, key: str, text: str) -> None:
        self.counts.refused[key] += 1
        self.counts.last_rejection = text
        if self.counts.refused[key] <= 10 or self.counts.refused[key] % 100 == 0:
            log.warning("refused #%d on %s: %s", self.counts.refused[key], key, text)

    def on_mode(self, request: Received[ModeCommand]) -> None:
        if not self._settle(ModeCommand.KEY, request, self._gate(ModeCommand.KEY, request)):
            return
        what = request.body.request
        if what == "resume":
            if not self.blocked:
                self._refused(
                    ModeCommand.KEY,
                    Refusal("resume: nothing to resume (setpoints not blocked)").text(ModeCommand.KEY),
                )
                return
            self.blocked = ""
            self.counts.accepted[ModeCommand.KEY] += 1
            return
        if what in ("hold", "land"):
            self.blocked = "pilot hold" if what == "hold" else "landing"
        message = convert.mode_request(what)
        assert message is not None
        self.pending[message.command] = Pending(ModeCommand.KEY, what, time.monotonic())
        self.send(message)

    def on_ack(self, ack: mavlink.MAVLink_message) -> None:
        pending = self.pending.pop(ack.command, None)
        if pending is None:
            return
        if ack.result == mavlink.MAV_RESULT_ACCEPTED:
            self.counts.accepted[pending.key] += 1
            return
        result = convert.RESULTS.get(ack.result, f"result {ack.result}")
        said = self.px4_text
        self._refused(
            pending.key,
            Refusal(f"{pending.what}: PX4 {result} it" + (f" ({said})" if said else "")).text(pending.key),
        )

    def expire_acks(self, now_s: float) -> None:
        for number, pending in list(self.pending.items()):
            if now_s - pending.sent_s > ACK_TIMEOUT_S:
                del self.pending[number]
                self._refused(
                    pending.key,
                    Refusal(f"{pending.what}: PX4 did not answer in {ACK_TIMEOUT_S} s").text(pending.key),
                )

    # --- to PX4 ---

    def stream(self, now_s: float) -> None:
        """Setpoints at the stream rate while the operator's are live; OFFBOARD once they stream."""
        setpoint = self.setpoint
        live = (
            setpoint is not None
            and time.time_ns() - setpoint.received_ns < self.config.operator_timeout_s * 1e9
        )
        if not live or self.blocked or setpoint is None:
            if self.streaming_since_s is not None:
                log.warning("setpoints stopped (operator silent or blocked): not streaming; PX4 fails safe")
            self.streaming_since_s = None
            return
        header = setpoint.header
        new = self.reflects is None or (self.reflects.seq, self.reflects.source) != (
            header.seq,
            header.source,
        )
        if (new and now_s >= self._sent_s + MIN_SEND_INTERVAL_S) or now_s >= self._due["setpoint"]:
            # a new setpoint goes at once; the newest again at the stream rate (PX4's keep-alive)
            self._sent_s, self._due["setpoint"] = now_s, now_s + 1.0 / self.config.setpoint_rate_hz
            self.send(convert.position_target(setpoint.body, self.boot_ms))
            if new:
                self.reflects = CommandRef(
                    header.seq, header.stamp_ns, header.source, time.time_ns(), setpoint.received_ns
                )
            if self.streaming_since_s is None:
                self.streaming_since_s = now_s
        flight = self.flight
        engage = flight.armed and not flight.offboard and flight.mode in ("armed", "flying")
        streamed_s = now_s - (self.streaming_since_s or now_s)
        if engage and streamed_s >= ENGAGE_AFTER_S and now_s >= self._due["engage"]:
            self._due["engage"] = now_s + ENGAGE_EVERY_S
            log.info("setpoints streaming: asking PX4 for OFFBOARD")
            self.send(convert.set_mode(px4.MAIN_OFFBOARD))
        self.send_arm(now_s)

    def send_arm(self, now_s: float) -> None:
        wanted = self.arm_wanted
        if wanted is None or now_s < self._due["arm"]:
            return
        joints, closed = tuple(wanted.body.joint_positions_rad), wanted.body.gripper_closed
        if self.arm_sent is not None and self.arm_sent == (joints, closed):
            return
        self._due["arm"] = now_s + ARM_EVERY_S
        if self.arm_sent is None or self.arm_sent[0] != joints:
            normalised = [
                2 * (j - low) / (high - low) - 1
                for j, (low, high) in zip(joints, ARM_RANGES_RAD, strict=True)
            ]
            self.pending[mavlink.MAV_CMD_DO_SET_ACTUATOR] = Pending(ArmCommand.KEY, "arm joints", now_s)
            unused = (math.nan,) * 3  # param4..6; param7 0: actuator set 0, whose first three are the joints
            self.send(convert.command(mavlink.MAV_CMD_DO_SET_ACTUATOR, *normalised, *unused, 0.0))
        if self.arm_sent is None or self.arm_sent[1] != closed:
            self.pending[mavlink.MAV_CMD_DO_GRIPPER] = Pending(ArmCommand.KEY, "gripper", now_s)
            self.send(convert.command(mavlink.MAV_CMD_DO_GRIPPER, 1.0, 1.0 if closed else 0.0))
        self.arm_sent = (joints, closed)
        header = wanted.header
        self.arm_ref = CommandRef(
            header.seq, header.stamp_ns, header.source, time.time_ns(), wanted.received_ns
        )

    # --- status ---

    def publish_status(self) -> None:
        flight, counts = self.flight, self.counts
        rejected = {key: self.inbox(key).stats.rejected + counts.refused[key] for key in COMMAND_KEYS}
        failsafe = "none"
        if self.blocked.startswith("PX4 left OFFBOARD"):
            failsafe = "land" if flight.mode == "landing" else "hold"
        last_seq = self.setpoint.header.seq if self.setpoint else -1
        status = VehicleStatus(
            flight.mode, flight.armed, flight.offboard, failsafe, self.blocked[:200], "", ROTORS_UNKNOWN,
            last_seq, dict(counts.accepted), rejected, counts.last_rejection[:500], 0, 0.0,
            self.boot_ms * 1e-3,
        )  # fmt: skip
        self.status_out.publish(status)

    def inbox(self, key: str) -> Any:
        return {Setpoint.KEY: self.setpoints, ModeCommand.KEY: self.modes, ArmCommand.KEY: self.arm_commands}[
            key
        ]


def _joint_refusal(targets_rad: tuple[float, ...]) -> Refusal | None:
    """A joint target outside its range (sent on, it could not be said as -1..1 of it), or None."""
    for index, (name, value, (low, high)) in enumerate(
        zip(ARM_JOINTS, targets_rad, ARM_RANGES_RAD, strict=True)
    ):
        if not low <= value <= high:
            return Refusal(
                f"{name} target {value:.3f} rad is outside [{low:.3f}, {high:.3f}] rad",
                f"joint_positions_rad[{index}]",
            )
    return None
