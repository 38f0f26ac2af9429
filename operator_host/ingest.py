"""The gate every WebSocket message passes: size, rate, JSON, controller model. Pure (no I/O).

The page sends three kinds of JSON text message: `{"type": "hello", "agent": ...}` once,
`{"type": "controllers", "left": HAND, "right": HAND, "received": N}` every headset frame, and
`{"type": "ack", "received": N}` every frame of a flat view and between frames. `received`
(optional) counts the frames the page has taken in, so operator-host keeps only a few in flight.

Nothing a browser sends can crash the operator or move the vehicle: a message that is too large,
arrives faster than the flood limit, is not JSON or does not validate is rejected whole, counted
by kind and logged (the first few, then every 100th), and the previous good state stays in use,
going stale (→ the mapping holds) if no good one follows.
"""

from __future__ import annotations

import json
import logging
from collections import Counter
from dataclasses import dataclass, field

from operator_host.controller import ControllerState, InputError, parse_controller_state

log = logging.getLogger(__name__)
_LOG_FIRST = 10
_LOG_EVERY = 100
MAX_RECEIVED = 2**53  # what a JavaScript number counts exactly
PAGE_MESSAGES = ("controllers", "ack", "hello")


@dataclass(frozen=True, slots=True)
class PageMessage:
    """A valid message from the page: its kind, the controller state it carries (controllers only),
    how many state batches it has received (None if it did not say), the browser's name (hello)."""

    kind: str
    state: ControllerState | None = None
    received_batches: int | None = None
    agent: str = ""


@dataclass(frozen=True, slots=True)
class GateLimits:
    max_message_bytes: int = 16_384  # a controller frame is about 500 bytes
    max_messages_per_s: float = 250.0  # headsets render at 72 to 120 Hz
    burst_messages: float = 50.0


@dataclass(slots=True)
class GateStats:
    accepted: int = 0
    rejected: int = 0
    rejected_by_kind: Counter[str] = field(default_factory=Counter)
    last_rejection: str = ""

    def as_json(self) -> dict[str, object]:
        return {
            "accepted": self.accepted,
            "rejected": self.rejected,
            "rejected_by_kind": dict(self.rejected_by_kind),
            "last_rejection": self.last_rejection,
        }


class TokenBucket:
    """Allows `rate` messages a second on average, `burst` at once."""

    def __init__(self, rate_per_s: float, burst: float) -> None:
        self.rate_per_s, self.burst = rate_per_s, burst
        self.tokens = burst
        self._last_s: float | None = None

    def take(self, now_s: float) -> bool:
        """One message at `now_s`: allowed, or not (a flood). A clock that steps back (the operator
        restarts its clock when it starts streaming, after a page may have connected) refills
        nothing; it never drains the bucket."""
        if self._last_s is not None:
            elapsed_s = max(0.0, now_s - self._last_s)
            self.tokens = min(self.burst, self.tokens + elapsed_s * self.rate_per_s)
        self._last_s = now_s
        if self.tokens < 1.0:
            return False
        self.tokens -= 1.0
        return True


class InputGate:
    """Validates messages from every client into one newest controller state."""

    def __init__(self, limits: GateLimits | None = None) -> None:
        self.limits = limits or GateLimits()
        self.stats = GateStats()

    def bucket(self) -> TokenBucket:
        """A flood limit for one client connection."""
        return TokenBucket(self.limits.max_messages_per_s, self.limits.burst_messages)

    def offer(self, data: str | bytes, now_s: float, bucket: TokenBucket) -> PageMessage | None:
        """The valid message (a controller state is stamped now_s), or None when rejected."""
        if not bucket.take(now_s):
            self.reject("flood", f"more than {self.limits.max_messages_per_s:.0f} messages/s")
            return None
        if isinstance(data, bytes):
            self.reject("binary", "binary messages are not accepted, send JSON text")
            return None
        if len(data) > self.limits.max_message_bytes:
            self.reject("too_large", f"{len(data)} bytes, at most {self.limits.max_message_bytes}")
            return None
        try:
            message = json.loads(data)
        except (json.JSONDecodeError, RecursionError) as error:
            self.reject("not_json", f"not JSON: {getattr(error, 'msg', error)}")
            return None
        if not isinstance(message, dict):
            self.reject("invalid", "a message must be a JSON object")
            return None
        kind = message.get("type")
        if kind not in PAGE_MESSAGES:
            expected = ", ".join(PAGE_MESSAGES)
            self.reject("invalid", f"unknown message type {kind!r}, expected one of {expected}")
            return None
        try:
            received = _received(message.get("received"))
            state = parse_controller_state(message, t_s=now_s) if kind == "controllers" else None
        except InputError as error:
            self.reject("invalid", str(error))
            return None
        self.stats.accepted += 1
        return PageMessage(kind, state, received, str(message.get("agent", ""))[:200])

    def reject(self, kind: str, reason: str) -> None:
        """Count and log a rejection."""
        stats = self.stats
        stats.rejected += 1
        stats.rejected_by_kind[kind] += 1
        stats.last_rejection = f"{kind}: {reason}"[:300]
        if stats.rejected <= _LOG_FIRST or stats.rejected % _LOG_EVERY == 0:
            log.warning("rejected WebSocket message #%d: %s", stats.rejected, stats.last_rejection)
        return None


def _received(raw: object) -> int | None:
    if raw is None:
        return None
    if isinstance(raw, bool) or not isinstance(raw, int) or not 0 <= raw <= MAX_RECEIVED:
        raise InputError(f"received: must be an integer in [0, {MAX_RECEIVED}], got {raw!r}")
    return raw
