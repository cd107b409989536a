"""PROTOCOL.md's minimal controller is runnable: taken from the file, run against a rig.

The "Minimal controller" section's Python block is written to a file and run as
``forcehil run --controller`` (lockstep, real processes over Zenoh on 127.0.0.1);
the robot accepts every command, the tool reaches the surface, and the run is
stable by the suite's criterion. The session snippet of "How a controller process
learns where to connect" must define ``open_session``.
"""

from __future__ import annotations

import json
import re
import sys
from pathlib import Path

import pytest

from services.apps.cli import main as forcehil

DOC = Path(__file__).resolve().parents[2] / "protocol" / "PROTOCOL.md"


def python_blocks(section: str) -> list[str]:
    text = DOC.read_text(encoding="utf-8")
    start = text.index(section)
    end = text.find("\n## ", start + len(section))
    return re.findall(r"```python\n(.*?)```", text[start:end if end > 0 else None], re.S)


def test_session_snippet_defines_open_session() -> None:
    (code,) = python_blocks("### How a controller process learns where to connect")
    ns: dict[str, object] = {}
    exec(compile(code, "PROTOCOL.md", "exec"), ns)
    assert callable(ns["open_session"])


@pytest.mark.integration
def test_minimal_controller_runs_against_a_rig(tmp_path: Path) -> None:
    (code,) = python_blocks("## Minimal controller")
    ctl = tmp_path / "my_controller.py"
    ctl.write_text(code)
    out = tmp_path / "run"
    rc = forcehil(["run", "default", "--duration", "8", "--quiet", "--out", str(out),
                   "--controller", f"{sys.executable} {ctl}", "--require", "stable"])
    m = json.loads((out / "metrics.json").read_text())
    assert rc == 0, (m.get("verdict"), m.get("warnings"))
    assert m["rejected"]["total"] == 0
    assert m["warnings"] == []
    assert m["contact_time_s"] is not None
    assert m["service_exit_codes"]["controller"] == 0
