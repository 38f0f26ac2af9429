"""The conformance kit: payloads of every message type, valid and invalid, with the verdict each must get.

`python -m schemas.conformance_kit` writes them to schemas/conformance/ (one `.msgpack` file per case,
under its key, and `manifest.json`), removing files it no longer makes. The verdicts below are written
by hand, not computed by the codec: tests/test_conformance.py checks that the committed files equal
this output and that the Python codec gives every verdict. Every invalid case has exactly one defect,
so a reader that checks fields in another order names the same field (for an edited sample, the
field edited).

Each valid payload is built from the samples below with the codec's encoder; a field added to a message
or to the header needs a value in its sample (or in HEADER_SAMPLE), then a run of this script.
"""

from __future__ import annotations

import dataclasses
import json
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final

import msgpack

from schemas import messages
from schemas.codec import MAX_CONTAINER_ITEMS, MAX_NESTING_DEPTH, M, encode
from schemas.fields import to_wire
from schemas.messages import MAX_OBJECTS, SCHEMA_VERSION, URDF_MAX_CHARS, Message

KIT_DIR = Path(__file__).resolve().parent / "conformance"
MANIFEST = "manifest.json"
PAYLOAD = "<payload>"
REMOVED: Final = object()  # an edit's value that takes the field out

Wire = dict[str, Any]
FieldPath = tuple[str | int, ...]

HEADER_SAMPLE = messages.Header(
    seq=1042,
    stamp_ns=1_765_530_000_123_456_789,
    source="",
    version=SCHEMA_VERSION,
    epoch=1_765_529_990_000_000_000,  # the publisher started 10 s before
)
SOURCES = {"cmd": "operator-host-ground1"}
STATE_SOURCE = "sim-host-vehicle1"

REF = messages.CommandRef(
    seq=1041,
    stamp_ns=1_765_530_000_103_456_789,
    source="operator-host-ground1",
    received_ns=1_765_530_000_104_000_000,
    arrived_ns=1_765_530_000_103_600_000,
)
LEVEL = (0.0, 0.0, 0.0, 1.0)
TURNED = (0.0, 0.0, 0.6, 0.8)
URDF = (
    "<robot name='aerial_manipulator'><link name='base_link'/><link name='arm_yaw_link'/>"
    "<joint name='arm_yaw' type='continuous'><parent link='base_link'/><child link='arm_yaw_link'/>"
    "<axis xyz='0 0 1'/></joint></robot>"
)
PAYLOAD_BOX = messages.WorldBody(
    "payload", "box", (0.04, 0.04, 0.04), (2.0, 0.0, 0.77), 0.0, 0.16, (220.0, 40.0, 40.0), True
)

SAMPLES: dict[str, Message] = {
    messages.Setpoint.KEY: messages.Setpoint((1.0, -2.0, 1.5), (0.25, 0.0, -0.5), 0.75),
    messages.ArmCommand.KEY: messages.ArmCommand((0.5, -0.25, 1.25), True),
    messages.ModeCommand.KEY: messages.ModeCommand("takeoff"),
    messages.VehiclePose.KEY: messages.VehiclePose(
        (1.0, -2.0, 1.5), TURNED, (0.5, 0.0, -0.1), (0.01, -0.02, 0.3), 12.5, REF
    ),
    messages.ArmJoints.KEY: messages.ArmJoints(
        (0.5, -0.25, 1.25), (0.0, 0.1, -0.1), 0.08, (0.035, 0.035), False, 12.5, REF
    ),
    messages.VehicleStatus.KEY: messages.VehicleStatus(
        mode="flying",
        armed=True,
        offboard=True,
        failsafe="none",
        setpoints_blocked="",
        grasped_object="payload",
        rotor_speeds_rad_s=(700.0, 710.0, 705.0, 702.0, 708.0, 709.0),
        last_setpoint_seq=1041,
        accepted={"cmd/setpoint": 900, "cmd/arm": 880, "cmd/mode": 2},
        rejected={"cmd/setpoint": 1},
        last_rejection="cmd/setpoint: field 'position_enu_m[1]': must be finite, got nan",
        loop_overruns=3,
        physics_rate_hz=1000.0,
        sim_time_s=12.5,
    ),
    messages.WorldObjects.KEY: messages.WorldObjects(
        (messages.ObjectPose("payload", (2.0, 0.0, 0.77), TURNED, False),), 12.5
    ),
    messages.RobotModel.KEY: messages.RobotModel("aerial_manipulator", URDF),
    messages.WorldDescription.KEY: messages.WorldDescription(
        "yard",
        (
            messages.WorldBody(
                "table", "box", (0.8, 0.6, 0.75), (2.0, 0.0, 0.375), 0.5, 0.0, (120.0, 80.0, 40.0), False
            ),
            PAYLOAD_BOX,
            messages.WorldBody(
                "post", "cylinder", (0.2, 0.2, 2.0), (-3.0, 1.0, 1.0), 0.0, 0.0, (90.0, 90.0, 100.0), False
            ),
        ),
        (messages.WorldZone("drop_zone", (0.0, 2.0, 0.0), (0.8, 0.8, 0.01), (40.0, 200.0, 80.0)),),
    ),
}


