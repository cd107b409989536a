"""The suite's sweeps: which emulated-timing parameters it varies, over which grids,
and how one point becomes a scenario run with a stability verdict.

Every point is the user's scenario plus ``--set``-style overrides, run through
:func:`services.launch.run_scenario` with the suite's runtime, so the in-process
and the lockstep runtime (and a swapped ``--controller`` process) go through
exactly the same path. Points whose resolved scenario is identical (e.g. the
1 ms baseline of every latency sweep) run once.
"""

from __future__ import annotations

import hashlib
import math
import re
import shutil
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import Future
from dataclasses import dataclass, field
from multiprocessing import get_context
from pathlib import Path
from typing import TYPE_CHECKING, Any

from services.apps.cluster import CaseExecutor, make_executor
from services.apps.progress import Progress
from services.apps.suite.criterion import DEFAULT_CRITERION, StabilityCriterion

if TYPE_CHECKING:
    from services.recorder.mcap_writer import Recording

__all__ = [
    "AXIS_SPECS",
    "FULL_GRID",
    "QUICK_GRID",
    "AxisSpec",
    "Grid",
    "PointResult",
    "Runner",
    "axis_overrides",
    "one_line",
    "run_point",
]

#: Gilbert-Elliott bursts of the ``loss.burst`` sweep: mean bad run 1/r = 4 messages,
#: everything lost in the bad state, nothing in the good one (netem ``loss gemodel``).
BURST_GE_R = 0.25


@dataclass(frozen=True)
class AxisSpec:
    """One swept parameter: its name (``sweep.param``), unit, and help text."""

    name: str
    unit: str
    what: str


AXIS_SPECS: dict[str, AxisSpec] = {
    "latency.sensor": AxisSpec("latency.sensor", "ms", "transport delay, ft_sensor -> controller"),
    "latency.command": AxisSpec("latency.command", "ms",
                                "transport delay, controller -> robot_server"),
    "latency.state": AxisSpec("latency.state", "ms", "transport delay, robot_server -> controller"),
    "latency.loop": AxisSpec("latency.loop", "ms",
                             "total loop latency: sensor link + command link, half each"),
    "period.sensor": AxisSpec("period.sensor", "ms", "F/T sensor sample period"),
    "period.robot": AxisSpec("period.robot", "ms", "robot server control period"),
    "jitter.uniform": AxisSpec("jitter.uniform", "ms",
                               "sensor-link jitter, uniform in delay +- J (delay = 1 step + J)"),
    "jitter.normal": AxisSpec("jitter.normal", "ms",
                              "sensor-link jitter, normal with std J (delay = 1 step + J)"),
    "jitter.pareto": AxisSpec("jitter.pareto", "ms",
                              "sensor-link jitter, netem pareto scaled by J (delay = 1 step + J)"),
    "loss.random": AxisSpec("loss.random", "%", "sensor-link random loss"),
    "loss.burst": AxisSpec("loss.burst", "%",
                           "sensor-link Gilbert-Elliott loss, mean bursts of 4 samples"),
}


def _fmt(x: float) -> str:
    return f"{x:g}"


