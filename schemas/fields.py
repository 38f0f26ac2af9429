"""Field validators: each checks one decoded msgpack value and names the field when it is wrong."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol


class MessageError(ValueError):
    """A payload that must not be acted on: names the key expression, the field and the reason."""

    def __init__(self, key: str, field: str, reason: str) -> None:
        super().__init__(f"{key}: field '{field}': {reason}")
        self.key = key
        self.field = field
        self.reason = reason


class FieldError(ValueError):
    """Raised by a validator; the codec adds the key expression and turns it into MessageError."""

    def __init__(self, path: str, reason: str) -> None:
        super().__init__(f"{path}: {reason}")
        self.path = path
        self.reason = reason


class Spec(Protocol):
    """Checks one wire value and returns it in its Python form."""

    def check(self, value: object, path: str) -> object: ...

    def describe(self) -> str: ...


def _type_name(value: object) -> str:
    return "nil" if value is None else type(value).__name__


def _integer_text(value: int) -> str:
    # msgpack carries at most 64 bits, but TOML missions are checked too and their integers have no
    # limit; str() of one past 4,300 digits raises ValueError.
    return str(value) if value.bit_length() <= 64 else f"an integer of {value.bit_length()} bits"


def _number(value: object, path: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise FieldError(path, f"expected a number, got {_type_name(value)}")
    try:
        number = float(value)
    except OverflowError:
        assert isinstance(value, int)
        raise FieldError(path, f"{_integer_text(value)} does not fit a float64") from None
    if not math.isfinite(number):
        raise FieldError(path, f"must be finite, got {number}")
    return number


def _finite_bounds(low: float, high: float) -> None:
    # The fast paths below lean on it: a NaN or an infinity fails `low <= x <= high` only when both
    # bounds are finite.
    assert math.isfinite(low) and math.isfinite(high), f"bounds must be finite, got [{low}, {high}]"


@dataclass(frozen=True, slots=True)
class Float:
    low: float
    high: float

    def __post_init__(self) -> None:
        _finite_bounds(self.low, self.high)

    def check(self, value: object, path: str) -> float:
        if type(value) is float and self.low <= value <= self.high:
            return value  # the common case, in one comparison; anything else is looked at closely
        number = _number(value, path)
        if not self.low <= number <= self.high:
            raise FieldError(path, f"{number} is outside [{self.low}, {self.high}]")
        return number

    def describe(self) -> str:
        return f"float64 in [{self.low}, {self.high}]"


@dataclass(frozen=True, slots=True)
class Int:
    low: int
    high: int

    def check(self, value: object, path: str) -> int:
        if type(value) is int and self.low <= value <= self.high:
            return value
        if isinstance(value, bool) or not isinstance(value, int):
            raise FieldError(path, f"expected an integer, got {_type_name(value)}")
        if not self.low <= value <= self.high:
            raise FieldError(path, f"{_integer_text(value)} is outside [{self.low}, {self.high}]")
        return value

    def describe(self) -> str:
        return f"integer in [{self.low}, {self.high}]"


@dataclass(frozen=True, slots=True)
class Bool:
    def check(self, value: object, path: str) -> bool:
        if not isinstance(value, bool):
            raise FieldError(path, f"expected a boolean, got {_type_name(value)}")
        return value

    def describe(self) -> str:
        return "boolean"


@dataclass(frozen=True, slots=True)
class Text:
    max_length: int

    def check(self, value: object, path: str) -> str:
        if type(value) is str and len(value) <= self.max_length:
            return value
        if not isinstance(value, str):
            raise FieldError(path, f"expected a string, got {_type_name(value)}")
        if len(value) > self.max_length:
            raise FieldError(path, f"string of {len(value)} characters, at most {self.max_length}")
        return value

    def describe(self) -> str:
        return f"string, at most {self.max_length} characters"


@dataclass(frozen=True, slots=True)
class Choice:
    values: tuple[str, ...]

    def check(self, value: object, path: str) -> str:
        if not isinstance(value, str):
            raise FieldError(path, f"expected a string, got {_type_name(value)}")
        if value not in self.values:
            raise FieldError(path, f"'{value[:40]}' is not one of {list(self.values)}")
        return value

    def describe(self) -> str:
        return "one of " + ", ".join(f'"{v}"' for v in self.values)


@dataclass(frozen=True, slots=True)
class Vector:
    """A fixed-length array of finite floats, each within [low, high]."""

    length: int
    low: float
    high: float

    def __post_init__(self) -> None:
        _finite_bounds(self.low, self.high)

    def check(self, value: object, path: str) -> tuple[float, ...]:
        if type(value) is list and len(value) == self.length:
            low, high = self.low, self.high
            if all(type(item) is float and low <= item <= high for item in value):
                return tuple(value)  # every item a float in range: what the slow path returns too
        if not isinstance(value, list | tuple):
            raise FieldError(path, f"expected an array of {self.length} numbers, got {_type_name(value)}")
        if len(value) != self.length:
            raise FieldError(path, f"expected {self.length} numbers, got {len(value)}")
        element = Float(self.low, self.high)
        return tuple(element.check(item, f"{path}[{index}]") for index, item in enumerate(value))

    def describe(self) -> str:
        return f"array of {self.length} float64 in [{self.low}, {self.high}]"


# A normalised quaternion's norm is 1 within a few ulps (~1e-16), never as far as this.
_UNIT_WITHIN_ROUNDING = 1e-12


@dataclass(frozen=True, slots=True)
class UnitQuaternion:
    """[x, y, z, w] with norm 1 within tolerance; returned normalised.

    One already unit within rounding is returned as sent: dividing it by its norm (1 ± 1 ulp) would
    change it, and a message decoded, re-encoded and decoded again (a relay, a recording) would differ.
    """

    tolerance: float = 1e-3

    def check(self, value: object, path: str) -> tuple[float, ...]:
        xyzw = Vector(4, -1.0 - self.tolerance, 1.0 + self.tolerance).check(value, path)
        norm = math.sqrt(sum(c * c for c in xyzw))
        if abs(norm - 1.0) > self.tolerance:
            raise FieldError(path, f"quaternion norm {norm:.6f} is not 1 (tolerance {self.tolerance})")
        if abs(norm - 1.0) <= _UNIT_WITHIN_ROUNDING:
            return xyzw
        return tuple(c / norm for c in xyzw)

    def describe(self) -> str:
        return f"array of 4 float64 [x, y, z, w], unit norm within {self.tolerance}"


@dataclass(frozen=True, slots=True)
class Counts:
    """A map from short strings to non-negative integer counters."""

    max_entries: int

    def check(self, value: object, path: str) -> dict[str, int]:
        if not isinstance(value, dict):
            raise FieldError(path, f"expected a map, got {_type_name(value)}")
        if len(value) > self.max_entries:
            raise FieldError(path, f"{len(value)} entries, at most {self.max_entries}")
        counter = Int(0, 2**63 - 1)
        name = Text(200)
        return {
            name.check(key, f"{path}.<key>"): counter.check(count, f"{path}.{key}")
            for key, count in value.items()
        }

    def describe(self) -> str:
        return f"map string → non-negative integer, at most {self.max_entries} entries"


@dataclass(frozen=True, slots=True)
class Maybe:
    """The inner spec, or nil (msgpack nil / Python None) meaning 'not available'."""

    inner: Spec

    def check(self, value: object, path: str) -> object:
        return None if value is None else self.inner.check(value, path)

    def describe(self) -> str:
        return f"nil, or {self.inner.describe()}"


@dataclass(frozen=True, slots=True)
class Nested:
    """A map decoded into a dataclass whose fields carry their own specs."""

    struct: type

    def check(self, value: object, path: str) -> object:
        return check_struct(self.struct, value, path)

    def describe(self) -> str:
        return f"map, see {self.struct.__name__}"


@dataclass(frozen=True, slots=True)
class Items:
    """A variable-length array of values of one spec, at most max_items long."""

    inner: Spec
    max_items: int

    def check(self, value: object, path: str) -> tuple[object, ...]:
        if not isinstance(value, list | tuple):
            raise FieldError(path, f"expected an array, got {_type_name(value)}")
        if len(value) > self.max_items:
            raise FieldError(path, f"{len(value)} items, at most {self.max_items}")
        return tuple(self.inner.check(item, f"{path}[{index}]") for index, item in enumerate(value))

    def describe(self) -> str:
        return f"array of at most {self.max_items} items, each {self.inner.describe()}"


_NO_DEFAULT: Any = dataclasses.MISSING


def wire(
    spec: Spec, doc: str, since_version: int = 1, default: Any = _NO_DEFAULT, may_be_absent: bool = False
) -> Any:
    """Declare a dataclass field: its validator and its one-line protocol description; a field added
    in a later schema version says since which (a reader of an older message gives it `default`).
    `may_be_absent`: a field added within a version, which writers of before it leave out: a map
    without it reads as `default` (present, it is checked like any other)."""
    assert not may_be_absent or default is not _NO_DEFAULT, "a field that may be absent needs a default"
    metadata = {"spec": spec, "doc": doc, "since_version": since_version, "may_be_absent": may_be_absent}
    if default is _NO_DEFAULT:
        return dataclasses.field(metadata=metadata)
    return dataclasses.field(default=default, metadata=metadata)


def since_version(field: dataclasses.Field[Any]) -> int:
    since: int = field.metadata.get("since_version", 1)
    return since


def may_be_absent(field: dataclasses.Field[Any]) -> bool:
    absent: bool = field.metadata.get("may_be_absent", False)
    return absent


def spec_of(field: dataclasses.Field[Any]) -> Spec:
    spec: Spec = field.metadata["spec"]
    return spec


def check_struct(struct: type, value: object, path: str) -> object:
    """Validate a decoded map against every field of `struct`; unknown keys are ignored."""
    plan = _STRUCT_PLANS.get(struct)
    if plan is None:
        plan = _STRUCT_PLANS[struct] = _plan(dataclasses.fields(struct))
    return struct(**_check_planned(value, path, plan))


def check_fields(value: object, path: str, fields: tuple[dataclasses.Field[Any], ...]) -> dict[str, object]:
    """Validate the given fields of `struct` in a decoded map, in order; their checked values by name."""
    plan = _FIELD_PLANS.get(fields)
    if plan is None:
        plan = _FIELD_PLANS[fields] = _plan(fields)
    return _check_planned(value, path, plan)


# What checking a field takes, read once from its metadata: (name, validator, may be absent, default).
_Plan = tuple[tuple[str, Callable[[object, str], object], bool, object], ...]
_STRUCT_PLANS: dict[type, _Plan] = {}
_FIELD_PLANS: dict[tuple[dataclasses.Field[Any], ...], _Plan] = {}


def _plan(fields: tuple[dataclasses.Field[Any], ...]) -> _Plan:
    return tuple((f.name, spec_of(f).check, may_be_absent(f), f.default) for f in fields)


def _check_planned(value: object, path: str, plan: _Plan) -> dict[str, object]:
    if not isinstance(value, dict):
        raise FieldError(path or "<payload>", f"expected a map, got {_type_name(value)}")
    arguments: dict[str, object] = {}
    for name, check, absent, default in plan:
        if name in value:
            arguments[name] = check(value[name], f"{path}.{name}" if path else name)
        elif absent:
            arguments[name] = default
        else:
            raise FieldError(f"{path}.{name}" if path else name, "missing")
    return arguments


_FIELD_NAMES: dict[type, tuple[str, ...]] = {}


def _field_names(struct_type: type) -> tuple[str, ...]:
    names = _FIELD_NAMES.get(struct_type)
    if names is None:
        names = _FIELD_NAMES[struct_type] = tuple(f.name for f in dataclasses.fields(struct_type))
    return names


def to_wire(struct: object) -> dict[str, object]:
    """The msgpack-ready map of a dataclass instance (msgpack writes tuples as arrays)."""
    return {name: _wire_value(getattr(struct, name)) for name in _field_names(type(struct))}


def shallow_wire(struct: object) -> dict[str, object]:
    """The map of a dataclass instance one level deep: for msgpack with `wire_default`, which maps
    the nested ones as msgpack meets them (what to_wire() gives, without walking every value)."""
    return {name: getattr(struct, name) for name in _field_names(type(struct))}


def wire_default(value: object) -> dict[str, object]:
    """msgpack's `default` for what it cannot write itself: a nested dataclass, as its map."""
    if not dataclasses.is_dataclass(value) or isinstance(value, type):
        raise TypeError(f"cannot write {type(value).__name__} into a message")
    return shallow_wire(value)


def _wire_value(value: object) -> object:
    if hasattr(value, "__dataclass_fields__"):
        return to_wire(value)
    if isinstance(value, tuple) and value and not isinstance(value[0], float | int | str):
        return [_wire_value(item) for item in value]
    return value
