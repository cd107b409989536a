"""A run says what happened (issue 28): a controller stamping with its own clock.

Every command is rejected as ``future``; the run reports the rig's true ``sim_s``
and ``rtf``, warns loudly, judges itself unstable, and ``--require stable`` exits
non-zero. Real processes over Zenoh on 127.0.0.1 (lockstep).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

from services.apps.cli import main as forcehil

pytestmark = pytest.mark.integration

REF = Path(__file__).resolve().parents[1] / "suite" / "ref_controller.py"


def test_own_clock_controller_run_tells_the_truth(tmp_path: Path,
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "run"
    rc = forcehil(["run", "default", "--duration", "4", "--quiet", "--out", str(out),
                   "--controller", f"{sys.executable} {REF} --fault ownclock",
                   "--require", "stable"])
    cap = capsys.readouterr()
    m = json.loads((out / "metrics.json").read_text())
    assert rc == 1, cap.err
    # The rig's clock: 4 simulated seconds, whatever the controller wrote.
    assert m["sim_s"] == pytest.approx(4.0, abs=0.06)
    assert m["rtf"] == pytest.approx(m["sim_s"] / m["wall_s"])
    assert m["verdict"]["stable"] is False and m["verdict"]["reasons"]
    assert any("rejected 80 of 80 commands (100 %)" in w and "future" in w
               for w in m["warnings"]), m["warnings"]
    assert any("never moved" in w for w in m["warnings"]), m["warnings"]
    assert "UNSTABLE" in cap.out
    assert "WARNING: the robot rejected" in cap.err
    assert "FAIL --require stable" in cap.err


def test_run_require_needs_a_property_alone(capsys: pytest.CaptureFixture[str]) -> None:
    assert forcehil(["run", "default", "--require", "latency.sensor<=50ms:stable"]) == 2
    assert "PROPERTY alone" in capsys.readouterr().err