def axis_overrides(axis: str, x: float, *, step_ms: float = 1.0) -> list[str]:
    """The scenario overrides that put ``axis`` at ``x`` (in the axis unit).

    Latencies below one physics step are raised to one step: nothing on a
    network is instantaneous, so a "0 ms" link is a one-step link.
    """
    sweep, _, param = axis.partition(".")
    if axis not in AXIS_SPECS:
        raise ValueError(f"unknown axis {axis!r} (known: {', '.join(AXIS_SPECS)})")
    if not (math.isfinite(x) and x >= 0):
        raise ValueError(f"{axis}: value {x!r} must be a finite number >= 0")
    if sweep == "latency" and param == "loop":
        # Half on each link of the loop, each at least one step (so at least 2 steps).
        half = _fmt(max(x / 2.0, step_ms))
        return [f"links.sensor.delay_ms={half}", f"links.command.delay_ms={half}"]
    if sweep == "latency":
        return [f"links.{param}.delay_ms={_fmt(max(x, step_ms))}"]
    if sweep == "period":
        path = "robot.sensor.period_ms" if param == "sensor" else "robot.server.period_ms"
        return [f"{path}={_fmt(max(x, step_ms))}"]
    if sweep == "jitter":
        if x == 0:
            return []
        # The mean delay sits one jitter above the floor so uniform jitter is never
        # clipped at the one-step minimum (normal / pareto tails below it are).
        return [f"links.sensor.delay_ms={_fmt(step_ms + x)}",
                f"links.sensor.jitter_distribution={param}",
                f"links.sensor.jitter_ms={_fmt(x)}"]
    if sweep == "loss":
        if x == 0:
            return ["links.sensor.loss=none"]
        p = x / 100.0
        if not p < 1:
            raise ValueError(f"{axis}: {x}% must be below 100%")
        if param == "random":
            return ["links.sensor.loss=random", f"links.sensor.loss_probability={p:.6g}"]
        # Stationary loss of the two-state chain: pi_bad = p / (p + r).
        ge_p = BURST_GE_R * p / (1.0 - p)
        if ge_p > 1:
            raise ValueError(f"{axis}: {x}% needs ge_p > 1 with bursts of 4; use <= 80%")
        return ["links.sensor.loss=gemodel", f"links.sensor.ge_p={ge_p:.6g}",
                f"links.sensor.ge_r={BURST_GE_R}", "links.sensor.ge_1_minus_h=1",
                "links.sensor.ge_1_minus_k=0"]
    raise AssertionError(axis)


@dataclass(frozen=True)
class Grid:
    """What the suite runs.

    sweeps: axis -> values (one-dimensional sweeps around the scenario).
    map_periods_ms x map_latencies_ms: the stability map (sensor period x sensor latency).
    latency_range_ms, latency_resolution_ms: the critical-latency bisection.
    period_range_ms, period_resolution_ms: the critical-sensor-period bisection.
    max_bisect_iter: probes per bisection besides the two ends.
    """

    sweeps: Mapping[str, tuple[float, ...]]
    map_periods_ms: tuple[float, ...]
    map_latencies_ms: tuple[float, ...]
    latency_range_ms: tuple[float, float] = (1.0, 500.0)
    latency_resolution_ms: float = 2.0
    period_range_ms: tuple[float, float] = (1.0, 200.0)
    period_resolution_ms: float = 1.0
    max_bisect_iter: int = 10

    def with_values(self, extra: Mapping[str, Sequence[float]]) -> Grid:
        """This grid with ``extra`` values added to its sweeps (e.g. require bounds)."""
        sweeps = {k: tuple(v) for k, v in self.sweeps.items()}
        for axis, values in extra.items():
            cur = set(sweeps.get(axis, ()))
            cur.update(values)
            sweeps[axis] = tuple(sorted(cur))
        return Grid(sweeps, self.map_periods_ms, self.map_latencies_ms, self.latency_range_ms,
                    self.latency_resolution_ms, self.period_range_ms, self.period_resolution_ms,
                    self.max_bisect_iter)


# Grids. Latency: log-spaced over 1-500 ms (the UR5's interesting range is 5-230 ms,
# notes/paper-equations.md). Period: the usual sensor rates 1 kHz .. 5 Hz. Jitter up
# to the UR5 sensor period. Loss up to 20%.
FULL_GRID = Grid(
    sweeps={
        "latency.sensor": (1, 5, 10, 20, 50, 100, 200, 500),
        "latency.command": (1, 10, 50, 100, 200, 500),
        "latency.state": (1, 50, 200, 500),
        "latency.loop": (2, 20, 100, 200, 500),
        "period.sensor": (1, 2, 4, 8, 16, 25, 50, 100, 200),
        "period.robot": (1, 2, 4, 8, 16, 32),
        "jitter.uniform": (5, 20, 50),
        "jitter.normal": (5, 20, 50),
        "jitter.pareto": (5, 20, 50),
        "loss.random": (1, 5, 10, 20),
        "loss.burst": (1, 5, 10, 20),
    },
    map_periods_ms=(4, 8, 16, 50, 100),
    map_latencies_ms=(1, 10, 50, 100, 200),
)

