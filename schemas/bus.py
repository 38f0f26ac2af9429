"""A typed bus over Zenoh: hosts publish and receive messages, never raw Zenoh samples or msgpack."""

from __future__ import annotations

import itertools
import logging
import re
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Generic

import msgpack
import zenoh

from schemas.codec import MAX_PAYLOAD_BYTES, M, decode, encode, size_error
from schemas.fields import MessageError, to_wire
from schemas.keys import KeySpace
from schemas.messages import SCHEMA_VERSION, Header

_HOST_ID_PATTERN = re.compile(r"^[A-Za-z0-9_.\-]{1,64}$")
_LOG_FIRST_REJECTIONS = 10
_LOG_EVERY_NTH_REJECTION = 100

log = logging.getLogger(__name__)


def check_host_id(host_id: str) -> str:
    if not _HOST_ID_PATTERN.match(host_id):
        raise ValueError(f"host id '{host_id}' is not valid: 1 to 64 letters, digits, '_', '.' or '-'")
    return host_id


def _is_matched(publisher: zenoh.Publisher) -> bool:
    status: object = publisher.matching_status
    # zenoh's stub says bool; at runtime it is a MatchingStatus with a .matching flag.
    return bool(getattr(status, "matching", status))


@dataclass(frozen=True, slots=True)
class Received(Generic[M]):
    """A validated message with the receiver's wall-clock time when it was taken from the bus, and
    its payload as it came (to forward it without encoding it again)."""

    header: Header
    body: M
    received_ns: int
    payload: bytes = b""

    @property
    def delay_ns(self) -> int:
        """One-way delay publish → taken in; exact on one machine, offset by clock skew across two."""
        return self.received_ns - self.header.stamp_ns


class Publisher(Generic[M]):
    """Publishes one message type; fills in the header (seq, wall-clock stamp, source, version)."""

    def __init__(self, publisher: zenoh.Publisher, message_type: type[M], source: str) -> None:
        self._publisher = publisher
        self._message_type = message_type
        self._source = source
        self._next_seq = 0

    def publish(self, body: M) -> Header:
        if not isinstance(body, self._message_type):
            raise TypeError(f"publisher of {self._message_type.__name__} got {type(body).__name__}")
        header = Header(self._next_seq, time.time_ns(), self._source, SCHEMA_VERSION)
        self._next_seq += 1
        self._publisher.put(encode(body, header))
        return header

    def wait_matched(self, timeout_s: float) -> bool:
        """Wait until at least one subscriber on the network matches this publisher's key."""
        deadline = time.monotonic() + timeout_s
        while not _is_matched(self._publisher):
            if time.monotonic() >= deadline:
                return False
            time.sleep(0.005)
        return True


@dataclass(slots=True)
class InboxStats:
    accepted: int = 0
    rejected: int = 0
    gaps: int = 0
    overflowed: int = 0  # arrivals dropped because the consumer fell a whole capacity behind
    last_rejection: str = ""
    last_rejection_ns: int = 0  # received_ns of the newest rejected payload (to order it among others)
    last_seq_by_source: dict[str, int] = field(default_factory=dict)


