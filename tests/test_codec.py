"""The codec: every message round-trips, and every kind of bad payload is rejected by field name."""

from __future__ import annotations

import dataclasses
import gc
from typing import Any

import msgpack
import pytest
from samples import SAMPLES

from schemas import (
    MAX_PAYLOAD_BYTES,
    MESSAGE_TYPES,
    SCHEMA_VERSION,
    ArmCommand,
    ArmJoints,
    Header,
    MessageError,
    ModeCommand,
    Setpoint,
    VehiclePose,
    decode,
    encode,
)
from schemas.fields import (
    Bool,
    Choice,
    FieldError,
    Float,
    Int,
    Maybe,
    Nested,
    Text,
    UnitQuaternion,
    Vector,
    check_struct,
    spec_of,
    to_wire,
)
from schemas.messages import COMMAND_MAX_BYTES

COMMAND_TYPES = (Setpoint, ArmCommand, ModeCommand)
HEADER = Header(
    seq=7, stamp_ns=1_765_000_000_123_456_789, source="sim-host-a", version=2, epoch=1_764_999_000_000_000_000
)


def wire_map(message_type: type) -> dict[str, Any]:
    payload = to_wire(SAMPLES[message_type])
    payload["header"] = to_wire(HEADER)
    return payload


def rejection(message_type: type, payload: Any) -> MessageError:
    packed = payload if isinstance(payload, bytes) else msgpack.packb(payload)
    with pytest.raises(MessageError) as caught:
        decode(message_type, packed, message_type.KEY)
    return caught.value


def test_every_message_type_has_a_sample() -> None:
    assert set(SAMPLES) == set(MESSAGE_TYPES)


@pytest.mark.parametrize("message_type", MESSAGE_TYPES, ids=lambda t: t.KEY)
def test_round_trip_returns_the_same_message_and_header(message_type: type) -> None:
    envelope = decode(message_type, encode(SAMPLES[message_type], HEADER), message_type.KEY)
    assert envelope.header == HEADER
    assert envelope.body == SAMPLES[message_type]


@pytest.mark.parametrize("message_type", MESSAGE_TYPES, ids=lambda t: t.KEY)
def test_encode_writes_the_bytes_of_the_whole_map(message_type: type) -> None:
    """encode() lets msgpack map the nested structs as it meets them: the same bytes as packing the
    map to_wire() builds whole, field order included."""
    assert encode(SAMPLES[message_type], HEADER) == msgpack.packb(wire_map(message_type), use_bin_type=True)


def test_a_value_msgpack_cannot_write_is_refused_by_name() -> None:
    with pytest.raises(TypeError, match="cannot write object into a message"):
        encode(dataclasses.replace(SAMPLES[ModeCommand], request=object()), HEADER)  # type: ignore[arg-type]


@pytest.mark.parametrize("message_type", MESSAGE_TYPES, ids=lambda t: t.KEY)
def test_payload_is_a_map_with_string_keys(message_type: type) -> None:
    raw = msgpack.unpackb(encode(SAMPLES[message_type], HEADER))
    assert isinstance(raw, dict) and all(isinstance(k, str) for k in raw)
    assert set(raw["header"]) == {"seq", "stamp_ns", "source", "version", "epoch"}


@pytest.mark.parametrize("message_type", MESSAGE_TYPES, ids=lambda t: t.KEY)
def test_unknown_extra_fields_are_ignored_for_forward_compatibility(message_type: type) -> None:
    payload = wire_map(message_type) | {"added_in_a_later_version": [1, 2, 3]}
    assert decode(message_type, msgpack.packb(payload), message_type.KEY).body == SAMPLES[message_type]


def test_not_msgpack_is_rejected() -> None:
    error = rejection(Setpoint, b"\xc1\xc1 definitely not msgpack")
    assert error.field == "<payload>" and "msgpack" in error.reason


def test_a_non_map_payload_is_rejected() -> None:
    assert rejection(Setpoint, [1, 2, 3]).field == "<payload>"


def test_oversized_payload_is_rejected_before_decoding() -> None:
    error = rejection(Setpoint, b"\x00" * (MAX_PAYLOAD_BYTES + 1))
    assert error.field == "<payload>" and "bytes" in error.reason