QUICK_GRID = Grid(
    sweeps={
        "latency.sensor": (1, 50, 200),
        "latency.command": (100,),
        "latency.state": (200,),
        "latency.loop": (100,),
        "period.sensor": (4, 50, 200),
        "period.robot": (8,),
        "jitter.uniform": (20,),
        "jitter.normal": (20,),
        "jitter.pareto": (20,),
        "loss.random": (20,),
        "loss.burst": (10,),
    },
    map_periods_ms=(4, 50),
    map_latencies_ms=(1, 50, 200),
    latency_resolution_ms=16.0,
    period_resolution_ms=8.0,
    max_bisect_iter=5,
)


@dataclass(frozen=True)
class PointResult:
    """One run: the overrides, the verdict (a dict of :class:`Verdict` fields) and metrics.

    error: why the run did not complete (the verdict is then unstable).
    worker: who ran it.
    """

    overrides: tuple[str, ...]
    out_dir: str
    verdict: Mapping[str, Any]
    metrics: Mapping[str, Any] = field(default_factory=dict)
    wall_s: float = 0.0
    error: str | None = None
    #: Who ran it: "local" (``--jobs``) or a Dask worker's address (``--cluster``).
    worker: str = "local"

    @property
    def stable(self) -> bool:
        return bool(self.verdict.get("stable"))

    def to_dict(self) -> dict[str, Any]:
        return {"overrides": list(self.overrides), "out_dir": self.out_dir,
                "verdict": dict(self.verdict), "metrics": dict(self.metrics),
                "wall_s": self.wall_s, "error": self.error, "worker": self.worker}


#: Metrics copied into each point's result (the full metrics.json stays on disk).
_METRIC_KEYS = ("mean_force_N", "std_force_N", "max_force_N", "peak_force_N", "peak_time_s",
                "settle_time_s", "contact_time_s", "stop_event_counts", "rtf", "wall_s",
                "n_samples", "n_steady", "stopped_early_at_s")


def _failed_verdict(F_d: float, why: str) -> dict[str, Any]:
    return {"stable": False, "bounded": False, "limit_cycle": False, "settled": False,
            "stopped": True, "reasons": [f"run failed: {why}"], "mean_force_N": None,
            "std_force_N": None, "max_force_N": None, "peak_force_N": None,
            "amplitude_N": None, "contact_losses": 0, "n_steady": 0, "F_d_N": F_d,
            "settle_time_s": None, "stops": {"run_failed": 1}, "mean_error_N": None}


def _point_dir(args: tuple[Any, ...], kwargs: Mapping[str, Any]) -> str:
    """The folder of a :func:`run_point` call (what ``--fetch-recordings`` copies back)."""
    return str(args[2])


def _lost_point(args: tuple[Any, ...], kwargs: Mapping[str, Any], why: str,
                worker: str) -> PointResult:
    """The failed point of a :func:`run_point` call the cluster lost (its worker died)."""
    from services.config.scenario import load_scenario

    s = load_scenario(args[0], list(args[1]), duration_s=kwargs.get("duration_s"))
    return PointResult(tuple(args[1]), str(args[2]), _failed_verdict(s.desired_force_N, why),
                       error=why, worker=worker)


