"""`aerial-avatar-pingpong`: what TLS + access control cost per hop, by ping-pong over each layout.

The ping (this process, with the operator's config) puts a real 177-byte `cmd/setpoint` payload;
the pong (another process, with the vehicle's config) puts the same bytes back on `vehicle/pose`.
Half the round trip is the one-way delay. Every layout runs at once on loopback (fresh
certificates in a temporary folder) and the layouts take turns in blocks, so a slow moment of
the machine does not fall on one layout only. The teleop-bench tool measures more paths.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from collections.abc import Iterator, Sequence
from contextlib import ExitStack, contextmanager
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import zenoh

from deploy import certs
from deploy.layouts import LAYOUTS, config_files
from deploy.router import READY_MESSAGE
from harness.hosts import HostProcess, start_host
from schemas import Header, Setpoint, encode
from schemas.ports import free_tcp_port
from schemas.runtime import ZenohOptions, zenoh_config

PING_KEY, PONG_KEY = "cmd/setpoint", "vehicle/pose"
STOP_PAYLOAD = b"stop"
READY_TIMEOUT_S = 30.0


def payload() -> bytes:
    """The protocol document's example setpoint: what the operator streams at 50 Hz."""
    header = Header(1042, 1_765_530_000_123_456_789, "operator-host-ground1", 2, 1_765_529_990_000_000_000)
    return encode(Setpoint((1.0, 0.5, 1.5), (0.0, 0.0, 0.0), 0.5), header)


def options(config: Path, connect: Sequence[str] = (), listen: Sequence[str] = ()) -> ZenohOptions:
    return ZenohOptions(
        connect=tuple(connect),
        listen=tuple(listen),
        config_file=config,
        multicast_scouting=False,
        host_id="pingpong",
        log_level="WARNING",
    )


def pong(config: Path, connect: Sequence[str], listen: Sequence[str]) -> None:
    """Echo every ping back until the stop payload comes."""
    with zenoh.open(zenoh_config(options(config, connect, listen))) as session:
        subscriber = session.declare_subscriber(PING_KEY, zenoh.handlers.FifoChannel(1024))
        publisher = session.declare_publisher(PONG_KEY, express=True)
        print("pong ready", flush=True)
        while True:
            data = subscriber.recv().payload.to_bytes()
            if data == STOP_PAYLOAD:
                return
            publisher.put(data)


@dataclass
class Pinger:
    """One layout's ping side: its session and the pong (and router) processes behind it."""

    layout: str
    session: zenoh.Session
    publisher: zenoh.Publisher
    replies: zenoh.Subscriber[zenoh.handlers.Handler[zenoh.Sample]]
    one_way_us: list[float]

    def wait_ready(self, data: bytes, timeout_s: float) -> bool:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            self.publisher.put(data)
            time.sleep(0.05)
            if self.replies.try_recv() is not None:
                while self.replies.try_recv() is not None:
                    pass
                return True
        return False

    def measure(self, data: bytes, samples: int) -> None:
        for _ in range(samples):
            start_ns = time.perf_counter_ns()
            self.publisher.put(data)
            reply = self.replies.recv()
            round_trip_ns = time.perf_counter_ns() - start_ns
            if reply.payload.to_bytes() != data:
                raise RuntimeError(f"{self.layout}: the pong sent back other bytes")
            self.one_way_us.append(round_trip_ns / 2e3)