@pytest.mark.parametrize("message_type", COMMAND_TYPES, ids=lambda t: t.KEY)
def test_a_command_over_its_cap_is_rejected_by_its_size_before_decoding(message_type: type) -> None:
    cap = message_type.MAX_BYTES
    assert cap == COMMAND_MAX_BYTES < MAX_PAYLOAD_BYTES
    largest = padded(message_type, cap)
    assert decode(message_type, largest, message_type.KEY).body == SAMPLES[message_type]
    error = rejection(message_type, padded(message_type, cap + 1))
    assert str(error) == f"{message_type.KEY}: field '<payload>': {cap + 1} bytes, at most {cap}"
    # Even what would take milliseconds to unpack (tiny containers) is refused on its length.
    assert "bytes, at most" in rejection(message_type, b"\x90" * (cap + 1)).reason


def padded(message_type: type, size_bytes: int) -> bytes:
    """A valid message of `message_type` made exactly `size_bytes` long by an unknown binary field."""
    for overhead in range(16):
        padding = b"\x00" * (size_bytes - len(msgpack.packb(wire_map(message_type))) - overhead)
        payload: bytes = msgpack.packb(wire_map(message_type) | {"padding": padding})
        if len(payload) == size_bytes:
            return payload
    raise AssertionError(f"cannot pad to {size_bytes} bytes")


def test_wrong_type_names_the_field() -> None:
    payload = wire_map(Setpoint) | {"yaw_rad": "north"}
    error = rejection(Setpoint, payload)
    assert error.field == "yaw_rad" and "number" in error.reason
    assert str(error).startswith("cmd/setpoint: field 'yaw_rad'")


def test_boolean_is_not_accepted_as_a_number() -> None:
    assert rejection(Setpoint, wire_map(Setpoint) | {"yaw_rad": True}).field == "yaw_rad"


def test_missing_field_names_the_field() -> None:
    payload = wire_map(Setpoint)
    del payload["position_enu_m"]
    error = rejection(Setpoint, payload)
    assert (error.field, error.reason) == ("position_enu_m", "missing")


def test_missing_header_is_rejected() -> None:
    payload = wire_map(Setpoint)
    del payload["header"]
    error = rejection(Setpoint, payload)
    assert (error.field, error.reason) == ("header", "missing")


@pytest.mark.parametrize("bad", [float("nan"), float("inf"), float("-inf")])
def test_non_finite_numbers_name_the_element(bad: float) -> None:
    payload = wire_map(Setpoint) | {"position_enu_m": [1.0, bad, 2.0]}
    error = rejection(Setpoint, payload)
    assert error.field == "position_enu_m[1]" and "finite" in error.reason


def test_out_of_range_value_is_rejected() -> None:
    payload = wire_map(Setpoint) | {"position_enu_m": [1.0, 2.0, 1e6]}
    error = rejection(Setpoint, payload)
    assert error.field == "position_enu_m[2]" and "outside" in error.reason


def test_wrong_array_length_is_rejected() -> None:
    assert (
        rejection(Setpoint, wire_map(Setpoint) | {"velocity_enu_mps": [0.0, 0.0]}).field == "velocity_enu_mps"
    )


def test_unknown_enum_value_is_rejected() -> None:
    from schemas import ModeCommand

    error = rejection(ModeCommand, wire_map(ModeCommand) | {"request": "loop-the-loop"})
    assert error.field == "request" and "not one of" in error.reason


def test_non_unit_quaternion_is_rejected() -> None:
    payload = wire_map(VehiclePose) | {"orientation_xyzw": [0.0, 0.0, 0.0, 0.5]}
    error = rejection(VehiclePose, payload)
    assert error.field == "orientation_xyzw" and "norm" in error.reason


def test_nested_command_reference_is_validated() -> None:
    payload = wire_map(VehiclePose)
    payload["reflects"]["seq"] = -3
    assert rejection(VehiclePose, payload).field == "reflects.seq"


@pytest.mark.parametrize("version", [0, 3, 99])
def test_unknown_schema_version_is_rejected(version: int) -> None:
    payload = wire_map(Setpoint)
    payload["header"]["version"] = version
    error = rejection(Setpoint, payload)
    assert error.field == "header.version" and "unknown" in error.reason


def test_a_version_1_message_is_read_with_epoch_0_and_its_epoch_field_ignored() -> None:
    payload = wire_map(Setpoint)
    payload["header"]["version"] = 1
    del payload["header"]["epoch"]
    envelope = decode(Setpoint, msgpack.packb(payload), Setpoint.KEY)
    assert envelope.header == Header(7, HEADER.stamp_ns, "sim-host-a", 1, epoch=0)
    payload["header"]["epoch"] = "not a number: version 1 has no such field"
    assert decode(Setpoint, msgpack.packb(payload), Setpoint.KEY).header.epoch == 0


