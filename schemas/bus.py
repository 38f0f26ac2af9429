"""A typed bus over Zenoh: hosts publish and receive messages, never raw Zenoh samples or msgpack."""

from __future__ import annotations

import itertools
import logging
import re
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Generic

import msgpack
import zenoh
import zenoh.ext

from schemas.codec import MAX_PAYLOAD_BYTES, M, decode, encode, size_error
from schemas.fields import MessageError, to_wire
from schemas.keys import KeySpace
from schemas.messages import SCHEMA_VERSION, STATE_TYPES, Header

_HOST_ID_PATTERN = re.compile(r"^[A-Za-z0-9_.\-]{1,64}$")
_LOG_FIRST_REJECTIONS = 10
_LOG_EVERY_NTH_REJECTION = 100
_LOG_EVERY_NTH_DROP = 10_000  # a flood drops thousands a second: a line every few seconds
# The state keys (STATE_TYPES) use Zenoh's advanced pub/sub. The publisher keeps its newest
# CACHE_SAMPLES samples (0.3 s of a 200 Hz stream) for late joiners and for recovering a loss, and
# numbers its samples; a heartbeat every HEARTBEAT_S says what it published last, so a subscriber
# notices the loss of a stream's last samples too. A subscriber asks each publisher, as it joins or
# as a publisher appears, for its newest HISTORY_SAMPLES (the newest state, at once), and asks the
# cache again for what it misses; what the cache no longer holds is reported as missed.
CACHE_SAMPLES = 64
HEARTBEAT_S = 0.5
HISTORY_SAMPLES = 1
_SampleFifo = zenoh.Handler[zenoh.Sample]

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
    """A validated message with the receiver's wall-clock times, and its payload as it came (to
    forward it without encoding it again).

    `received_ns`: when it arrived in this process, for an inbox that stamps arrivals; otherwise when
    drain() took it from Zenoh's queue. `taken_ns`: when drain() handed it to the consumer (equal to
    received_ns for a polled inbox), so received_ns ≤ taken_ns and their difference is the wait for
    the consumer."""

    header: Header
    body: M
    received_ns: int
    taken_ns: int
    payload: bytes = b""

    @property
    def delay_ns(self) -> int:
        """One-way delay publish → taken in; exact on one machine, offset by clock skew across two."""
        return self.received_ns - self.header.stamp_ns


class Publisher(Generic[M]):
    """Publishes one message type; fills in the header (seq, wall-clock stamp, source, version and
    the process's epoch). `matching` is a plain publisher on the same key, never put to, that tells
    whether a subscriber matches (an advanced publisher does not say)."""

    def __init__(
        self,
        publisher: zenoh.Publisher | zenoh.ext.AdvancedPublisher,
        message_type: type[M],
        source: str,
        epoch_ns: int,
        matching: zenoh.Publisher | None = None,
    ) -> None:
        self._publisher = publisher
        self._matching = matching
        self._message_type = message_type
        self._source = source
        self._epoch_ns = epoch_ns
        self._next_seq = 0

    @property
    def source(self) -> str:
        """The header.source this publisher stamps."""
        return self._source

    def publish(self, body: M) -> Header:
        if not isinstance(body, self._message_type):
            raise TypeError(f"publisher of {self._message_type.__name__} got {type(body).__name__}")
        header = Header(self._next_seq, time.time_ns(), self._source, SCHEMA_VERSION, self._epoch_ns)
        self._next_seq += 1
        self._publisher.put(encode(body, header))
        return header

    def wait_matched(self, timeout_s: float) -> bool:
        """Wait until at least one subscriber on the network matches this publisher's key."""
        deadline = time.monotonic() + timeout_s
        publisher = self._matching if self._matching is not None else self._publisher
        assert isinstance(publisher, zenoh.Publisher)
        while not _is_matched(publisher):
            if time.monotonic() >= deadline:
                return False
            time.sleep(0.005)
        return True


@dataclass(frozen=True, slots=True)
class SeqMark:
    """Where one source's stream stands: its run (header.epoch) and the newest seq seen in it."""

    epoch: int
    seq: int


def sequence_step(last: SeqMark | None, header: Header) -> tuple[int, bool]:
    """(messages missing just before `header`'s, whether it starts a new run of its source).

    A new epoch from a source is a restart: its seqs start again, and nothing is counted missing
    (whatever it published before this receiver saw it, as for a source seen for the first time).
    Within a run a step of n > 1 misses n - 1; a seq that does not increase misses nothing. Version-1
    headers have epoch 0 throughout, so their restarts look like a seq that went back (no gap).
    """
    if last is None:
        return 0, False
    if header.epoch != last.epoch:
        return 0, True
    return max(0, header.seq - last.seq - 1), False


