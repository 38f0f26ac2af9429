"""Writes the generated parts of schemas/README.md from the code, so the document stays true: the field
tables of every message and nested struct, the decoder's limits and the hosts' Zenoh link settings.

Run `python -m schemas.doc` to print them, `python -m schemas.doc --write` to put them in the README
(between their markers); a test checks the README holds exactly this text.
"""

from __future__ import annotations

import dataclasses
import sys
import textwrap
from collections.abc import Iterator
from pathlib import Path

from schemas.codec import MAX_CONTAINER_ITEMS, MAX_NESTING_DEPTH, MAX_PAYLOAD_BYTES
from schemas.fields import Items, Maybe, Nested, Spec, spec_of
from schemas.messages import MESSAGE_TYPES, Header
from schemas.runtime import LINK_DEFAULTS_JSON5

README = Path(__file__).resolve().parent / "README.md"
BEGIN = "<!-- generated field tables: python -m schemas.doc -->"
END = "<!-- end of generated field tables -->"
LIMITS_BEGIN = "<!-- generated limits: python -m schemas.doc -->"
LIMITS_END = "<!-- end of generated limits -->"
LINK_BEGIN = "<!-- generated link settings: python -m schemas.doc -->"
LINK_END = "<!-- end of generated link settings -->"


def field_table(struct: type, title: str) -> str:
    lines = [f"### {title}", ""]
    doc = " ".join((struct.__doc__ or "").split())
    if doc and not doc.startswith(struct.__name__ + "("):  # not the dataclass's generated signature
        lines += [doc, ""]
    lines += ["| field | type | meaning |", "| --- | --- | --- |"]
    for field in dataclasses.fields(struct):
        lines.append(f"| `{field.name}` | {spec_of(field).describe()} | {field.metadata['doc']} |")
    return "\n".join(lines)


def _structs_in(spec: Spec) -> Iterator[type]:
    if isinstance(spec, Nested):
        yield spec.struct
        yield from nested_structs(spec.struct)
    elif isinstance(spec, Maybe | Items):
        yield from _structs_in(spec.inner)


def nested_structs(struct: type) -> Iterator[type]:
    """Every struct carried inside `struct`'s fields, depth first (repeats included)."""
    for field in dataclasses.fields(struct):
        yield from _structs_in(spec_of(field))


def all_nested_structs() -> tuple[type, ...]:
    """The structs nested in any message, once each, in order of first appearance."""
    found = (struct for message_type in MESSAGE_TYPES for struct in nested_structs(message_type))
    return tuple(dict.fromkeys(found))


def generated_tables() -> str:
    sections = [field_table(Header, "`header` (in every message)")]
    sections += [
        field_table(message_type, f"`{message_type.KEY}` — {message_type.__name__}")
        + f"\n\nA payload on `{message_type.KEY}` is at most {message_type.MAX_BYTES:,} bytes."
        for message_type in MESSAGE_TYPES
    ]
    sections += [field_table(struct, f"{struct.__name__} (nested)") for struct in all_nested_structs()]
    return "\n\n".join([BEGIN, *sections, END])


def _size_caps() -> str:
    """Each key's size cap in words: the keys of each cap, smallest cap first."""
    by_cap: dict[int, list[str]] = {}
    for message_type in MESSAGE_TYPES:
        by_cap.setdefault(message_type.MAX_BYTES, []).append(f"`{message_type.KEY}`")
    return "; ".join(f"on {', '.join(keys)} at most {cap:,} bytes" for cap, keys in sorted(by_cap.items()))


def generated_limits() -> str:
    text = (
        f"- **Size**: a payload is at most its key's size cap: {_size_caps()}. A reader checks it on "
        "the sample's length, before copying or decoding a byte of it, and rejects a payload over it "
        "as `<key>: field '<payload>': <N> bytes, at most <cap>` (a command is about 200 bytes; its cap "
        "leaves room for fields added later, and makes a flood of large hostile payloads cheap to "
        f"refuse). Inside a payload, every array and map at most {MAX_CONTAINER_ITEMS:,} entries, every "
        f"string and binary at most {MAX_PAYLOAD_BYTES:,} bytes, arrays and maps nested at most "
        f"{MAX_NESTING_DEPTH:,} deep (the payload's own map is the first level). These hold anywhere in "
        "the payload, in fields a reader does not know too; a payload past any of them is rejected whole."
    )
    return "\n".join([LIMITS_BEGIN, textwrap.fill(text, 100, subsequent_indent="  "), LIMITS_END])


def generated_link_settings() -> str:
    lines = ["| Zenoh config key | value |", "| --- | --- |"]
    lines += [f"| `{key}` | `{value}` |" for key, value in LINK_DEFAULTS_JSON5.items()]
    return "\n".join([LINK_BEGIN, *lines, LINK_END])


def generated_parts() -> tuple[str, ...]:
    return generated_link_settings(), generated_limits(), generated_tables()


def with_parts(readme: str) -> str:
    """`readme` with each generated part replaced between its first and last lines (its markers)."""
    for part in generated_parts():
        begin, end = part.splitlines()[0], part.splitlines()[-1]
        start, stop = readme.index(begin), readme.index(end) + len(end)
        readme = readme[:start] + part + readme[stop:]
    return readme


if __name__ == "__main__":
    if sys.argv[1:] == ["--write"]:
        README.write_text(with_parts(README.read_text()))
    else:
        print("\n\n".join(generated_parts()))