@dataclass(frozen=True, slots=True)
class Case:
    """One file of the kit: its payload, and the verdict: accepted (`message` is the decoded message)
    or rejected naming `field`."""

    key: str
    name: str
    about: str
    payload: bytes
    field: str | None = None
    message: Wire | None = None

    @property
    def file(self) -> str:
        return f"{self.key}/{self.name}.msgpack"

    def entry(self) -> Wire:
        entry: Wire = {"file": self.file, "key": self.key, "about": self.about}
        if self.field is None:
            return entry | {"verdict": "accept", "message": self.message}
        return entry | {"verdict": "reject", "field": self.field}


# --- building payloads -------------------------------------------------------------------------------


def header(key: str) -> messages.Header:
    return dataclasses.replace(HEADER_SAMPLE, source=SOURCES.get(key.split("/")[0], STATE_SOURCE))


def decoded(key: str, body: Message | None = None) -> Wire:
    """The message as a reader returns it, as JSON: its fields and its header."""
    message = to_wire(SAMPLES[key] if body is None else body) | {"header": to_wire(header(key))}
    plain: Wire = json.loads(json.dumps(message))
    return plain


def wire_map(key: str) -> Wire:
    """The sample's wire map, as a reader unpacks it (arrays as lists), to edit into a case."""
    raw: Wire = msgpack.unpackb(encode(SAMPLES[key], header(key)))
    return raw


def pack(value: object, single_float: bool = False) -> bytes:
    packed: bytes = msgpack.packb(value, use_bin_type=True, use_single_float=single_float)
    return packed


def edited(key: str, path: FieldPath, value: object) -> bytes:
    """The sample with the value at `path` replaced (or added), or taken out if `value` is REMOVED."""
    raw = wire_map(key)
    *parents, last = path
    target: Any = raw
    for step in parents:
        target = target[step]
    if value is REMOVED:
        del target[last]
    else:
        target[last] = value
    return pack(raw)


def with_raw_entry(key: str, packed_name: bytes, packed_value: bytes) -> bytes:
    """The sample with one more map entry given as raw msgpack bytes: how what the Python packer will
    not write (ext types, invalid UTF-8, deep nesting, an integer key) gets in."""
    raw = wire_map(key)
    entries = b"".join(pack(k) + pack(v) for k, v in raw.items())
    count = len(raw) + 1
    map_header = bytes([0x80 | count]) if count < 16 else b"\xde" + count.to_bytes(2, "big")
    return map_header + entries + packed_name + packed_value


def with_raw_field(key: str, name: str, packed_value: bytes) -> bytes:
    """The sample with one more (unknown) field whose value is `packed_value`, raw msgpack bytes."""
    return with_raw_entry(key, pack(name), packed_value)


def padded_to(key: str, size: int) -> bytes:
    """The sample with an unknown field 'padding' (a binary) making the payload exactly `size` bytes."""
    for overhead in range(16):
        payload = edited(key, ("padding",), b"\x00" * (size - len(pack(wire_map(key))) - overhead))
        if len(payload) == size:
            return payload
    raise AssertionError(f"cannot pad to {size} bytes")


