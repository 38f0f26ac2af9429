"""avatar-host: rebuilds the robot and its world from the state stream and logs them to Rerun."""

from __future__ import annotations

import json
import logging
import time
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass
from datetime import timedelta
from pathlib import Path

import rerun as rr

from avatar_host import overlays
from avatar_host.blueprint import DEFAULT_ROBOT, blueprint
from avatar_host.columns import Columns
from avatar_host.latency import DelayStats, format_summary
from avatar_host.robot import ROOT_FRAME, RobotView, batch_base
from avatar_host.world import batch_objects, log_world
from schemas import (
    ArmCommand,
    ArmJoints,
    Header,
    RobotModel,
    Setpoint,
    VehiclePose,
    VehicleStatus,
    WorldDescription,
    WorldObjects,
)
from schemas.bus import Bus, Inbox, InboxStats, Received
from schemas.codec import M
from schemas.keys import VEHICLE_ROLES
from schemas.messages import STATE_TYPES
from schemas.runtime import StopSignal, freeze_heap

ROLE = "avatar-host"
APPLICATION_ID = "aerial-avatar"
IDLE_WAKE_S = 0.05  # with no message, wake this often for the freshness check and rates
FRESHNESS_PERIOD_S = 0.1
RATE_PERIOD_S = 1.0
TRAIL_PERIOD_S = 0.2
QUERY_TRIES = 5
QUERY_RETRY_S = 0.2
STATE_KEYS = tuple(message_type.KEY for message_type in STATE_TYPES)
# Rerun's batcher hands what was logged to the sinks this often; the file sink writes it at once
# (no buffering of its own), so a recording whose avatar is killed holds all but the last ~0.2 s.
# Each flush starts a new chunk per entity: a shorter period means a bigger file, not a slower loop.
RECORDING_FLUSH_PERIOD_S = 0.2
# The state streams are gathered as columns and sent past Rerun's batcher, straight to the sinks
# (see columns.py: the cost is per chunk sent). The scene (the vehicle's, the joints' and the
# objects' transforms, rows of one entity) goes once a sim tick's state is in: at the end of the
# loop pass that drew the tick's vehicle/pose and arm/joints (the same sim time; they may arrive in
# either order), or once its oldest row has waited LOG_WINDOW_S (a pose published alone, on the tick
# that applied a new setpoint; a tick's world/objects that came after its pose and joints). One
# chunk a tick, not one a message. The plots and delay series, which no one reads to the
# millisecond, go every PLOT_WINDOW_S: ~40 rows a chunk instead of one.
LOG_WINDOW_S = 0.001
PLOT_WINDOW_S = RECORDING_FLUSH_PERIOD_S  # as late as what goes through Rerun's batcher
log = logging.getLogger("avatar_host")


@dataclass(frozen=True, slots=True)
class AvatarConfig:
    stale_after_s: float = 0.5  # no state for this long: the avatar shows STALE (not the sim's command age)
    trail_points: int = 300
    query_timeout_s: float = 3.0
    stats_json: Path | None = None
    # 0: draw every message (the avatar that records). Above 0: wake at most this often and draw only
    # the newest pose, joints, objects and commands of what came meanwhile (every one is still
    # taken in, validated and counted; every status is handled, so no event is missed).
    draw_rate_hz: float = 0.0
    log_window_s: float = LOG_WINDOW_S
    plot_window_s: float = PLOT_WINDOW_S


def open_recording(save: Path | None, spawn: bool, viewer_urls: Sequence[str]) -> rr.RecordingStream:
    """A recording stream with every sink asked for (live viewers and a file at once)."""
    batching = rr.ChunkBatcherConfig(flush_tick=timedelta(seconds=RECORDING_FLUSH_PERIOD_S))
    rec = rr.RecordingStream(APPLICATION_ID, batcher_config=batching)
    sinks: list[rr.FileSink | rr.GrpcSink] = []
    if spawn:
        rr.spawn(connect=False)
        sinks.append(rr.GrpcSink())
    sinks.extend(rr.GrpcSink(url) for url in viewer_urls)  # --connect, and the web viewer's server
    if save is not None:
        save.parent.mkdir(parents=True, exist_ok=True)
        # No RRD footer: building it keeps an index entry per chunk in memory until the file is
        # closed (measured: about 15 MiB a minute at 200 Hz), so a long flight would grow without
        # bound. The file reads and plays the same; `rerun rrd optimize` adds a footer afterwards.
        sinks.append(rr.FileSink(str(save), write_footer=False))
    rec.set_sinks(*sinks, default_blueprint=blueprint())
    return rec


