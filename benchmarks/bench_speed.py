"""Speed of an in-process run against the plant stepping alone (its ceiling).

Prints, measured side by side in one run (the cases are interleaved in every
repetition, so a noisy neighbour slows them all alike; figures are medians):

- ``plant alone``: the scenario's plant (``services.assembly.build_plant``) stepped
  in contact, sliding at the scenario's tangential speed, no cores, no messages:
  the real-time factor no in-process run can beat;
- ``inprocess``: ``run_inprocess`` of the whole scenario (plant, F/T sensor, robot
  server, controller), without a recorder and with the MCAP recorder writing every
  message (file closed inside the timing); core construction is excluded;
- the ratio inprocess rtf / plant-alone rtf (issue 9 target: >= 0.8 without
  the recorder);
- ``run_scenario``: the launcher's complete in-process run of the UR5 scenario
  (recording, metrics, plot), what ``forcehil run``/``paper`` pay per scenario;
- ``suite point``: the same and its verdict (``suite``'s ``run_point``), what
  ``forcehil suite`` pays per point.

Cases: the default scenario (paper Group 2 (a), UR5, 8 ms control, 50 ms sensor),
a Group 3-like Xmate7Pro one (1 ms control, 4 ms sensor), and the default with
``plant=spring1d`` (the paper's 1-D model).

    .venv/bin/python benchmarks/bench_speed.py [--quick] [--reps N] [--duration S] \\
        [--only 'suite point,run_scenario']

``--baseline DIR`` compares against another checkout (e.g. ``git archive HEAD | tar
-x -C /tmp/base``): one worker subprocess per tree, each importing its tree's code;
every case runs on both trees back to back (which goes first alternates), and the
table gains the baseline's medians and the ratio after / before. ``--baseline-rev REV``
does the ``git archive`` itself (into a temporary folder), e.g. ``--baseline-rev 938ee12``.

``--cpu-time`` divides by the process's CPU time (``time.process_time``) instead of the
wall time: on a machine shared with other work the time spent waiting for a core is
left out, so the figures move far less between repetitions (the rtf is then that of
an otherwise idle core).
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from functools import partial
from pathlib import Path

import numpy as np

from services.assembly import build_cores, build_plant
from services.config.scenario import Scenario, load_scenario
from services.config.typed import ConfigError
from services.plant.base import Plant
from services.recorder.outputs import RecorderSink
from services.runtime.inprocess import run_inprocess

__all__ = ["main"]

#: The clock the cases are timed with (``--cpu-time``: the process's CPU time).
_clock: Callable[[], float] = time.perf_counter

#: The Group 3-like Xmate7Pro case as issue 9 words it; some config versions do not
#: resolve a named part given by ``--set`` (robot=...), then group3_flat stands in.
XMATE_OVERRIDES = ["robot=xmate7pro", "controller=nvts_xmate7pro",
                   "motion.tangential_velocity_m_s=[0.0065,0,0]"]


def _scenarios(duration_s: float) -> dict[str, Scenario]:
    out = {"ur5": load_scenario("default", duration_s=duration_s)}
    try:
        out["xmate7pro"] = load_scenario("default", XMATE_OVERRIDES, duration_s=duration_s)
    except ConfigError:
        out["xmate7pro"] = load_scenario("group3_flat", duration_s=duration_s)
    out["spring1d"] = load_scenario("default", ["plant=spring1d"], duration_s=duration_s)
    return out


def _targets(plant: Plant, twist: np.ndarray) -> None:
    kin = getattr(plant, "kin", None)
    if kin is not None and hasattr(kin, "qdot_for_twist"):
        plant.set_joint_velocity_targets(kin.qdot_for_twist(plant.truth().q, twist))
    else:  # the 1-D model: its joints are the tool's Cartesian x, y, z
        plant.set_joint_velocity_targets(twist[: len(plant.joint_names)])


def _plant_alone(s: Scenario, steps: int) -> float:
    """Rtf of the scenario's plant pressed into the surface, sliding at the scan speed."""
    plant = build_plant(s)
    try:
        # 10 mm/s down for 0.4 s: through the start gap and ~2 mm into the surface
        # (about the 10 N of the scenarios), so contact is part of the cost.
        _targets(plant, np.array([0.0, 0.0, -0.01, 0.0, 0.0, 0.0]))
        for _ in range(400):
            plant.step()
        _targets(plant, np.array([*s.motion.tangential_velocity_m_s, 0.0, 0.0, 0.0]))
        t0 = _clock()
        for _ in range(steps):
            plant.step()
        wall = _clock() - t0
        return steps * plant.step_ns * 1e-9 / wall
    finally:
        plant.close()


