"""check-controller against the good and the broken reference controllers (Zenoh, loopback)."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

from services.apps.suite.conformance import check_controller, format_report

HERE = Path(__file__).parent
REF = f"{sys.executable} {HERE / 'ref_controller.py'}"

pytestmark = pytest.mark.integration


def test_reference_controller_conforms(tmp_path: Path) -> None:
    r = check_controller(REF, log_path=str(tmp_path / "ctl.log"))
    text = format_report(r)
    assert r.passed, text
    names = {c.name for c in r.checks}
    assert {"uses sample_ns for time", "killed", "answers every sample (restart)",
            "survives a dropped sample (first start)"} <= names
    assert all(c.passed for c in r.checks), text


def test_wall_clock_controller_fails_the_clock_check(tmp_path: Path) -> None:
    r = check_controller(f"{REF} --fault wallclock", log_path=str(tmp_path / "ctl.log"))
    assert not r.passed
    c = r.get("uses sample_ns for time")
    assert c is not None and not c.passed and "own clock" in c.detail
    a = r.get("answers every sample (first start)")
    assert a is not None and a.passed


def test_skipping_controller_fails_answers(tmp_path: Path) -> None:
    r = check_controller(f"{REF} --fault skip", log_path=str(tmp_path / "ctl.log"))
    assert not r.passed
    c = r.get("answers every sample (first start)")
    assert c is not None and not c.passed and "no reply" in c.detail


def test_silent_process_fails_subscribes() -> None:
    r = check_controller("sleep 30", start_timeout_s=2.0)
    assert not r.passed
    c = r.get("subscribes (first start)")
    assert c is not None and not c.passed
    assert "DOES NOT conform" in format_report(r)


def test_own_clock_stamps_fail_with_the_robot_servers_rule(tmp_path: Path) -> None:
    """The controller that stamps with time.monotonic_ns(): run rejects every command
    as ``future`` (issue 28), so check-controller fails it, naming the rule."""
    r = check_controller(f"{REF} --fault ownclock", log_path=str(tmp_path / "ctl.log"))
    text = format_report(r)
    assert not r.passed, text
    c = r.get("accepted by the robot server (first start)")
    assert c is not None and not c.passed, text
    assert "rule 'future'" in c.detail and "stamp_ns" in c.detail, c.detail
    assert "DOES NOT conform" in text


def test_missing_liveliness_token_fails(tmp_path: Path) -> None:
    r = check_controller(f"{REF} --fault notoken", log_path=str(tmp_path / "ctl.log"))
    text = format_report(r)
    assert not r.passed, text
    c = r.get("alive (first start)")
    assert c is not None and not c.passed and "required in lockstep" in c.detail, text
    assert "FAIL alive (first start)" in text
    assert not any(line.lstrip().startswith("WARN") for line in text.splitlines()), text
