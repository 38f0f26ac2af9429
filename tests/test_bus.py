"""The typed bus over two real Zenoh sessions on a loopback endpoint (scouting off)."""

from __future__ import annotations

import time

import msgpack
import pytest
import zenoh
from conftest import wait_until
from samples import SAMPLES

from schemas import MESSAGE_TYPES, SCHEMA_VERSION, KeySpace, Setpoint, VehiclePose
from schemas.bus import Bus, Received
from schemas.conformance_kit import SAMPLES as KIT_SAMPLES
from schemas.conformance_kit import padded_to


@pytest.mark.parametrize("message_type", MESSAGE_TYPES, ids=lambda t: t.KEY)
def test_every_message_type_crosses_the_bus_with_its_header(
    session_pair: tuple[zenoh.Session, zenoh.Session], message_type: type
) -> None:
    sender = Bus(session_pair[0], KeySpace(), "sim-host", "sender-1")
    receiver = Bus(session_pair[1], KeySpace(), "avatar-host", "receiver-1")
    inbox = receiver.inbox(message_type)
    publisher = sender.publisher(message_type)
    assert publisher.wait_matched(5.0)
    before_ns = time.time_ns()
    headers = [publisher.publish(SAMPLES[message_type]) for _ in range(3)]
    received: list[Received[object]] = []
    assert wait_until(lambda: len(received.__iadd__(inbox.drain())) >= 3, 5.0)
    assert [r.body for r in received] == [SAMPLES[message_type]] * 3
    assert [r.header.seq for r in received] == [0, 1, 2] == [h.seq for h in headers]
    assert all(r.header.source == "sender-1" and r.header.version == SCHEMA_VERSION for r in received)
    assert all(before_ns <= r.header.stamp_ns <= r.received_ns for r in received)
    assert 0 < received[0].delay_ns < 5_000_000_000
    assert inbox.stats.accepted == 3 and inbox.stats.rejected == 0 and inbox.stats.gaps == 0


def test_an_arrival_stamped_inbox_that_overflows_counts_what_it_dropped(
    session_pair: tuple[zenoh.Session, zenoh.Session],
) -> None:
    sender = Bus(session_pair[0], KeySpace(), "sim-host", "sim")
    receiver = Bus(session_pair[1], KeySpace(), "avatar-host", "avatar")
    inbox = receiver.inbox(VehiclePose, capacity=4, stamp_arrival=True)
    publisher = sender.publisher(VehiclePose)
    assert publisher.wait_matched(5.0)
    for _ in range(10):
        publisher.publish(SAMPLES[VehiclePose])
    assert wait_until(lambda: inbox.stats.overflowed == 6, 5.0), inbox.stats
    kept = inbox.drain()
    assert [m.header.seq for m in kept] == [6, 7, 8, 9]  # the newest four; the six before are counted
    assert inbox.stats.gaps == 0  # nothing was seen before the drain, so no gap can be inferred


def test_newest_returns_the_last_valid_message_even_behind_garbage(
    session_pair: tuple[zenoh.Session, zenoh.Session],
) -> None:
    sender = Bus(session_pair[0], KeySpace(), "operator-host", "op")
    inbox = Bus(session_pair[1], KeySpace(), "sim-host", "sim").inbox(Setpoint)
    publisher = sender.publisher(Setpoint)
    raw = session_pair[0].declare_publisher("cmd/setpoint")
    assert publisher.wait_matched(5.0)
    for _ in range(20):
        last = publisher.publish(SAMPLES[Setpoint])
    for _ in range(20):
        raw.put(b"garbage after the last valid setpoint")
    newest: list[Received[Setpoint]] = []

    def all_arrived() -> bool:
        message = inbox.newest()
        if message is not None:
            newest.append(message)
        return inbox.stats.accepted + inbox.stats.rejected == 40

    assert wait_until(all_arrived, 5.0)
    assert newest[-1].header.seq == last.seq
    assert inbox.stats.rejected == 20


