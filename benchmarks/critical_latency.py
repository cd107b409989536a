"""The suite's critical sensor latency on both plants (PyBullet, MuJoCo), side by side.

For each scenario and plant this runs what ``forcehil suite`` runs for the
``latency.sensor`` axis: the grid's sweep points as seeds, then the bisection over
the grid's latency range (``services/apps/suite/suite.py`` ``_bisect``), with the
suite's stability criterion and its decided-run early stop, in-process, one run at a
time. Only this axis is run (the suite also sweeps and bisects the others).

    .venv/bin/python benchmarks/critical_latency.py [--scenario default --scenario group3_flat]
        [--full] [--plant mujoco] [--rows out/critical_latency.jsonl]

``--full`` uses the suite's full grid (resolution 2 ms), the default its ``--quick``
grid (seeds 1, 50, 200 ms; resolution 16 ms; at most 5 probes per bracket). Each
finished (scenario, plant) is appended to ``--rows`` and not run again.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

__all__ = ["critical_latency", "main"]

PLANTS = ("pybullet", "mujoco")


def critical_latency(scenario: str, plant: str, *, full: bool = False) -> dict[str, Any]:
    """The ``latency.sensor`` bisection of ``scenario`` on ``plant``: its boundaries and
    every probe (value, stable, std, peak, stopped early at)."""
    from services.apps.suite.suite import _bisect
    from services.apps.suite.sweeps import FULL_GRID, QUICK_GRID, PointResult, Runner

    grid = FULL_GRID if full else QUICK_GRID
    axis = "latency.sensor"
    probes: list[tuple[float, PointResult]] = []
    t0 = time.monotonic()
    with tempfile.TemporaryDirectory() as d:
        # No pool (not entered as a context): every run in this process, one at a time.
        runner = Runner(scenario, Path(d), base_overrides=[f"plant={plant}"], jobs=1)
        res = _bisect(runner, axis, *grid.latency_range_ms, grid.latency_resolution_ms,
                      grid.max_bisect_iter, grid.sweeps.get(axis, ()), probes)
    pts = []
    for x, p in sorted({x: p for x, p in probes}.items()):
        m = p.metrics
        pts.append({"latency_ms": x, "stable": p.stable, "error": p.error,
                    "std": m.get("std_force_N"), "peak": m.get("peak_force_N"),
                    "stopped_early_at_s": m.get("stopped_early_at_s"),
                    "reasons": list(p.verdict.get("reasons") or [])})
    return {"scenario": scenario, "plant": plant, "grid": "full" if full else "quick",
            "stable_side": res.stable_side, "converged": res.converged,
            "boundaries": [(b.stable_at, b.unstable_at) for b in res.boundaries],
            "probes": pts, "wall_s": time.monotonic() - t0}


def _line(r: dict[str, Any]) -> str:
    b = "; ".join(f"stable at {s:g} ms, unstable at {u:g} ms" for s, u in r["boundaries"])
    probes = ", ".join(f"{p['latency_ms']:g}{'' if p['stable'] else '!'}" for p in r["probes"])
    return (f"| {r['scenario']} | {r['plant']} | {r['stable_side']} | {b or '—'} | {probes} "
            f"| {r['wall_s']:.0f} |")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("--scenario", action="append", default=[])
    ap.add_argument("--full", action="store_true", help="the suite's full grid")
    ap.add_argument("--plant", action="append", choices=PLANTS, default=[],
                    help="run only this plant (repeatable; default both): two processes, "
                         "one plant each, use both cores")
    ap.add_argument("--rows", default="out/critical_latency.jsonl")
    ap.add_argument("--table", action="store_true", help="print the table of --rows only")
    args = ap.parse_args(argv)
    scenarios = args.scenario or ["default", "group3_flat"]
    grid = "full" if args.full else "quick"
    rows_path = Path(args.rows)
    rows_path.parent.mkdir(parents=True, exist_ok=True)
    by: dict[tuple[str, str, str], dict[str, Any]] = {}
    if rows_path.is_file():
        for line in rows_path.read_text(encoding="utf-8").splitlines():
            r = json.loads(line)
            by[(r["scenario"], r["plant"], r["grid"])] = r
    if not args.table:
        for s in scenarios:
            for p in args.plant or PLANTS:
                if (s, p, grid) in by:
                    continue
                r = critical_latency(s, p, full=args.full)
                by[(s, p, grid)] = r
                with rows_path.open("a", encoding="utf-8") as f:
                    f.write(json.dumps(r) + "\n")
                print(_line(r), flush=True)
    print(f"\nlatency.sensor, {grid} grid (probes in ms, ! = unstable):\n")
    print("| scenario | plant | stable side | boundary | probes (ms) | wall (s) |")
    print("|---|---|---|---|---|---:|")
    for s in scenarios:
        for p in PLANTS:
            r = by.get((s, p, grid))
            print(_line(r) if r else f"| {s} | {p} | not run | | | |")
    for s in scenarios:
        rs = [by.get((s, p, grid)) for p in PLANTS]
        if all(rs):
            print(f"\n{s}, every probe:\n")
            print(_probes([r for r in rs if r]))
    return 0


def _probe_cell(p: dict[str, Any] | None) -> str:
    if p is None:
        return "not probed"
    out = "stable" if p["stable"] else "UNSTABLE"
    if p.get("error"):
        out += f" (run failed: {str(p['error']).splitlines()[0][:80]})"
    if p["std"] is not None:
        out += f", std {p['std']:.3f} N"
    if p["peak"] is not None:
        out += f", peak {p['peak']:.2f} N"
    if p["stopped_early_at_s"] is not None:
        out += f", stopped at {p['stopped_early_at_s']:.1f} s"
    if not p["stable"] and p.get("reasons"):  # rows written before reasons were kept lack it
        out += f" ({'; '.join(p['reasons'])})"
    return out


def _probes(rows: list[dict[str, Any]]) -> str:
    """Every probed latency with each plant's verdict, std, peak and early stop."""
    by_x = [{p["latency_ms"]: p for p in r["probes"]} for r in rows]
    xs = sorted(set().union(*by_x))
    lines = ["| latency (ms) | " + " | ".join(r["plant"] for r in rows) + " |",
             "|---:|" + "---|" * len(rows)]
    for x in xs:
        lines.append(f"| {x:g} | " + " | ".join(_probe_cell(b.get(x)) for b in by_x) + " |")
    return "\n".join(lines)


if __name__ == "__main__":
    raise SystemExit(main())