def test_a_version_1_header_is_written_without_an_epoch() -> None:
    v1 = Header(7, HEADER.stamp_ns, "sim-host-a", 1)
    raw = msgpack.unpackb(encode(SAMPLES[Setpoint], v1))
    assert set(raw["header"]) == {"seq", "stamp_ns", "source", "version"}
    assert decode(Setpoint, encode(SAMPLES[Setpoint], v1), Setpoint.KEY).header == v1


@pytest.mark.parametrize("epoch", [None, -1, 1.5, "1"])
def test_a_version_2_header_needs_a_valid_epoch(epoch: object) -> None:
    payload = wire_map(Setpoint)
    if epoch is None:
        del payload["header"]["epoch"]
    else:
        payload["header"]["epoch"] = epoch
    error = rejection(Setpoint, payload)
    assert error.field == "header.epoch", error


def test_the_version_is_checked_before_the_fields_it_adds() -> None:
    payload = wire_map(Setpoint)
    payload["header"]["version"] = 3
    del payload["header"]["epoch"]
    assert rejection(Setpoint, payload).field == "header.version"


def test_negative_sequence_number_is_rejected() -> None:
    payload = wire_map(Setpoint)
    payload["header"]["seq"] = -1
    assert rejection(Setpoint, payload).field == "header.seq"


def test_huge_array_is_rejected_as_not_decodable() -> None:
    payload = wire_map(Setpoint) | {"position_enu_m": [0.0] * 5000}
    assert rejection(Setpoint, payload).field == "<payload>"


def test_protocol_document_holds_the_generated_field_tables() -> None:
    from pathlib import Path

    from schemas.doc import generated_tables

    readme = (Path(__file__).resolve().parent.parent / "schemas" / "README.md").read_text()
    assert generated_tables() in readme, "regenerate the tables: python -m schemas.doc"


def test_protocol_document_example_decodes() -> None:
    from pathlib import Path

    readme = (Path(__file__).resolve().parent.parent / "schemas" / "README.md").read_text()
    hex_block = readme.split("and its msgpack bytes in hex:\n\n```\n")[1].split("```")[0]
    envelope = decode(Setpoint, bytes.fromhex("".join(hex_block.split())), "cmd/setpoint")
    assert envelope.body == Setpoint((1.0, 0.5, 1.5), (0.0, 0.0, 0.0), 0.5)
    epoch = 1765529990000000000
    assert envelope.header == Header(1042, 1765530000123456789, "operator-host-ground1", 2, epoch)


def test_a_decoded_quaternion_decodes_again_to_the_same_value() -> None:
    """Found by fuzzing: dividing a normalised quaternion by its norm (1 ± 1 ulp) changed it again."""
    payload = wire_map(VehiclePose) | {"orientation_xyzw": [0.0, 0.0, 0.7076909216745482, 0.7076909216745482]}
    first = decode(VehiclePose, msgpack.packb(payload), VehiclePose.KEY)
    assert first.body.orientation_xyzw == (0.0, 0.0, 0.7071067811865475, 0.7071067811865475)
    assert decode(VehiclePose, encode(first.body, first.header), VehiclePose.KEY) == first


@pytest.mark.parametrize("data", [b"", b"\x01"], ids=["empty", "one byte"])
def test_extension_types_are_rejected(data: bytes) -> None:
    """Found by fuzzing: an empty ext value got through as a (code, data) tuple, i.e. an array."""
    payload = wire_map(ArmJoints) | {"finger_positions_m": msgpack.ExtType(5, data)}
    error = rejection(ArmJoints, msgpack.packb(payload))
    assert error.field == "<payload>" and "ext" in error.reason


def test_nesting_deeper_than_msgpack_decodes_is_rejected_with_a_reason() -> None:
    error = rejection(VehiclePose, b"\x91" * 10_000 + b"\xc0")  # a key whose cap is 64 KiB
    assert error.field == "<payload>" and "nested too deep" in error.reason


@pytest.mark.parametrize("digits", [309, 400, 5000], ids=lambda d: f"10**{d}")
def test_integers_too_large_for_any_field_are_field_errors(digits: int) -> None:
    """Found by fuzzing: float() raised OverflowError and str() ValueError past 4,300 digits. msgpack
    carries at most 64 bits, but the validators also check TOML missions, whose integers have no limit."""
    setpoint = to_wire(SAMPLES[Setpoint]) | {"yaw_rad": 10**digits}
    with pytest.raises(FieldError) as caught:
        check_struct(Setpoint, setpoint, "")
    assert caught.value.path == "yaw_rad" and "float64" in caught.value.reason
    header = to_wire(HEADER) | {"seq": -(10**digits)}
    with pytest.raises(FieldError) as caught:
        check_struct(Header, header, "header")
    assert caught.value.path == "header.seq" and "outside" in caught.value.reason


