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
from intruder import take_over
from watcher import Watch

from schemas import KeySpace, ModeCommand, RobotModel, Setpoint, VehiclePose, decode
from schemas.bus import Bus
from schemas.runtime import ZenohOptions, zenoh_config

ROGUE_ID = "rogue"
SKEW_S = 3600.0  # what a forged clock reply claims: an hour ahead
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
    sent = take_over(modes, setpoints, poses, duration_s)
    for item in [*held, *listeners]:
        item.undeclare()
    bus.close()
    return {"sent": sent, "heard": sum(heard.values())}


def model_and_clock_replies(
    session: zenoh.Session, keys: KeySpace, seen: Counter[str], clocks: Counter[str]
) -> float:
    """Ask for the model and the clocks: count who answers (the model's source, the clock key), and
    return the largest offset of a clock answer from our clock, s."""
    for reply in session.get(keys.of(RobotModel), timeout=QUERY_TIMEOUT_S):
        if reply.ok is not None:
            body = decode(RobotModel, reply.ok.payload.to_bytes(), RobotModel.KEY)
            seen[body.header.source] += 1
    largest_s = 0.0
    for asked in (keys.full("clock/**"), keys.full("clock/sim-host/*")):
        for reply in session.get(asked, timeout=QUERY_TIMEOUT_S):
            if reply.ok is not None:
                clocks[keys.relative(str(reply.ok.key_expr))] += 1
                largest_s = max(largest_s, clock_offset_s(reply.ok.payload.to_bytes()))
    return largest_s


def clock_offset_s(payload: bytes) -> float:
    answer = msgpack.unpackb(payload, raw=False)
    if isinstance(answer, dict) and isinstance(answer.get("time_ns"), int):
        return float(abs(answer["time_ns"] - time.time_ns()) * 1e-9)
    return 0.0


def watch(session: zenoh.Session, keys: KeySpace, ready_file: Path, stop_file: Path) -> dict[str, object]:
    """As an honest host of the vehicle (an avatar), until stop_file exists: who is online, who puts
    poses, who answers model and clock queries, and how far each clock answer is from ours."""
    seen = Watch(session, (VehiclePose,), keys=keys, role="avatar-host", host_id="watcher", presence=True)
    model_sources: Counter[str] = Counter()
    clock_replies: Counter[str] = Counter()
    largest_clock_offset_s = 0.0
    deadline = time.monotonic() + WATCH_LIMIT_S
    stopping = False
    while not stopping:
        stopping = stop_file.exists() or time.monotonic() >= deadline
        largest_s = model_and_clock_replies(session, keys, model_sources, clock_replies)
        largest_clock_offset_s = max(largest_clock_offset_s, largest_s)
        if seen.poses and not ready_file.exists():
            ready_file.touch()  # subscribed, and the vehicle's poses arrive
        if not stopping:
            time.sleep(0.05)
    seen.close()
    return {
        "online": sorted({f"{e.role}/{e.host_id}" for _, e in seen.presence if e.online}),
        "pose_sources": dict(Counter(message.header.source for message in seen.poses)),
        "model_sources": dict(model_sources),
        "clock_replies": dict(clock_replies),
        "largest_clock_offset_s": largest_clock_offset_s,
    }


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
