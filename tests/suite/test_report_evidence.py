"""The suite shows its evidence (issue 28), on fake runs (no network, no physics).

Every bisection probe is a row of suite.md (each UNSTABLE with its reasons) and a
point of latency.png; the command-link and total-loop latencies get their own
bisections; a short --duration and an unsettled baseline are warned about.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from services.apps.suite.report import write_report
from services.apps.suite.suite import run_suite
from services.apps.suite.sweeps import QUICK_GRID, PointResult, Runner
from tests.suite.test_suite_progress import _value


def fake_run(scenario: str, overrides: list[str], out_dir: str, **kw: Any) -> PointResult:
    """Unstable above 37 ms of sensor latency, 60 ms of command latency, or 70 ms of
    both together; the reason names the latencies, so each row can be checked."""
    sensor = _value(overrides, "links.sensor.delay_ms", 1.0)
    command = _value(overrides, "links.command.delay_ms", 1.0)
    stable = sensor < 37.0 and command < 60.0 and sensor + command < 70.0
    reasons = [] if stable else [f"fake: sensor {sensor:g} ms, command {command:g} ms"]
    v = {"stable": stable, "reasons": reasons, "peak_force_N": 12.0 if stable else 31.0,
         "settle_time_s": 1.0, "stops": {}}
    return PointResult(tuple(overrides), out_dir, v, {"std_force_N": 0.3}, 1.0)


def test_every_probe_is_in_the_tables_and_the_plot(tmp_path: Path) -> None:
    runner = Runner("default", tmp_path, run_fn=fake_run)
    r = run_suite(runner, QUICK_GRID, stability_map=False)
    assert set(r.critical) == {"latency.sensor", "latency.command", "latency.loop",
                               "period.sensor"}
    (bs,) = r.critical["latency.sensor"].boundaries
    assert bs.stable_at < 37.0 <= bs.unstable_at
    (bc,) = r.critical["latency.command"].boundaries
    assert bc.stable_at < 60.0 <= bc.unstable_at
    (bl,) = r.critical["latency.loop"].boundaries
    assert bl.stable_at < 70.0 <= bl.unstable_at
    paths = write_report(r, tmp_path)
    md = paths["md"].read_text()
    d = json.loads(paths["json"].read_text())
    for axis, b in r.critical.items():
        probed = sorted({x for x, _ in b.probes})
        assert [x for x, _ in r.probe_points[axis]] == probed
        section = md.split(f"## Bisection probes: {axis}", 1)[1].split("\n## ", 1)[0]
        rows = [ln for ln in section.splitlines() if ln.startswith("| ") and " ms |" in ln]
        assert len(rows) == len(probed), (axis, rows)
        for (x, p), row in zip(r.probe_points[axis], rows, strict=True):
            assert row.startswith(f"| {x:g} ms |")
            if not p.stable:
                assert "**UNSTABLE**" in row and "fake: sensor" in row, row
        pj = d["bisections"][axis]["probe_points"]
        assert [q["value"] for q in pj] == probed
        assert all(q["reasons"] for q in pj if not q["stable"])
    assert "critical command-link latency: stable for command-link latencies <= ~" in md
    assert "critical total loop latency: stable for total loop latencies <= ~" in md
    assert paths["latency_png"].stat().st_size > 10_000
    assert "![force deviation vs latency, every probe](latency.png)" in md


def test_a_short_duration_is_warned_about(tmp_path: Path) -> None:
    notes: list[str] = []

    def unsettled(scenario: str, overrides: list[str], out_dir: str, **kw: Any) -> PointResult:
        p = fake_run(scenario, overrides, out_dir)
        return PointResult(p.overrides, p.out_dir, {**p.verdict, "settle_time_s": None},
                           p.metrics, p.wall_s)

    runner = Runner("default", tmp_path, run_fn=unsettled, duration_s=30.0,
                    progress=notes.append)
    r = run_suite(runner, QUICK_GRID, bisect=False, stability_map=False,
                  axes=["latency.sensor"])
    warnings = r.info["warnings"]
    assert any("--duration 30 s is shorter than the scenario's 100 s" in w for w in warnings)
    assert any("the baseline never settled" in w for w in warnings)
    assert any(n.startswith("warning: --duration 30 s") for n in notes)
    md = write_report(r, tmp_path)["md"].read_text()
    assert "## Warnings" in md and "depend on --duration" in md
