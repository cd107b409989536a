"""The suite's progress count, its critical values and its partial report, on fake runs.

No network and no physics: the run function decides stability from the overrides
(UR5 NVTS-like: unstable at sensor periods below 12 ms, stable up to 37 ms of
sensor-link latency), so the suite's plan, bisection and report logic are what is
tested.
"""

from __future__ import annotations

import io
import json
import re
from pathlib import Path
from typing import Any

import pytest

from services.apps.progress import LinePrinter, Progress, format_duration
from services.apps.suite.report import write_report
from services.apps.suite.suite import SuiteInterrupted, run_suite
from services.apps.suite.sweeps import QUICK_GRID, PointResult, Runner


def _value(overrides: list[str], path: str, default: float) -> float:
    for o in overrides:
        k, _, v = o.partition("=")
        if k == path:
            return float(v)
    return default


def fake_run(scenario: str, overrides: list[str], out_dir: str, **kw: Any) -> PointResult:
    period = _value(overrides, "robot.sensor.period_ms", 50.0)
    latency = _value(overrides, "links.sensor.delay_ms", 1.0)
    stable = period >= 12.0 and latency < 37.0
    return PointResult(tuple(overrides), out_dir, {"stable": stable, "reasons": []},
                       {"std_force_N": 0.3}, 1.0)


def test_count_is_said_up_front_and_grows_only_with_a_note(tmp_path: Path) -> None:
    lines: list[str] = []
    runner = Runner("default", tmp_path, run_fn=fake_run, progress=lines.append)
    r = run_suite(runner, QUICK_GRID)
    assert lines[0].startswith("15 runs planned")
    runs = [ln for ln in lines if ln.startswith("[")]
    total = 15
    for i, ln in enumerate(runs, 1):
        m = re.match(r"\[(\d+)/(\d+)\] ", ln)
        assert m, ln
        n, shown = int(m.group(1)), int(m.group(2))
        assert n == i
        note = re.search(r"\(\+(\d+) bisection runs?: (\d+) in all\)$", ln)
        if shown != total:  # the total changes only on a line that says so
            assert note is not None, ln
            assert int(note.group(2)) == shown == total + int(note.group(1))
            total = shown
        else:
            assert note is None, ln
    assert total > 15 and int(re.match(r"\[(\d+)/", runs[-1]).group(1)) == total  # type: ignore[union-attr]
    assert r.runs == total and not r.partial

    cp, cl = r.critical_period, r.critical_latency
    assert cp is not None and cl is not None
    assert cp.stable_side == "above" and cl.stable_side == "below"
    (b,) = cp.boundaries
    assert b.unstable_at < 12.0 <= b.stable_at
    assert cp.stated("ms", "sensor periods").startswith("stable for sensor periods >= ~")
    (bl,) = cl.boundaries
    assert bl.stable_at < 37.0 <= bl.unstable_at
    paths = write_report(r, tmp_path)
    md = paths["md"].read_text()
    assert "critical sensor period: stable for sensor periods >= ~" in md
    d = json.loads(paths["json"].read_text())
    assert d["critical_sensor_period_ms"]["stable_side"] == "above"
    assert d["partial"] is False


def test_interrupt_gives_a_partial_result_of_what_finished(tmp_path: Path) -> None:
    def interrupted_in_bisection(scenario: str, overrides: list[str], out_dir: str,
                                 **kw: Any) -> PointResult:
        if "bisect_" in out_dir:
            raise KeyboardInterrupt("signal 15")
        return fake_run(scenario, overrides, out_dir, **kw)

    runner = Runner("default", tmp_path, run_fn=interrupted_in_bisection)
    with pytest.raises(SuiteInterrupted) as info:
        run_suite(runner, QUICK_GRID)
    assert isinstance(info.value, KeyboardInterrupt)  # stops children like Ctrl-C does
    p = info.value.partial
    assert p.partial and p.baseline is not None and p.finished_runs == 15
    assert sum(len(v) for v in p.sweeps.values()) > 0 and p.requirements == []
    paths = write_report(p, tmp_path)
    assert "PARTIAL: the suite was interrupted" in paths["md"].read_text()
    d = json.loads(paths["json"].read_text())
    assert d["partial"] is True and d["passed"] is None and d["finished_runs"] == 15


def test_progress_eta_and_printer() -> None:
    t = [0.0]
    p = Progress(4, clock=lambda: t[0])
    t[0] = 10.0
    assert p.finished("a", "stable", 9.5) == "[1/4] a: stable, 9.5 s, ETA 30 s"
    p.add(2, "bisection run")
    t[0] = 20.0
    assert p.finished("b", "UNSTABLE", 9.0) == (
        "[2/6] b: UNSTABLE, 9.0 s, ETA 40 s (+2 bisection runs: 6 in all)")
    assert format_duration(100) == "1 min 40 s" and format_duration(7260) == "2 h 1 min"

    log = io.StringIO()
    LinePrinter(log, tty=False)("[1/2] a")
    assert log.getvalue() == "[1/2] a\n"
    term = io.StringIO()
    pr = LinePrinter(term, tty=True)
    pr("[1/2] a")
    pr("[2/2] b")
    pr.message("note")
    pr.close()
    assert term.getvalue() == "\r[1/2] a\x1b[K\r[2/2] b\x1b[K\r\x1b[Knote\n"
