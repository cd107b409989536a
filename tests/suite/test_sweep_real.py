"""A short real sweep on spring1d: soft surface stable, stiff surface with large latency not.

One 60 s run per surface (the UR5 NVTS loop rings with a ~20 s period and needs
the paper's t >= 40 s window to settle); the baseline and the latency point are
the same resolved scenario, so the runner runs each once, both at once.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from services.apps.suite.require import parse_requirement
from services.apps.suite.suite import run_suite
from services.apps.suite.sweeps import Grid, Runner

pytestmark = pytest.mark.slow

GRID = Grid(sweeps={"latency.sensor": (200,)}, map_periods_ms=(), map_latencies_ms=())


def test_soft_stable_and_stiff_unstable_at_200ms(tmp_path: Path) -> None:
    from services.apps.suite.report import write_report

    results = {}
    for name, k_e in (("soft", 2000), ("stiff", 8000)):
        runner = Runner("default", tmp_path / name, jobs=1, base_overrides=[
            "plant=spring1d", f"environment.material.k_e_N_per_m={k_e}",
            "links.sensor.delay_ms=200"])
        results[name] = runner
    # Both surfaces at once (2 cores): submit, then collect.
    with results["soft"] as soft, results["stiff"] as stiff:
        reqs = [parse_requirement("latency.sensor<=200ms:stable")]
        fs = soft.submit("baseline", []), stiff.submit("baseline", [])
        for f in fs:
            f.result()
        rs = run_suite(soft, GRID, reqs, bisect=False), run_suite(stiff, GRID, reqs,
                                                                  bisect=False)
    r_soft, r_stiff = rs
    assert r_soft.runs == 1 and r_stiff.runs == 1
    (_, p_soft), = r_soft.sweeps["latency.sensor"]
    (_, p_stiff), = r_stiff.sweeps["latency.sensor"]
    assert p_soft.stable, p_soft.verdict["reasons"]
    # Notes: k_e <= 3e3 is robust, peak 16.6 -> 16.9 N up to 200 ms.
    assert 15.0 < p_soft.verdict["peak_force_N"] < 18.5
    assert not p_stiff.stable
    assert p_stiff.verdict["limit_cycle"] or p_stiff.verdict["stopped"]
    assert r_soft.passed and not r_stiff.passed
    paths = write_report(r_stiff, tmp_path / "stiff")
    doc = json.loads(paths["json"].read_text())
    assert doc["requirements"][0]["passed"] is False
    assert "UNSTABLE" in paths["md"].read_text()
    assert paths["latency_png"].stat().st_size > 1000