def _plant_alone_case(s: Scenario, steps: int, _tmp: Path) -> float:
    return _plant_alone(s, steps)


def _inprocess(s: Scenario, record: bool, tmp: Path) -> float:
    cores = build_cores(s)
    sink = RecorderSink.open(tmp / f"{s.name}.mcap", rig=s.rig) if record else None
    try:
        t0 = _clock()
        run_inprocess(cores, s.duration_ns, sink, rig=s.rig)
        if sink is not None:
            sink.stop()
        wall = _clock() - t0
    finally:
        for c in cores:
            close = getattr(getattr(c, "plant", None), "close", None)
            if close is not None:
                close()
    return s.duration_s / wall


def _run_scenario(s: Scenario, tmp: Path) -> float:
    from services.launch import run_scenario

    t0 = time.perf_counter()
    run_scenario(s, "inprocess", tmp / "run")
    return s.duration_s / (time.perf_counter() - t0)


def _suite_point(s: Scenario, tmp: Path) -> float:
    """A suite point: the run, its outputs and its verdict (``suite``'s unit of work)."""
    from services.apps.suite.sweeps import run_point

    t0 = time.perf_counter()
    run_point(s.name, [], str(tmp / "point"), runtime="inprocess", duration_s=s.duration_s)
    return s.duration_s / (time.perf_counter() - t0)


def _cases(scen: dict[str, Scenario], steps: int,
           run_scenario: bool) -> dict[str, Callable[[Path], float]]:
    cases: dict[str, Callable[[Path], float]] = {}
    for name, s in scen.items():
        cases[f"{name:9s} plant alone"] = partial(_plant_alone_case, s, steps)
        cases[f"{name:9s} inprocess, no recorder"] = partial(_inprocess, s, False)
        cases[f"{name:9s} inprocess, recorder"] = partial(_inprocess, s, True)
    if run_scenario:
        cases["ur5       run_scenario (all outputs)"] = partial(_run_scenario, scen["ur5"])
        cases["ur5       suite point (run + verdict)"] = partial(_suite_point, scen["ur5"])
    return cases


def _one_rep(cases: dict[str, Callable[[Path], float]]) -> dict[str, float]:
    with tempfile.TemporaryDirectory() as d:
        return {label: fn(Path(d)) for label, fn in cases.items()}


class _Worker:
    """A subprocess importing ``tree``'s code that runs one case per request (stdin
    line: the case label; stdout line: ``RTF <rtf>``), so two trees can alternate case by
    case while each keeps its imports and warm caches."""

    def __init__(self, tree: Path, args: argparse.Namespace) -> None:
        cmd = [sys.executable, str(Path(__file__).resolve()), "--worker",
               "--duration", str(args.duration), "--steps", str(args.steps)]
        if args.no_run_scenario:
            cmd.append("--no-run-scenario")
        if args.only:
            cmd += ["--only", args.only]
        if args.cpu_time:
            cmd.append("--cpu-time")
        env = {**os.environ, "PYTHONPATH": str(tree)}
        self.tree = tree
        self.proc = subprocess.Popen(cmd, cwd=tree, env=env, stdin=subprocess.PIPE,
                                     stdout=subprocess.PIPE, text=True)

    def run(self, label: str) -> float:
        assert self.proc.stdin is not None and self.proc.stdout is not None
        self.proc.stdin.write(label + "\n")
        self.proc.stdin.flush()
        while True:  # skip what the libraries print (pybullet writes to stdout)
            line = self.proc.stdout.readline()
            if not line:
                raise RuntimeError(f"benchmark worker on {self.tree} died "
                                   f"(exit code {self.proc.wait()})")
            if line.startswith("RTF "):
                return float(line[4:])

    def close(self) -> None:
        if self.proc.stdin is not None:
            self.proc.stdin.close()
        self.proc.wait(timeout=60)


