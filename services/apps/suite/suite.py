"""Running the suite: sweeps, the stability map, the bisections, the requirements.

Order: every grid point is submitted at once (the runner runs ``jobs`` at a
time and each distinct resolved scenario once), then the critical values are
bisected concurrently: the sensor-link latency and the sensor period always, the
command-link latency and the total loop latency (:data:`BISECTED`) when the grid
sweeps them; then the ``--require`` specs are checked against the sweep points
(their bound values were added to the grids, so each bound is tested at its edge).
Every bisection probe is kept with its verdict (:attr:`SuiteResult.probe_points`).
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

__all__ = ["ALWAYS_BISECTED", "BISECTED", "SuiteAborted", "SuiteInterrupted", "SuiteResult",
           "duration_warnings", "run_suite"]

#: Axes bisected in every suite.
ALWAYS_BISECTED: tuple[str, ...] = ("latency.sensor", "period.sensor")
#: Every axis a suite may bisect (the others when the grid sweeps them).
BISECTED: tuple[str, ...] = ("latency.sensor", "latency.command", "latency.loop",
                             "period.sensor")


@dataclass
class SuiteResult:
    """Everything the report needs.

    sweeps: axis -> [(value, point)] in grid order (baseline = the scenario as is).
    stability_map: (period_ms, latency_ms) -> point.
    critical_latency / critical_period: the bisections (None when not run).
    critical: every bisection by axis (those two included).
    probe_points: per bisected axis, every probe (sweep seeds and bisection runs) with
        its point, in value order.
    requirements: one result per ``--require`` spec.
    """

    scenario: str
    runtime: str
    controller: str
    grid: Grid
    baseline: PointResult | None
    sweeps: dict[str, list[tuple[float, PointResult]]] = field(default_factory=dict)
    stability_map: dict[tuple[float, float], PointResult] = field(default_factory=dict)
    critical_latency: BisectResult | None = None
    critical_period: BisectResult | None = None
    critical: dict[str, BisectResult] = field(default_factory=dict)
    probe_points: dict[str, list[tuple[float, PointResult]]] = field(default_factory=dict)
    requirements: list[RequirementResult] = field(default_factory=list)
    runs: int = 0
    wall_s: float = 0.0
    #: Interrupted: only the runs that had finished (requirements are not checked).
    partial: bool = False
    finished_runs: int = 0
    info: dict[str, Any] = field(default_factory=dict)

    @property
    def passed(self) -> bool:
        return all(r.passed for r in self.requirements)


def _bisect(runner: Runner, axis: str, lo: float, hi: float, resolution: float,
            max_iter: int, seeds: Sequence[float] = (),
            probes: list[tuple[float, PointResult]] | None = None) -> BisectResult:
    """Bisect ``axis`` over [lo, hi]; ``seeds`` (the sweep's points: already run, so
    free) let the scan find a boundary in either direction, or a stable band.
    ``probes`` receives every probe's point."""
    def ok(x: float) -> bool:
        p = runner.run(f"bisect_{axis}={x:g}",
                       axis_overrides(axis, x, step_ms=runner.step_ms),
                       why="bisection run")
        if probes is not None:
            probes.append((x, p))
        return p.stable

    # The loop latency is split over two links, each snapped to the step.
    quantum = runner.step_ms * (2 if axis == "latency.loop" else 1)
    return bisect_critical(ok, lo, hi, resolution=resolution, max_iter=max_iter,
                           quantum=quantum, geometric=True, seeds=seeds)


class SuiteAborted(RuntimeError):
    """The suite cannot give a result (its baseline run did not complete)."""


class SuiteInterrupted(KeyboardInterrupt):
    """The suite was interrupted (Ctrl-C, SIGTERM); ``partial`` holds what finished.

    A KeyboardInterrupt, so everything that stops children on one still does."""

    def __init__(self, partial: SuiteResult, why: str = "") -> None:
        super().__init__(why or "interrupted")
        self.partial = partial


