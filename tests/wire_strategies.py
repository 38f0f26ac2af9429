"""Hypothesis strategies for the codec's fuzz tests: valid wire maps built from the field specs,
adversarial values, the nodes of a wire map, and an oracle that says whether a decoded value
satisfies its spec.
"""

from __future__ import annotations

import copy
import dataclasses
import math
from collections.abc import Iterator
from dataclasses import dataclass
from typing import cast

import msgpack
from hypothesis import strategies as st

from schemas import SCHEMA_VERSION, Header, Message, fields, messages
from schemas.fields import Spec, may_be_absent, spec_of

Path = tuple[str | int, ...]
WireMap = dict[str, object]
MessageType = type[Message]

COUNTS_KEY_MAX_CHARS = 200
COUNTER_MAX = 2**63 - 1
# A normalised quaternion's norm differs from 1 by a few ulps; anything farther was not normalised.
NORMALISED_WITHIN = 1e-9


def message_types() -> list[MessageType]:
    """Every message type schemas.messages defines: a dataclass with a KEY, found by looking, so a
    type added there is fuzzed even if it is missing from MESSAGE_TYPES."""
    found = [
        cast(MessageType, value)
        for value in vars(messages).values()
        if isinstance(value, type) and dataclasses.is_dataclass(value) and hasattr(value, "KEY")
    ]
    return sorted(found, key=lambda message_type: message_type.KEY)


def show(path: Path) -> str:
    """A path as the codec names it: 'objects[0].name', 'header.version'."""
    text = ""
    for part in path:
        text += f"[{part}]" if isinstance(part, int) else (f".{part}" if text else part)
    return text


# --- valid wire values, from the specs ---------------------------------------------------------


def valid_wire(spec: Spec) -> st.SearchStrategy[object]:
    """Wire values (as msgpack would decode them) that `spec` must accept."""
    match spec:
        case fields.Float(low=low, high=high):
            return st.floats(low, high) | st.integers(math.ceil(low), math.floor(high))
        case fields.Int(low=low, high=high):
            return st.integers(low, high)
        case fields.Bool():
            return st.booleans()
        case fields.Text(max_length=max_length):
            return st.text(max_size=min(max_length, 40)) | st.just("a" * max_length)
        case fields.Choice(values=values):
            return st.sampled_from(values)
        case fields.Vector(length=length, low=low, high=high):
            return st.lists(valid_wire(fields.Float(low, high)), min_size=length, max_size=length)
        case fields.UnitQuaternion(tolerance=tolerance):
            return _quaternions(tolerance)
        case fields.Counts(max_entries=max_entries):
            keys = st.text(max_size=30) | st.just("k" * COUNTS_KEY_MAX_CHARS)
            return st.dictionaries(keys, st.integers(0, COUNTER_MAX), max_size=min(max_entries, 4))
        case fields.Maybe(inner=inner):
            return st.none() | valid_wire(inner)
        case fields.Nested(struct=struct):
            return valid_struct(struct)
        case fields.Items(inner=inner, max_items=max_items):
            return st.lists(valid_wire(inner), max_size=min(max_items, 3))
    raise NotImplementedError(f"no strategy for {spec!r}: add one to tests/wire_strategies.py")


def _quaternions(tolerance: float) -> st.SearchStrategy[object]:
    directions = st.lists(st.floats(-1.0, 1.0), min_size=4, max_size=4).filter(lambda q: _norm(q) > 0.1)
    scales = st.floats(1.0 - 0.9 * tolerance, 1.0 + 0.9 * tolerance)
    return st.tuples(directions, scales).map(lambda pair: [c / _norm(pair[0]) * pair[1] for c in pair[0]])


def _norm(components: list[float]) -> float:
    return math.sqrt(sum(c * c for c in components))


def valid_struct(struct: type) -> st.SearchStrategy[WireMap]:
    members = {field.name: valid_wire(spec_of(field)) for field in dataclasses.fields(struct)}
    if struct is Header:
        members["version"] = st.just(SCHEMA_VERSION)
    return st.fixed_dictionaries(members)