class AvatarHost:
    def __init__(self, bus: Bus, rec: rr.RecordingStream, config: AvatarConfig) -> None:
        self.bus = bus
        self.rec = rec
        self.config = config
        self.poses = bus.inbox(VehiclePose, stamp_arrival=True)
        self.joints = bus.inbox(ArmJoints, stamp_arrival=True)
        self.status = bus.inbox(VehicleStatus, capacity=1024, stamp_arrival=True)
        self.objects = bus.inbox(WorldObjects, capacity=4096, stamp_arrival=True)
        self.setpoints = bus.inbox(Setpoint, capacity=4096)
        self.arm_commands = bus.inbox(ArmCommand, capacity=4096)
        self.presence = bus.presence()
        self.robot: RobotView | None = None
        self.root_frame = ROOT_FRAME
        self.delays = {key: DelayStats() for key in STATE_KEYS}
        self.processing = DelayStats()
        self.counted = dict.fromkeys(STATE_KEYS, 0)
        self.reported_losses = dict.fromkeys(STATE_KEYS, (0, 0, 0))  # (gaps, missed, restarts) told so far
        self.vehicle_mode = ""
        self.failsafe = "none"
        self.rejected = 0  # the vehicle's total count of rejected messages, from its status
        self.rejection_reason: str | None = None  # while it rejects commands
        self.rejected_since_reason = 0
        self.recent_processing_ns: list[int] = []  # since the last rate period
        self.trail: deque[tuple[float, ...]] = deque(maxlen=config.trail_points)
        self.last_pose: VehiclePose | None = None
        self.last_pose_ns = 0
        self.stale = True
        self.next_freshness = self.next_rate = self.next_trail = 0.0
        self.scene = Columns(rec)  # the transforms the 3-D views draw
        self.plots = Columns(rec)  # the time series: plots and delays
        self.waiting_received_ns: list[int] = []  # arrival of each message whose scene rows wait
        # A tick's scene is in once its vehicle/pose and arm/joints (the same sim time) are drawn,
        # whichever came first; what waits for its partner goes after the window at the latest.
        self.drawn_sim_time_s: dict[str, float | None] = {VehiclePose.KEY: None, ArmJoints.KEY: None}
        self.complete_sim_time_s: float | None = None  # of the newest tick whose pose and joints are in
        self.tick_complete = False

    def state_inboxes(
        self,
    ) -> dict[str, Inbox[VehiclePose] | Inbox[ArmJoints] | Inbox[VehicleStatus] | Inbox[WorldObjects]]:
        return {
            VehiclePose.KEY: self.poses,
            ArmJoints.KEY: self.joints,
            VehicleStatus.KEY: self.status,
            WorldObjects.KEY: self.objects,
        }

    def event(self, text: str, level: str = "INFO") -> None:
        log.log(logging.WARNING if level == "WARN" else logging.INFO, "%s", text)
        overlays.log_event(self.rec, time.time_ns(), text, level)

    def _ask(self, message_type: type[M]) -> Received[M] | None:
        """Query with a few tries: a sim that has just come online may not have its answer routed yet."""
        for _ in range(QUERY_TRIES):
            answer = self.bus.query(message_type, self.config.query_timeout_s)
            if answer is not None:
                return answer
            time.sleep(QUERY_RETRY_S)
        return None

    def load_model_and_world(self) -> None:
        """Ask the sim for its model and world and draw them (again, after a restart)."""
        model = self._ask(RobotModel)
        if model is None:
            self.event("no answer to the vehicle/model query: the robot is drawn as soon as it comes", "WARN")
        else:
            if self.robot is not None:
                self.robot.close()
            self.robot = RobotView(self.rec, model.body.urdf_xml, model.body.name)
            if self.robot.tree.name != DEFAULT_ROBOT:
                self.rec.send_blueprint(blueprint(self.robot.tree.name))
            self.root_frame = self.robot.root_frame
            overlays.log_onboard_camera(self.rec, self.root_frame)
            self.event(f"robot model '{model.body.name}' received ({len(self.robot.link_names)} links)")
        world = self._ask(WorldDescription)
        if world is None:
            self.event("no answer to the world/description query", "WARN")
        else:
            log_world(self.rec, world.body)
            self.event(
                f"world '{world.body.name}' received ({len(world.body.bodies)} bodies, "
                f"{len(world.body.zones)} zones)"
            )

    def poll(self) -> int:
        """Log everything waiting now; returns how many messages were handled."""
        for change in self.presence.drain():
            self.event(
                f"{change.role} {change.host_id} {'online' if change.online else 'offline'}",
                "INFO" if change.online else "WARN",
            )
            if change.role in VEHICLE_ROLES and change.online:
                self.load_model_and_world()
        handled = self._log_poses() + self._log_joints() + self._log_status() + self._log_objects()
        self._log_commands()
        self._periodic(time.monotonic())
        return handled

    def flush_columns(self, force: bool = False, scene_now: bool = False) -> int:
        """Send the scene's rows when a tick's state is in or the oldest has waited its window (or
        now, if `scene_now`), the plots' when theirs has (or both now, if `force`). Each message's
        processing (taken in → its scene sent; a status, which draws none: → the end of the pass
        that took it in) is counted here. Returns the rows sent."""
        now_ns = time.monotonic_ns()
        sent = 0
        if force or self.plots.due(now_ns, self._ns(self.config.plot_window_s)):
            sent += self.plots.flush()
        scene_due = self.scene.due(now_ns, self._ns(self.config.log_window_s))
        if not (force or scene_now or scene_due or self.tick_complete or self.scene.rows == 0):
            return sent
        sent += self.scene.flush()
        self.tick_complete = False
        sent_ns = time.time_ns()
        for received_ns in self.waiting_received_ns:
            self.processing.add(sent_ns - received_ns)
            self.recent_processing_ns.append(sent_ns - received_ns)
        self.waiting_received_ns = []
        return sent

    def _wait_s(self) -> float:
        """How long the loop may sleep before waiting rows are due."""
        now_ns = time.monotonic_ns()
        scene_s = self.scene.wait_s(now_ns, self._ns(self.config.log_window_s), IDLE_WAKE_S)
        return self.plots.wait_s(now_ns, self._ns(self.config.plot_window_s), scene_s)

    @staticmethod
    def _ns(window_s: float) -> int:
        return int(window_s * 1e9)

    def _begin(self, key: str, header: Header) -> None:
        overlays.at_message(self.rec, key, header.stamp_ns, header.seq)

    def _done(self, key: str, message: Received[M], now_ns: int) -> None:
        """The message's last row (its delay), batched; counted."""
        header = message.header
        delay_ms = [message.delay_ns * 1e-6]
        self.plots.scalars(overlays.delay_entity(key), key, header.stamp_ns, header.seq, delay_ms, now_ns)
        self.delays[key].add(message.delay_ns)
        self.waiting_received_ns.append(message.received_ns)
        self.counted[key] += 1

    def _drawn(self, messages: list[Received[M]], key: str | None = None) -> list[Received[M]]:
        """What of a drained batch to draw: all of it, or its newest when the drawing is thinned
        (those left out still count in the key's rate)."""
        drawn = messages[-1:] if self.config.draw_rate_hz > 0 else messages
        if key is not None:
            self.counted[key] += len(messages) - len(drawn)
        return drawn

    def _log_poses(self) -> int:
        messages = self.poses.drain()
        now_ns = time.monotonic_ns()
        for message in self._drawn(messages, VehiclePose.KEY):
            batch_base(self.scene, message.header, message.body, self.root_frame, now_ns)
            overlays.batch_pose_plots(self.plots, message.header, message.body, now_ns)
            self._done(VehiclePose.KEY, message, now_ns)
            self._drawn_at(VehiclePose.KEY, message.body.sim_time_s)
        if messages:
            self.last_pose = messages[-1].body
            self.last_pose_ns = messages[-1].received_ns
        return len(messages)

    def _log_joints(self) -> int:
        messages = self.joints.drain()
        now_ns = time.monotonic_ns()
        for message in self._drawn(messages, ArmJoints.KEY):
            if self.robot is not None:
                self.robot.batch_joints(self.scene, message.header, message.body, now_ns)
            overlays.batch_joint_plots(self.plots, message.header, message.body, now_ns)
            self._done(ArmJoints.KEY, message, now_ns)
            self._drawn_at(ArmJoints.KEY, message.body.sim_time_s)
        return len(messages)

    def _drawn_at(self, key: str, sim_time_s: float) -> None:
        """A pose or joints of `sim_time_s` is in the scene: with its partner of that tick, the tick is."""
        self.drawn_sim_time_s[key] = sim_time_s
        if self.drawn_sim_time_s[VehiclePose.KEY] == self.drawn_sim_time_s[ArmJoints.KEY]:
            self.tick_complete, self.complete_sim_time_s = True, sim_time_s
            self.drawn_sim_time_s = dict.fromkeys(self.drawn_sim_time_s)  # the next tick's pair

    def _log_status(self) -> int:
        messages = self.status.drain()
        now_ns = time.monotonic_ns()
        for message in messages:
            self._done(VehicleStatus.KEY, message, now_ns)
            self._status_events(message.body)  # at once, at their own time
        return len(messages)

    def _status_events(self, status: VehicleStatus) -> None:
        if status.mode != self.vehicle_mode:
            self.event(f"vehicle mode: {self.vehicle_mode or '?'} → {status.mode}")
            self.vehicle_mode = status.mode
        if status.failsafe != self.failsafe:
            self.event(f"failsafe: {self.failsafe} → {status.failsafe}", "WARN")
            self.failsafe = status.failsafe
        self._rejection_events(status)

    def _rejection_events(self, status: VehicleStatus) -> None:
        """One event when the vehicle starts rejecting commands or gives a new reason, and one when
        a status brings no new rejection (with how many there were), not one per status."""
        total = sum(status.rejected.values())
        new = total - self.rejected if total >= self.rejected else total  # a restarted sim counts from 0
        self.rejected = total
        if new > 0:
            if status.last_rejection != self.rejection_reason:
                self.event(f"vehicle rejects commands: {status.last_rejection}", "WARN")
                self.rejection_reason, self.rejected_since_reason = status.last_rejection, 0
            self.rejected_since_reason += new
        elif self.rejection_reason is not None:
            self.event(
                f"vehicle accepts commands again ({self.rejected_since_reason} rejected: "
                f"{self.rejection_reason})"
            )
            self.rejection_reason = None

    def _log_objects(self) -> int:
        messages = self.objects.drain()
        now_ns = time.monotonic_ns()
        for message in self._drawn(messages, WorldObjects.KEY):
            batch_objects(self.scene, message.header, message.body, now_ns)
            self._done(WorldObjects.KEY, message, now_ns)
            if message.body.sim_time_s == self.complete_sim_time_s:
                self.tick_complete = True  # they came after their tick's pose and joints
        return len(messages)

    def _log_commands(self) -> None:
        for setpoint in self._drawn(self.setpoints.drain()):
            self._begin(Setpoint.KEY, setpoint.header)
            overlays.log_setpoint(self.rec, setpoint.body)
            overlays.end_message(self.rec, Setpoint.KEY)
        for command in self._drawn(self.arm_commands.drain()):
            self._begin(ArmCommand.KEY, command.header)
            overlays.log_arm_command(self.rec, command.body)
            overlays.end_message(self.rec, ArmCommand.KEY)

    def _periodic(self, now: float) -> None:
        now_ns = time.time_ns()
        if now >= self.next_freshness and self.last_pose is not None:
            self.next_freshness = now + FRESHNESS_PERIOD_S
            age_s = (now_ns - self.last_pose_ns) * 1e-9
            stale = age_s > self.config.stale_after_s
            if stale != self.stale:
                self.event(
                    f"avatar {'STALE: no vehicle state for ' + f'{age_s:.1f} s' if stale else 'live again'}",
                    "WARN" if stale else "INFO",
                )
                self.stale = stale
            overlays.at_stamp(self.rec, now_ns)
            overlays.log_freshness(self.rec, self.last_pose.position_enu_m, stale, age_s)
        if now >= self.next_trail and self.last_pose is not None:
            self.next_trail = now + TRAIL_PERIOD_S
            self.trail.append(self.last_pose.position_enu_m)
            overlays.at_stamp(self.rec, now_ns)
            overlays.log_trail(self.rec, list(self.trail))
        if now >= self.next_rate:
            self.next_rate = now + RATE_PERIOD_S
            overlays.at_stamp(self.rec, now_ns)
            for key, inbox in self.state_inboxes().items():
                self.rec.log(overlays.rate_entity(key), rr.Scalars([self.counted[key] / RATE_PERIOD_S]))
                self.rec.log(overlays.gaps_entity(key), rr.Scalars([inbox.stats.gaps]))
                self.counted[key] = 0
                self._loss_events(key, inbox.stats)
            if self.recent_processing_ns:
                self.rec.log(
                    overlays.PROCESSING_PLOT, rr.Scalars(overlays.processing_ms(self.recent_processing_ns))
                )
                self.recent_processing_ns = []

    def _loss_events(self, key: str, stats: InboxStats) -> None:
        """An event when messages went missing (by seq, or as Zenoh detected) or the sim restarted."""
        gaps, missed, restarts = self.reported_losses[key]
        if stats.gaps > gaps or stats.missed > missed:
            self.event(
                f"{key}: {stats.gaps - gaps} lost by sequence, {stats.missed - missed} missed as Zenoh "
                f"detected (in all {stats.gaps} and {stats.missed})",
                "WARN",
            )
        if stats.restarts > restarts:
            self.event(f"{key}: the publisher restarted (a new epoch): its seqs start again, not a loss")
        self.reported_losses[key] = (stats.gaps, stats.missed, stats.restarts)

    def run(self, stop: StopSignal) -> None:
        overlays.log_series_styles(self.rec)
        self.bus.announce()
        log.info("running")
        freeze_heap()
        started_wall, started_cpu = time.monotonic(), time.process_time()
        period_s = 1.0 / self.config.draw_rate_hz if self.config.draw_rate_hz > 0 else 0.0
        while not stop.is_set():
            woken = time.monotonic()
            self.bus.wait_for_messages(self._wait_s())
            self.poll()
            self.flush_columns(scene_now=period_s > 0)  # a thinned avatar sleeps past the window
            if period_s:
                stop.wait(max(0.0, woken + period_s - time.monotonic()))
        self.poll()
        self.flush_columns(force=True)
        self.summarise(time.process_time() - started_cpu, time.monotonic() - started_wall)

    def summarise(self, cpu_s: float, wall_s: float) -> None:
        summary: dict[str, object] = {
            "cpu_share": cpu_s / max(wall_s, 1e-9),
            "wall_s": wall_s,
            "processing": self.processing.summary_ms(),
            "keys": {},
        }
        keys: dict[str, object] = {}
        for key, inbox in self.state_inboxes().items():
            stats = inbox.stats
            keys[key] = {
                **self.delays[key].summary_ms(),
                "accepted": stats.accepted,
                "rejected": stats.rejected,
                "gaps": stats.gaps,
                "missed": stats.missed,
                "restarts": stats.restarts,
                "overflowed": stats.overflowed,
            }
            log.info(
                "%s; accepted %d, rejected %d, sequence gaps %d, missed %d, restarts %d, overflowed %d",
                format_summary(key, self.delays[key].summary_ms()),
                stats.accepted,
                stats.rejected,
                stats.gaps,
                stats.missed,
                stats.restarts,
                stats.overflowed,
            )
        for commands in (self.setpoints, self.arm_commands):
            counts = commands.stats
            keys[commands.key] = {
                "accepted": counts.accepted,
                "rejected": counts.rejected,
                "gaps": counts.gaps,
                "restarts": counts.restarts,
                "overflowed": counts.overflowed,
            }
        summary["keys"] = keys
        log.info(
            "%s",
            format_summary(
                "avatar processing (taken in → its scene sent to the sinks)", self.processing.summary_ms()
            ),
        )
        log.info("CPU share %.1f %% of one core over %.1f s", 100 * cpu_s / max(wall_s, 1e-9), wall_s)
        if self.config.stats_json is not None:
            self.config.stats_json.write_text(json.dumps(summary, indent=2))
        if self.robot is not None:
            self.robot.close()
