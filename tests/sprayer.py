"""A hostile or careless client, run as a script by the fault tests.

  flood: valid setpoints at a fixed rate through the project's bus (a runaway operator). Setpoint
         number i is at flood_position_m(i), so a test can tell which one the vehicle acts on.
  fuzz:  malformed and mutated payloads on raw Zenoh keys, with no project code on the send path:
         random bytes, truncated and bit-flipped valid payloads, wrong types, NaN and inf, huge
         arrays, deep nesting, unknown fields and versions. Every payload is one the codec must
         reject (a mutation that happens to be a valid message is not sent), so each receiver's
         rejection count must grow by exactly what was sent to it.

Prints one JSON line: what was sent, per key, and the rate achieved.
"""

from __future__ import annotations

import argparse
import json
import math
import random
import time
from collections.abc import Iterator

import msgpack
import zenoh
from samples import SAMPLES

from schemas import (
    MESSAGE_TYPES,
    SCHEMA_VERSION,
    Header,
    KeySpace,
    Message,
    MessageError,
    RobotModel,
    Setpoint,
    WorldDescription,
    decode,
    encode,
)
from schemas.bus import Bus
from schemas.runtime import ZenohOptions, zenoh_config

FLOOD_START_ENU_M = (0.0, 0.0, 1.6)
FLOOD_SPEED_MPS = 0.1
SOURCE = "sprayer"
# Every key a host subscribes to (the model and the world are queries, not subscriptions).
FUZZ_TYPES: dict[str, type[Message]] = {
    message_type.KEY: message_type
    for message_type in MESSAGE_TYPES
    if message_type not in (RobotModel, WorldDescription)
}


def flood_position_m(seq: int, rate_hz: float) -> tuple[float, float, float]:
    """Where setpoint `seq` of a flood at rate_hz points: along +x at FLOOD_SPEED_MPS."""
    x0, y0, z0 = FLOOD_START_ENU_M
    return (x0 + FLOOD_SPEED_MPS * seq / rate_hz, y0, z0)


def flood(
    session: zenoh.Session, rate_hz: float, duration_s: float, key: str | None = None
) -> dict[str, object]:
    """Valid setpoints at rate_hz on cmd/setpoint, or, with `key`, the same on a key nobody
    subscribes to (the control: the same work on this side, nothing for the sim to take in)."""
    bus = Bus(session, KeySpace(), "operator-host", SOURCE)
    if key is None:
        setpoints = bus.publisher(Setpoint)
        setpoints.wait_matched(10.0)
        publish = setpoints.publish
    else:
        raw = session.declare_publisher(key, congestion_control=zenoh.CongestionControl.DROP, express=False)
        seq = iter(range(1 << 62))

        def publish(body: Setpoint) -> None:
            raw.put(encode(body, Header(next(seq), time.time_ns(), SOURCE, SCHEMA_VERSION)))

    velocity_mps = (FLOOD_SPEED_MPS, 0.0, 0.0)
    sent = 0
    start = time.monotonic()
    while (elapsed_s := time.monotonic() - start) < duration_s:
        due = int(elapsed_s * rate_hz)
        while sent < due:
            publish(Setpoint(flood_position_m(sent, rate_hz), velocity_mps, 0.0))
            sent += 1
        time.sleep(0.0005)
    wall_s = time.monotonic() - start
    return {"sent": sent, "wall_s": wall_s, "rate_hz": sent / wall_s, "last_seq": sent - 1}


def _valid_payload(message_type: type[Message], seq: int) -> bytes:
    return encode(SAMPLES[message_type], Header(seq, time.time_ns(), SOURCE, SCHEMA_VERSION))


def _deep(levels: int) -> bytes:
    return b"\x91" * levels + b"\xc0"  # fixarray of one, nested `levels` deep, then nil


def _structural(raw: dict[str, object], rng: random.Random) -> dict[str, object]:
    """One field of a valid message's map replaced by something its spec forbids."""
    mutated = dict(raw)
    name = rng.choice([k for k in raw if k != "header"] or ["header"])
    mutated[name] = rng.choice(
        [
            math.nan,
            math.inf,
            -math.inf,
            "a string",
            None,
            [1e308] * 2000,
            {"nested": {"deeper": [None]}},
            2**64 - 1,
            -(2**63),
            True,
            b"\x00\x01",
        ]
    )
    return mutated