def accept(key: str, name: str, about: str, payload: bytes, body: Message | None = None) -> Case:
    return Case(key, name, about, payload, message=decoded(key, body))


def reject(key: str, name: str, about: str, payload: bytes, field: str) -> Case:
    return Case(key, name, about, payload, field=field)


# A case rejected for one edit of the sample: its name, what it is, the path of the value edited, and
# the value put there (REMOVED: the field taken out). The reader must name the field edited.
Edit = tuple[str, str, FieldPath, object]


def rejected_edits(key: str, *rows: Edit) -> list[Case]:
    """The sample edited once per row, each payload rejected naming the field at the row's path."""
    return [
        reject(key, name, about, edited(key, path, value), field_name(path))
        for name, about, path, value in rows
    ]


def field_name(path: FieldPath) -> str:
    """The field at `path` as a reader names it, e.g. `header.seq`, `objects[0].name`."""
    first, *steps = path
    return str(first) + "".join(f"[{step}]" if isinstance(step, int) else f".{step}" for step in steps)


def sample_of(message_type: type[M]) -> M:
    """The sample of a message type, typed as it."""
    sample = SAMPLES[message_type.KEY]
    assert isinstance(sample, message_type)
    return sample


def valid(key: str) -> Case:
    return accept(key, "valid", f"a valid {key}", encode(SAMPLES[key], header(key)))


# --- the cases, per key --------------------------------------------------------------------------------


def size_cases(message_type: type[Message]) -> list[Case]:
    """The payload one byte over its key's size cap (rejected on its length) and exactly at it."""
    key, cap = message_type.KEY, message_type.MAX_BYTES
    return [
        reject(
            key,
            "too-large",
            f"{cap + 1:,} bytes, one over this key's cap (padded by an unknown field)",
            padded_to(key, cap + 1),
            PAYLOAD,
        ),
        accept(
            key,
            "largest",
            f"exactly {cap:,} bytes, this key's cap (padded by an unknown field)",
            padded_to(key, cap),
        ),
    ]


def setpoint_cases() -> list[Case]:
    sample = sample_of(messages.Setpoint)
    key = sample.KEY
    whole = dataclasses.replace(sample, position_enu_m=(1.0, -2.0, 3.0), yaw_rad=0.0)
    return [
        *size_cases(messages.Setpoint),
        accept(
            key,
            "integers-in-float-fields",
            "integers where float64 is expected are read as float64",
            _integers_payload(key),
            whole,
        ),
        accept(
            key, "float32", "every float written as msgpack float32", pack(wire_map(key), single_float=True)
        ),
        accept(
            key,
            "unknown-fields",
            "fields a reader does not know, in the body and the header, are ignored",
            _with_unknown_fields(key),
        ),
        # Numbers not finite, out of range or not numbers; arrays of the wrong length; a field left out.
        *rejected_edits(
            key,
            ("nan", "NaN in a position", ("position_enu_m", 1), float("nan")),
            ("infinity", "+infinity as the yaw", ("yaw_rad",), float("inf")),
            ("out-of-range", "z of 1e6 m, outside [-10000, 10000]", ("position_enu_m", 2), 1e6),
            ("boolean-as-number", "true where a number is expected", ("yaw_rad",), True),
            ("string-as-number", "a string where a number is expected", ("yaw_rad",), "north"),
            ("nil-as-number", "nil where a number is expected", ("yaw_rad",), None),
            ("short-array", "2 numbers where 3 are expected", ("velocity_enu_mps",), [0.0, 0.0]),
            ("long-array", "4 numbers where 3 are expected", ("position_enu_m",), [1.0, -2.0, 1.5, 0.0]),
            ("missing-field", "no position_enu_m", ("position_enu_m",), REMOVED),
        ),
        *header_cases(key),
    ]


