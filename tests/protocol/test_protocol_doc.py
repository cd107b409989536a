"""PROTOCOL.md documents exactly the keys and fields the code defines."""

from __future__ import annotations

import re
from pathlib import Path

from protocol import (
    MESSAGE_TYPES,
    RECORDER_COUNTS,
    ROBOT_UNLOCK,
    TOPIC_TYPES,
    Topic,
    decode,
    key,
    liveliness_key,
)
from protocol.codec import wire_fields
from protocol.docgen import BEGIN, END, EXAMPLES, render

DOC = Path(__file__).resolve().parents[2] / "protocol" / "PROTOCOL.md"


def generated_section() -> str:
    text = DOC.read_text(encoding="utf-8")
    start = text.index(BEGIN)
    return text[start : text.index(END, start) + len(END)]


def test_generated_section_is_current() -> None:
    assert generated_section() == render(), "run: python -m protocol.docgen --write"


def test_every_key_documented() -> None:
    section = generated_section()
    documented = set(
        re.findall(r"`forcehil/<rig>/([a-z_/]+?)(?:/<service>)?`", section.split("## Messages")[0])
    )
    assert documented - {"alive"} == {t.value for t in Topic} | {RECORDER_COUNTS,
                                                                     ROBOT_UNLOCK}


def test_every_field_documented_with_meaning() -> None:
    section = generated_section()
    for cls in MESSAGE_TYPES.values():
        block = section.split(f"### `{cls.TYPE}`")[1].split("### ")[0]
        rows = dict(re.findall(r"^\| `(\w+)` \|.*\| ([^|]*) \|$", block, flags=re.M))
        for name, _, _ in wire_fields(cls):
            assert name in rows, f"{cls.__name__}.{name} missing from PROTOCOL.md"
            assert rows[name].strip(), f"{cls.__name__}.{name} has no meaning in PROTOCOL.md"
        assert set(rows) == {"v", "type"} | {n for n, _, _ in wire_fields(cls)}


def test_worked_examples_decode() -> None:
    assert set(EXAMPLES) == set(MESSAGE_TYPES.values())
    section = generated_section()
    for cls in MESSAGE_TYPES.values():
        block = section.split(f"### `{cls.TYPE}`")[1].split("### ")[0]
        hexdump = block.split("```")[1]
        data = bytes(int(b, 16) for line in hexdump.strip().splitlines() for b in line.split()[1:])
        assert decode(data, cls) == EXAMPLES[cls]


def test_env_vars_and_liveliness_documented() -> None:
    text = DOC.read_text(encoding="utf-8")
    for var in (
        "FORCEHIL_RIG",
        "FORCEHIL_ZENOH_CONNECT",
        "FORCEHIL_ZENOH_LISTEN",
        "FORCEHIL_ZENOH_MODE",
        "FORCEHIL_ZENOH_CONFIG",
    ):
        assert var in text
    assert liveliness_key("r1", "controller") == "forcehil/r1/alive/controller"
    assert key("r1", Topic.WRENCH) == "forcehil/r1/ft/wrench"
    assert set(TOPIC_TYPES) == set(Topic)
