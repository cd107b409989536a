"""Running the suite: sweeps, the stability map, two bisections, the requirements.

Order: every grid point is submitted at once (the runner runs ``jobs`` at a
time and each distinct resolved scenario once), then the critical sensor-link
latency and the critical sensor period are bisected concurrently, then the
``--require`` specs are checked against the sweep points (their bound values
were added to the grids, so each bound is tested at its edge).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Sequence
from concurrent.futures import Future
from dataclasses import dataclass, field
from typing import Any

from services.apps.suite.bisect import BisectResult, bisect_critical
from services.apps.suite.require import Requirement, RequirementResult, check_requirement
from services.apps.suite.sweeps import AXIS_SPECS, Grid, PointResult, Runner, axis_overrides

__all__ = ["SuiteAborted", "SuiteResult", "run_suite"]


@dataclass
class SuiteResult:
    """Everything the report needs.

    sweeps: axis -> [(value, point)] in grid order (baseline = the scenario as is).
    stability_map: (period_ms, latency_ms) -> point.
    critical_latency / critical_period: the bisections (None when not run).
    requirements: one result per ``--require`` spec.
    """

    scenario: str
    runtime: str
    controller: str
    grid: Grid
    baseline: PointResult
    sweeps: dict[str, list[tuple[float, PointResult]]] = field(default_factory=dict)
    stability_map: dict[tuple[float, float], PointResult] = field(default_factory=dict)
    critical_latency: BisectResult | None = None
    critical_period: BisectResult | None = None
    requirements: list[RequirementResult] = field(default_factory=list)
    runs: int = 0
    wall_s: float = 0.0
    info: dict[str, Any] = field(default_factory=dict)

    @property
    def passed(self) -> bool:
        return all(r.passed for r in self.requirements)


def _bisect(runner: Runner, axis: str, lo: float, hi: float, resolution: float,
            max_iter: int) -> BisectResult:
    def ok(x: float) -> bool:
        return runner.run(f"bisect_{axis}={x:g}",
                          axis_overrides(axis, x, step_ms=runner.step_ms)).stable

    return bisect_critical(ok, lo, hi, resolution=resolution, max_iter=max_iter,
                           quantum=runner.step_ms, geometric=True)


class SuiteAborted(RuntimeError):
    """The suite cannot give a result (its baseline run did not complete)."""


def run_suite(
    runner: Runner,
    grid: Grid,
    requirements: Sequence[Requirement] = (),
    *,
    bisect: bool = True,
    stability_map: bool = True,
    axes: Sequence[str] | None = None,
) -> SuiteResult:
    """Run the suite on ``runner``'s scenario. ``axes`` limits the 1-D sweeps."""
    # Long: plans every sweep and bisection up front and runs them in one pool;
    # the phases share the pool and the results.
    t0 = time.monotonic()
    extra: dict[str, list[float]] = {}
    for req in requirements:
        v = req.grid_value()
        if v is not None:
            extra.setdefault(req.axis, []).append(v)
    grid = grid.with_values(extra)
    chosen = list(grid.sweeps) if axes is None else list(axes)
    for req in requirements:
        if req.axis not in chosen:
            chosen.append(req.axis)
    step = runner.step_ms

    base_f = runner.submit("baseline", [])
    sweep_f: dict[str, list[tuple[float, Future[PointResult]]]] = {}
    for axis in chosen:
        if axis not in AXIS_SPECS:
            raise ValueError(f"unknown axis {axis!r}")
        sweep_f[axis] = [(float(x), runner.submit(f"{axis}={x:g}",
                                                 axis_overrides(axis, float(x), step_ms=step)))
                         for x in grid.sweeps.get(axis, ())]
    map_f: dict[tuple[float, float], Future[PointResult]] = {}
    if stability_map:
        for p in grid.map_periods_ms:
            for lat in grid.map_latencies_ms:
                ov = [*axis_overrides("period.sensor", p, step_ms=step),
                      *axis_overrides("latency.sensor", lat, step_ms=step)]
                map_f[(float(p), float(lat))] = runner.submit(f"map_p{p:g}_l{lat:g}", ov)

    # A baseline that cannot run (a controller that crashes, a missing program)
    # means every other point fails the same way: stop here, with its error.
    base = base_f.result()
    if base.error is not None:
        raise SuiteAborted(f"the baseline run failed, so the suite stopped: {base.error}")

    crit: dict[str, BisectResult] = {}
    errors: list[BaseException] = []
    if bisect:
        jobs = [("latency.sensor", *grid.latency_range_ms, grid.latency_resolution_ms),
                ("period.sensor", *grid.period_range_ms, grid.period_resolution_ms)]

        def work(axis: str, lo: float, hi: float, res: float) -> None:
            try:
                crit[axis] = _bisect(runner, axis, lo, hi, res, grid.max_bisect_iter)
            except BaseException as exc:  # re-raised in the caller's thread
                errors.append(exc)

        threads = [threading.Thread(target=work, args=j, daemon=True) for j in jobs]
        for th in threads:
            th.start()
        for th in threads:
            th.join()
        if errors:
            raise errors[0]

    result = SuiteResult(
        scenario=runner.scenario, runtime=runner.runtime,
        controller=runner.controller_cmd or f"built-in {runner.base.controller.type}",
        grid=grid, baseline=base_f.result(),
        sweeps={a: [(x, f.result()) for x, f in fs] for a, fs in sweep_f.items()},
        stability_map={k: f.result() for k, f in map_f.items()},
        critical_latency=crit.get("latency.sensor"),
        critical_period=crit.get("period.sensor"),
    )
    for req in requirements:
        pts = [(x, p.verdict) for x, p in result.sweeps.get(req.axis, [])]
        result.requirements.append(check_requirement(req, pts))
    result.runs = runner.runs
    result.wall_s = time.monotonic() - t0
    b = runner.base
    result.info = {
        "robot": b.robot.name, "plant": b.plant, "k_e_N_per_m": b.environment.material.k_e_N_per_m,
        "T_R_s": b.robot.server.T_R_s, "sensor_period_ms": b.robot.sensor.period_ms,
        "robot_period_ms": b.robot.server.period_ms, "F_d_N": b.desired_force_N,
        "duration_s": b.duration_s, "steady_from_s": b.steady_from_s, "seed": b.seed,
        "base_overrides": list(runner.base_overrides),
    }
    return result
