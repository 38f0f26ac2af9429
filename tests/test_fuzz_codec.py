"""Fuzzing the codec: whatever the bytes, decode returns a valid message or raises MessageError naming
the key and the field; never another exception, never a hang.

Hypothesis settings come from the profile tests/conftest.py loads (fixed examples under CI=true).
"""

from __future__ import annotations

import dataclasses
import math
import re
import struct
import time
from collections.abc import Callable
from typing import Any

import msgpack
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from samples import SAMPLES
from wire_strategies import (
    REQUIRED,
    MessageType,
    Node,
    WireMap,
    adversarial_python,
    adversarial_wire,
    any_size_integers,
    assert_struct_conforms,
    message_nodes,
    message_types,
    msgpack_trees,
    nested_lists,
    protocol_trees,
    replaced,
    show,
    valid_message,
    value_at,
    without,
    wrong_type,
)

from schemas import (
    MAX_PAYLOAD_BYTES,
    MESSAGE_TYPES,
    SCHEMA_VERSION,
    Envelope,
    MessageError,
    decode,
    encode,
    messages,
)
from schemas.fields import FieldError, Float, Int, Nested, UnitQuaternion, check_struct, to_wire
from schemas.messages import READABLE_VERSIONS

FUZZED_TYPES = message_types()
# Generous: a decode of at most 64 KiB takes well under 10 ms; this only catches a hang or a slow path.
DECODE_BOUND_S = 1.0
HEADER = messages.Header(
    seq=7, stamp_ns=1_765_000_000_123_456_789, source="sim-host-a", version=SCHEMA_VERSION
)

