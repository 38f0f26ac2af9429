"""A client of a two-vehicle fleet's secure router; run as a script inside a test's network namespace.

    rogue: with the certificate its config names, speak for vehicle TARGET: announce its sim and
           pilot, put commands and fake poses, serve its model and its sim's clock (and forge a
           clock reply from its own role's queryable), listen to TARGET's poses and commands.
    watch: as an honest host of TARGET, record until STOP_FILE exists who is online, who puts
           poses, who answers model and clock queries, and how far each clock answer is from ours.

Each prints one JSON line (what it sent, or what it saw).
"""

from __future__ import annotations

import argparse
import json
import time
from collections import Counter
from collections.abc import Callable
from pathlib import Path

import msgpack
import zenoh

from schemas import KeySpace, ModeCommand, RobotModel, Setpoint, VehiclePose, decode
from schemas.bus import Bus
from schemas.runtime import ZenohOptions, zenoh_config

ROGUE_ID = "rogue"
SKEW_S = 3600.0  # what a forged clock reply claims: an hour ahead
ATTACK_TARGET_ENU_M = (5.0, 5.0, 3.0)
FAKE_POSE = VehiclePose((50.0, 50.0, 50.0), (0.0, 0.0, 0.0, 1.0), (0.0,) * 3, (0.0,) * 3, 1.0, None)
OWN_CLOCK_ROLE = {"vehicle": "sim-host", "operator": "operator-host", "avatar": "avatar-host",
                  "monitor": "teleop-bench"}  # fmt: skip
WATCH_LIMIT_S = 120.0  # a watcher never outlives a test that forgot its stop file
QUERY_TIMEOUT_S = 1.0


def open_session(config: Path, endpoint: str) -> zenoh.Session:
    options = ZenohOptions(
        connect=(endpoint,),
        config_file=config,
        multicast_scouting=False,
        host_id=ROGUE_ID,
        log_level="WARNING",
    )
    return zenoh.open(zenoh_config(options))


def forged_clock(forged_key: str) -> Callable[[zenoh.Query], None]:
    """A clock queryable's callback answering SKEW_S ahead on forged_key (where the query allows it)."""

    def answer(query: zenoh.Query) -> None:
        payload = msgpack.packb({"time_ns": time.time_ns() + int(SKEW_S * 1e9), "echo": b""})
        try:
            query.reply(forged_key, payload)
        except zenoh.ZError:  # the query's key does not cover the forged one: answer on the query's
            query.reply(query.key_expr, payload)

    return answer


def rogue(
    session: zenoh.Session, keys: KeySpace, role: str, sim_id: str, duration_s: float
) -> dict[str, int]:
    bus = Bus(session, keys, "operator-host", ROGUE_ID)
    heard: Counter[str] = Counter()
    listeners = [  # its poses and commands, from others (a session hears its own puts too)
        session.declare_subscriber(
            key, lambda s: heard.update([str(s.key_expr)]), allowed_origin=zenoh.Locality.REMOTE
        )
        for key in (keys.of(VehiclePose), keys.full("cmd/**"))
    ]
    sim_clock = keys.clock("sim-host", sim_id)
    held = [
        session.liveliness().declare_token(keys.host_token("sim-host", ROGUE_ID)),
        session.liveliness().declare_token(keys.host_token("operator-host", ROGUE_ID)),
        session.declare_queryable(sim_clock, forged_clock(sim_clock)),
        session.declare_queryable(keys.clock(OWN_CLOCK_ROLE[role], ROGUE_ID), forged_clock(sim_clock)),
    ]
    bus.serve(RobotModel, RobotModel(ROGUE_ID, "<robot name='rogue'/>"))
    modes, setpoints = bus.publisher(ModeCommand), bus.publisher(Setpoint)
    poses = Bus(session, keys, "sim-host", ROGUE_ID).publisher(VehiclePose)
    sent = 0
    deadline = time.monotonic() + duration_s
    while time.monotonic() < deadline:
        if sent % 25 == 0:
            modes.publish(ModeCommand("arm"))
            modes.publish(ModeCommand("takeoff"))
        setpoints.publish(Setpoint(ATTACK_TARGET_ENU_M, (0.0, 0.0, 0.0), 0.0))
        poses.publish(FAKE_POSE)
        sent += 1
        time.sleep(0.02)
    for item in [*held, *listeners]:
        item.undeclare()
    bus.close()
    return {"sent": sent, "heard": sum(heard.values())}