def test_decoding_thousands_of_arrays_runs_no_garbage_collection() -> None:
    """Found by fuzzing: 64 KiB of nested arrays (60,000 lists) made CPython run collections of the
    whole process while decoding, 40-100 ms a payload with a host's heap instead of about 5."""
    nested: list[object] = []
    for _ in range(499):
        nested = [nested]
    payload = msgpack.packb(wire_map(VehiclePose) | {"sim_time_s": [nested] * 120})
    collections: list[int] = []

    def on_collection(phase: str, info: dict[str, int]) -> None:
        if phase == "start":
            collections.append(info["generation"])

    gc.collect()
    gc.callbacks.append(on_collection)
    try:
        with pytest.raises(MessageError) as caught:
            decode(VehiclePose, payload, VehiclePose.KEY)
    finally:
        gc.callbacks.remove(on_collection)
    assert caught.value.field == "sim_time_s" and collections == []


def largest_value(spec: object) -> object:
    """The value of `spec` that msgpack writes longest: every string at its most characters, each a
    4-byte UTF-8 one, integers at their widest, every optional present, every array full."""
    if isinstance(spec, Int):
        return max(spec.low, spec.high, key=abs)
    if isinstance(spec, Float):
        return float(spec.high)  # msgpack writes every Python float as a float64: 9 bytes
    if isinstance(spec, Bool):
        return True
    if isinstance(spec, Text):
        return "\U0010ffff" * spec.max_length
    if isinstance(spec, Choice):
        return max(spec.values, key=lambda value: len(value.encode()))
    if isinstance(spec, Vector):
        return (float(spec.high),) * spec.length
    if isinstance(spec, UnitQuaternion):
        return (0.5, 0.5, 0.5, 0.5)
    if isinstance(spec, Maybe):
        return largest_value(spec.inner)
    if isinstance(spec, Nested):
        return largest(spec.struct)
    raise AssertionError(f"no largest value for {spec}: a command grew a field kind this test must learn")


def largest(struct: type) -> object:
    return struct(**{field.name: largest_value(spec_of(field)) for field in dataclasses.fields(struct)})


@pytest.mark.parametrize("message_type", COMMAND_TYPES, ids=lambda t: t.KEY)
def test_the_largest_valid_command_is_well_inside_its_cap(message_type: type) -> None:
    """Room for fields added later (old readers ignore them): the longest a valid command can be
    today, header included, is at most half its cap."""
    widest = largest(Header)
    assert isinstance(widest, Header)
    header = dataclasses.replace(widest, version=SCHEMA_VERSION)
    payload = encode(largest(message_type), header)  # type: ignore[arg-type]
    assert decode(message_type, payload, message_type.KEY).header == header
    assert len(payload) <= message_type.MAX_BYTES // 2, f"{len(payload)} bytes, cap {message_type.MAX_BYTES}"


@pytest.mark.parametrize(
    ("spec", "value"),
    [
        (Float(-1.0, 1.0), 1.0),
        (Float(-1.0, 1.0), 1),  # a whole number, read as a float
        (Int(0, 10), 10),
        (Text(3), "abc"),
        (Vector(3, -1.0, 1.0), [1.0, -1.0, 0.0]),
        (Vector(3, -1.0, 1.0), [1, 0.5, -1]),  # whole numbers among floats
        (Vector(3, -1.0, 1.0), (0.0, 0.0, 0.0)),  # a tuple, as a TOML mission gives
    ],
)
def test_each_validator_returns_the_same_value_whichever_path_it_takes(spec: Any, value: Any) -> None:
    """The validators accept the common case (a float in range, a list of them) in one comparison;
    whatever takes the careful path must come out the same: floats, arrays as tuples."""
    checked = spec.check(value, "field")
    if isinstance(value, list | tuple):
        expected: Any = tuple(float(v) for v in value)
    else:
        expected = float(value) if isinstance(spec, Float) else value
    assert checked == expected and type(checked) is type(expected)
    if isinstance(checked, tuple):
        assert all(type(item) is float for item in checked)


@pytest.mark.parametrize("bound", [float("inf"), float("nan")])
def test_number_specs_take_finite_bounds_only(bound: float) -> None:
    """The quick acceptance relies on it: NaN and infinity fail `low <= x <= high` only between
    finite bounds."""
    with pytest.raises(AssertionError, match="finite"):
        Float(0.0, bound)
    with pytest.raises(AssertionError, match="finite"):
        Vector(3, -bound, 1.0)
