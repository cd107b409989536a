"""A suite whose baseline cannot run stops at once with that run's error."""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest

from services.apps.suite.suite import SuiteAborted, run_suite
from services.apps.suite.sweeps import QUICK_GRID, PointResult, Runner

REPO = Path(__file__).resolve().parents[2]


def test_failed_baseline_aborts_before_any_bisection(tmp_path: Path) -> None:
    calls: list[list[str]] = []
    lines: list[str] = []

    def broken(scenario: str, overrides: list[str], out_dir: str, **kw: Any) -> PointResult:
        calls.append(overrides)
        return PointResult(tuple(overrides), out_dir, {"stable": False}, {}, 0.1,
                           error="controller exited with status 3 before declaring ...")

    runner = Runner("default", tmp_path, run_fn=broken, progress=lines.append)
    with pytest.raises(SuiteAborted, match=r"baseline run failed.*status 3"):
        run_suite(runner, QUICK_GRID)
    # The sweeps were submitted with the baseline (one pass, no pool here), but
    # the bisections that would have followed never started.
    n_sweeps = sum(len(v) for v in QUICK_GRID.sweeps.values()) + 1
    assert len(calls) <= n_sweeps + len(QUICK_GRID.map_periods_ms) * len(
        QUICK_GRID.map_latencies_ms)
    # The plan is said up front, and the count is out of it.
    assert lines[0].startswith("15 runs planned")
    assert lines[1].startswith("[1/15] baseline: run failed: controller exited")
    assert ":," not in lines[1]  # the error's first line ended with a colon (issue 28)


@pytest.mark.integration
def test_suite_with_a_crashing_controller_exits_1_quickly(tmp_path: Path) -> None:
    ctl = f"{sys.executable} -c \"print('boom: no msgpack'); raise SystemExit(3)\""
    t0 = time.monotonic()
    r = subprocess.run([sys.executable, "-m", "services.apps.cli", "suite", "--controller", ctl,
                        "--quick", "--duration", "5", "--set", "plant=spring1d",
                        "--out", str(tmp_path)],
                       capture_output=True, text=True, cwd=REPO, timeout=300)
    assert r.returncode == 1, r.stderr[-2000:]
    assert "baseline run failed" in r.stderr and "boom: no msgpack" in r.stderr
    assert time.monotonic() - t0 < 90.0