def header_cases(key: str) -> list[Case]:
    """The header's defects, the same on every key: missing, not a map, versions this reader does not
    know (and version 1's, which it takes), epoch, seq, stamp and source."""
    return [
        *rejected_edits(
            key,
            ("missing-header", "no header", ("header",), REMOVED),
            ("header-not-a-map", "the header is an array", ("header",), [1042, 0, "x", 1]),
            ("version-0", "header.version 0", ("header", "version"), 0),
            (
                "version-next",
                f"header.version {SCHEMA_VERSION + 1}, a version this reader does not know",
                ("header", "version"),
                SCHEMA_VERSION + 1,
            ),
        ),
        *_version_1_cases(key),
        *rejected_edits(
            key,
            ("epoch-missing", "a version-2 header without epoch", ("header", "epoch"), REMOVED),
            ("epoch-negative", "header.epoch -1", ("header", "epoch"), -1),
            ("epoch-float", "header.epoch as a float", ("header", "epoch"), 1.5e18),
            ("seq-negative", "header.seq -1", ("header", "seq"), -1),
            (
                "seq-float",
                "header.seq 1042.0: a float is not an integer, even a whole one",
                ("header", "seq"),
                1042.0,
            ),
            ("stamp-missing", "no header.stamp_ns", ("header", "stamp_ns"), REMOVED),
            ("source-too-long", "header.source of 65 characters", ("header", "source"), "o" * 65),
        ),
    ]


def _version_1_cases(key: str) -> list[Case]:
    """Version-1 headers, which a version-2 reader takes: no epoch (read as 0), or one it ignores."""
    v1 = dataclasses.replace(header(key), version=1, epoch=0)
    message = json.loads(json.dumps(to_wire(SAMPLES[key]) | {"header": to_wire(v1)}))
    with_epoch = pack(wire_map(key) | {"header": to_wire(v1) | {"epoch": HEADER_SAMPLE.epoch}})
    return [
        Case(key, "version-1", "a version-1 header (no epoch): read, with epoch 0",
             encode(SAMPLES[key], v1), message=message),
        Case(key, "version-1-with-epoch",
             "a version-1 header holding an epoch: a field version 1 does not know, ignored (epoch 0)",
             with_epoch, message=message),
    ]  # fmt: skip


def _integers_payload(key: str) -> bytes:
    raw = wire_map(key) | {"position_enu_m": [1, -2, 3], "yaw_rad": 0}
    return pack(raw)


def _with_unknown_fields(key: str) -> bytes:
    raw = wire_map(key)
    raw["added_later"] = {"nested": [1, 2.5, "three", None, b"\x04"]}
    raw["header"]["added_later"] = 7
    return pack(raw)


def payload_cases() -> list[Case]:
    """Defects of the payload as a whole, before any field is looked at (on vehicle/pose, which every
    client decodes)."""
    key = messages.VehiclePose.KEY
    good = encode(SAMPLES[key], header(key))
    return [
        reject(key, "not-msgpack", "0xc1, a byte msgpack never uses", b"\xc1\xc1 not msgpack", PAYLOAD),
        reject(key, "empty", "no bytes at all", b"", PAYLOAD),
        reject(key, "truncated", "a valid payload cut short by 5 bytes", good[:-5], PAYLOAD),
        reject(
            key, "trailing-bytes", "a valid payload followed by one more byte (nil)", good + b"\xc0", PAYLOAD
        ),
        reject(key, "not-a-map", "an array, not a map", pack([1, 2, 3]), PAYLOAD),
        reject(
            key,
            "integer-map-key",
            "a map key that is an integer, not a string",
            with_raw_entry(key, pack(7), pack(0)),
            PAYLOAD,
        ),
        *_value_type_cases(key),
        *_container_limit_cases(key),
    ]


def _value_type_cases(key: str) -> list[Case]:
    """Values msgpack can carry and the protocol does not use (extension types, invalid UTF-8), each as
    the raw msgpack of an unknown field."""
    extras = (
        ("ext-type", "an extension type (code 5, 1 byte), in an unknown field", b"\xd4\x05\x01"),
        ("ext-type-empty", "an empty extension type (code 5, no data), in an unknown field", b"\xc7\x00\x05"),
        (
            "timestamp-ext",
            "msgpack's timestamp extension (-1) in an unknown field",
            b"\xd6\xff" + (1_765_530_000).to_bytes(4, "big"),
        ),
        ("invalid-utf8", "a string that is not UTF-8, in an unknown field", b"\xa2\xff\xfe"),
    )
    return [
        reject(key, name, about, with_raw_field(key, "extra", raw), PAYLOAD) for name, about, raw in extras
    ]