def run_point(
    scenario: str,
    overrides: Sequence[str],
    out_dir: str,
    *,
    runtime: str = "inprocess",
    controller_cmd: str | None = None,
    duration_s: float | None = None,
    criterion: StabilityCriterion = DEFAULT_CRITERION,
    keep_recording: bool = False,
) -> PointResult:
    """Run one scenario point and judge it (module-level so a process pool can call it)."""
    from services.apps.suite.criterion import decided_rule
    from services.apps.verdict import judge_run
    from services.config.scenario import load_scenario
    from services.launch import RunFailed, run_scenario
    from services.recorder.metrics import write_metrics

    s = load_scenario(scenario, list(overrides), duration_s=duration_s)
    out = Path(out_dir)
    t0 = time.monotonic()
    kept: list[Recording] = []
    try:
        # A run whose verdict is final stops there (in-process: the run loop's).
        m = run_scenario(s, runtime, out, controller_cmd=controller_cmd, quiet=True,
                         decided=decided_rule(s.desired_force_N, criterion),
                         on_recording=kept.append)
    except (RunFailed, OSError, RuntimeError) as exc:
        return PointResult(tuple(overrides), str(out), _failed_verdict(s.desired_force_N, str(exc)),
                           wall_s=time.monotonic() - t0, error=str(exc))
    wall = time.monotonic() - t0
    rec_path = out / "recording.mcap"
    # In-process, the recording as the recorder kept it: the file is not read again.
    v, warnings = judge_run(s, out, m, criterion=criterion,
                            recording=kept[0] if kept else None)
    # The point's metrics.json says what its suite row says (as forcehil run's does).
    write_metrics({**m, "verdict": v.to_dict(), "warnings": warnings}, out / "metrics.json")
    if not keep_recording:
        # A 60 s recording is ~6 MB; a full suite has ~100 of them. metrics.json and
        # force.png stay, and the point can be re-run from its overrides.
        rec_path.unlink(missing_ok=True)
    metrics = {**{k: m.get(k) for k in _METRIC_KEYS}, "warnings": warnings}
    return PointResult(tuple(overrides), str(out), v.to_dict(), metrics, wall)


def one_line(error: str) -> str:
    """A run's error in one line: a first line that introduces a quoted output
    ("...: <log tail>") gets the output's last line, not a dangling colon."""
    lines = [ln.strip() for ln in error.splitlines() if ln.strip()]
    if not lines:
        return "(no message)"
    first = lines[0]
    if first.endswith(":"):
        first = first[:-1] + (f" (last output: {lines[-1]})" if len(lines) > 1 else "")
    return first


def _slug(label: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.=-]+", "_", label)[:60]


