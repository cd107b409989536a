"""The reruns of ``realtime`` tests (tests/conftest.py), run on a pytest of their own."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

from tests.conftest import ATTEMPTS
from tests.support.starved import CpuTimes, cpu_times, steal_between

REPO = Path(__file__).resolve().parents[1]

CASES = '''
import pytest
from pathlib import Path
from tests.support.tools import RealtimeNotKept

def _bump(name):
    p = Path(__file__).with_name(name)
    n = int(p.read_text()) + 1 if p.exists() else 1
    p.write_text(str(n))
    return n

@pytest.mark.realtime
def test_void_once_then_passes():
    if _bump("a") < 2:
        raise RealtimeNotKept("the rig fell behind", pytrace=False)

@pytest.mark.realtime
def test_void_every_time():
    _bump("b")
    raise RealtimeNotKept("the rig fell behind", pytrace=False)

@pytest.mark.realtime
def test_plain_failure_on_a_quiet_machine():
    _bump("c")
    assert 1 == 2

def test_unmarked_void_is_not_rerun():
    _bump("d")
    raise RealtimeNotKept("the rig fell behind", pytrace=False)
'''


def _pytest(tmp_path: Path, **env: str) -> tuple[subprocess.CompletedProcess[str],
                                                  dict[str, int]]:
    (tmp_path / "test_cases.py").write_text(CASES)
    e = dict(os.environ, PYTHONPATH=str(REPO), FORCEHIL_QUIET_WAIT_S="0", **env)
    r = subprocess.run([sys.executable, "-m", "pytest", "-p", "tests.conftest", "-c",
                        os.devnull, "-p", "no:cacheprovider", "-q", str(tmp_path)],
                       cwd=tmp_path, env=e, capture_output=True, text=True, timeout=120)
    return r, {n: int((tmp_path / n).read_text()) for n in "abcd"}


def test_a_void_attempt_is_run_again_and_a_real_failure_is_not(tmp_path: Path) -> None:
    r, counts = _pytest(tmp_path)
    # A plain failure is void only after a second or more on a starved machine: the
    # steal of a few milliseconds says nothing, so "c" runs once however busy the host.
    assert counts == {"a": 2, "b": ATTEMPTS, "c": 1, "d": 1}, r.stdout
    assert "1 passed" in r.stdout and "3 failed" in r.stdout, r.stdout
    assert "realtime tests run again on a starved machine" in r.stdout
    assert "test_void_once_then_passes: attempt 1 failed and was run again" in r.stdout
    assert "test_unmarked_void_is_not_rerun: attempt" not in r.stdout


def test_the_sessions_reruns_are_bounded(tmp_path: Path) -> None:
    r, counts = _pytest(tmp_path, FORCEHIL_MAX_RERUNS="1")
    assert counts == {"a": 2, "b": 1, "c": 1, "d": 1}, r.stdout
    assert "test_void_every_time: not run again" in r.stdout
    assert "the session's 1 reruns are spent" in r.stdout


def test_steal_is_read_from_proc_stat(tmp_path: Path) -> None:
    stat = tmp_path / "stat"
    stat.write_text("cpu  100 0 50 800 10 0 5 35 7 0\ncpu0 1 2 3\n")
    t = cpu_times(stat)
    assert t == CpuTimes(total=1000, steal=35)  # guest time is inside user already
    assert steal_between(CpuTimes(1000, 35), CpuTimes(2000, 285)) == 0.25
    assert steal_between(None, t) == 0.0 and steal_between(t, t) == 0.0
    assert steal_between(CpuTimes(1000, 35), CpuTimes(1050, 60)) == 0.0  # too short
    stat.write_text("intr 1 2\n")
    assert cpu_times(stat) is None