class Inbox(Generic[M]):
    """Receives one message type into a queue; drain() validates and returns them.

    Every payload is looked at, so every bad one is counted and a flood of garbage cannot push
    a valid command out. A consumer that wants only the newest command calls newest(). Drain
    every inbox regularly: a full FIFO stalls the session's receive thread.

    A payload over its type's size cap (MAX_BYTES: a command's is 1 KiB) is rejected on its length
    alone, never copied out of Zenoh nor decoded: a 64 KiB hostile payload costs the consumer
    2-6 us of CPU, where decoding one of tiny containers took ~6 ms.

    By default samples wait in a Zenoh-side FIFO and `received_ns` is the time drain() takes them,
    so it includes the wait for the next drain. Given a `doorbell`, a tiny callback stamps each
    sample's arrival time, queues it and rings the doorbell, so the consumer can block on the
    doorbell instead of polling and `received_ns` is the true arrival time in this process.
    """

    def __init__(
        self,
        session: zenoh.Session,
        key: str,
        message_type: type[M],
        relative_key: str,
        capacity: int,
        doorbell: threading.Event | None = None,
    ) -> None:
        self._message_type = message_type
        self.key = relative_key
        self.stats = InboxStats()
        self._fifo: zenoh.Subscriber[zenoh.Handler[zenoh.Sample]] | None = None
        self._callback: zenoh.Subscriber[None] | None = None
        self._max_bytes = message_type.MAX_BYTES
        # (received_ns, payload), or (received_ns, its size) for a payload over the cap, not copied.
        self._arrivals: deque[tuple[int, bytes | int]] = deque(maxlen=capacity)
        if doorbell is None:
            self._fifo = session.declare_subscriber(key, zenoh.handlers.FifoChannel(capacity))
        else:
            arrivals, stats, max_bytes = self._arrivals, self.stats, self._max_bytes

            def on_sample(sample: zenoh.Sample) -> None:
                # Runs on Zenoh's callback thread and needs the GIL: stamp, queue, ring; nothing else.
                if len(arrivals) == capacity:
                    stats.overflowed += 1  # the deque drops its oldest: say so, never silently
                size_bytes = len(sample.payload)
                taken = sample.payload.to_bytes() if size_bytes <= max_bytes else size_bytes
                arrivals.append((time.time_ns(), taken))
                doorbell.set()

            self._callback = session.declare_subscriber(key, on_sample)

    def drain(self, limit: int = 100_000) -> list[Received[M]]:
        """Every valid message waiting now, oldest first; invalid ones are counted and logged."""
        out: list[Received[M]] = []
        for _ in range(limit):
            arrival: tuple[int, bytes | int]
            if self._fifo is not None:
                sample = self._fifo.try_recv()
                if sample is None:
                    break
                size_bytes = len(sample.payload)  # the length only: no copy of an oversized payload
                taken = sample.payload.to_bytes() if size_bytes <= self._max_bytes else size_bytes
                arrival = (time.time_ns(), taken)
            elif self._arrivals:
                arrival = self._arrivals.popleft()
            else:
                break
            received_ns, payload = arrival
            if isinstance(payload, int):
                too_large = size_error(self._message_type, payload, self.key)
                assert too_large is not None
                self._reject(str(too_large), received_ns)
                continue
            received = self._accept(payload, received_ns)
            if received is not None:
                out.append(received)
        return out

    def newest(self) -> Received[M] | None:
        """The newest valid message waiting now (older ones are counted and dropped)."""
        messages = self.drain()
        return messages[-1] if messages else None

    def _accept(self, payload: bytes, received_ns: int) -> Received[M] | None:
        try:
            envelope = decode(self._message_type, payload, self.key)
        except MessageError as error:
            self._reject(str(error), received_ns)
            return None
        header = envelope.header
        last_seq = self.stats.last_seq_by_source.get(header.source)
        if last_seq is not None and header.seq > last_seq + 1:
            self.stats.gaps += header.seq - last_seq - 1
        self.stats.last_seq_by_source[header.source] = header.seq
        self.stats.accepted += 1
        return Received(header, envelope.body, received_ns, payload)

    def _reject(self, reason: str, received_ns: int) -> None:
        self.stats.rejected += 1
        self.stats.last_rejection = reason
        self.stats.last_rejection_ns = received_ns
        count = self.stats.rejected
        if count <= _LOG_FIRST_REJECTIONS or count % _LOG_EVERY_NTH_REJECTION == 0:
            log.warning("rejected message #%d on %s: %s", count, self.key, reason)

    def close(self) -> None:
        if self._fifo is not None:
            self._fifo.undeclare()
        if self._callback is not None:
            self._callback.undeclare()


@dataclass(frozen=True, slots=True)
class PresenceEvent:
    role: str
    host_id: str
    online: bool


class Presence:
    """Watches the liveliness tokens of all hosts in the namespace."""

    def __init__(self, session: zenoh.Session, keys: KeySpace) -> None:
        self._keys = keys
        self.online: dict[str, set[str]] = {}
        self._subscriber = session.liveliness().declare_subscriber(
            keys.all_hosts(), zenoh.handlers.FifoChannel(1024), history=True
        )

    def drain(self) -> list[PresenceEvent]:
        events: list[PresenceEvent] = []
        while (sample := self._subscriber.try_recv()) is not None:
            parts = self._keys.relative(str(sample.key_expr)).split("/")
            if len(parts) != 3:
                log.warning("ignoring liveliness token with unexpected key %s", sample.key_expr)
                continue
            _, role, host_id = parts
            online = sample.kind == zenoh.SampleKind.PUT
            hosts = self.online.setdefault(role, set())
            if online:
                hosts.add(host_id)
            else:
                hosts.discard(host_id)
            events.append(PresenceEvent(role, host_id, online))
        return events

    def is_online(self, role: str) -> bool:
        return bool(self.online.get(role))

    def wait_for(self, role: str, timeout_s: float) -> bool:
        """Drain presence until a host of `role` is online or the timeout passes."""
        deadline = time.monotonic() + timeout_s
        while True:
            self.drain()
            if self.is_online(role):
                return True
            if time.monotonic() >= deadline:
                return False
            time.sleep(0.01)

    def close(self) -> None:
        self._subscriber.undeclare()