class Runner:
    """Runs points of one scenario, at most ``jobs`` at a time, each resolved scenario once.

    scenario: name or path; base_overrides: applied before every point's own.
    run_fn: the point function (default :func:`run_point`; tests inject fakes).
    """

    def __init__(
        self,
        scenario: str,
        out_dir: Path,
        *,
        base_overrides: Sequence[str] = (),
        runtime: str = "inprocess",
        controller_cmd: str | None = None,
        duration_s: float | None = None,
        criterion: StabilityCriterion = DEFAULT_CRITERION,
        jobs: int = 2,
        keep_recordings: bool = False,
        max_runs: int = 400,
        run_fn: Callable[..., PointResult] = run_point,
        progress: Callable[[str], None] | None = None,
        notify: Callable[[str], None] | None = None,
        cluster: str | None = None,
    ) -> None:
        from services.config.scenario import dump_scenario, load_scenario

        if jobs < 1:
            raise ValueError(f"jobs: {jobs} must be >= 1")
        self.scenario = scenario
        self.out_dir = out_dir
        self.base_overrides = tuple(base_overrides)
        self.runtime = runtime
        self.controller_cmd = controller_cmd
        self.duration_s = duration_s
        self.criterion = criterion
        self.jobs = jobs
        self.keep_recordings = keep_recordings
        self.max_runs = max_runs
        #: Called with one line per finished run (the CLI prints it to stderr).
        self.progress = progress
        #: Called with a note of its own (the plan); default: ``progress``.
        self.notify = notify
        #: Finished runs out of the planned total (:meth:`plan`), and the ETA.
        self.progress_count = Progress()
        self._planned: set[str] | None = None
        self._run_fn = run_fn
        self._load = load_scenario
        self._dump = dump_scenario
        self.base = load_scenario(scenario, list(self.base_overrides), duration_s=duration_s)
        self._futures: dict[str, Future[PointResult]] = {}
        #: A Dask scheduler address: the points run there instead of ``jobs`` at a time.
        self.cluster = cluster
        self._pool: CaseExecutor | None = None
        # The two bisections submit from their own threads.
        self._lock = threading.Lock()
        self.runs = 0

    @property
    def step_ms(self) -> float:
        return self.base.physics_step_ms

    def __enter__(self) -> Runner:
        # spawn, not fork: workers must not inherit a PyBullet client or Zenoh threads.
        self._pool = make_executor(
            self.jobs, self.cluster, mp_context=get_context("spawn"),
            fetch_dir=_point_dir if self.keep_recordings else None,
            on_failure=_lost_point)
        return self

    def __exit__(self, exc_type: type[BaseException] | None, *exc: object) -> None:
        if self._pool is not None:
            if exc_type is not None:
                # Interrupted or failed: stop the runs in flight too (each stops its
                # own children), and start none of the queued ones.
                self._pool.interrupt()
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None

    def key(self, overrides: Sequence[str]) -> str:
        """Identity of a point: a hash of the fully resolved scenario it runs."""
        s = self._load(self.scenario, [*self.base_overrides, *overrides],
                       duration_s=self.duration_s)
        return hashlib.sha256(self._dump(s).encode()).hexdigest()[:12]

    @property
    def done(self) -> int:
        """Runs finished so far."""
        return self.progress_count.done

    def plan(self, overrides: Sequence[Sequence[str]]) -> int:
        """Announce the runs to come: the progress total is their distinct count, and a
        later :meth:`submit` of anything else is counted (and said) as an extra run."""
        keys = {self.key(ov) for ov in overrides}
        with self._lock:
            self._planned = keys | set(self._futures)
            self.progress_count.total = len(self._planned)
        return len(self._planned)

    def note(self, text: str) -> None:
        """A line of its own to whoever watches (the CLI: stderr)."""
        out = self.notify or self.progress
        if out is not None:
            out(text)

    def submit(self, label: str, overrides: Sequence[str], *, why: str = "extra run"
               ) -> Future[PointResult]:
        """Start (or reuse) the run of ``overrides``; validates them first (ConfigError).

        A run outside :meth:`plan` grows the progress total by one, said on the
        next progress line as ``(+1 <why>: N in all)``."""
        k = self.key(overrides)
        with self._lock:
            fut = self._futures.get(k)
            if fut is not None:
                return fut
            if self.runs >= self.max_runs:
                raise RuntimeError(f"the suite would exceed max_runs={self.max_runs} runs")
            self.runs += 1
            n = self.runs
            if self._planned is None:
                self.progress_count.total += 1
            elif k not in self._planned:
                self.progress_count.add(1, why)
            placeholder: Future[PointResult] = Future()
            self._futures[k] = placeholder
        out = self.out_dir / "runs" / f"{n:03d}_{_slug(label)}_{k[:6]}"
        if out.exists():
            shutil.rmtree(out)  # a stale point from an earlier suite in the same --out
        args = (self.scenario, [*self.base_overrides, *overrides], str(out))
        kw: dict[str, Any] = {"runtime": self.runtime, "controller_cmd": self.controller_cmd,
                              "duration_s": self.duration_s, "criterion": self.criterion,
                              "keep_recording": self.keep_recordings}
        if self._pool is None:
            try:
                placeholder.set_result(self._run_fn(*args, **kw))
                self._report(label, placeholder.result())
            except Exception as exc:  # surfaced by .result(), as from a pool
                placeholder.set_exception(exc)
            return placeholder
        inner = self._pool.submit(self._run_fn, *args, **kw)

        def relay(done: Future[PointResult]) -> None:
            if done.cancelled():
                placeholder.cancel()
                return
            exc = done.exception()
            if exc is not None:
                placeholder.set_exception(exc)
            else:
                placeholder.set_result(done.result())
                self._report(label, done.result())

        inner.add_done_callback(relay)
        return placeholder

    def _report(self, label: str, r: PointResult) -> None:
        if r.error is not None:
            what = f"run failed: {one_line(r.error)}"
        else:
            std = r.metrics.get("std_force_N")
            what = ("stable" if r.stable else "UNSTABLE") + (
                f", std {std:.2f} N" if isinstance(std, (int, float)) else "")
        line = self.progress_count.finished(label, what, r.wall_s)
        if self.progress is not None:
            self.progress(line)

    def run(self, label: str, overrides: Sequence[str], *, why: str = "extra run"
            ) -> PointResult:
        return self.submit(label, overrides, why=why).result()