def _container_limit_cases(key: str) -> list[Case]:
    """The decoder's limits on containers: items per array and map, and nesting depth."""
    # Arrays of one item (0x91) around a nil: with the payload's map, MAX_NESTING_DEPTH levels, then one more.
    deepest = b"\x91" * (MAX_NESTING_DEPTH - 1) + b"\xc0"
    return [
        reject(
            key,
            "array-too-long",
            f"an array of {MAX_CONTAINER_ITEMS + 1:,} entries, in an unknown field",
            edited(key, ("extra",), [0] * (MAX_CONTAINER_ITEMS + 1)),
            PAYLOAD,
        ),
        accept(
            key,
            "array-longest",
            f"an array of {MAX_CONTAINER_ITEMS:,} entries, in an unknown field",
            edited(key, ("extra",), [0] * MAX_CONTAINER_ITEMS),
        ),
        reject(
            key,
            "map-too-long",
            f"a map of {MAX_CONTAINER_ITEMS + 1:,} entries, in an unknown field",
            edited(key, ("extra",), {str(i): 0 for i in range(MAX_CONTAINER_ITEMS + 1)}),
            PAYLOAD,
        ),
        accept(
            key,
            "nesting-deepest",
            f"containers nested {MAX_NESTING_DEPTH:,} deep: the payload's map, arrays in an extra field",
            with_raw_field(key, "extra", deepest),
        ),
        reject(
            key,
            "nesting-too-deep",
            f"containers nested {MAX_NESTING_DEPTH + 1:,} deep: the payload's map, arrays in an extra field",
            with_raw_field(key, "extra", b"\x91" + deepest),
            PAYLOAD,
        ),
    ]


def pose_cases() -> list[Case]:
    sample = sample_of(messages.VehiclePose)
    key = sample.KEY
    return [
        reflects_nil(sample, "setpoint"),
        accept(
            key,
            "reflects-arrived-missing",
            "no reflects.arrived_ns (a sim of before it): read as 0, 'not given'",
            edited(key, ("reflects", "arrived_ns"), REMOVED),
            dataclasses.replace(sample, reflects=dataclasses.replace(REF, arrived_ns=0)),
        ),
        accept(
            key,
            "quaternion-normalised",
            "a quaternion of norm 1.0005 (within 0.001) is read normalised",
            edited(key, ("orientation_xyzw",), [0.0, 0.0, 0.6003, 0.8004]),
            dataclasses.replace(sample, orientation_xyzw=_normalised((0.0, 0.0, 0.6003, 0.8004))),
        ),
        *rejected_edits(
            key,
            ("quaternion-not-unit", "a quaternion of norm 0.5", ("orientation_xyzw",), [0.0, 0.0, 0.0, 0.5]),
            ("quaternion-3", "a quaternion of 3 numbers", ("orientation_xyzw",), [0.0, 0.0, 1.0]),
            # `reflects`, the command the state shows applied: its defects.
            (
                "reflects-missing",
                "no reflects: a nil field is sent as nil, never left out",
                ("reflects",),
                REMOVED,
            ),
            ("reflects-arrived-negative", "reflects.arrived_ns -1", ("reflects", "arrived_ns"), -1),
            ("reflects-seq-negative", "reflects.seq -3", ("reflects", "seq"), -3),
            ("reflects-not-a-map", "reflects is a string", ("reflects",), "1041"),
            ("sim-time-negative", "sim_time_s -1", ("sim_time_s",), -1.0),
        ),
        *payload_cases(),
    ]


def reflects_nil(sample: messages.VehiclePose | messages.ArmJoints, before: str) -> Case:
    """A state message whose `reflects` is nil, as before the first command of its kind: read."""
    key = sample.KEY
    return accept(
        key,
        "reflects-nil",
        f"reflects nil (before the first {before})",
        edited(key, ("reflects",), None),
        dataclasses.replace(sample, reflects=None),
    )