def valid_message(message_type: MessageType) -> st.SearchStrategy[WireMap]:
    """A whole payload map that decode must accept: the body's fields and a current header."""
    return st.tuples(valid_struct(message_type), valid_struct(Header)).map(
        lambda pair: {**pair[0], "header": pair[1]}
    )


# --- adversarial values ------------------------------------------------------------------------

SPECIAL_FLOATS = (
    math.nan,
    -math.nan,
    math.inf,
    -math.inf,
    -0.0,
    5e-324,
    -5e-324,
    2.2250738585072014e-308,
    1.7976931348623157e308,
    -1.7976931348623157e308,
    float(2**63),
    2 * math.pi + 1e-12,
)
# The edges of msgpack's integer formats (it has none wider than 64 bits).
SPECIAL_INTS = (0, -1, 1, 127, 128, 255, 256, 2**31, 2**32, 2**63 - 1, 2**63, 2**64 - 1, -(2**31), -(2**63))
MSGPACK_INTS = st.integers(-(2**63), 2**64 - 1) | st.sampled_from(SPECIAL_INTS)
# Arrays and maps longer than the codec's 1,024-entry limit, and more items than any field allows.
HUGE_CONTAINERS: st.SearchStrategy[object] = (
    st.integers(1025, 3000).map(lambda n: [0.0] * n)
    | st.integers(257, 1024).map(lambda n: [{}] * n)
    | st.integers(1025, 2000).map(lambda n: {str(i): i for i in range(n)})
    | st.integers(33, 1024).map(lambda n: {str(i): i for i in range(n)})
)
HUGE_STRINGS: st.SearchStrategy[object] = st.sampled_from([60_001, 66_000]).map(lambda n: "u" * n) | st.just(
    b"\x00" * 66_000
)


def nested_lists(depth: int) -> object:
    """[[[...[]...]]] `depth` deep, built without recursion."""
    value: object = []
    for _ in range(depth - 1):
        value = [value]
    return value


def nested_maps(depth: int) -> object:
    value: object = {}
    for _ in range(depth - 1):
        value = {"k": value}
    return value


def msgpack_scalars(ext_types: bool = True) -> st.SearchStrategy[object]:
    """Every kind of msgpack scalar: nil, booleans, integers, floats, str, bin and, unless told
    otherwise, ext types (the reserved negative ones are built by hand in the tests)."""
    scalars = (
        st.none()
        | st.booleans()
        | MSGPACK_INTS
        | st.floats()
        | st.sampled_from(SPECIAL_FLOATS)
        | st.text(max_size=30)
        | st.binary(max_size=30)
    )
    ext = st.builds(msgpack.ExtType, st.integers(0, 127), st.binary(max_size=4))
    return scalars | ext if ext_types else scalars


ANY_KEYS = st.text(max_size=12) | st.binary(max_size=12) | MSGPACK_INTS | st.none() | st.floats()


def msgpack_trees(
    scalars: st.SearchStrategy[object] | None = None, keys: st.SearchStrategy[object] = ANY_KEYS
) -> st.SearchStrategy[object]:
    """msgpack values nested a few levels, maps keyed by anything msgpack can write unless told."""
    return st.recursive(
        msgpack_scalars() if scalars is None else scalars,
        lambda children: st.lists(children, max_size=5) | st.dictionaries(keys, children, max_size=5),
        max_leaves=20,
    )


def protocol_trees() -> st.SearchStrategy[object]:
    """What the protocol allows anywhere, e.g. in a field a later version adds: no ext types, maps
    keyed by strings."""
    return msgpack_trees(msgpack_scalars(ext_types=False), st.text(max_size=12))


def adversarial_wire() -> st.SearchStrategy[object]:
    """What an attacker or a broken publisher could put in a field: anything msgpack can carry."""
    deep = st.integers(2, 400).map(nested_lists) | st.integers(2, 400).map(nested_maps)
    return msgpack_trees() | HUGE_CONTAINERS | HUGE_STRINGS | deep