@dataclass
class _Plan:
    """The futures of one suite, so a partial result can be built from them."""

    runner: Runner
    grid: Grid
    base: Future[PointResult]
    sweeps: dict[str, list[tuple[float, Future[PointResult]]]] = field(default_factory=dict)
    map: dict[tuple[float, float], Future[PointResult]] = field(default_factory=dict)
    crit: dict[str, BisectResult] = field(default_factory=dict)
    probes: dict[str, list[tuple[float, PointResult]]] = field(default_factory=dict)


def _planned_overrides(grid: Grid, axes: Sequence[str], stability_map: bool, step: float
                       ) -> list[tuple[str, list[str]]]:
    """(label, overrides) of every grid run, baseline first."""
    out: list[tuple[str, list[str]]] = [("baseline", [])]
    for axis in axes:
        if axis not in AXIS_SPECS:
            raise ValueError(f"unknown axis {axis!r}")
        out += [(f"{axis}={x:g}", axis_overrides(axis, float(x), step_ms=step))
                for x in grid.sweeps.get(axis, ())]
    if stability_map:
        for p in grid.map_periods_ms:
            for lat in grid.map_latencies_ms:
                out.append((f"map_p{p:g}_l{lat:g}",
                            [*axis_overrides("period.sensor", p, step_ms=step),
                             *axis_overrides("latency.sensor", lat, step_ms=step)]))
    return out


def duration_warnings(runner: Runner, baseline: PointResult | None) -> list[str]:
    """Why the verdicts may measure a transient: a ``--duration`` shorter than the
    scenario's, and a baseline that had not settled when its steady window began."""
    from services.config.scenario import load_scenario

    out: list[str] = []
    b = runner.base
    own = load_scenario(runner.scenario, list(runner.base_overrides)).duration_s
    if runner.duration_s is not None and runner.duration_s < own:
        out.append(f"--duration {runner.duration_s:g} s is shorter than the scenario's "
                   f"{own:g} s (steady window t >= {b.steady_from_s:g} s): a decaying "
                   "oscillation not yet settled in it reads UNSTABLE, so the critical values "
                   "depend on --duration")
    if baseline is not None and baseline.error is None:
        v = baseline.verdict
        settle = v.get("settle_time_s")
        if v.get("oscillation") == "decaying" or settle is None or settle > b.steady_from_s:
            when = "never settled" if settle is None else f"settled at t = {settle:.1f} s"
            out.append(f"the baseline {when}, after its steady window began (t >= "
                       f"{b.steady_from_s:g} s): its settling needs a longer run than "
                       f"{b.duration_s:g} s, and the verdicts judge the transient")
    return out


def _done(f: Future[PointResult]) -> PointResult | None:
    if not f.done() or f.cancelled() or f.exception() is not None:
        return None
    return f.result()


def _collect(plan: _Plan, requirements: Sequence[Requirement], t0: float, *,
             partial: bool) -> SuiteResult:
    """The result of ``plan``: everything (or, partial, whatever has finished)."""
    runner = plan.runner
    get = _done if partial else (lambda f: f.result())
    result = SuiteResult(
        scenario=runner.scenario, runtime=runner.runtime,
        controller=runner.controller_cmd or f"built-in {runner.base.controller.type}",
        grid=plan.grid, baseline=get(plan.base),
        sweeps={a: [(x, p) for x, f in fs if (p := get(f)) is not None]
                for a, fs in plan.sweeps.items()},
        stability_map={k: p for k, f in plan.map.items() if (p := get(f)) is not None},
        critical_latency=plan.crit.get("latency.sensor"),
        critical_period=plan.crit.get("period.sensor"),
        critical={a: plan.crit[a] for a in BISECTED if a in plan.crit},
        probe_points={a: _unique_sorted(pts) for a, pts in plan.probes.items()},
        partial=partial,
    )
    if not partial:  # a partial suite has not run every point a requirement covers
        for req in requirements:
            pts = [(x, p.verdict) for x, p in result.sweeps.get(req.axis, [])]
            result.requirements.append(check_requirement(req, pts))
    result.runs = runner.runs
    result.finished_runs = runner.progress_count.done
    result.wall_s = time.monotonic() - t0
    b = runner.base
    result.info = {
        "robot": b.robot.name, "plant": b.plant, "k_e_N_per_m": b.environment.material.k_e_N_per_m,
        "T_R_s": b.robot.server.T_R_s, "sensor_period_ms": b.robot.sensor.period_ms,
        "robot_period_ms": b.robot.server.period_ms, "F_d_N": b.desired_force_N,
        "duration_s": b.duration_s, "steady_from_s": b.steady_from_s, "seed": b.seed,
        "base_overrides": list(runner.base_overrides),
        "warnings": duration_warnings(runner, result.baseline),
    }
    return result