def _normalised(xyzw: tuple[float, ...]) -> tuple[float, ...]:
    norm = sum(c * c for c in xyzw) ** 0.5
    return tuple(c / norm for c in xyzw)


def arm_cases() -> list[Case]:
    key = messages.ArmCommand.KEY
    return [
        *size_cases(messages.ArmCommand),
        *rejected_edits(
            key,
            ("gripper-integer", "gripper_closed 1: an integer is not a boolean", ("gripper_closed",), 1),
            (
                "joint-out-of-range",
                "a joint target of 7 rad, outside [-2π, 2π]",
                ("joint_positions_rad", 1),
                7.0,
            ),
            ("missing-gripper", "no gripper_closed", ("gripper_closed",), REMOVED),
        ),
    ]


def mode_cases() -> list[Case]:
    key = messages.ModeCommand.KEY
    return [
        *size_cases(messages.ModeCommand),
        *rejected_edits(
            key,
            ("unknown-request", "request 'fly'", ("request",), "fly"),
            ("upper-case", "request 'TAKEOFF': values are case-sensitive", ("request",), "TAKEOFF"),
            ("request-integer", "request 1", ("request",), 1),
        ),
    ]


def joints_cases() -> list[Case]:
    sample = sample_of(messages.ArmJoints)
    key = sample.KEY
    return [
        reflects_nil(sample, "cmd/arm"),
        *rejected_edits(
            key,
            (
                "fingers-3",
                "3 finger positions where 2 are expected",
                ("finger_positions_m",),
                [0.0, 0.0, 0.0],
            ),
            ("opening-out-of-range", "gripper_opening_m 1.5, outside [0, 1]", ("gripper_opening_m",), 1.5),
            ("gripper-nil", "gripper_closed nil", ("gripper_closed",), None),
        ),
    ]


def status_cases() -> list[Case]:
    sample = sample_of(messages.VehicleStatus)
    key = sample.KEY
    start = dataclasses.replace(sample, last_setpoint_seq=-1, accepted={}, rejected={}, last_rejection="")
    too_many = {f"key{i}": 1 for i in range(33)}
    return [
        accept(
            key,
            "before-any-command",
            "last_setpoint_seq -1 and empty counters",
            pack(
                wire_map(key)
                | {"last_setpoint_seq": -1, "accepted": {}, "rejected": {}, "last_rejection": ""}
            ),
            start,
        ),
        *rejected_edits(
            key,
            ("unknown-mode", "mode 'hovering'", ("mode",), "hovering"),
            ("last-setpoint-seq-2", "last_setpoint_seq -2, below -1", ("last_setpoint_seq",), -2),
            ("count-negative", "a negative count", ("rejected", "cmd/setpoint"), -1),
            ("counts-too-many", "33 entries in accepted, at most 32", ("accepted",), too_many),
            ("rejection-too-long", "last_rejection of 501 characters", ("last_rejection",), "x" * 501),
            ("rotors-5", "5 rotor speeds where 6 are expected", ("rotor_speeds_rad_s",), [700.0] * 5),
        ),
    ]


def objects_cases() -> list[Case]:
    sample = sample_of(messages.WorldObjects)
    key = sample.KEY
    one = to_wire(sample.objects[0])
    return [
        accept(
            key,
            "no-objects",
            "an empty objects array",
            edited(key, ("objects",), []),
            dataclasses.replace(sample, objects=()),
        ),
        *rejected_edits(
            key,
            (
                "too-many-objects",
                f"{MAX_OBJECTS + 1} objects, at most {MAX_OBJECTS}",
                ("objects",),
                [one] * (MAX_OBJECTS + 1),
            ),
            (
                "object-quaternion-not-unit",
                "an object's quaternion of norm 1.13",
                ("objects", 0, "orientation_xyzw"),
                [0.0, 0.0, 0.8, 0.8],
            ),
            ("object-name-missing", "an object without a name", ("objects", 0, "name"), REMOVED),
            ("objects-not-an-array", "objects is a map", ("objects",), {"payload": one}),
        ),
    ]