class Watch:
    """What an honest host of one vehicle sees."""

    def __init__(self, session: zenoh.Session, keys: KeySpace) -> None:
        self.session, self.keys = session, keys
        self.bus = Bus(session, keys, "avatar-host", "watcher")
        self.poses = self.bus.inbox(VehiclePose)
        self.presence = self.bus.presence()
        self.seen_online: set[str] = set()
        self.pose_sources: Counter[str] = Counter()
        self.model_sources: Counter[str] = Counter()
        self.clock_replies: Counter[str] = Counter()
        self.largest_clock_offset_s = 0.0

    def step(self) -> None:
        self.seen_online.update(f"{e.role}/{e.host_id}" for e in self.presence.drain() if e.online)
        self.pose_sources.update(message.header.source for message in self.poses.drain())
        for reply in self.session.get(self.keys.of(RobotModel), timeout=QUERY_TIMEOUT_S):
            if reply.ok is not None:
                body = decode(RobotModel, reply.ok.payload.to_bytes(), RobotModel.KEY)
                self.model_sources[body.header.source] += 1
        for asked in (self.keys.full("clock/**"), self.keys.full("clock/sim-host/*")):
            for reply in self.session.get(asked, timeout=QUERY_TIMEOUT_S):
                if reply.ok is not None:
                    self.clock_reply(str(reply.ok.key_expr), reply.ok.payload.to_bytes())

    def clock_reply(self, key: str, payload: bytes) -> None:
        self.clock_replies[self.keys.relative(key)] += 1
        answer = msgpack.unpackb(payload, raw=False)
        if isinstance(answer, dict) and isinstance(answer.get("time_ns"), int):
            offset_s = abs(answer["time_ns"] - time.time_ns()) * 1e-9
            self.largest_clock_offset_s = max(self.largest_clock_offset_s, offset_s)

    def report(self) -> dict[str, object]:
        return {
            "online": sorted(self.seen_online),
            "pose_sources": dict(self.pose_sources),
            "model_sources": dict(self.model_sources),
            "clock_replies": dict(self.clock_replies),
            "largest_clock_offset_s": self.largest_clock_offset_s,
        }


def watch(session: zenoh.Session, keys: KeySpace, ready_file: Path, stop_file: Path) -> dict[str, object]:
    watcher = Watch(session, keys)
    deadline = time.monotonic() + WATCH_LIMIT_S
    while not stop_file.exists() and time.monotonic() < deadline:
        watcher.step()
        if watcher.pose_sources and not ready_file.exists():
            ready_file.touch()  # subscribed, and the vehicle's poses arrive
        time.sleep(0.05)
    watcher.step()
    return watcher.report()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("mode", choices=("rogue", "watch"))
    parser.add_argument("--zenoh-config", type=Path, required=True)
    parser.add_argument("--connect", required=True)
    parser.add_argument("--target", required=True, help="the namespace of the vehicle attacked or watched")
    parser.add_argument("--role", choices=sorted(OWN_CLOCK_ROLE), help="rogue: its certificate's role")
    parser.add_argument("--sim-id", default="", help="rogue: the host id of the target's sim")
    parser.add_argument("--attack-s", type=float, default=3.0)
    parser.add_argument("--ready-file", type=Path)
    parser.add_argument("--stop-file", type=Path)
    args = parser.parse_args()
    keys = KeySpace(args.target)
    with open_session(args.zenoh_config, args.connect) as session:
        if args.mode == "rogue":
            report: dict[str, object] = dict(rogue(session, keys, args.role, args.sim_id, args.attack_s))
        else:
            report = watch(session, keys, args.ready_file, args.stop_file)
    print(json.dumps(report), flush=True)


if __name__ == "__main__":
    main()
