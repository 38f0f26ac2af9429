"""avatar-host: rebuilds the robot's scene from the state stream and logs it to Rerun."""

from __future__ import annotations

import argparse
import logging
import sys
import time
from collections.abc import Sequence
from pathlib import Path

import rerun as rr

from avatar_host import scene
from avatar_host.latency import DelayStats, format_summary
from schemas import ArmJoints, VehiclePose, VehicleStatus
from schemas.bus import Bus
from schemas.cli import (
    StopSignal,
    add_common_arguments,
    keyspace,
    open_session,
    options_from,
    run_host,
    setup_logging,
)

ROLE = "avatar-host"
APPLICATION_ID = "aerial-avatar"
IDLE_WAKE_S = 0.05  # with no message, wake this often to log presence and notice a stop
log = logging.getLogger("avatar_host")


def open_recording(save: Path | None, spawn: bool, viewer_urls: Sequence[str]) -> rr.RecordingStream:
    """A recording stream with every sink asked for (live viewer and file at once)."""
    rec = rr.RecordingStream(APPLICATION_ID)
    sinks: list[rr.FileSink | rr.GrpcSink] = []
    if spawn:
        rr.spawn(connect=False)
        sinks.append(rr.GrpcSink())
    sinks.extend(rr.GrpcSink(url) for url in viewer_urls)
    if save is not None:
        save.parent.mkdir(parents=True, exist_ok=True)
        sinks.append(rr.FileSink(str(save)))
    rec.set_sinks(*sinks)
    return rec


class AvatarHost:
    def __init__(self, bus: Bus, rec: rr.RecordingStream) -> None:
        self.bus = bus
        self.rec = rec
        # Arrival-stamped inboxes: the delay logged is publish → arrival here, and the loop sleeps
        # on the bus's doorbell instead of polling, so a message waits for nothing but the GIL.
        self.poses = bus.inbox(VehiclePose, stamp_arrival=True)
        self.joints = bus.inbox(ArmJoints, stamp_arrival=True)
        self.status = bus.inbox(VehicleStatus, capacity=1024, stamp_arrival=True)
        self.presence = bus.presence()
        self.delays = {key: DelayStats() for key in (VehiclePose.KEY, ArmJoints.KEY, VehicleStatus.KEY)}
        self.vehicle_mode = ""

    def poll(self) -> int:
        """Log everything waiting now; returns how many messages were handled."""
        rec = self.rec
        for event in self.presence.drain():
            text = f"{event.role} {event.host_id} {'online' if event.online else 'offline'}"
            log.info("%s", text)
            scene.log_event(rec, time.time_ns(), text, "INFO" if event.online else "WARN")
        handled = 0
        for pose in self.poses.drain():
            scene.log_pose(rec, pose)
            self.delays[VehiclePose.KEY].add(pose.delay_ns)
            handled += 1
        for joints in self.joints.drain():
            scene.log_joints(rec, joints)
            self.delays[ArmJoints.KEY].add(joints.delay_ns)
            handled += 1
        for status in self.status.drain():
            scene.log_status(rec, status, self.vehicle_mode)
            if status.body.mode != self.vehicle_mode:
                log.info("vehicle mode: %s", status.body.mode)
                self.vehicle_mode = status.body.mode
            self.delays[VehicleStatus.KEY].add(status.delay_ns)
            handled += 1
        return handled

    def run(self, stop: StopSignal) -> None:
        scene.log_static_scene(self.rec)
        self.bus.announce()
        log.info("running")
        while not stop.is_set():
            self.bus.wait_for_messages(IDLE_WAKE_S)
            self.poll()
        self.poll()
        for key, stats in self.delays.items():
            log.info("%s", format_summary(key, stats.summary_ms()))
        for inbox in (self.poses, self.joints, self.status):
            counts = inbox.stats
            log.info(
                "%s: accepted %d, rejected %d, sequence gaps %d",
                inbox.key,
                counts.accepted,
                counts.rejected,
                counts.gaps,
            )


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="avatar-host",
        description="The robot's avatar: subscribes vehicle/pose, arm/joints, vehicle/status and "
        "logs the scene and per-key delays to Rerun. Give at least one of --save, --spawn, or "
        "--connect with a viewer URL.",
    )
    parser.add_argument(
        "--save",
        type=Path,
        default=None,
        metavar="FILE.rrd",
        help="write the recording to this file (every state message is kept)",
    )
    parser.add_argument(
        "--spawn",
        action="store_true",
        help="start the native Rerun viewer on this machine and stream to it",
    )
    add_common_arguments(
        parser,
        ROLE,
        connect_help="a Zenoh endpoint (tcp/192.168.1.10:7447) to connect to, or a Rerun viewer URL "
        "(rerun+http://127.0.0.1:9876/proxy) to stream to; tell them apart by '://' (repeatable)",
    )
    return parser


def split_connect(targets: Sequence[str]) -> tuple[list[str], list[str]]:
    """Zenoh endpoints look like proto/address; Rerun viewer URLs have a scheme (rerun+http://)."""
    viewers = [target for target in targets if "://" in target]
    return [target for target in targets if "://" not in target], viewers


def main(args: argparse.Namespace) -> int:
    args.connect, viewer_urls = split_connect(args.connect)
    options = options_from(args)
    setup_logging(options.log_level)
    sys.setswitchinterval(0.0005)  # the arrival callback waits less for the GIL behind Rerun logging
    if args.save is None and not args.spawn and not viewer_urls:
        log.error("no Rerun sink: give --save FILE.rrd, --spawn or --connect rerun+http://HOST:PORT/proxy")
        return 2
    stop = StopSignal()
    rec = open_recording(args.save, args.spawn, viewer_urls)
    try:
        with open_session(options) as session:
            bus = Bus(session, keyspace(options), ROLE, options.host_id)
            AvatarHost(bus, rec).run(stop)
            bus.close()
    finally:
        rec.flush(timeout_sec=5.0)
        rec.disconnect()
    log.info("stopped")
    return 0


def cli(argv: Sequence[str] | None = None) -> None:
    run_host(main, build_parser(), argv)


if __name__ == "__main__":
    cli()