def test_garbage_is_rejected_counted_and_not_returned(
    session_pair: tuple[zenoh.Session, zenoh.Session],
) -> None:
    inbox = Bus(session_pair[1], KeySpace(), "sim-host", "sim").inbox(Setpoint)
    raw = session_pair[0].declare_publisher("cmd/setpoint")
    deadline = time.monotonic() + 5.0
    while not raw.matching_status.matching and time.monotonic() < deadline:
        time.sleep(0.01)
    for garbage in (b"", b"\xff\xfe", b"\x93\x01\x02\x03", b"{not json either}"):
        raw.put(garbage)
    accepted: list[Received[Setpoint]] = []

    def all_rejected() -> bool:
        accepted.extend(inbox.drain())
        return inbox.stats.rejected == 4

    assert wait_until(all_rejected, 5.0)
    assert accepted == [] and inbox.stats.accepted == 0
    assert "cmd/setpoint: field '<payload>'" in inbox.stats.last_rejection


HOSTILE_COUNT = 100


def _tiny_containers(size_bytes: int) -> bytes:
    """Valid msgpack of about `size_bytes`: a map whose field holds ~size_bytes empty arrays, the
    payload that costs most to unpack (one Python list a byte, ~6 ms for 60 KiB)."""
    packed: bytes = msgpack.packb({"header": {}, "x": [[[]] * 60] * (size_bytes // 61)})
    return packed


@pytest.mark.parametrize("stamp_arrival", [False, True], ids=["fifo", "stamped"])
def test_an_oversized_command_is_rejected_on_its_length_and_the_valid_ones_still_arrive(
    session_pair: tuple[zenoh.Session, zenoh.Session], stamp_arrival: bool
) -> None:
    sender = Bus(session_pair[0], KeySpace(), "operator-host", "op")
    inbox = Bus(session_pair[1], KeySpace(), "sim-host", "sim").inbox(Setpoint, stamp_arrival=stamp_arrival)
    publisher = sender.publisher(Setpoint)
    raw = session_pair[0].declare_publisher("cmd/setpoint", congestion_control=zenoh.CongestionControl.BLOCK)
    assert publisher.wait_matched(5.0)
    hostile = _tiny_containers(60 * 1024)
    for _ in range(HOSTILE_COUNT):
        raw.put(hostile)
        last = publisher.publish(SAMPLES[Setpoint])
    taken: list[Received[Setpoint]] = []
    cpu_s = 0.0

    def all_arrived() -> bool:
        nonlocal cpu_s
        started_s = time.thread_time()
        taken.extend(inbox.drain())
        cpu_s += time.thread_time() - started_s
        return inbox.stats.accepted + inbox.stats.rejected == 2 * HOSTILE_COUNT

    assert wait_until(all_arrived, 10.0), inbox.stats
    assert inbox.stats.rejected == HOSTILE_COUNT and inbox.stats.accepted == HOSTILE_COUNT
    assert [m.header.seq for m in taken] == list(range(last.seq + 1))
    cap = Setpoint.MAX_BYTES
    reason = f"{len(hostile)} bytes, at most {cap}"
    assert inbox.stats.last_rejection == f"cmd/setpoint: field '<payload>': {reason}"
    # Decoding them would take ~0.6 s of this thread's CPU; refusing them on their length a few ms
    # (with the valid ones decoded too). The bound is generous: CPU time, not wall-clock.
    assert cpu_s < 0.1, f"{cpu_s * 1e3:.1f} ms of CPU to take in {2 * HOSTILE_COUNT} payloads"


def test_a_state_message_of_60_kib_still_crosses_the_bus(
    session_pair: tuple[zenoh.Session, zenoh.Session],
) -> None:
    """Only commands have the small cap: a large message on a 64 KiB key (a newer sim's extra
    fields, ignored here) is taken."""
    inbox = Bus(session_pair[1], KeySpace(), "avatar-host", "avatar").inbox(VehiclePose)
    raw = session_pair[0].declare_publisher("vehicle/pose")
    assert wait_until(lambda: bool(raw.matching_status.matching), 5.0)
    payload = padded_to(VehiclePose.KEY, 60 * 1024)  # the conformance kit's sample, padded
    assert VehiclePose.MAX_BYTES > len(payload) > Setpoint.MAX_BYTES
    raw.put(payload)
    taken: list[Received[VehiclePose]] = []
    assert wait_until(lambda: bool(taken.extend(inbox.drain()) or taken), 5.0), inbox.stats
    assert taken[0].body == KIT_SAMPLES[VehiclePose.KEY] and inbox.stats.rejected == 0


def test_namespaces_keep_vehicles_apart(session_pair: tuple[zenoh.Session, zenoh.Session]) -> None:
    namespaces = ("fleet/v1", "fleet/v2", "")
    publishers = [
        Bus(session_pair[0], KeySpace(ns), "sim-host", f"vehicle{i}").publisher(VehiclePose)
        for i, ns in enumerate(namespaces)
    ]
    inboxes = [
        Bus(session_pair[1], KeySpace(ns), "avatar-host", f"avatar{i}").inbox(VehiclePose)
        for i, ns in enumerate(namespaces)
    ]
    assert all(p.wait_matched(5.0) for p in publishers)
    for publisher in publishers:  # every vehicle publishes once; each avatar must see only its own
        publisher.publish(SAMPLES[VehiclePose])
    received: list[list[Received[VehiclePose]]] = [[], [], []]

    def each_got_one() -> bool:
        for inbox, messages in zip(inboxes, received, strict=True):
            messages.extend(inbox.drain())
        return all(messages for messages in received)

    assert wait_until(each_got_one, 5.0)
    each_got_one()
    sources = [[m.header.source for m in messages] for messages in received]
    assert sources == [["vehicle0"], ["vehicle1"], ["vehicle2"]]


def test_presence_sees_hosts_come_and_go(session_pair: tuple[zenoh.Session, zenoh.Session]) -> None:
    watcher = Bus(session_pair[1], KeySpace(), "avatar-host", "watcher").presence()
    vehicle = Bus(session_pair[0], KeySpace(), "sim-host", "vehicle-7")
    vehicle.announce()
    assert watcher.wait_for("sim-host", 5.0)
    assert watcher.online["sim-host"] == {"vehicle-7"}
    vehicle.close()
    assert wait_until(lambda: not watcher.drain() and not watcher.is_online("sim-host"), 5.0)


def test_invalid_host_id_is_refused(session_pair: tuple[zenoh.Session, zenoh.Session]) -> None:
    with pytest.raises(ValueError, match="host id"):
        Bus(session_pair[0], KeySpace(), "sim-host", "bad/id*")


def test_invalid_namespace_is_refused() -> None:
    with pytest.raises(ValueError, match="namespace"):
        KeySpace("fleet/**")


@pytest.mark.parametrize("name", ["vehicle.json5", "ground.json5"])
def test_shipped_zenoh_configs_load_with_a_one_second_lease(name: str) -> None:
    from pathlib import Path

    config = zenoh.Config.from_file(str(Path(__file__).resolve().parent.parent / "deploy" / "zenoh" / name))
    assert config.get_json("transport/link/tx/lease") == "1000"
    assert config.get_json("scouting/multicast/enabled") == "false"


def test_command_line_flags_override_the_config_file() -> None:
    from pathlib import Path

    from schemas.runtime import ZenohOptions, zenoh_config

    config_file = Path(__file__).resolve().parent.parent / "deploy" / "zenoh" / "vehicle.json5"
    options = ZenohOptions(
        mode="peer",
        listen=("tcp/127.0.0.1:17999",),
        config_file=config_file,
        multicast_scouting=True,
        host_id="h",
    )
    config = zenoh_config(options)
    assert config.get_json("listen/endpoints") == '["tcp/127.0.0.1:17999"]'
    assert config.get_json("transport/link/tx/lease") == "1000"


def test_hosts_run_without_a_config_file_get_the_one_second_lease_and_the_deeper_queue() -> None:
    from schemas.runtime import ZenohOptions, zenoh_config

    config = zenoh_config(ZenohOptions(multicast_scouting=False, host_id="h"))
    assert config.get_json("transport/link/tx/lease") == "1000"
    assert config.get_json("transport/link/tx/queue/size/data") == "16"


def test_hosts_run_without_a_config_file_retry_a_lost_link_at_least_every_half_second() -> None:
    """Zenoh's default backs off to a retry every 4 s: a restarted vehicle would wait that long."""
    import json

    from schemas.runtime import ZenohOptions, zenoh_config

    options = ZenohOptions(connect=("tcp/127.0.0.1:17999",), multicast_scouting=False, host_id="h")
    retry = json.loads(zenoh_config(options).get_json("connect/retry"))
    assert retry == {"period_init_ms": 100, "period_max_ms": 500, "period_increase_factor": 2.0}


def test_a_missing_config_file_is_named() -> None:
    from pathlib import Path

    from schemas.runtime import ZenohOptions, zenoh_config

    options = ZenohOptions(config_file=Path("/nonexistent/z.json5"), multicast_scouting=True, host_id="h")
    with pytest.raises(FileNotFoundError, match=r"/nonexistent/z\.json5"):
        zenoh_config(options)


def test_every_shipped_config_and_the_default_keep_a_deep_transmit_queue() -> None:
    from pathlib import Path

    from schemas.runtime import ZenohOptions, zenoh_config

    configs = [zenoh_config(ZenohOptions(multicast_scouting=False, host_id="h"))]
    folder = Path(__file__).resolve().parent.parent / "deploy" / "zenoh"
    configs += [zenoh.Config.from_file(str(path)) for path in sorted(folder.glob("*.json5"))]
    for config in configs:
        assert config.get_json("transport/link/tx/queue/size/data") == "16"
        assert config.get_json("transport/link/tx/queue/congestion_control/drop/wait_before_drop") == "20000"


def test_clock_replies_come_on_each_hosts_own_key_with_a_header(
    session_pair: tuple[zenoh.Session, zenoh.Session],
) -> None:
    """A get on clock/** is answered by every host, each on its own clock/<role>/<id> and with a
    header naming it, so the asker can tell who answered (and the seq counts the replies)."""
    import msgpack

    hosts = [Bus(session_pair[0], KeySpace("fleet"), "sim-host", "sim-1")]
    hosts.append(Bus(session_pair[0], KeySpace("fleet"), "operator-host", "op-1"))
    for host in hosts:
        host.announce()
    expected = {"fleet/clock/sim-host/sim-1": "sim-1", "fleet/clock/operator-host/op-1": "op-1"}

    def answers() -> dict[str, dict[str, object]]:
        replies = session_pair[1].get("fleet/clock/**", payload=b"ping", timeout=2.0)
        return {str(r.ok.key_expr): msgpack.unpackb(r.ok.payload.to_bytes()) for r in replies if r.ok}

    assert wait_until(lambda: set(answers()) == set(expected), 10.0), answers()
    before_ns = time.time_ns()
    second = answers()
    for key, source in expected.items():
        answer = second[key]
        header = answer["header"]
        assert isinstance(header, dict)
        assert header["source"] == source and header["version"] == SCHEMA_VERSION
        assert header["stamp_ns"] == answer["time_ns"] and abs(before_ns - header["stamp_ns"]) < 5e9
        assert answer["echo"] == b"ping"
        assert header["seq"] >= 1  # one reply at least went out before: seq counts up per reply
    third = answers()
    for key in expected:
        assert third[key]["header"]["seq"] == second[key]["header"]["seq"] + 1  # type: ignore[index]
    for host in hosts:
        host.close()


def test_a_restarted_publisher_counts_as_a_restart_and_a_lost_message_as_a_gap(
    session_pair: tuple[zenoh.Session, zenoh.Session],
) -> None:
    """The same host id twice, as a host restarted (seq from 0 again, a new epoch): a restart, no
    gap; then a message lost within the new run (seq 3 never sent): one gap; then a version-1 writer
    under another id, whose epoch 0 never reads as a restart."""
    import msgpack

    from schemas import Header, encode

    receiver = Bus(session_pair[1], KeySpace(), "avatar-host", "avatar")
    inbox = receiver.inbox(VehiclePose, stamp_arrival=True)
    received: list[Received[VehiclePose]] = []
    first = Bus(session_pair[0], KeySpace(), "sim-host", "sim", epoch_ns=1_000)
    publisher = first.publisher(VehiclePose)
    assert publisher.wait_matched(5.0)
    for _ in range(5):
        publisher.publish(SAMPLES[VehiclePose])
    assert wait_until(lambda: len(received.__iadd__(inbox.drain())) >= 5, 5.0)
    again = Bus(session_pair[0], KeySpace(), "sim-host", "sim", epoch_ns=2_000)
    assert again.epoch_ns != first.epoch_ns
    restarted = again.publisher(VehiclePose)
    for _ in range(3):
        restarted.publish(SAMPLES[VehiclePose])
    assert wait_until(lambda: len(received.__iadd__(inbox.drain())) >= 8, 5.0)
    assert [(r.header.epoch, r.header.seq) for r in received] == [(1_000, s) for s in range(5)] + [
        (2_000, s) for s in range(3)
    ]
    assert (inbox.stats.restarts, inbox.stats.gaps) == (1, 0), inbox.stats
    raw = session_pair[0].declare_publisher("vehicle/pose")
    raw.put(encode(SAMPLES[VehiclePose], Header(4, time.time_ns(), "sim", SCHEMA_VERSION, 2_000)))
    for seq in (7, 8, 0, 1):  # a version-1 writer: no epoch; its seq going back is no gap, no restart
        v1 = msgpack.unpackb(encode(SAMPLES[VehiclePose], Header(seq, time.time_ns(), "old-sim", 1)))
        assert "epoch" not in v1["header"]
        raw.put(msgpack.packb(v1))
    assert wait_until(lambda: len(received.__iadd__(inbox.drain())) >= 13, 5.0)
    assert (inbox.stats.restarts, inbox.stats.gaps, inbox.stats.accepted) == (1, 1, 13), inbox.stats
    for bus in (first, again, receiver):
        bus.close()


def test_sequence_steps_tell_restarts_from_losses() -> None:
    from schemas import Header
    from schemas.bus import SeqMark, sequence_step

    def at(seq: int, epoch: int) -> Header:
        return Header(seq, 1, "sim", SCHEMA_VERSION, epoch)

    assert sequence_step(None, at(40, 5)) == (0, False)  # first seen: nothing inferred
    assert sequence_step(SeqMark(5, 40), at(41, 5)) == (0, False)
    assert sequence_step(SeqMark(5, 40), at(44, 5)) == (3, False)
    assert sequence_step(SeqMark(5, 40), at(40, 5)) == (0, False)  # a duplicate misses nothing
    assert sequence_step(SeqMark(5, 40), at(0, 6)) == (0, True)
    assert sequence_step(SeqMark(5, 40), at(9, 6)) == (0, True)  # a new run: not a gap either
    assert sequence_step(SeqMark(6, 0), at(7, 5)) == (0, True)  # epochs compare for equality only
    assert sequence_step(SeqMark(0, 9), at(0, 0)) == (0, False)  # version 1 (epoch 0): as before


def test_state_inboxes_get_the_newest_state_at_once_and_report_what_zenoh_could_not_recover(
    session_pair: tuple[zenoh.Session, zenoh.Session],
) -> None:
    """A joiner gets the newest state from the publisher's cache without waiting for the next one;
    a receiver that stalls Zenoh's receive thread (a full FIFO, never drained) makes the sender drop
    samples: those still in the cache are recovered, the older ones are reported missed (counted and
    told apart from seq gaps, which count them too)."""
    from schemas import VehicleStatus

    sender = Bus(session_pair[0], KeySpace(), "sim-host", "sim")
    status = sender.publisher(VehicleStatus)
    published = [status.publish(SAMPLES[VehicleStatus]) for _ in range(3)]
    joiner = Bus(session_pair[1], KeySpace(), "avatar-host", "late").inbox(VehicleStatus)
    newest: list[Received[VehicleStatus]] = []
    assert wait_until(lambda: bool(newest.__iadd__(joiner.drain())), 5.0), "no history from the cache"
    # The newest state at once (with, when Zenoh found the publisher after the joiner's first query,
    # the older samples its cache still holds, in order).
    seqs = [m.header.seq for m in newest]
    assert seqs[-1] == published[-1].seq and seqs == list(range(seqs[0], seqs[-1] + 1)), seqs
    assert joiner.stats.gaps == 0 and joiner.stats.missed == 0

    poses = sender.publisher(VehiclePose)
    stalled = Bus(session_pair[1], KeySpace(), "avatar-host", "stalled").inbox(VehiclePose, capacity=2)
    assert poses.wait_matched(5.0)
    count = 40_000  # ≈ 16 MB: more than the socket buffers and the transmit queue hold
    for _ in range(count):
        poses.publish(SAMPLES[VehiclePose])
    received: list[Received[VehiclePose]] = []
    assert wait_until(
        lambda: bool(received.__iadd__(stalled.drain())) and received[-1].header.seq == count - 1, 20.0
    ), stalled.stats
    stats = stalled.stats
    # Zenoh reports a miss once its recovery query has come back without the samples: maybe later.
    assert wait_until(lambda: not stalled.drain() and stats.missed >= stats.gaps > 0, 10.0), stats
    print(f"\n{count} published, {len(received)} received; gaps {stats.gaps}, missed {stats.missed}")
    assert [m.header.seq for m in received] == sorted({m.header.seq for m in received})  # in order
    assert stats.missed > 0 and len(received) + stats.gaps == count, stats
