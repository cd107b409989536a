"""Statements in the docs that drifted once (issue 28) and must not again.

- the run's recording is ``recording.mcap`` (never ``run.mcap``);
- recordings are protobuf by default: no doc says a recording *is* JSON(-encoded),
  only that JSON is an option;
- PROTOCOL.md's minimal controller is a Python block (run by
  tests/protocol/test_minimal_controller.py), linked from README.md.
"""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DOCS = sorted([ROOT / "README.md", ROOT / "protocol" / "PROTOCOL.md",
               *(ROOT / "docs").glob("*.md")])

#: A sentence claiming the recording is JSON: "channels are JSON-encoded",
#: "recording is JSON", "message_encoding: json" as the encoding used.
JSON_CLAIM = re.compile(
    r"(channels|recording|recordings|file)\s+(are|is)\s+\**JSON|JSON\**-encoded|"
    r"`message_encoding: json`", re.I)


def test_no_run_mcap_in_docs() -> None:
    hits = [f"{p.relative_to(ROOT)}:{i}" for p in DOCS
            for i, line in enumerate(p.read_text(encoding="utf-8").splitlines(), 1)
            if re.search(r"\brun\.mcap\b", line)]
    assert not hits, f"the recording is recording.mcap: {hits}"


def test_no_doc_says_recordings_are_json() -> None:
    hits = []
    for p in DOCS:
        text = p.read_text(encoding="utf-8")
        for m in JSON_CLAIM.finditer(text):
            line = text.count("\n", 0, m.start()) + 1
            # History ("Until session 6 the recording was JSON") and the option ("JSON
            # channels ... are optional") are not claims.
            ctx = text[max(0, m.start() - 80):m.end() + 80]
            if re.search(r"\b(until|was|were|option|optional|asked)\b", ctx, re.I):
                continue
            hits.append(f"{p.relative_to(ROOT)}:{line}: {m.group(0)}")
    assert not hits, f"recordings are protobuf by default: {hits}"


def test_claim_pattern_catches_the_old_sentence() -> None:
    old = "Its channels\n  are **JSON**-encoded (`message_encoding: json`, one JSON schema"
    assert JSON_CLAIM.search(old)


def test_minimal_controller_is_python_and_linked() -> None:
    protocol = (ROOT / "protocol" / "PROTOCOL.md").read_text(encoding="utf-8")
    section = protocol[protocol.index("## Minimal controller"):]
    assert section.split("\n## ", 1)[0].count("```python") == 1
    assert "pseudo-code" not in protocol
    assert "PROTOCOL.md#minimal-controller" in (ROOT / "README.md").read_text(encoding="utf-8")