@dataclass(slots=True)
class InboxStats:
    accepted: int = 0
    rejected: int = 0
    gaps: int = 0  # messages missing by their seqs, within each run of each source
    restarts: int = 0  # a source seen again under a new epoch (a restarted host): not gaps
    missed: int = 0  # samples Zenoh detected as lost and could not recover (advanced subscribers)
    # Arrivals dropped unread because the consumer fell behind: a whole capacity, or further than it
    # chose to catch up on (drop_oldest). Each also shows as a gap in the seqs of what was read.
    overflowed: int = 0
    last_rejection: str = ""
    last_rejection_ns: int = 0  # received_ns of the newest rejected payload (to order it among others)
    last_seq_by_source: dict[str, SeqMark] = field(default_factory=dict)


class Inbox(Generic[M]):
    """Receives one message type into a queue; drain() validates and returns them.

    Every payload is looked at, so every bad one is counted and a flood of garbage cannot push
    a valid command out. A consumer that wants only the newest command calls newest(). Drain
    every inbox regularly: a full FIFO stalls the session's receive thread.

    A payload over its type's size cap (MAX_BYTES: a command's is 1 KiB) is rejected on its length
    alone, never copied out of Zenoh nor decoded: a 64 KiB hostile payload costs the consumer
    2-6 us of CPU, where decoding one of tiny containers took ~6 ms.

    By default samples wait in a Zenoh-side FIFO and `received_ns` is the time drain() takes them,
    so it includes the wait for the next drain. With `stamp_arrival`, a tiny callback stamps each
    sample's arrival time and queues it, so `received_ns` is the true arrival time in this process
    (and `taken_ns` the drain's); given a `doorbell` too, the callback rings it, so the consumer can
    block on the doorbell instead of polling.

    `advanced`: a Zenoh advanced subscriber (for the state keys, whose publishers keep a cache): it
    gets each publisher's newest sample at once, recovers lost samples from the cache, delivers in
    order, and reports what it could not recover, counted in `stats.missed` and logged.
    """

    def __init__(
        self,
        session: zenoh.Session,
        key: str,
        message_type: type[M],
        relative_key: str,
        capacity: int,
        doorbell: threading.Event | None = None,
        advanced: bool = False,
        stamp_arrival: bool = False,
    ) -> None:
        self._message_type = message_type
        self.key = relative_key
        self.stats = InboxStats()
        self._fifo: zenoh.Subscriber[zenoh.Handler[zenoh.Sample]] | None = None
        self._advanced_fifo: zenoh.ext.AdvancedSubscriber[_SampleFifo] | None = None
        self._subscriptions: list[zenoh.Subscriber[None] | zenoh.ext.AdvancedSubscriber[None]] = []
        self._miss_listener: zenoh.ext.SampleMissListener[None] | None = None
        self._max_bytes = message_type.MAX_BYTES
        # (received_ns, payload), or (received_ns, its size) for a payload over the cap, not copied.
        self._arrivals: deque[tuple[int, bytes | int]] = deque(maxlen=capacity)
        self._misses: deque[tuple[str, int]] = deque()  # (publisher's Zenoh id, samples missed)
        stamped = stamp_arrival or doorbell is not None
        on_sample = self._arrival_callback(capacity, doorbell) if stamped else None
        if not advanced:
            if on_sample is None:
                self._fifo = session.declare_subscriber(key, zenoh.handlers.FifoChannel(capacity))
            else:
                self._subscriptions.append(session.declare_subscriber(key, on_sample))
            return
        history = zenoh.ext.HistoryConfig(detect_late_publishers=True, max_samples=HISTORY_SAMPLES)
        recovery = zenoh.ext.RecoveryConfig(heartbeat=True, periodic_queries=None)
        subscriber: zenoh.ext.AdvancedSubscriber[None] | zenoh.ext.AdvancedSubscriber[_SampleFifo]
        if on_sample is None:
            subscriber = self._advanced_fifo = zenoh.ext.declare_advanced_subscriber(
                session, key, zenoh.handlers.FifoChannel(capacity), history=history, recovery=recovery
            )
        else:
            callback_subscriber = zenoh.ext.declare_advanced_subscriber(
                session, key, on_sample, history=history, recovery=recovery
            )
            self._subscriptions.append(callback_subscriber)
            subscriber = callback_subscriber
        misses = self._misses

        def on_miss(miss: zenoh.ext.Miss) -> None:
            misses.append((str(miss.source.zid), miss.nb))  # counted and logged by drain()

        self._miss_listener = subscriber.sample_miss_listener(on_miss)

    def _arrival_callback(
        self, capacity: int, doorbell: threading.Event | None
    ) -> Callable[[zenoh.Sample], None]:
        arrivals, stats, max_bytes = self._arrivals, self.stats, self._max_bytes

        def on_sample(sample: zenoh.Sample) -> None:
            # Runs on Zenoh's callback thread and needs the GIL: stamp, queue, ring; nothing else.
            if len(arrivals) == capacity:
                stats.overflowed += 1  # the deque drops its oldest: say so, never silently
            size_bytes = len(sample.payload)
            taken = sample.payload.to_bytes() if size_bytes <= max_bytes else size_bytes
            arrivals.append((time.time_ns(), taken))
            if doorbell is not None:
                doorbell.set()

        return on_sample

    def drain(self, limit: int = 100_000) -> list[Received[M]]:
        """Every valid message waiting now, oldest first; invalid ones are counted and logged, and
        so are samples Zenoh reported missed."""
        self._count_misses()
        fifo = self._fifo if self._fifo is not None else self._advanced_fifo
        out: list[Received[M]] = []
        for _ in range(limit):
            arrival: tuple[int, bytes | int]
            if fifo is not None:
                sample = fifo.try_recv()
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
            taken_ns = time.time_ns() if fifo is None else received_ns  # popped after it was stamped
            if isinstance(payload, int):
                too_large = size_error(self._message_type, payload, self.key)
                assert too_large is not None
                self._reject(str(too_large), received_ns)
                continue
            received = self._accept(payload, received_ns, taken_ns)
            if received is not None:
                out.append(received)
        return out

    def _count_misses(self) -> None:
        while self._misses:
            publisher, count = self._misses.popleft()
            self.stats.missed += count
            log.warning(
                "%s: %d samples from publisher %s missed (lost, and no longer in its cache); %d in all",
                self.key, count, publisher, self.stats.missed,
            )  # fmt: skip

    def waiting(self) -> int:
        """Samples arrived and not drained yet; an inbox that stamps arrivals only (a polled one's
        queue is Zenoh's and cannot be counted)."""
        assert self._fifo is None and self._advanced_fifo is None, "a polled inbox cannot count"
        return len(self._arrivals)

    def drop_oldest(self, keep: int) -> int:
        """Drop all but the newest `keep` arrivals unread, counted in stats.overflowed, and return how
        many: a consumer that can look at only so many before it must act keeps the newest. An inbox
        that stamps arrivals only."""
        dropped = max(0, self.waiting() - keep)
        if dropped == 0:
            return 0
        for _ in range(dropped):
            self._arrivals.popleft()
        before, self.stats.overflowed = self.stats.overflowed, self.stats.overflowed + dropped
        if (
            before < _LOG_FIRST_REJECTIONS
            or before // _LOG_EVERY_NTH_DROP != self.stats.overflowed // _LOG_EVERY_NTH_DROP
        ):
            log.warning(
                "%s: %d dropped unread, the consumer behind (kept the newest %d); %d in all",
                self.key, dropped, keep, self.stats.overflowed,
            )  # fmt: skip
        return dropped

    def newest(self) -> Received[M] | None:
        """The newest valid message waiting now (older ones are counted and dropped)."""
        messages = self.drain()
        return messages[-1] if messages else None

    def _accept(self, payload: bytes, received_ns: int, taken_ns: int) -> Received[M] | None:
        try:
            envelope = decode(self._message_type, payload, self.key)
        except MessageError as error:
            self._reject(str(error), received_ns)
            return None
        header = envelope.header
        last = self.stats.last_seq_by_source.get(header.source)
        missing, restarted = sequence_step(last, header)
        self.stats.gaps += missing
        if restarted:
            assert last is not None
            self.stats.restarts += 1
            log.info(
                "%s: %s restarted (epoch %d, was %d; seq %d, was %d): a restart, not a gap",
                self.key, header.source, header.epoch, last.epoch, header.seq, last.seq,
            )  # fmt: skip
        self.stats.last_seq_by_source[header.source] = SeqMark(header.epoch, header.seq)
        self.stats.accepted += 1
        return Received(header, envelope.body, received_ns, taken_ns, payload)

    def _reject(self, reason: str, received_ns: int) -> None:
        self.stats.rejected += 1
        self.stats.last_rejection = reason
        self.stats.last_rejection_ns = received_ns
        count = self.stats.rejected
        if count <= _LOG_FIRST_REJECTIONS or count % _LOG_EVERY_NTH_REJECTION == 0:
            log.warning("rejected message #%d on %s: %s", count, self.key, reason)

    def close(self) -> None:
        # zenoh.ext's stub leaves some undeclare() untyped.
        for subscription in (self._miss_listener, self._fifo, self._advanced_fifo, *self._subscriptions):
            if subscription is not None:
                subscription.undeclare()  # type: ignore[no-untyped-call, unused-ignore]
        self._subscriptions.clear()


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

    def __init__(
        self, session: zenoh.Session, keys: KeySpace, role: str, host_id: str, epoch_ns: int | None = None
    ) -> None:
        self.session = session
        self.keys = keys
        self.role = role
        self.host_id = check_host_id(host_id)
        # This run of the host: every header it sends carries it, so a restart is told from a loss.
        self.epoch_ns = time.time_ns() if epoch_ns is None else epoch_ns
        self.doorbell = threading.Event()
        self._token: zenoh.LivelinessToken | None = None
        self._queryables: list[zenoh.Queryable[None]] = []

    def announce(self) -> None:
        """Declare this host's liveliness token and its clock queryable: call after declaring every
        inbox and publisher, so a host that sees the token can rely on them being in place."""
        if self._token is None:
            clock_key = self.keys.clock(self.role, self.host_id)
            self._queryables.append(
                self.session.declare_queryable(clock_key, ClockAnswer(clock_key, self.host_id, self.epoch_ns))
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
        key = self.keys.full(message_type.KEY)
        zenoh_publisher = self.session.declare_publisher(
            key, congestion_control=zenoh.CongestionControl.DROP, express=False
        )
        if message_type not in STATE_TYPES:
            return Publisher(zenoh_publisher, message_type, self.host_id, self.epoch_ns)
        miss_detection = zenoh.ext.MissDetectionConfig(heartbeat=HEARTBEAT_S, sporadic_heartbeat=None)
        advanced = zenoh.ext.declare_advanced_publisher(
            self.session,
            key,
            congestion_control=zenoh.CongestionControl.DROP,
            express=False,
            cache=zenoh.ext.CacheConfig(max_samples=CACHE_SAMPLES),
            sample_miss_detection=miss_detection,
            publisher_detection=True,
        )
        return Publisher(advanced, message_type, self.host_id, self.epoch_ns, matching=zenoh_publisher)

    def inbox(
        self, message_type: type[M], capacity: int = 16_384, stamp_arrival: bool = False, ring: bool = True
    ) -> Inbox[M]:
        """Subscribe to `message_type`; `capacity` messages may wait between two drains.

        stamp_arrival=True: received_ns is the arrival time, and (with `ring`) the inbox rings
        `doorbell` (see wait_for_messages): for a loop that waits for messages rather than ticks. A
        loop that ticks on a clock and drains each tick passes ring=False: the arrival stamps, and
        no wake-ups it would not use."""
        return Inbox(
            self.session,
            self.keys.full(message_type.KEY),
            message_type,
            message_type.KEY,
            capacity,
            self.doorbell if stamp_arrival and ring else None,
            advanced=message_type in STATE_TYPES,
            stamp_arrival=stamp_arrival,
        )

    def presence(self) -> Presence:
        return Presence(self.session, self.keys)

    def serve(self, message_type: type[M], body: M) -> None:
        """Answer every query on message_type's key with `body` (e.g. the robot model, the world).

        The payload is encoded once; the header's stamp is when the answer was made."""
        header = Header(0, time.time_ns(), self.host_id, SCHEMA_VERSION, self.epoch_ns)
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
            now_ns = time.time_ns()
            return Received(envelope.header, envelope.body, now_ns, now_ns, payload)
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
    as a round-trip probe of that size) and a `header` like every message's (seq +1 per reply, the
    host's epoch)."""

    def __init__(self, key: str, source: str, epoch_ns: int) -> None:
        self._key = key
        self._source = source
        self._epoch_ns = epoch_ns
        self._seqs = itertools.count()  # next() is atomic: queries may be answered on several threads

    def __call__(self, query: zenoh.Query) -> None:
        now_ns = time.time_ns()
        echo = query.payload.to_bytes() if query.payload is not None else b""
        header = Header(next(self._seqs), now_ns, self._source, SCHEMA_VERSION, self._epoch_ns)
        reply = {
            "time_ns": now_ns,
            "echo": echo if len(echo) <= MAX_PAYLOAD_BYTES else b"",
            "header": to_wire(header),
        }
        query.reply(self._key, msgpack.packb(reply, use_bin_type=True))