def model_cases() -> list[Case]:
    sample = sample_of(messages.RobotModel)
    key = sample.KEY
    wide = "é" * 64  # 64 characters, 128 bytes of UTF-8
    return [
        # On a key whose messages may be large (the URDF): the protocol's largest cap.
        *size_cases(messages.RobotModel),
        accept(
            key,
            "name-64-characters",
            "a name of 64 characters (128 bytes): lengths count characters",
            edited(key, ("name",), wide),
            dataclasses.replace(sample, name=wide),
        ),
        *rejected_edits(
            key,
            ("name-65-characters", "a name of 65 characters", ("name",), wide + "é"),
            (
                "urdf-too-long",
                f"urdf_xml of {URDF_MAX_CHARS + 1:,} characters",
                ("urdf_xml",),
                " " * (URDF_MAX_CHARS + 1),
            ),
        ),
    ]


def world_cases() -> list[Case]:
    sample = sample_of(messages.WorldDescription)
    key = sample.KEY
    return [
        accept(
            key,
            "empty",
            "no bodies, no zones",
            pack(wire_map(key) | {"bodies": [], "zones": []}),
            dataclasses.replace(sample, bodies=(), zones=()),
        ),
        *rejected_edits(
            key,
            ("unknown-shape", "a body of shape 'sphere'", ("bodies", 2, "shape"), "sphere"),
            ("colour-256", "a colour channel of 256, outside [0, 255]", ("bodies", 0, "color_rgb", 0), 256.0),
            ("zone-size-negative", "a zone of height -0.01 m", ("zones", 0, "size_m", 2), -0.01),
            ("mass-negative", "a mass of -1 kg", ("bodies", 1, "mass_kg"), -1.0),
        ),
    ]


# Each key's cases: its valid sample, then those its maker makes.
CASE_MAKERS: dict[type[Message], Callable[[], list[Case]]] = {
    messages.Setpoint: setpoint_cases,
    messages.ArmCommand: arm_cases,
    messages.ModeCommand: mode_cases,
    messages.VehiclePose: pose_cases,
    messages.ArmJoints: joints_cases,
    messages.VehicleStatus: status_cases,
    messages.WorldObjects: objects_cases,
    messages.RobotModel: model_cases,
    messages.WorldDescription: world_cases,
}


def cases() -> list[Case]:
    return [case for message_type, make in CASE_MAKERS.items() for case in [valid(message_type.KEY), *make()]]


def manifest(kit: list[Case]) -> str:
    """JSON, one case a line (so a change to one case is a one-line diff)."""
    about = (
        "aerial-avatar conformance kit: decode each file as the message of its key; verdict 'accept': "
        "the decoded message equals 'message'; 'reject': rejected, naming 'field' ('<payload>': the "
        "payload as a whole). See schemas/README.md, 'Conformance kit'."
    )
    lines = [json.dumps(case.entry(), ensure_ascii=False, allow_nan=False) for case in kit]
    return (
        f'{{"about": {json.dumps(about)},\n "schema_version": {SCHEMA_VERSION},\n "cases": [\n  '
        + ",\n  ".join(lines)
        + "\n]}\n"
    )


def files() -> dict[str, bytes]:
    """Every file of the kit, by its path relative to KIT_DIR."""
    kit = cases()
    out = {case.file: case.payload for case in kit}
    assert len(out) == len(kit), "two cases share a file name"
    return out | {MANIFEST: manifest(kit).encode()}


def committed() -> dict[str, bytes]:
    return {
        str(path.relative_to(KIT_DIR)): path.read_bytes() for path in KIT_DIR.rglob("*") if path.is_file()
    }


def write(directory: Path = KIT_DIR) -> None:
    wanted = files()
    for path in directory.rglob("*.msgpack"):
        if str(path.relative_to(directory)) not in wanted:
            path.unlink()
    for name, content in wanted.items():
        target = directory / name
        target.parent.mkdir(parents=True, exist_ok=True)
        target.write_bytes(content)
    for folder in sorted((p for p in directory.rglob("*") if p.is_dir()), reverse=True):
        if not any(folder.iterdir()):
            folder.rmdir()


if __name__ == "__main__":
    write()
    print(f"wrote {len(files())} files to {KIT_DIR}", file=sys.stderr)
