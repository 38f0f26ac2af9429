"""Writes the field tables of schemas/README.md from the message definitions, so the doc stays true.

Run `python -m schemas.doc` to print them; a test checks the README holds exactly this text.
"""

from __future__ import annotations

import dataclasses

from schemas.fields import spec_of
from schemas.messages import MESSAGE_TYPES, CommandRef, Header

BEGIN = "<!-- generated field tables: python -m schemas.doc -->"
END = "<!-- end of generated field tables -->"


def field_table(struct: type, title: str) -> str:
    lines = [f"### {title}", "", "| field | type | meaning |", "| --- | --- | --- |"]
    for field in dataclasses.fields(struct):
        lines.append(f"| `{field.name}` | {spec_of(field).describe()} | {field.metadata['doc']} |")
    return "\n".join(lines)


def generated_tables() -> str:
    sections = [field_table(Header, "`header` (in every message)"), field_table(CommandRef, "CommandRef")]
    for message_type in MESSAGE_TYPES:
        doc = (message_type.__doc__ or "").strip()
        sections.append(field_table(message_type, f"`{message_type.KEY}` — {message_type.__name__}"))
        sections[-1] = sections[-1].replace("\n\n", f"\n\n{doc}\n\n", 1)
    return "\n\n".join([BEGIN, *sections, END])


if __name__ == "__main__":
    print(generated_tables())