each_type = pytest.mark.parametrize("message_type", FUZZED_TYPES, ids=lambda t: t.KEY)
# The profile (tests/conftest.py) sets the examples a property gets; one run per message type
# shares them among the types.
_PROFILE = settings.default
assert _PROFILE is not None
EXAMPLES_PER_PROPERTY = _PROFILE.max_examples
shared_among_types = settings(max_examples=max(10, EXAMPLES_PER_PROPERTY // len(FUZZED_TYPES)))


def each_type_drawing(test: Callable[..., None]) -> Callable[..., None]:
    """A property of every message type, the profile's examples shared among them, drawing from `data`."""
    drawing: Callable[..., None] = each_type(shared_among_types(given(data=st.data())(test)))
    return drawing


def pack(value: object, single_float: bool = False) -> bytes:
    packed: bytes = msgpack.packb(value, use_bin_type=True, use_single_float=single_float)
    return packed


def sample_map(message_type: MessageType) -> WireMap:
    wire = to_wire(SAMPLES[message_type])
    wire["header"] = to_wire(HEADER)
    return wire


def decode_or_reject(message_type: MessageType, payload: bytes) -> Envelope[Any] | MessageError:
    """The property every payload must satisfy: a valid, round-tripping message, or MessageError
    naming the key and a field of the type; in bounded time."""
    key = f"fuzz/{message_type.KEY}"
    started_s = time.perf_counter()
    try:
        envelope = decode(message_type, payload, key)
    except MessageError as error:
        assert time.perf_counter() - started_s < DECODE_BOUND_S
        assert error.key == key and error.reason
        assert _field_root(error.field) in {"<payload>", "header", *_field_names(message_type)}, error
        return error
    assert time.perf_counter() - started_s < DECODE_BOUND_S
    assert isinstance(envelope.body, message_type) and isinstance(envelope.header, messages.Header)
    assert envelope.header.version == SCHEMA_VERSION
    assert_struct_conforms(envelope.header)
    assert_struct_conforms(envelope.body)
    assert decode(message_type, encode(envelope.body, envelope.header), key) == envelope
    return envelope


def _field_root(field: str) -> str:
    return field if field == "<payload>" else re.split(r"[.\[]", field)[0]


def _field_names(struct_type: type) -> set[str]:
    return {field.name for field in dataclasses.fields(struct_type)}


def rejected(message_type: MessageType, payload: bytes) -> MessageError:
    outcome = decode_or_reject(message_type, payload)
    assert isinstance(outcome, MessageError), f"accepted: {outcome}"
    return outcome


def accepted(message_type: MessageType, payload: bytes) -> Envelope[Any]:
    outcome = decode_or_reject(message_type, payload)
    assert isinstance(outcome, Envelope), f"rejected: {outcome}"
    return outcome


def test_every_message_type_is_fuzzed() -> None:
    known = {
        messages.Setpoint,
        messages.ArmCommand,
        messages.ModeCommand,
        messages.VehiclePose,
        messages.ArmJoints,
        messages.VehicleStatus,
        messages.WorldObjects,
    }
    assert known | {messages.RobotModel, messages.WorldDescription} <= set(FUZZED_TYPES)
    assert set(FUZZED_TYPES) == set(MESSAGE_TYPES), "a message type is missing from MESSAGE_TYPES"


# --- valid payloads ------------------------------------------------------------------------------


@each_type_drawing
def test_any_valid_payload_is_accepted_and_round_trips(
    message_type: MessageType, data: st.DataObject
) -> None:
    sent = data.draw(valid_message(message_type))
    envelope = accepted(message_type, pack(sent))
    resent = msgpack.unpackb(encode(envelope.body, envelope.header))
    assert _blank_quaternions(message_type, resent) == _blank_quaternions(message_type, sent)


def _blank_quaternions(message_type: MessageType, payload: WireMap) -> WireMap:
    """Quaternions come back normalised; everything else comes back as sent."""
    for node in message_nodes(message_type, payload):
        if isinstance(node.spec, UnitQuaternion):
            payload = replaced(payload, node.path, None)
    return payload


@each_type_drawing
def test_a_payload_in_single_precision_floats_is_valid_or_rejected(
    message_type: MessageType, data: st.DataObject
) -> None:
    decode_or_reject(message_type, pack(data.draw(valid_message(message_type)), single_float=True))


# --- damaged bytes -------------------------------------------------------------------------------


@given(message_type=st.sampled_from(FUZZED_TYPES), payload=st.binary(max_size=2048))
def test_random_bytes_are_rejected_or_valid(message_type: MessageType, payload: bytes) -> None:
    decode_or_reject(message_type, payload)


@given(message_type=st.sampled_from(FUZZED_TYPES), value=msgpack_trees())
def test_any_msgpack_value_is_rejected_or_valid(message_type: MessageType, value: object) -> None:
    decode_or_reject(message_type, pack(value))


@each_type_drawing
def test_a_truncated_payload_is_rejected_as_not_msgpack(
    message_type: MessageType, data: st.DataObject
) -> None:
    payload = pack(data.draw(valid_message(message_type)))
    cut = data.draw(st.integers(0, len(payload) - 1))
    assert rejected(message_type, payload[:cut]).field == "<payload>"


@each_type
def test_every_truncation_of_the_sample_is_rejected(message_type: MessageType) -> None:
    payload = pack(sample_map(message_type))
    for cut in range(len(payload)):
        assert rejected(message_type, payload[:cut]).field == "<payload>"


@each_type_drawing
def test_a_payload_with_mutated_bytes_is_rejected_or_valid(
    message_type: MessageType, data: st.DataObject
) -> None:
    payload = bytearray(pack(data.draw(valid_message(message_type))))
    for _ in range(data.draw(st.integers(1, 8))):
        offset = data.draw(st.integers(0, len(payload)))
        byte = data.draw(st.integers(0, 255))
        match data.draw(st.sampled_from(["overwrite", "insert", "delete"])):
            case "overwrite" if offset < len(payload):
                payload[offset] = byte
            case "insert":
                payload.insert(offset, byte)
            case "delete" if offset < len(payload):
                del payload[offset]
    decode_or_reject(message_type, bytes(payload))


# --- damaged fields ------------------------------------------------------------------------------


def draw_node(
    data: st.DataObject, message_type: MessageType, fields_only: bool = False
) -> tuple[WireMap, Node]:
    """A valid payload and one of its nodes (a field, with fields_only)."""
    payload = data.draw(valid_message(message_type))
    nodes = [n for n in message_nodes(message_type, payload) if n.is_field or not fields_only]
    return payload, data.draw(st.sampled_from(nodes), label="node")


@each_type_drawing
def test_any_field_replaced_by_anything_is_rejected_or_valid(
    message_type: MessageType, data: st.DataObject
) -> None:
    payload, node = draw_node(data, message_type)
    decode_or_reject(message_type, pack(replaced(payload, node.path, data.draw(adversarial_wire()))))


@each_type_drawing
def test_a_value_of_the_wrong_type_is_rejected_naming_it(
    message_type: MessageType, data: st.DataObject
) -> None:
    payload, node = draw_node(data, message_type)
    error = rejected(message_type, pack(replaced(payload, node.path, data.draw(wrong_type(node.spec)))))
    assert error.field == show(node.path) and "expected" in error.reason


def has_numbers(message_type: MessageType) -> bool:
    return any(isinstance(n.spec, Float) for n in message_nodes(message_type, sample_map(message_type)))


@pytest.mark.parametrize("message_type", [t for t in FUZZED_TYPES if has_numbers(t)], ids=lambda t: t.KEY)
@shared_among_types
@given(data=st.data(), bad=st.sampled_from([math.nan, math.inf, -math.inf]))
def test_a_non_finite_number_is_rejected_naming_it(
    message_type: MessageType, data: st.DataObject, bad: float
) -> None:
    payload = data.draw(valid_message(message_type))
    numbers = [n for n in message_nodes(message_type, payload) if isinstance(n.spec, Float)]
    assume(numbers)
    node = data.draw(st.sampled_from(numbers))
    error = rejected(message_type, pack(replaced(payload, node.path, bad)))
    assert error.field == show(node.path) and "finite" in error.reason


@each_type_drawing
def test_a_missing_field_is_rejected_naming_it(message_type: MessageType, data: st.DataObject) -> None:
    payload, node = draw_node(data, message_type, fields_only=True)
    if node.absent_reads_as is not REQUIRED:  # a field added within its version (schemas/README.md)
        decoded: object = accepted(message_type, pack(without(payload, node.path)))
        value = decoded if node.path[0] == "header" else decoded.body  # type: ignore[attr-defined]
        for part in node.path:
            value = getattr(value, part) if isinstance(part, str) else value[part]  # type: ignore[index]
        assert value == node.absent_reads_as
        return
    error = rejected(message_type, pack(without(payload, node.path)))
    assert (error.field, error.reason) == (show(node.path), "missing")


@each_type_drawing
def test_unknown_fields_anywhere_are_ignored(message_type: MessageType, data: st.DataObject) -> None:
    payload = data.draw(valid_message(message_type))
    expected = accepted(message_type, pack(payload))
    maps = [(), *(n.path for n in message_nodes(message_type, payload) if isinstance(n.spec, Nested))]
    path = data.draw(st.sampled_from(maps))
    target = value_at(payload, path)
    assert isinstance(target, dict)
    extra_name = data.draw(st.text(min_size=1, max_size=20).filter(lambda name: name not in target))
    extended = replaced(payload, (*path, extra_name), data.draw(protocol_trees()))
    assert accepted(message_type, pack(extended)) == expected


@each_type
@shared_among_types
@given(data=st.data(), version=st.integers(-(2**63), 2**64 - 1).filter(lambda v: v not in READABLE_VERSIONS))
def test_an_unknown_header_version_is_rejected(
    message_type: MessageType, data: st.DataObject, version: int
) -> None:
    payload = replaced(data.draw(valid_message(message_type)), ("header", "version"), version)
    assert rejected(message_type, pack(payload)).field == "header.version"


def check_payload(message_type: MessageType, payload: WireMap) -> None:
    """What decode checks once msgpack has unpacked the payload, for values msgpack cannot carry."""
    check_struct(messages.Header, payload["header"], "header")
    check_struct(message_type, payload, "")


@each_type_drawing
def test_validators_raise_only_field_errors_on_any_python_value(
    message_type: MessageType, data: st.DataObject
) -> None:
    """check_struct also validates TOML missions and other Python data: integers of any size, tuples."""
    payload, node = draw_node(data, message_type)
    try:
        check_payload(message_type, replaced(payload, node.path, data.draw(adversarial_python())))
    except FieldError as error:
        assert _field_root(error.path) in {"header", *_field_names(message_type)} and error.reason


@each_type
@shared_among_types
@given(data=st.data(), number=any_size_integers())
def test_validators_take_an_integer_of_any_size_or_name_its_field(
    message_type: MessageType, data: st.DataObject, number: int
) -> None:
    payload = data.draw(valid_message(message_type))
    numbers = [n for n in message_nodes(message_type, payload) if isinstance(n.spec, Float | Int)]
    node = data.draw(st.sampled_from(numbers))
    try:
        check_payload(message_type, replaced(payload, node.path, number))
    except FieldError as error:
        assert error.path == show(node.path) and error.reason


# --- hand-built adversarial payloads, timed --------------------------------------------------------


def map_with_raw_value(payload: WireMap, name: str, raw_value: bytes) -> bytes:
    """`payload` as a msgpack map whose field `name` holds `raw_value`, bytes msgpack would not write."""
    entries = [(key, value) for key, value in payload.items() if key != name]
    packed = b"".join(pack(key) + pack(value) for key, value in entries)
    return b"\xde" + struct.pack(">H", len(entries) + 1) + packed + pack(name) + raw_value


DEEP_ARRAYS = b"\x91" * 10_000 + b"\xc0"
DEEP_MAPS = b"\x81\xa1k" * 10_000 + b"\xc0"
# Headers claiming 2**32 - 1 entries or bytes, with nothing behind them.
CLAIMS = {
    "array32": b"\xdd\xff\xff\xff\xff",
    "map32": b"\xdf\xff\xff\xff\xff",
    "str32": b"\xdb\xff\xff\xff\xff",
    "bin32": b"\xc6\xff\xff\xff\xff",
    "ext32": b"\xc9\xff\xff\xff\xff\x05",
    "empty ext": b"\xc7\x00\x05",
    "empty timestamp": b"\xc7\x00\xff",
    "timestamp": b"\xd6\xff\x00\x00\x00\x01",
    "reserved ext type -2": b"\xd4\xfe\x00",
    "reserved byte": b"\xc1",
}
ADVERSARIAL_VALUES = {"deep arrays": DEEP_ARRAYS, "deep maps": DEEP_MAPS, **CLAIMS}


@pytest.mark.parametrize("raw", ADVERSARIAL_VALUES.values(), ids=ADVERSARIAL_VALUES.keys())
def test_a_hand_built_payload_is_rejected(raw: bytes) -> None:
    assert rejected(messages.Setpoint, raw).field == "<payload>"


@each_type
@pytest.mark.parametrize("raw", ADVERSARIAL_VALUES.values(), ids=ADVERSARIAL_VALUES.keys())
def test_a_hand_built_value_in_any_field_is_rejected(message_type: MessageType, raw: bytes) -> None:
    payload = sample_map(message_type)
    for name in [*_field_names(message_type), "header", "added_in_a_later_version"]:
        assert rejected(message_type, map_with_raw_value(payload, name, raw)).field == "<payload>"


FILLERS: dict[str, object] = {
    "one bin": b"\xab" * (MAX_PAYLOAD_BYTES - 1024),
    "1024 strings": ["s" * 60] * 1024,
    "1024 maps": [{"k": [0.5, 1.5, 2.5, 3.5, 4.5, 5.5], "j": None}] * 1024,
    "60 arrays of 1024 nils": [[None] * 1024] * 60,
    "120 arrays nested 500 deep": [nested_lists(500)] * 120,
    "a map of 1024 maps": {str(i): {chr(97 + j) * 2: j for j in range(12)} for i in range(1024)},
}


@each_type
@pytest.mark.parametrize("filler", FILLERS.values(), ids=FILLERS.keys())
def test_a_64_kib_payload_decodes_in_bounded_time(message_type: MessageType, filler: object) -> None:
    sample = sample_map(message_type)
    in_unknown_field = map_with_raw_value(sample, "padding", pack(filler))
    assert 0.8 * MAX_PAYLOAD_BYTES < len(in_unknown_field) <= MAX_PAYLOAD_BYTES
    if len(in_unknown_field) > message_type.MAX_BYTES:  # a command: refused on its length alone
        error = rejected(message_type, in_unknown_field)
        assert error.field == "<payload>" and error.reason.endswith(f"at most {message_type.MAX_BYTES}")
        return
    assert accepted(message_type, in_unknown_field).body == SAMPLES[message_type]
    for name in _field_names(message_type):
        rejected(message_type, map_with_raw_value(sample, name, pack(filler)))


def test_the_largest_allowed_messages_decode_in_bounded_time() -> None:
    model = messages.RobotModel("m" * 64, "u" * 60_000)
    assert accepted(messages.RobotModel, encode(model, HEADER)).body == model
    world = SAMPLES[messages.WorldDescription]
    assert isinstance(world, messages.WorldDescription)
    crowded = dataclasses.replace(world, bodies=world.bodies[:1] * 256)
    assert accepted(messages.WorldDescription, encode(crowded, HEADER)).body == crowded
    too_many = sample_map(messages.VehicleStatus) | {"accepted": {str(i): i for i in range(1024)}}
    assert rejected(messages.VehicleStatus, pack(too_many)).field == "accepted"


def test_an_oversized_payload_is_rejected_by_its_size() -> None:
    payload = map_with_raw_value(sample_map(messages.Setpoint), "padding", pack(b"\x00" * MAX_PAYLOAD_BYTES))
    error = rejected(messages.Setpoint, payload)
    assert error.field == "<payload>" and "bytes" in error.reason