def any_size_integers() -> st.SearchStrategy[int]:
    """Integers as TOML (and Python) have them: past 64 bits, past float64 (10**309), past what str()
    converts by default (4,300 digits)."""
    powers = st.integers(300, 5000).map(lambda digits: 10**digits)
    return (
        st.integers()
        | st.integers(min_value=2**64)
        | st.integers(max_value=-(2**63) - 1)
        | powers
        | powers.map(lambda power: -power)
        | st.sampled_from((2**1024, -(2**1024)))
    )


def adversarial_python() -> st.SearchStrategy[object]:
    """Values only a Python caller (or a TOML or JSON document) can hand a validator: integers of
    any size, tuples, sets."""
    scalars = msgpack_scalars() | any_size_integers()
    tuples = st.lists(scalars, max_size=5).map(tuple) | st.frozensets(st.integers(), max_size=4)
    return msgpack_trees(scalars | tuples)


# msgpack's kinds of value, and the kinds each spec accepts: any other kind is a wrong type.
KINDS: dict[str, st.SearchStrategy[object]] = {
    "nil": st.none(),
    "boolean": st.booleans(),
    "integer": MSGPACK_INTS,
    "float": st.floats(),
    "str": st.text(max_size=8),
    "bin": st.binary(max_size=8),
    "array": st.lists(MSGPACK_INTS, max_size=3),
    "map": st.dictionaries(st.text(max_size=3), MSGPACK_INTS, max_size=3),
}


def accepted_kinds(spec: Spec) -> set[str]:
    match spec:
        case fields.Float():
            return {"integer", "float"}
        case fields.Int():
            return {"integer"}
        case fields.Bool():
            return {"boolean"}
        case fields.Text() | fields.Choice():
            return {"str"}
        case fields.Vector() | fields.UnitQuaternion() | fields.Items():
            return {"array"}
        case fields.Counts() | fields.Nested():
            return {"map"}
        case fields.Maybe(inner=inner):
            return {"nil", *accepted_kinds(inner)}
    raise NotImplementedError(f"no kinds for {spec!r}: add them to tests/wire_strategies.py")


def wrong_type(spec: Spec) -> st.SearchStrategy[object]:
    """A value of a msgpack kind `spec` never accepts (bin for a string, a map for an array, ...)."""
    wrong = sorted(set(KINDS) - accepted_kinds(spec))
    return st.sampled_from(wrong).flatmap(lambda kind: KINDS[kind])


# --- nodes of a wire map -----------------------------------------------------------------------

REQUIRED = object()  # a field without which a message is malformed


@dataclass(frozen=True, slots=True)
class Node:
    """One place in a wire map: its path, the spec that checks it, and whether it is a struct field
    (which must be present, unless it may be absent: then it reads as its default)."""

    path: Path
    spec: Spec
    is_field: bool
    absent_reads_as: object = REQUIRED


def message_nodes(message_type: type, payload: WireMap) -> list[Node]:
    """Every node of a valid payload map: the header, its fields, and the body's, all the way down."""
    return [
        Node(("header",), fields.Nested(Header), True),
        *struct_nodes(Header, payload["header"], ("header",)),
        *struct_nodes(message_type, payload, ()),
    ]


def struct_nodes(struct: type, value: object, prefix: Path) -> Iterator[Node]:
    assert isinstance(value, dict)
    for field in dataclasses.fields(struct):
        path = (*prefix, field.name)
        yield Node(path, spec_of(field), True, field.default if may_be_absent(field) else REQUIRED)
        yield from _inner_nodes(spec_of(field), value[field.name], path)


