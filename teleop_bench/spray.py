"""A hostile client for `teleop-bench hostile`, run as its own process: 60-65 KiB payloads on the
command keys at a fixed rate, straight onto Zenoh (no project code on the send path).

Two kinds, alternating: garbage (random bytes) and valid msgpack that is as costly as msgpack gets to
unpack (a map whose field holds one empty array per byte: ~60,000 Python lists). The payloads are made
before the first is sent, so the spraying costs this process little. Sent blocking when the link is
congested, so every payload reaches the receiver, which must count each one.

Prints one JSON line: what was sent, per kind, and when (wall clock, ns).
"""

from __future__ import annotations

import argparse
import json
import random
import time

import msgpack
import zenoh

from schemas.keys import KeySpace
from schemas.runtime import ZenohOptions, zenoh_config

SIZE_RANGE_BYTES = (60 * 1024, 65 * 1024)
KINDS = ("garbage", "msgpack")
COMMAND_KEYS = ("cmd/setpoint", "cmd/arm", "cmd/mode")
DISTINCT_PAYLOADS = 16  # of each kind
MATCH_TIMEOUT_S = 10.0
LINGER_S = 2.0


def garbage(size_bytes: int, rng: random.Random) -> bytes:
    return rng.randbytes(size_bytes)


def costly_msgpack(size_bytes: int) -> bytes:
    """A msgpack map of about `size_bytes` (within 64 bytes, never over), nearly all of it empty
    arrays (0x90), grouped 60 to an array (3 bytes of header each) so that no array is longer than
    the protocol allows."""
    group = 60
    groups = (size_bytes - 32) // (group + 3)
    packed: bytes = msgpack.packb({"header": {}, "padding": [[[]] * group] * groups})
    return packed


def payloads(rng: random.Random) -> list[tuple[str, bytes]]:
    """(kind, payload) pairs, the kinds alternating, sizes drawn from SIZE_RANGE_BYTES."""
    made = []
    for _ in range(DISTINCT_PAYLOADS):
        made.append(("garbage", garbage(rng.randint(*SIZE_RANGE_BYTES), rng)))
        made.append(("msgpack", costly_msgpack(rng.randint(*SIZE_RANGE_BYTES))))
    return made


def _matched(publisher: zenoh.Publisher) -> bool:
    status: object = publisher.matching_status
    return bool(getattr(status, "matching", status))


def spray(
    session: zenoh.Session, namespace: str, rate_hz: float, duration_s: float, seed: int
) -> dict[str, object]:
    made = payloads(random.Random(seed))
    keys = KeySpace(namespace)
    publishers = [
        session.declare_publisher(keys.full(key), congestion_control=zenoh.CongestionControl.BLOCK)
        for key in COMMAND_KEYS
    ]
    deadline = time.monotonic() + MATCH_TIMEOUT_S
    while not all(_matched(p) for p in publishers) and time.monotonic() < deadline:
        time.sleep(0.01)
    sent_by_kind = dict.fromkeys(KINDS, 0)
    sent_by_key = dict.fromkeys(COMMAND_KEYS, 0)
    bytes_sent = 0
    sent = 0
    start_ns = time.time_ns()
    cpu_start_s = time.process_time()
    start = time.monotonic()
    while (elapsed_s := time.monotonic() - start) < duration_s:
        due = int(elapsed_s * rate_hz)
        while sent < due:
            kind, payload = made[sent % len(made)]
            publishers[sent % len(publishers)].put(payload)
            sent_by_kind[kind] += 1
            sent_by_key[COMMAND_KEYS[sent % len(publishers)]] += 1
            bytes_sent += len(payload)
            sent += 1
        time.sleep(0.0005)
    wall_s = time.monotonic() - start
    end_ns = time.time_ns()
    cpu_s = time.process_time() - cpu_start_s
    time.sleep(LINGER_S)  # what still waits in this session's transmit queue goes out before it closes
    for publisher in publishers:
        publisher.undeclare()
    return {
        "sent": sent,
        "by_kind": sent_by_kind,
        "by_key": sent_by_key,
        "bytes": bytes_sent,
        "start_ns": start_ns,
        "end_ns": end_ns,
        "rate_hz": sent / wall_s,
        "cpu_s": cpu_s,  # this process's, every thread (Zenoh's too)
        "wall_s": wall_s,
        "smallest_bytes": min(len(p) for _, p in made),
        "largest_bytes": max(len(p) for _, p in made),
    }


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--connect", required=True, help="the endpoint to connect to")
    parser.add_argument("--namespace", default="")
    parser.add_argument("--rate-hz", type=float, default=1000.0)
    parser.add_argument("--duration-s", type=float, default=10.0)
    parser.add_argument("--seed", type=int, default=7)
    args = parser.parse_args()
    zenoh.init_log_from_env_or("warn")  # Zenoh's own warnings (a link closed, ...) on stderr
    options = ZenohOptions(
        connect=(args.connect,),
        multicast_scouting=False,
        namespace=args.namespace,
        host_id="hostile-sprayer",
        log_level="WARNING",
    )
    with zenoh.open(zenoh_config(options)) as session:
        report = spray(session, args.namespace, args.rate_hz, args.duration_s, args.seed)
    print(json.dumps(report), flush=True)


if __name__ == "__main__":
    main()
