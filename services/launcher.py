"""``forcehil run``: one scenario, in one of three runtimes, to four output files.

``inprocess`` runs every core in this process. ``lockstep`` and ``realtime``
start plant, ft_sensor, robot_server, recorder and controller (or the user's
``--controller CMD``) as separate OS processes with their own Zenoh sessions,
wait until all are live, run, stop them, and never leave one behind.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from services.config.scenario import Scenario, dump_scenario, load_scenario

__all__ = ["LATENESS_WARN_NS", "RunFailed", "default_out_dir", "realtime_timing_warnings",
           "run_command", "run_scenario", "service_command"]


class RunFailed(RuntimeError):
    """A run that did not complete (a service died, a timeout, a failed stop)."""


def default_out_dir(s: Scenario) -> Path:
    return Path("out") / s.name


def _metadata(s: Scenario, runtime: str, t0_ns: int) -> dict[str, Any]:
    return {
        "scenario": s.name,
        "runtime": runtime,
        "seed": s.seed,
        "duration_s": s.duration_s,
        "steady_from_s": s.steady_from_s,
        "desired_force_N": s.desired_force_N,
        "rig": s.rig,
        "t0_ns": t0_ns,
        "config": dump_scenario(s),
    }


def _finish(
    s: Scenario,
    runtime: str,
    out: Path,
    wall_s: float,
    sink_invalid: dict[str, int],
    extra: dict[str, Any] | None = None,
) -> dict[str, Any]:
    from services.recorder.core import write_outputs

    outputs = write_outputs(
        out / "recording.mcap",
        out,
        F_d=s.desired_force_N,
        steady_from_s=s.steady_from_s,
        title=f"{s.name} ({runtime})",
        wall_s=wall_s,
        recorder_invalid=sink_invalid,
        scenario=s.name,
        runtime=runtime,
        seed=s.seed,
        duration_s=s.duration_s,
    )
    metrics = outputs.metrics
    if extra:
        metrics.update(extra)
        from services.recorder.metrics import write_metrics

        write_metrics(metrics, out / "metrics.json")
    return metrics


def _run_inprocess(s: Scenario, out: Path, quiet: bool) -> dict[str, Any]:
    from services.assembly import build_cores
    from services.recorder.core import RecorderSink
    from services.runtime.inprocess import run_inprocess

    cores = build_cores(s)
    sink = RecorderSink.open(
        out / "recording.mcap", rig=s.rig, metadata=_metadata(s, "inprocess", 0)
    )
    t_start = time.monotonic()
    try:
        summary = run_inprocess(cores, s.duration_ns, sink, rig=s.rig)
    finally:
        sink.stop()
        for c in cores:
            close = getattr(getattr(c, "plant", None), "close", None)
            if close is not None:
                close()
    wall = time.monotonic() - t_start
    if not quiet:
        print(
            f"inprocess: {s.duration_s:.1f} s simulated in {wall:.1f} s "
            f"({s.duration_s / wall:.1f}x real time)",
            file=sys.stderr,
        )
    return _finish(s, "inprocess", out, wall, dict(sink.invalid), {"published": summary.published})


def run_scenario(
    s: Scenario,
    runtime: str,
    out_dir: Path | str | None = None,
    *,
    controller_cmd: str | None = None,
    quiet: bool = True,
    zenoh_args: argparse.Namespace | None = None,
    separate: bool = False,
) -> dict[str, Any]:
    """Run ``s`` and write recording.mcap, metrics.json, force.png (and logs) to ``out_dir``.

    ``separate``: lockstep with every service in its own process (by default the
    emulated hardware shares the supervisor's process; realtime always separates).
    Returns the metrics dict. Raises :class:`RunFailed` when the run did not complete.
    """
    out = Path(out_dir) if out_dir is not None else default_out_dir(s)
    out.mkdir(parents=True, exist_ok=True)
    (out / "scenario.resolved.yaml").write_text(dump_scenario(s), encoding="utf-8")
    if runtime == "inprocess":
        if controller_cmd:
            raise RunFailed("--controller needs a networked runtime (lockstep or realtime)")
        return _run_inprocess(s, out, quiet)
    from services.supervisor import run_networked

    return run_networked(
        s,
        runtime,
        out,
        controller_cmd=controller_cmd,
        quiet=quiet,
        zenoh_args=zenoh_args,
        finish=_finish,
        separate=separate,
    )


#: A realtime service whose timers fire later than this at p99 did not keep the
#: configured timing (ns): one physics step of the default scenarios.
LATENESS_WARN_NS = 1_000_000


def realtime_timing_warnings(metrics: Mapping[str, Any],
                             lateness_warn_ns: float = LATENESS_WARN_NS) -> list[str]:
    """One line per realtime service whose timers ran late: p99 lateness above
    ``lateness_warn_ns`` (each service's ServiceStats, ``service_period`` in metrics)."""
    out = []
    for name, v in sorted((metrics.get("service_period") or {}).items()):
        p99 = v.get("lateness_p99_ns")
        if isinstance(p99, (int, float)) and p99 > lateness_warn_ns:
            mx = v.get("lateness_max_ns") or 0.0
            out.append(f"{name}: timers late by {p99 / 1e6:.1f} ms at p99 (max {mx / 1e6:.1f} ms),"
                       f" {v.get('overruns', 0):.0f} overruns")
    return out


def run_command(args: argparse.Namespace) -> int:
    overrides = list(args.set)
    if args.rig:
        overrides.append(f"rig={args.rig}")
    s = load_scenario(args.scenario, overrides, seed=args.seed, duration_s=args.duration)
    try:
        m = run_scenario(
            s,
            args.runtime,
            args.out,
            controller_cmd=args.controller,
            quiet=args.quiet,
            zenoh_args=args,
            separate=bool(getattr(args, "separate_processes", False)),
        )
    except RunFailed as exc:
        print(f"forcehil run: failed: {exc}", file=sys.stderr)
        return 1
    out = Path(args.out) if args.out else default_out_dir(s)
    def num(name: str) -> str:
        v = m.get(name)
        return f"{v:.2f}" if isinstance(v, (int, float)) else "n/a"

    print(
        f"{s.name}: mean {num('mean_force_N')} N, std {num('std_force_N')} N, "
        f"max {num('max_force_N')} N (t >= {s.steady_from_s:g} s), "
        f"peak {num('peak_force_N')} N, rtf {num('rtf')}"
    )
    print(f"wrote {out}/recording.mcap, metrics.json, force.png")
    if args.runtime == "realtime":
        late = realtime_timing_warnings(m)
        if late:
            print("forcehil run: warning: realtime timing was not kept (more processes than "
                  "free cores, or a slow core), so the run's periods and latencies are not "
                  "the configured ones; --runtime lockstep gives them exactly:", file=sys.stderr)
            for line in late:
                print(f"    {line}", file=sys.stderr)
    return 0


def service_command(args: argparse.Namespace) -> int:
    from services.supervisor import service_main

    scenario = args.scenario or os.environ.get("FORCEHIL_SCENARIO")
    if not scenario:
        print(
            "forcehil service: no scenario: pass --scenario or set FORCEHIL_SCENARIO",
            file=sys.stderr,
        )
        return 2
    return service_main(args, scenario)
