"""The conformance kit (schemas/conformance/): the committed files are the generator's output, and the
Python codec gives every file exactly the verdict its manifest states."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from schemas import MESSAGE_TYPES, MessageError, decode
from schemas.conformance_kit import KIT_DIR, MANIFEST, committed, files
from schemas.doc import generated_parts
from schemas.fields import to_wire

TYPES = {message_type.KEY: message_type for message_type in MESSAGE_TYPES}
CASES: list[dict[str, Any]] = json.loads((KIT_DIR / MANIFEST).read_text())["cases"]
README = Path(__file__).resolve().parent.parent / "schemas" / "README.md"


def verdict_of(case: dict[str, Any]) -> dict[str, Any]:
    """What the Python codec makes of the case's file, in the manifest's terms."""
    key = case["key"]
    try:
        envelope = decode(TYPES[key], (KIT_DIR / case["file"]).read_bytes(), key)
    except MessageError as error:
        assert error.key == key
        return {"verdict": "reject", "field": error.field}
    message = to_wire(envelope.body) | {"header": to_wire(envelope.header)}
    return {"verdict": "accept", "message": json.loads(json.dumps(message))}


def test_the_committed_kit_is_the_generators_output() -> None:
    expected, found = files(), committed()
    assert sorted(found) == sorted(expected), "regenerate the kit: python -m schemas.conformance_kit"
    changed = [name for name in expected if found[name] != expected[name]]
    assert not changed, f"regenerate the kit (python -m schemas.conformance_kit): {changed}"


@pytest.mark.parametrize("case", CASES, ids=[case["file"] for case in CASES])
def test_the_codec_gives_the_manifests_verdict(case: dict[str, Any]) -> None:
    wanted = {name: case[name] for name in ("verdict", "field", "message") if name in case}
    got = verdict_of(case)
    # json.dumps tells 1 from 1.0, which == does not.
    assert json.dumps(got, sort_keys=True) == json.dumps(wanted, sort_keys=True)


def test_every_key_has_accepted_and_rejected_cases() -> None:
    for key in TYPES:
        verdicts = {case["verdict"] for case in CASES if case["key"] == key}
        assert verdicts == {"accept", "reject"}, key


def test_the_kit_stays_small() -> None:
    assert sum(len(content) for content in committed().values()) < 400 * 1024


def test_protocol_document_holds_every_generated_part() -> None:
    readme = README.read_text()
    for part in generated_parts():
        assert part in readme, "regenerate the parts: python -m schemas.doc"