def _inner_nodes(spec: Spec, value: object, path: Path) -> Iterator[Node]:
    match spec:
        case fields.Maybe(inner=inner) if value is not None:
            yield from _inner_nodes(inner, value, path)
        case fields.Nested(struct=struct):
            yield from struct_nodes(struct, value, path)
        case fields.Items(inner=inner):
            assert isinstance(value, list)
            for index, item in enumerate(value):
                yield Node((*path, index), inner, False)
                yield from _inner_nodes(inner, item, (*path, index))
        case fields.Vector(length=length, low=low, high=high):
            yield from (Node((*path, index), fields.Float(low, high), False) for index in range(length))
        case fields.UnitQuaternion(tolerance=tolerance):
            element = fields.Float(-1.0 - tolerance, 1.0 + tolerance)
            yield from (Node((*path, index), element, False) for index in range(4))


def replaced(payload: WireMap, path: Path, value: object) -> WireMap:
    """A deep copy of `payload` with the node at `path` set to `value`."""
    copied = copy.deepcopy(payload)
    container: object = copied
    for part in path[:-1]:
        container = container[part]  # type: ignore[index]
    container[path[-1]] = value  # type: ignore[index]
    return copied


def without(payload: WireMap, path: Path) -> WireMap:
    """A deep copy of `payload` with the struct field at `path` removed."""
    copied = copy.deepcopy(payload)
    container: object = copied
    for part in path[:-1]:
        container = container[part]  # type: ignore[index]
    assert isinstance(container, dict)
    del container[path[-1]]
    return copied


def value_at(payload: object, path: Path) -> object:
    for part in path:
        payload = payload[part]  # type: ignore[index]
    return payload


# --- the oracle: does a decoded value satisfy its spec? ------------------------------------------


def assert_struct_conforms(instance: object) -> None:
    """Every field of a decoded dataclass holds what its spec allows (checked independently of it)."""
    assert dataclasses.is_dataclass(instance) and not isinstance(instance, type)
    for field in dataclasses.fields(instance):
        assert_conforms(spec_of(field), getattr(instance, field.name), field.name)


def assert_conforms(spec: Spec, value: object, path: str) -> None:
    match spec:
        case fields.Float(low=low, high=high):
            assert type(value) is float and math.isfinite(value) and low <= value <= high, (path, value)
        case fields.Int(low=low, high=high):
            assert type(value) is int and low <= value <= high, (path, value)
        case fields.Bool():
            assert type(value) is bool, (path, value)
        case fields.Text(max_length=max_length):
            assert type(value) is str and len(value) <= max_length, (path, value)
        case fields.Choice(values=values):
            assert type(value) is str and value in values, (path, value)
        case fields.Vector(length=length, low=low, high=high):
            assert type(value) is tuple and len(value) == length, (path, value)
            for index, item in enumerate(value):
                assert_conforms(fields.Float(low, high), item, f"{path}[{index}]")
        case fields.UnitQuaternion():
            assert type(value) is tuple and len(value) == 4, (path, value)
            assert all(type(c) is float and math.isfinite(c) for c in value), (path, value)
            assert abs(_norm(list(value)) - 1.0) <= NORMALISED_WITHIN, (path, value)
        case fields.Counts(max_entries=max_entries):
            _assert_counts(value, max_entries, path)
        case fields.Maybe(inner=inner):
            if value is not None:
                assert_conforms(inner, value, path)
        case fields.Nested(struct=struct):
            assert type(value) is struct, (path, value)
            assert_struct_conforms(value)
        case fields.Items(inner=inner, max_items=max_items):
            assert type(value) is tuple and len(value) <= max_items, (path, value)
            for index, item in enumerate(value):
                assert_conforms(inner, item, f"{path}[{index}]")
        case _:
            raise NotImplementedError(f"no oracle for {spec!r}: add one to tests/wire_strategies.py")


def _assert_counts(value: object, max_entries: int, path: str) -> None:
    assert type(value) is dict and len(value) <= max_entries, (path, value)
    for key, count in value.items():
        assert type(key) is str and len(key) <= COUNTS_KEY_MAX_CHARS, (path, key)
        assert type(count) is int and 0 <= count <= COUNTER_MAX, (path, key, count)
