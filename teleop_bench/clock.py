"""Clock offset of a remote host, NTP-style over a Zenoh query, keeping the minimum-RTT exchange."""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Sequence
from dataclasses import dataclass

import msgpack
import zenoh


@dataclass(frozen=True, slots=True)
class Exchange:
    """One query: sent at t0, answered with the remote's clock, reply received at t1 (local ns)."""

    sent_ns: int
    remote_ns: int
    received_ns: int

    @property
    def rtt_ns(self) -> int:
        return self.received_ns - self.sent_ns


@dataclass(frozen=True, slots=True)
class ClockOffset:
    """remote clock - local clock, ± half the round trip of the exchange it came from."""

    offset_ms: float
    uncertainty_ms: float
    rtt_ms: float
    exchanges: int

    def as_json(self) -> dict[str, float | int]:
        return dataclasses.asdict(self)


def estimate_offset(exchanges: Sequence[Exchange]) -> ClockOffset:
    """The remote stamped somewhere inside [t0, t1]: offset = T - (t0 + t1) / 2, error ≤ RTT / 2.
    The exchange with the smallest RTT bounds the error best (queueing only ever adds delay)."""
    if not exchanges:
        raise ValueError("no clock exchanges to estimate an offset from")
    best = min(exchanges, key=lambda e: e.rtt_ns)
    offset_ns = best.remote_ns - (best.sent_ns + best.received_ns) / 2
    return ClockOffset(offset_ns * 1e-6, best.rtt_ns * 0.5e-6, best.rtt_ns * 1e-6, len(exchanges))


def query_clock(session: zenoh.Session, key: str, timeout_s: float, payload: bytes = b"") -> Exchange | None:
    """One clock query to `key` (a host's clock queryable); None when no reply came in time."""
    sent_ns = time.time_ns()
    replies = session.get(key, timeout=timeout_s, payload=payload or None)
    for reply in replies:
        received_ns = time.time_ns()
        if reply.ok is None:
            return None
        answer = msgpack.unpackb(reply.ok.payload.to_bytes(), raw=False)
        return Exchange(sent_ns, int(answer["time_ns"]), received_ns)
    return None


def measure_offset(session: zenoh.Session, key: str, samples: int = 40) -> ClockOffset | None:
    exchanges = [e for _ in range(samples) if (e := query_clock(session, key, 1.0)) is not None]
    return estimate_offset(exchanges) if exchanges else None
