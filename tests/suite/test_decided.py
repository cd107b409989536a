"""Decided runs stop: the watch's conditions, and a real unstable run stopped early
gets the verdict of the same run played to its end."""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

import numpy as np
import pytest

from protocol import Event, WrenchSample
from services.apps.suite.criterion import contact_losses, decided_rule
from services.apps.suite.sweeps import PointResult, run_point
from services.recorder.decided import DecidedWatch
from services.recorder.mcap_writer import read_recording


def _sample(seq: int, fz: float) -> WrenchSample:
    return WrenchSample(seq=seq, stamp_ns=seq * 1_000_000, source="ft", sample_ns=seq * 1_000_000,
                        force_N=(0.0, 0.0, -fz), torque_Nm=(0.0, 0.0, 0.0))


def test_watch_decides_on_peak_losses_and_failing_stops() -> None:
    rule = decided_rule(10.0)
    forces = [0.0, 6.0, 0.5, 6.0, 0.9, 0.0]  # in, lost, in, lost: the 2nd loss decides
    w = DecidedWatch(rule)
    for i, f in enumerate(forces):
        w("k", _sample(i, f), b"")
        assert w.decided() == (i >= 4)
    assert w.losses == contact_losses(np.array(forces), 5.0, 1.0) == 2
    w = DecidedWatch(rule)
    for i, f in enumerate([0.0, 29.9, 2.0, 30.1]):
        w("k", _sample(i, f), b"")
    assert w.decided() and w.why == "peak" and w.decided_ns == 3_000_000
    w = DecidedWatch(rule)
    w("k", Event(seq=0, stamp_ns=5, source="robot_server", kind="watchdog_stop",
                 severity="warning"), b"")
    assert not w.decided()  # a watchdog stop does not decide the verdict
    w("k", Event(seq=1, stamp_ns=7, source="robot_server", kind="protective_stop",
                 severity="error"), b"")
    assert w.decided() and w.decided_ns == 7


@pytest.mark.parametrize("overrides", [["plant=spring1d", "links.sensor.delay_ms=120"]])
def test_an_unstable_run_stops_early_with_the_full_run_s_verdict(
    overrides: list[str], monkeypatch: pytest.MonkeyPatch,
) -> None:
    with tempfile.TemporaryDirectory() as d:
        early = run_point("default", overrides, d, duration_s=20.0)
    # The same point played to its end: the run loop is never told it is decided.
    import services.apps.suite.criterion as criterion

    monkeypatch.setattr(criterion, "decided_rule", lambda F_d, c=None: None)
    with tempfile.TemporaryDirectory() as d:
        full = run_point("default", overrides, d, duration_s=20.0)
    t = early.metrics["stopped_early_at_s"]
    assert t is not None and t < 19.0
    _full_run_agrees(early, full)


def _full_run_agrees(early: PointResult, full: PointResult) -> None:
    """What decided the early run holds for the full run too (peak, stops and losses
    only grow); the full run may add what happens later (more bouncing, the steady
    window), which the early one does not report."""
    assert full.metrics["stopped_early_at_s"] is None
    assert early.verdict["stable"] is full.verdict["stable"] is False
    assert not early.verdict["bounded"] and not full.verdict["bounded"]
    for k in ("stopped", "limit_cycle"):
        assert full.verdict[k] or not early.verdict[k], k
    kinds = {r.split()[0] for r in early.verdict["reasons"]}
    assert kinds and kinds <= {r.split()[0] for r in full.verdict["reasons"]}
    assert early.metrics["n_samples"] < full.metrics["n_samples"]  # it did stop there


LAW = Path(__file__).resolve().parents[1] / "support" / "controllers" / "builtin_law.py"
EXTERNAL_LAW = f"{sys.executable} {LAW}"
RUNTIME_KEYS = ("/clock/", "/stats/", "/events")


def _streams(path: Path) -> dict[str, list]:
    out: dict[str, list] = {}
    for m in read_recording(path):
        if not any(x in m.topic for x in RUNTIME_KEYS):
            out.setdefault(m.topic, []).append(m.message)
    return out


@pytest.mark.integration
def test_a_decided_lockstep_run_with_an_external_controller_stops_as_in_process(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
) -> None:
    """A suite point with a swapped controller (lockstep) stops at the in-process
    instant, with its verdict and recording; and its reasons hold for the full run."""
    overrides = ["plant=spring1d", "links.sensor.delay_ms=120"]
    ip = run_point("default", overrides, str(tmp_path / "ip"), duration_s=20.0,
                   keep_recording=True)
    ls = run_point("default", overrides, str(tmp_path / "ls"), runtime="lockstep",
                   controller_cmd=EXTERNAL_LAW, duration_s=20.0, keep_recording=True)
    assert ls.error is None, ls.error
    t = ls.metrics["stopped_early_at_s"]
    assert t is not None and t < 19.0
    assert t == ip.metrics["stopped_early_at_s"]
    assert ls.verdict == ip.verdict
    a = _streams(tmp_path / "ip" / "recording.mcap")
    b = _streams(tmp_path / "ls" / "recording.mcap")
    assert set(a) == set(b)
    for k in a:
        assert a[k] == b[k], k
    import services.apps.suite.criterion as criterion

    monkeypatch.setattr(criterion, "decided_rule", lambda F_d, c=None: None)
    full = run_point("default", overrides, str(tmp_path / "full"), runtime="lockstep",
                     controller_cmd=EXTERNAL_LAW, duration_s=20.0)
    assert full.error is None, full.error
    _full_run_agrees(ls, full)