def _serve(cases: dict[str, Callable[[Path], float]]) -> None:
    import services

    print(f"tree {Path(services.__file__).resolve().parent.parent}", file=sys.stderr)
    with tempfile.TemporaryDirectory() as d:
        for line in sys.stdin:
            print(f"RTF {cases[line.strip()](Path(d))!r}", flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("--quick", action="store_true",
                    help="short runs, 2 repetitions (a smoke test, noisy figures)")
    ap.add_argument("--reps", type=int, default=None, help="repetitions (default 5, quick 2)")
    ap.add_argument("--duration", type=float, default=None,
                    help="simulated seconds per in-process run (default 10, quick 2)")
    ap.add_argument("--no-run-scenario", action="store_true",
                    help="skip the complete run_scenario case")
    ap.add_argument("--baseline", type=Path, default=None, metavar="DIR",
                    help="another checkout to compare with, run alternately in subprocesses")
    ap.add_argument("--baseline-rev", default=None, metavar="REV",
                    help="a git revision of this repository to compare with (git archive "
                         "into a temporary folder, then as --baseline)")
    ap.add_argument("--cpu-time", action="store_true",
                    help="time by the process's CPU time, not the wall clock (noisy machines)")
    ap.add_argument("--only", default=None, metavar="WORDS",
                    help="only the cases whose label contains one of these (comma-separated), "
                         "e.g. 'suite point,run_scenario'")
    ap.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--steps", type=int, default=None, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.cpu_time:
        global _clock
        _clock = time.process_time
    reps = args.reps if args.reps is not None else (2 if args.quick else 5)
    args.duration = args.duration if args.duration is not None else (2.0 if args.quick else 10.0)
    args.steps = args.steps if args.steps is not None else (1000 if args.quick else 5000)
    duration, steps = args.duration, args.steps
    scen = _scenarios(duration)
    cases = _cases(scen, steps, not args.no_run_scenario)
    if args.only:
        cases = {k: v for k, v in cases.items() if any(w in k for w in args.only.split(","))}
        if not cases:
            ap.error(f"--only {args.only!r} matches no case")
    if args.worker:
        _serve(cases)
        return

    here = Path(__file__).resolve().parent.parent
    if args.baseline_rev is not None:
        if args.baseline is not None:
            ap.error("--baseline and --baseline-rev exclude each other")
        base_dir = Path(tempfile.mkdtemp(prefix="bench_speed_base_"))
        archive = subprocess.run(["git", "-C", str(here), "archive", args.baseline_rev],
                                 check=True, capture_output=True).stdout
        subprocess.run(["tar", "-x", "-C", str(base_dir)], input=archive, check=True)
        args.baseline = base_dir
        print(f"baseline {args.baseline_rev} extracted to {base_dir}", flush=True)
    results: dict[str, list[float]] = {k: [] for k in cases}
    base: dict[str, list[float]] = {k: [] for k in cases}
    workers: list[tuple[_Worker, dict[str, list[float]]]] = []
    if args.baseline is not None:
        workers = [(_Worker(here, args), results), (_Worker(args.baseline.resolve(), args), base)]
    try:
        for rep in range(reps):
            if not workers:
                for label, rtf in _one_rep(cases).items():
                    results[label].append(rtf)
            else:
                # Case by case, the two trees back to back, alternating which goes first.
                for c, label in enumerate(cases):
                    pair = workers if (rep + c) % 2 == 0 else workers[::-1]
                    for worker, into in pair:
                        into[label].append(worker.run(label))
            print(f"repetition {rep + 1}/{reps} done", flush=True)
    finally:
        for worker, _ in workers:
            worker.close()

    med = {k: statistics.median(v) for k, v in results.items()}
    print(f"\nmedian real-time factor (simulated s / {'CPU' if args.cpu_time else 'wall'} s), "
          f"{reps} repetitions, "
          f"in-process runs of {duration:g} s, plant alone {steps} steps")
    if args.baseline is not None:
        print(f"  this tree: {here}   baseline: {args.baseline.resolve()}")
        bmed = {k: statistics.median(v) for k, v in base.items()}
        for label, v in results.items():
            print(f"  {label:40s} rtf {med[label]:6.2f}   baseline {bmed[label]:6.2f}   "
                  f"after/before {med[label] / bmed[label]:5.2f}   "
                  f"(min {min(v):.2f}, max {max(v):.2f})")
    else:
        for label, v in results.items():
            print(f"  {label:40s} rtf {med[label]:6.2f}   (min {min(v):.2f}, max {max(v):.2f})")
    kinds = ("plant alone", "inprocess, no recorder", "inprocess, recorder")
    shown = [n for n in scen if all(f"{n:9s} {c}" in med for c in kinds)]
    if shown:
        print("\nratio inprocess rtf / plant-alone rtf (target >= 0.8 without the recorder)")
    for name in shown:
        ceiling = med[f"{name:9s} plant alone"]
        no_rec = med[f"{name:9s} inprocess, no recorder"] / ceiling
        rec = med[f"{name:9s} inprocess, recorder"] / ceiling
        line = f"  {name:9s} no recorder {no_rec:5.2f}   recorder {rec:5.2f}"
        if args.baseline is not None:
            b_ceiling = bmed[f"{name:9s} plant alone"]
            line += (f"   (baseline {bmed[f'{name:9s} inprocess, no recorder'] / b_ceiling:5.2f}"
                     f" / {bmed[f'{name:9s} inprocess, recorder'] / b_ceiling:5.2f})")
        print(line)


if __name__ == "__main__":
    main()
