"""msgpack encoding of messages, and decoding that validates every field before anything acts on it."""

from __future__ import annotations

import dataclasses
import gc
from dataclasses import dataclass
from typing import Generic, TypeVar

import msgpack

from schemas.fields import (
    FieldError,
    MessageError,
    check_fields,
    check_struct,
    shallow_wire,
    since_version,
    wire_default,
)
from schemas.messages import MAX_PAYLOAD_BYTES as MAX_PAYLOAD_BYTES  # re-exported: the codec's limit
from schemas.messages import READABLE_VERSIONS, SCHEMA_VERSION, Header, Message

MAX_CONTAINER_ITEMS = 1024
# Not a setting: msgpack's unpacker stops deeper nesting (StackError) by itself. Stated here for the
# protocol document; the conformance kit holds a payload at this depth and one a level deeper.
MAX_NESTING_DEPTH = 1024

M = TypeVar("M", bound=Message)


@dataclass(frozen=True, slots=True)
class Envelope(Generic[M]):
    """A decoded message with its header."""

    header: Header
    body: M


_HEADER_FIELDS = dataclasses.fields(Header)
_V1_HEADER_FIELDS = tuple(field for field in _HEADER_FIELDS if since_version(field) == 1)
_ADDED_SINCE_V1 = {
    version: tuple(field for field in _HEADER_FIELDS if 1 < since_version(field) <= version)
    for version in READABLE_VERSIONS
}


def check_header(value: object) -> Header:
    """The header's version-1 fields in table order, then the version, then the fields that version
    added: a version-1 header (no `epoch`) is read with those at their defaults."""
    arguments = check_fields(value, "header", _V1_HEADER_FIELDS)
    version = arguments["version"]
    if version not in READABLE_VERSIONS:
        known = " and ".join(str(v) for v in READABLE_VERSIONS)
        raise FieldError("header.version", f"version {version} unknown, this reader knows {known}")
    assert isinstance(version, int)
    arguments |= check_fields(value, "header", _ADDED_SINCE_V1[version])
    return Header(**arguments)  # type: ignore[arg-type]


def header_wire(header: Header) -> dict[str, object]:
    """The header's map as its version has it (a version-1 header is written without `epoch`)."""
    wire = shallow_wire(header)  # numbers and a string: nothing nested
    if header.version >= SCHEMA_VERSION:
        return wire
    return {f.name: wire[f.name] for f in _HEADER_FIELDS if since_version(f) <= header.version}


def encode(body: Message, header: Header) -> bytes:
    """The msgpack map of `body` with `header` under the key "header"."""
    payload = shallow_wire(body)
    payload["header"] = header_wire(header)
    packed: bytes = msgpack.packb(payload, use_bin_type=True, default=wire_default)
    return packed


def _no_extension_types(code: int, data: bytes) -> object:
    # max_ext_len=0 stops every ext value with data; this stops the empty ones, which msgpack would
    # return as an ExtType, a (code, data) tuple the validators would take for an array.
    raise ValueError(f"extension type {code}: the protocol uses none")


def size_error(message_type: type[M], size_bytes: int, key: str) -> MessageError | None:
    """The rejection of a payload of `size_bytes` on `key` for its size alone (its type's MAX_BYTES),
    or None: a reader checks this on the payload's length, before copying or decoding it."""
    if size_bytes > message_type.MAX_BYTES:
        return MessageError(key, "<payload>", f"{size_bytes} bytes, at most {message_type.MAX_BYTES}")
    return None


def decode(message_type: type[M], payload: bytes, key: str) -> Envelope[M]:
    """Decode and validate; raise MessageError naming `key` and the field on any defect."""
    too_large = size_error(message_type, len(payload), key)
    if too_large is not None:
        raise too_large
    # No garbage collection while a payload is unpacked and checked (msgpack's own advice): 64 KiB
    # of msgpack can hold 60,000 nested or empty arrays, and allocating them made CPython run
    # collections of the whole process meanwhile: 40-70 ms a payload with a host's heap, not 4.
    # Whatever decode unpacks is freed before collection resumes (by reference counting: it holds
    # no cycles), so there is nothing for it to catch up on. (Paused inline: a context manager
    # cost a command's decode a quarter of its time.)
    was_enabled = gc.isenabled()
    gc.disable()
    try:
        outcome = _decode(message_type, payload, key)
    finally:
        if was_enabled:
            gc.enable()
    if isinstance(outcome, MessageError):
        raise outcome
    return outcome


def _decode(message_type: type[M], payload: bytes, key: str) -> Envelope[M] | MessageError:
    """decode's work. It returns its error rather than raise it: a traceback would keep the unpacked
    objects alive, and collected, after collection resumes."""
    try:
        raw = msgpack.unpackb(
            payload,
            raw=False,
            strict_map_key=True,
            max_array_len=MAX_CONTAINER_ITEMS,
            max_map_len=MAX_CONTAINER_ITEMS,
            max_str_len=MAX_PAYLOAD_BYTES,
            max_bin_len=MAX_PAYLOAD_BYTES,
            max_ext_len=0,
            ext_hook=_no_extension_types,
        )
    except msgpack.StackError:
        return MessageError(key, "<payload>", "not a msgpack message (nested too deep to decode)")
    except (ValueError, TypeError, msgpack.UnpackException) as error:
        return MessageError(key, "<payload>", f"not a msgpack message ({error})")
    if not isinstance(raw, dict):
        return MessageError(key, "<payload>", f"expected a map, got {type(raw).__name__}")
    try:
        if "header" not in raw:
            raise FieldError("header", "missing")
        header = check_header(raw["header"])
        body = check_struct(message_type, raw, "")
    except FieldError as error:
        return MessageError(key, error.path, error.reason)
    assert isinstance(body, message_type)
    return Envelope(header, body)
