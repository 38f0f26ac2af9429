"""msgpack encoding of messages, and decoding that validates every field before anything acts on it."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Generic, TypeVar

import msgpack

from schemas.fields import FieldError, MessageError, check_struct, to_wire
from schemas.messages import SCHEMA_VERSION, Header, Message

MAX_PAYLOAD_BYTES = 64 * 1024
_MAX_CONTAINER_ITEMS = 1024

M = TypeVar("M", bound=Message)


@dataclass(frozen=True, slots=True)
class Envelope(Generic[M]):
    """A decoded message with its header."""

    header: Header
    body: M


def encode(body: Message, header: Header) -> bytes:
    """The msgpack map of `body` with `header` under the key "header"."""
    payload = to_wire(body)
    payload["header"] = to_wire(header)
    packed: bytes = msgpack.packb(payload, use_bin_type=True)
    return packed


def _no_extension_types(code: int, data: bytes) -> object:
    # max_ext_len=0 stops every ext value with data; this stops the empty ones, which msgpack would
    # return as an ExtType, a (code, data) tuple the validators would take for an array.
    raise ValueError(f"extension type {code}: the protocol uses none")


def decode(message_type: type[M], payload: bytes, key: str) -> Envelope[M]:
    """Decode and validate; raise MessageError naming `key` and the field on any defect."""
    if len(payload) > MAX_PAYLOAD_BYTES:
        raise MessageError(key, "<payload>", f"{len(payload)} bytes, at most {MAX_PAYLOAD_BYTES}")
    try:
        raw = msgpack.unpackb(
            payload,
            raw=False,
            strict_map_key=True,
            max_array_len=_MAX_CONTAINER_ITEMS,
            max_map_len=_MAX_CONTAINER_ITEMS,
            max_str_len=MAX_PAYLOAD_BYTES,
            max_bin_len=MAX_PAYLOAD_BYTES,
            max_ext_len=0,
            ext_hook=_no_extension_types,
        )
    except msgpack.StackError:
        raise MessageError(key, "<payload>", "not a msgpack message (nested too deep to decode)") from None
    except (ValueError, TypeError, msgpack.UnpackException) as error:
        raise MessageError(key, "<payload>", f"not a msgpack message ({error})") from None
    if not isinstance(raw, dict):
        raise MessageError(key, "<payload>", f"expected a map, got {type(raw).__name__}")
    try:
        if "header" not in raw:
            raise FieldError("header", "missing")
        header = check_struct(Header, raw["header"], "header")
        assert isinstance(header, Header)
        if header.version != SCHEMA_VERSION:
            raise FieldError(
                "header.version",
                f"version {header.version} unknown, this reader knows {SCHEMA_VERSION}",
            )
        body = check_struct(message_type, raw, "")
    except FieldError as error:
        raise MessageError(key, error.path, error.reason) from None
    assert isinstance(body, message_type)
    return Envelope(header, body)