def _header_mutation(raw: dict[str, object], rng: random.Random) -> dict[str, object]:
    original = raw.get("header")
    header: dict[str, object] = dict(original) if isinstance(original, dict) else {}
    choice = rng.randrange(4)
    if choice == 0:
        header["version"] = SCHEMA_VERSION + rng.randint(1, 100)
    elif choice == 1:
        header["seq"] = -rng.randint(1, 10**6)
    elif choice == 2:
        header["stamp_ns"] = "yesterday"
    else:
        header.pop("source", None)
    return {**raw, "header": header}


def _packed(value: object) -> bytes:
    packed: bytes = msgpack.packb(value, use_bin_type=True)
    return packed


def _mutant(valid: bytes, rng: random.Random) -> bytes:
    """One of the ways a payload goes wrong, applied to a valid one."""
    raw = msgpack.unpackb(valid, raw=False)
    kind = rng.randrange(9)
    if kind == 0:
        return rng.randbytes(rng.randint(0, 300))
    if kind == 1:
        return valid[: rng.randrange(len(valid))]
    if kind == 2:
        return bytes(b ^ (1 << rng.randrange(8)) if rng.random() < 0.05 else b for b in valid)
    if kind == 3:
        return _packed(_structural(raw, rng))
    if kind == 4:
        return _packed(_header_mutation(raw, rng))
    if kind == 5:
        return _packed({**raw, "unknown_field": 1})
    if kind == 6:
        return _packed([raw])
    if kind == 7:
        return _deep(rng.choice([100, 2000, 60000]))
    return b"\xdd\xff\xff\xff\xff"  # an array claiming 4 billion items


def payloads(message_type: type[Message], rng: random.Random) -> Iterator[bytes]:
    """An endless stream of payloads that `message_type`'s decoder must reject."""
    seq = 0
    while True:
        seq += 1
        payload = _mutant(_valid_payload(message_type, seq), rng)
        try:
            decode(message_type, payload, message_type.KEY)
        except MessageError:
            yield payload


def fuzz(session: zenoh.Session, keys: list[str], count: int, rate_hz: float, seed: int) -> dict[str, object]:
    """`count` payloads spread over `keys` round robin, at rate_hz, straight onto Zenoh. They are
    made before the first is sent, so the spraying itself costs the machine almost nothing."""
    rng = random.Random(seed)
    streams = {key: payloads(FUZZ_TYPES[key], rng) for key in keys}
    batch = [(key, next(streams[key])) for key in (keys[index % len(keys)] for index in range(count))]
    # Blocking rather than dropping when the receivers' queues are full: every payload arrives, so
    # each receiver's count must match what was sent exactly.
    publishers = {
        key: session.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK) for key in keys
    }
    sent = dict.fromkeys(keys, 0)
    start = time.monotonic()
    for index, (key, payload) in enumerate(batch):
        publishers[key].put(payload)
        sent[key] += 1
        delay_s = start + (index + 1) / rate_hz - time.monotonic()
        if delay_s > 0:
            time.sleep(delay_s)
    wall_s = time.monotonic() - start
    for publisher in publishers.values():
        publisher.undeclare()
    return {"sent": sent, "total": count, "wall_s": wall_s, "rate_hz": count / wall_s}


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("mode", choices=("flood", "fuzz"))
    parser.add_argument("--connect", required=True, help="the endpoint to connect to")
    parser.add_argument("--rate-hz", type=float, default=10_000.0)
    parser.add_argument("--duration-s", type=float, default=10.0, help="flood: how long")
    parser.add_argument("--count", type=int, default=10_000, help="fuzz: how many payloads")
    parser.add_argument("--keys", nargs="+", default=sorted(FUZZ_TYPES), help="fuzz: the keys to spray")
    parser.add_argument("--seed", type=int, default=7)
    parser.add_argument("--key", default=None, help="flood: spray this key, not cmd/setpoint (a control)")
    args = parser.parse_args()
    options = ZenohOptions(connect=(args.connect,), multicast_scouting=False, host_id=SOURCE)
    with zenoh.open(zenoh_config(options)) as session:
        if args.mode == "flood":
            report = flood(session, args.rate_hz, args.duration_s, args.key)
        else:
            report = fuzz(session, args.keys, args.count, args.rate_hz, args.seed)
    print(json.dumps(report), flush=True)


if __name__ == "__main__":
    main()