class Bus:
    """One host's view of the network: typed publishers, inboxes, presence and its own token."""

    def __init__(self, session: zenoh.Session, keys: KeySpace, role: str, host_id: str) -> None:
        self.session = session
        self.keys = keys
        self.role = role
        self.host_id = check_host_id(host_id)
        self.doorbell = threading.Event()
        self._token: zenoh.LivelinessToken | None = None
        self._queryables: list[zenoh.Queryable[None]] = []

    def announce(self) -> None:
        """Declare this host's liveliness token and its clock queryable: call after declaring every
        inbox and publisher, so a host that sees the token can rely on them being in place."""
        if self._token is None:
            clock_key = self.keys.clock(self.role, self.host_id)
            self._queryables.append(
                self.session.declare_queryable(clock_key, ClockAnswer(clock_key, self.host_id))
            )
            self._token = self.session.liveliness().declare_token(
                self.keys.host_token(self.role, self.host_id)
            )

    def wait_for_messages(self, timeout_s: float) -> bool:
        """Block until an inbox made with stamp_arrival=True has something (True) or the timeout."""
        rang = self.doorbell.wait(timeout_s)
        self.doorbell.clear()  # before draining, so a message arriving during the drain rings again
        return rang

    def publisher(self, message_type: type[M]) -> Publisher[M]:
        """Not express: Zenoh batches what waits in its transmit queue, so the queue's 16 batches hold
        thousands of messages rather than 16. When the sender's Zenoh threads get no CPU for a while
        (a busy machine) while its loop keeps publishing, express messages were dropped after 16;
        batched ones wait. An idle link still sends each message at once (same latency, measured)."""
        zenoh_publisher = self.session.declare_publisher(
            self.keys.full(message_type.KEY),
            congestion_control=zenoh.CongestionControl.DROP,
            express=False,
        )
        return Publisher(zenoh_publisher, message_type, self.host_id)

    def inbox(self, message_type: type[M], capacity: int = 16_384, stamp_arrival: bool = False) -> Inbox[M]:
        """Subscribe to `message_type`; `capacity` messages may wait between two drains.

        stamp_arrival=True: received_ns is the arrival time and the inbox rings `doorbell`
        (see wait_for_messages); use it in a loop that waits for messages rather than ticks."""
        return Inbox(
            self.session,
            self.keys.full(message_type.KEY),
            message_type,
            message_type.KEY,
            capacity,
            self.doorbell if stamp_arrival else None,
        )

    def presence(self) -> Presence:
        return Presence(self.session, self.keys)

    def serve(self, message_type: type[M], body: M) -> None:
        """Answer every query on message_type's key with `body` (e.g. the robot model, the world).

        The payload is encoded once; the header's stamp is when the answer was made."""
        header = Header(0, time.time_ns(), self.host_id, SCHEMA_VERSION)
        payload = encode(body, header)
        key = self.keys.full(message_type.KEY)

        def reply(query: zenoh.Query) -> None:
            query.reply(key, payload)

        self._queryables.append(self.session.declare_queryable(key, reply))

    def query(self, message_type: type[M], timeout_s: float) -> Received[M] | None:
        """Ask for message_type's key and return the first valid reply, or None (logged) if none."""
        key = self.keys.full(message_type.KEY)
        for reply in self.session.get(key, timeout=timeout_s):
            if reply.ok is None:
                log.warning("query %s: error reply %s", key, reply.err)
                continue
            payload = reply.ok.payload.to_bytes()
            try:
                envelope = decode(message_type, payload, message_type.KEY)
            except MessageError as error:
                log.warning("query %s: rejected reply: %s", key, error)
                continue
            return Received(envelope.header, envelope.body, time.time_ns(), payload)
        return None

    def close(self) -> None:
        for queryable in self._queryables:
            queryable.undeclare()
        self._queryables.clear()
        if self._token is not None:
            self._token.undeclare()
            self._token = None


class ClockAnswer:
    """Answers clock queries on the host's own key `clock/<role>/<host_id>` (whatever key the query
    used, e.g. `clock/**`), so a client sees which host answered: a msgpack map of the host's wall
    clock `time_ns`, the query's payload as `echo` (up to MAX_PAYLOAD_BYTES, so the same query serves
    as a round-trip probe of that size) and a `header` like every message's (seq +1 per reply)."""

    def __init__(self, key: str, source: str) -> None:
        self._key = key
        self._source = source
        self._seqs = itertools.count()  # next() is atomic: queries may be answered on several threads

    def __call__(self, query: zenoh.Query) -> None:
        now_ns = time.time_ns()
        echo = query.payload.to_bytes() if query.payload is not None else b""
        header = Header(next(self._seqs), now_ns, self._source, SCHEMA_VERSION)
        reply = {
            "time_ns": now_ns,
            "echo": echo if len(echo) <= MAX_PAYLOAD_BYTES else b"",
            "header": to_wire(header),
        }
        query.reply(self._key, msgpack.packb(reply, use_bin_type=True))