def _unique_sorted(pts: Sequence[tuple[float, PointResult]]) -> list[tuple[float, PointResult]]:
    """One point per probed value (a value probed twice ran once), in value order."""
    return sorted({x: p for x, p in pts}.items(), key=lambda xp: xp[0])


def _bisect_all(plan: _Plan) -> None:
    """The bisections (module doc), concurrently (each waits on its own runs)."""
    runner, grid = plan.runner, plan.grid
    jobs: list[tuple[str, float, float, float]] = [
        (a, *grid.latency_range_ms, grid.latency_resolution_ms)
            for a in ("latency.sensor", "latency.command", "latency.loop")
            if a in ALWAYS_BISECTED or a in plan.sweeps]
    jobs.append(("period.sensor", *grid.period_range_ms, grid.period_resolution_ms))
    errors: list[BaseException] = []

    def work(axis: str, lo: float, hi: float, res: float) -> None:
        try:
            plan.crit[axis] = _bisect(runner, axis, lo, hi, res, grid.max_bisect_iter,
                                      grid.sweeps.get(axis, ()),
                                      plan.probes.setdefault(axis, []))
        except BaseException as exc:  # re-raised in the caller's thread
            errors.append(exc)

    threads = [threading.Thread(target=work, args=j, daemon=True) for j in jobs]
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    if errors:
        raise errors[0]


def run_suite(
    runner: Runner,
    grid: Grid,
    requirements: Sequence[Requirement] = (),
    *,
    bisect: bool = True,
    stability_map: bool = True,
    axes: Sequence[str] | None = None,
) -> SuiteResult:
    """Run the suite on ``runner``'s scenario. ``axes`` limits the 1-D sweeps.

    Raises :class:`SuiteAborted` when the baseline cannot run, and
    :class:`SuiteInterrupted` (with the partial result) on a KeyboardInterrupt.
    """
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
    planned = _planned_overrides(grid, chosen, stability_map, runner.step_ms)
    n = runner.plan([ov for _, ov in planned])
    runner.note(f"{n} runs planned" + (
        f"; the bisections add what the grid has not run (up to {grid.max_bisect_iter} "
        "per boundary, plus the range ends)" if bisect else ""))
    futs = [runner.submit(label, ov) for label, ov in planned]
    plan = _Plan(runner, grid, futs[0])
    i = 1
    for axis in chosen:
        k = len(grid.sweeps.get(axis, ()))
        plan.sweeps[axis] = [(float(x), f) for x, f in zip(grid.sweeps.get(axis, ()),
                                                            futs[i:i + k], strict=True)]
        i += k
    if stability_map:
        cells = [(float(p), float(lat)) for p in grid.map_periods_ms
                 for lat in grid.map_latencies_ms]
        plan.map = dict(zip(cells, futs[i:], strict=True))
    try:
        # A baseline that cannot run (a controller that crashes, a missing program)
        # means every other point fails the same way: stop here, with its error.
        base = plan.base.result()
        if base.error is not None:
            raise SuiteAborted(f"the baseline run failed, so the suite stopped: {base.error}")
        for w in duration_warnings(runner, base):
            runner.note(f"warning: {w}")
        if bisect:
            _bisect_all(plan)
        for f in futs:
            f.result()
    except KeyboardInterrupt as exc:
        raise SuiteInterrupted(_collect(plan, requirements, t0, partial=True),
                               str(exc)) from exc
    return _collect(plan, requirements, t0, partial=False)
