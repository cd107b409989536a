"""What PROTOCOL.md and README say about the recording's encoding is the recorder's default.

PROTOCOL.md said the channels were JSON for a session after they became protobuf
(issue 16). Here every *statement of encoding* (a sentence or table row outside
code blocks that names the recording, MCAP or its channels and an encoding) must
name the default of :class:`~services.recorder.mcap_writer.McapRecorder` first,
and may name another of its encodings only as optional. A wire format (MessagePack)
named in such a statement fails too: the file is not the wire.
"""

from __future__ import annotations

import inspect
import re
from pathlib import Path

import pytest

from services.recorder.mcap_writer import DEFAULT_ENCODING, ENCODINGS, McapRecorder

ROOT = Path(__file__).resolve().parents[2]
DOCS = (ROOT / "protocol" / "PROTOCOL.md", ROOT / "README.md")

#: Words that make a statement one about the recording file.
_RECORDING = re.compile(r"recording|\bmcap\b|\.mcap\b|\bchannels?\b", re.I)
#: Wire formats, never a recording's encoding.
_WIRE = ("messagepack", "msgpack")


def _name_pattern(name: str) -> re.Pattern[str]:
    # ``json`` but not ``metrics.json``, ``JSON5`` or ``jsonschema``.
    return re.compile(rf"(?<![.\w]){re.escape(name)}(?![\w])", re.I)


_NAMES = {n: _name_pattern(n) for n in (*ENCODINGS, *_WIRE)}


def statements(text: str) -> list[str]:
    """Sentences and table rows of a markdown text, fenced code left out."""
    out: list[str] = []
    para: list[str] = []
    fenced = False

    def flush() -> None:
        if para:
            out.extend(re.split(r"(?<=[.!?;])\s+(?=[A-Z*`(])", " ".join(para)))
            para.clear()

    for line in text.splitlines():
        s = line.strip()
        if s.startswith("```"):
            flush()
            fenced = not fenced
            continue
        if fenced:
            continue
        if s.startswith("|"):
            flush()
            out.append(s)
        elif not s or s.startswith(("#", "- ", "* ")):
            flush()
            if s.startswith(("- ", "* ")):
                para.append(s[2:])
        else:
            para.append(s)
    flush()
    return out


def encoding_statements(text: str) -> list[tuple[str, list[str]]]:
    """(statement, encodings it names in order of appearance) for each statement of
    the recording's encoding."""
    found: list[tuple[str, list[str]]] = []
    for st in statements(text):
        if not _RECORDING.search(st):
            continue
        hits = sorted((m.start(), n) for n, pat in _NAMES.items() for m in pat.finditer(st))
        if hits:
            found.append((st, [n for _, n in hits]))
    return found


def problems(text: str) -> list[str]:
    """What is wrong with the encoding statements of ``text`` (empty: all true).

    A statement may name the default alone, or another of the recorder's
    encodings as optional (after the default, when it names both).
    """
    bad: list[str] = []
    for st, names in encoding_statements(text):
        wire = sorted({n for n in names if n in _WIRE})
        others = [n for n in names if n != DEFAULT_ENCODING and n not in _WIRE]
        if wire:
            bad.append(f"names the wire format {wire[0]!r} as the recording's: {st}")
        if others and not re.search(r"\boptional", st, re.I):
            bad.append(f"names {others[0]!r} without saying it is optional: {st}")
        elif others and DEFAULT_ENCODING in names and names[0] != DEFAULT_ENCODING:
            bad.append(f"names {names[0]!r} before the default {DEFAULT_ENCODING!r}: {st}")
    return bad


def test_default_is_what_the_recorder_writes() -> None:
    # The constant the docs are checked against is the one the recorder uses.
    default = inspect.signature(McapRecorder).parameters["encoding"].default
    assert default == DEFAULT_ENCODING == "protobuf"


@pytest.mark.parametrize("doc", DOCS, ids=lambda p: p.name)
def test_every_encoding_statement_is_true(doc: Path) -> None:
    text = doc.read_text(encoding="utf-8")
    assert encoding_statements(text), f"{doc.name} no longer states the recording's encoding"
    assert not problems(text), "\n".join(problems(text))


def test_the_check_catches_the_old_statement() -> None:
    # What PROTOCOL.md said until issue 23, and two other ways to drift.
    old = ("- **Recordings.** `recording.mcap` holds every message of the rig. Its channels\n"
           "  are **JSON**-encoded (`message_encoding: json`, one JSON schema per message\n"
           "  type) so that Foxglove opens them; the wire is MessagePack, the file is not.\n")
    assert len(problems(old)) == 2  # JSON not optional; MessagePack named
    assert problems("The recording's channels are MessagePack.\n")
    assert problems("Channels are protobuf or JSON.\n")
    assert problems("Channels are JSON, optionally protobuf.\n")
    assert not problems("Channels are protobuf, optionally JSON.\n")
    assert not problems("Channels are protobuf; JSON channels are optional.\n")
    # Not statements of the recording's encoding: a metrics file, a Zenoh config.
    assert not encoding_statements("The recording comes with metrics.json.\n"
                                   "A recording's JSON5 config.\n")