@contextmanager
def layout_pinger(name: str, work: Path, certs_dir: Path) -> Iterator[Pinger]:
    layout = LAYOUTS[name]
    configs = config_files(layout, work / name, certs_dir if layout.scheme == "tls" else None)
    endpoint = f"{layout.scheme}/127.0.0.1:{free_tcp_port()}"
    logs = work / name / "logs"
    processes: list[HostProcess] = []
    pong_flags = ["--zenoh-config", str(configs["vehicle"])]
    if "router" in configs:
        router = start_host(
            "zenoh-router", ["--zenoh-config", str(configs["router"]), "--listen", endpoint], logs
        )
        processes.append(router)
        if not router.wait_for_log(READY_MESSAGE, READY_TIMEOUT_S):
            raise RuntimeError(f"{name}: router did not start: {router.log_text()}")
        pong_flags += ["--connect", endpoint]
    else:
        pong_flags += ["--listen", endpoint]
    pong_process = start_host("aerial-avatar-pingpong", ["pong", *pong_flags], logs, name="pong")
    processes.append(pong_process)
    try:
        if not pong_process.wait_for_log("pong ready", READY_TIMEOUT_S):
            raise RuntimeError(f"{name}: pong did not start: {pong_process.log_text()}")
        with zenoh.open(zenoh_config(options(configs["operator"], connect=[endpoint]))) as session:
            pinger = Pinger(
                name,
                session,
                session.declare_publisher(PING_KEY, express=True),
                session.declare_subscriber(PONG_KEY, zenoh.handlers.FifoChannel(1024)),
                [],
            )
            if not pinger.wait_ready(payload(), READY_TIMEOUT_S):
                raise RuntimeError(f"{name}: no reply from the pong; logs in {logs}")
            yield pinger
            pinger.publisher.put(STOP_PAYLOAD)
    finally:
        for process in reversed(processes):
            process.stop()


def summary(pinger: Pinger) -> dict[str, float]:
    one_way_us = np.array(pinger.one_way_us)
    p50, p90, p99 = np.percentile(one_way_us, [50, 90, 99])
    return {"samples": float(len(one_way_us)), "p50_us": p50, "p90_us": p90, "p99_us": p99}


def run(layouts: Sequence[str], samples: int, rounds: int) -> dict[str, dict[str, float]]:
    data = payload()
    with tempfile.TemporaryDirectory(prefix="pingpong-") as work_name, ExitStack() as stack:
        work = Path(work_name)
        certs_dir = work / "certs"
        certs.create_all(certs_dir, ["127.0.0.1"])
        pingers = [stack.enter_context(layout_pinger(name, work, certs_dir)) for name in layouts]
        for pinger in pingers:
            pinger.measure(data, 200)  # warm-up, not kept
            pinger.one_way_us.clear()
        for _ in range(rounds):
            for pinger in pingers:
                pinger.measure(data, samples // rounds)
        return {pinger.layout: summary(pinger) for pinger in pingers}


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="aerial-avatar-pingpong", description=__doc__)
    commands = parser.add_subparsers(dest="command")
    pong_parser = commands.add_parser("pong", help="(internal) the echo side")
    pong_parser.add_argument("--zenoh-config", type=Path, required=True)
    pong_parser.add_argument("--connect", action="append", default=[])
    pong_parser.add_argument("--listen", action="append", default=[])
    parser.add_argument(
        "--layout", action="append", choices=sorted(LAYOUTS), help="(repeatable; default: all)"
    )
    parser.add_argument("--samples", type=int, default=5000, help="round trips per layout (default: 5000)")
    parser.add_argument("--rounds", type=int, default=10, help="turns the layouts take (default: 10)")
    parser.add_argument("--json", action="store_true", help="print the figures as JSON")
    args = parser.parse_args(argv)
    if args.command == "pong":
        pong(args.zenoh_config, args.connect, args.listen)
        return 0
    layouts = args.layout or ["plain", "routed", "secure"]
    results = run(layouts, args.samples, args.rounds)
    if args.json:
        print(json.dumps(results, indent=2))
        return 0
    print(f"one-way delay (round trip / 2), {len(payload())}-byte payload, loopback, µs:")
    print(f"{'layout':<8} {'samples':>8} {'p50':>8} {'p90':>8} {'p99':>8}")
    for name, figures in results.items():
        print(
            f"{name:<8} {figures['samples']:>8.0f} {figures['p50_us']:>8.1f} "
            f"{figures['p90_us']:>8.1f} {figures['p99_us']:>8.1f}"
        )
    return 0


def cli() -> None:
    sys.exit(main())


if __name__ == "__main__":
    cli()
