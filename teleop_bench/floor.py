"""The transport floor: a bare Zenoh ping-pong between the vehicle's place and the avatar's place.

`pong` (at the sim's place) echoes every ping; `ping` (at the avatar's place) sends pings of the
state messages' payload size at a fixed rate and records RTT / 2. `ping --query KEY` instead queries a
host's clock queryable, which echoes the payload (attach mode, where nothing can be started remotely).
Each ping's send time (Unix ns) is kept beside its delay; with --spill-dir both are written there in
chunks as it goes (see teleop_bench.spill), so a long run does not grow the ping.
Run by teleop-bench as `python -m teleop_bench.floor ping|pong ...`.
"""

from __future__ import annotations

import argparse
import json
import struct
import sys
import threading
import time
from collections.abc import Sequence
from pathlib import Path

import zenoh

from schemas import runtime
from schemas.runtime import StopSignal
from teleop_bench.spill import Spill

PING_KEY = "bench/floor/ping"
PONG_KEY = "bench/floor/pong"
REPLY_TIMEOUT_S = 1.0


def pong(session: zenoh.Session, ping_key: str, pong_key: str, stop: StopSignal) -> None:
    publisher = session.declare_publisher(
        pong_key, congestion_control=zenoh.CongestionControl.DROP, express=True
    )
    # The callback is the whole responder: hand the payload straight back.
    subscriber = session.declare_subscriber(ping_key, lambda sample: publisher.put(sample.payload))
    while not stop.wait(0.2):
        pass
    subscriber.undeclare()


class PubSubPinger:
    def __init__(self, session: zenoh.Session, ping_key: str, pong_key: str) -> None:
        self._publisher = session.declare_publisher(
            ping_key, congestion_control=zenoh.CongestionControl.DROP, express=True
        )
        self._answered = threading.Event()
        self._expected = -1
        self.received_ns = 0
        self._subscriber = session.declare_subscriber(pong_key, self._on_pong)

    def _on_pong(self, sample: zenoh.Sample) -> None:
        now_ns = time.perf_counter_ns()
        if struct.unpack_from("<q", sample.payload.to_bytes())[0] == self._expected:
            self.received_ns = now_ns
            self._answered.set()

    def round_trip_ns(self, seq: int, payload: bytearray) -> int | None:
        struct.pack_into("<q", payload, 0, seq)
        self._expected = seq
        self._answered.clear()
        sent_ns = time.perf_counter_ns()
        self._publisher.put(bytes(payload))
        if not self._answered.wait(REPLY_TIMEOUT_S if seq >= 0 else 0.1):
            return None
        return self.received_ns - sent_ns


class QueryPinger:
    def __init__(self, session: zenoh.Session, key: str) -> None:
        self._session = session
        self._key = key

    def round_trip_ns(self, seq: int, payload: bytearray) -> int | None:
        sent_ns = time.perf_counter_ns()
        for reply in self._session.get(self._key, payload=bytes(payload), timeout=REPLY_TIMEOUT_S):
            return time.perf_counter_ns() - sent_ns if reply.ok is not None else None
        return None


def ping(pinger: PubSubPinger | QueryPinger, args: argparse.Namespace, stop: StopSignal) -> dict[str, object]:
    payload = bytearray(max(8, args.payload_bytes))
    deadline = time.monotonic() + args.wait_timeout_s
    while pinger.round_trip_ns(-100, payload) is None:  # until the other end answers
        if stop.is_set() or time.monotonic() > deadline:
            raise SystemExit(f"no answer to pings within {args.wait_timeout_s:.0f} s")
    for seq in range(-50, 0):  # warm the path up (first round trips set up routes and buffers)
        pinger.round_trip_ns(seq, payload)
    one_way_ms: list[float] = []
    sent_unix_ns: list[int] = []
    lost = 0
    period_s = 1.0 / args.rate_hz
    start = next_s = time.monotonic()
    seq = 0
    spill = Spill(args.spill_dir, args.spill_every_s)
    while not stop.is_set() and time.monotonic() - start < args.duration_s:
        sent_ns = time.time_ns()
        rtt_ns = pinger.round_trip_ns(seq, payload)
        if rtt_ns is None:
            lost += 1
        else:
            one_way_ms.append(rtt_ns * 0.5e-6)
            sent_unix_ns.append(sent_ns)
        seq += 1
        if spill.due():
            spill.write({"one_way_ms": one_way_ms, "sent_unix_ns": sent_unix_ns})
            one_way_ms, sent_unix_ns = [], []
        next_s += period_s
        time.sleep(max(0.0, next_s - time.monotonic()))
    elapsed_s = time.monotonic() - start
    achieved_hz = (seq / elapsed_s) if elapsed_s > 0 else 0.0  # below the asked rate
    return {
        "one_way_ms": one_way_ms,
        "sent_unix_ns": sent_unix_ns,
        "lost": lost,
        "payload_bytes": len(payload),
        "rate_hz": achieved_hz,
    }


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="teleop-bench-floor", description=__doc__)
    parser.add_argument("role", choices=("ping", "pong"))
    parser.add_argument("--out", type=Path, help="ping: JSON file for the results")
    parser.add_argument("--query", metavar="KEY", help="ping: query this clock queryable instead of a pong")
    parser.add_argument(
        "--rate-hz", type=float, help="ping: pings a second (required; teleop-bench gives its own)"
    )
    parser.add_argument("--duration-s", type=float, default=5.0)
    parser.add_argument("--payload-bytes", type=int, default=300)
    parser.add_argument("--wait-timeout-s", type=float, default=60.0)
    parser.add_argument("--spill-dir", type=Path, help="ping: write the delays here in chunks as they come")
    parser.add_argument("--spill-every-s", type=float, default=10.0, help="ping: seconds between chunks")
    runtime.add_common_arguments(parser, "teleop-bench-floor")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.role == "ping" and args.rate_hz is None:
        parser.error("ping needs --rate-hz")
    options = runtime.host_options(args)
    keys = runtime.keyspace(options)
    stop = StopSignal()
    with runtime.open_session(options) as session:
        if args.role == "pong":
            pong(session, keys.full(PING_KEY), keys.full(PONG_KEY), stop)
            return 0
        pinger = (
            QueryPinger(session, args.query)
            if args.query
            else PubSubPinger(session, keys.full(PING_KEY), keys.full(PONG_KEY))
        )
        result = ping(pinger, args, stop)
        result["method"] = f"query to {args.query}, RTT / 2" if args.query else "pub/sub ping-pong, RTT / 2"
        args.out.write_text(json.dumps(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
