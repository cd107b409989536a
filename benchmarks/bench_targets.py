"""Every row of issue 16's target table, measured in one sequence, with its command.

    .venv/bin/python benchmarks/bench_targets.py [--seconds 8] [--repeats 2]
        [--realtime-s 10] [--skip paper,suite] [--out DIR]

(also ``forcehil bench --what targets``). One thing runs at a time, so each figure
sees the machine the others saw; the plant-alone figure of the same run comes
first, since absolute figures mean little without it (issue 16: quote ratios).
The rows:

- plant alone: ``bench_plant.measure``, three times each, interleaved: a step with
  its full truth (issue 16's "plant alone", what a step cost before the truth was
  built lazily), and the step with the reads only (the strict ceiling);
- in-process rtf of ``run_inprocess`` with the MCAP recorder (the sink
  ``run_scenario`` uses) and without any sink, alternating in one interpreter:
  group3_flat, and the UR5 default as a ratio of the plant alone;
- lockstep rtf, built-in controller (hosted: the emulated hardware beside the clock
  master, the controller a process) and the same law in an external process that
  speaks only the wire (``bench_lockstep``'s modes ``hosted`` / ``external``);
- ``forcehil paper --jobs 2`` at full length, and ``forcehil suite --quick`` on the
  default with an external controller: wall time of the real commands;
- realtime: the UR5 default with every service a process and with the shared
  emulator (p99 period deviation per timed service, realised - configured link
  latency p99), and group3_flat at 1 kHz with the shared emulator (kept up: the
  simulated over the wall span of the plant's truth; plant overruns per step; p99
  period deviation).

Prints a markdown table (figure, command, value, target, met); ``--out`` also
keeps the realtime recordings and writes the table to ``targets.md``.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(ROOT))

import bench_lockstep  # noqa: E402
import bench_plant  # noqa: E402
import bench_realtime  # noqa: E402

__all__ = ["Row", "main", "measure_all"]

#: The CLI as a user runs it (``forcehil``, from this interpreter's environment).
FORCEHIL = [sys.executable, "-m", "services.apps.cli"]
EXTERNAL = bench_lockstep.EXTERNAL_CMD
MS = 1e6

Row = tuple[str, str, str, str, bool | None]  # figure, command, value, target, met


def _median_rtf(case: str, mode: str, seconds: float, repeats: int) -> float:
    return statistics.median(bench_lockstep._run(case, seconds, None, mode)["rtf"]
                             for _ in range(repeats))


def _inprocess_rtf(case: str, seconds: float, repeats: int) -> tuple[float, float]:
    """Median rtf of ``run_inprocess`` with the MCAP recorder (the sink ``run_scenario``
    uses) and with no sink, alternating in one fresh interpreter so both see the same
    machine; fresh cores every run."""
    code = (
        "import statistics, sys, tempfile, time\n"
        "from services.assembly import build_cores\n"
        "from services.config.scenario import load_scenario\n"
        "from services.recorder.outputs import RecorderSink\n"
        "from services.runtime.inprocess import run_inprocess\n"
        f"name, ov = {bench_lockstep.CASES[case]!r}\n"
        "res = {True: [], False: []}\n"
        f"for _ in range({repeats}):\n"
        "    for rec in (True, False):\n"
        f"        s = load_scenario(name, ov, duration_s={seconds!r})\n"
        "        cores = build_cores(s)\n"
        "        with tempfile.TemporaryDirectory() as d:\n"
        "            sink = RecorderSink.open(d + '/r.mcap', rig=s.rig) if rec else None\n"
        "            t0 = time.perf_counter()\n"
        "            run_inprocess(cores, s.duration_ns, sink, rig=s.rig)\n"
        "            res[rec].append(s.duration_s / (time.perf_counter() - t0))\n"
        "            if sink is not None:\n"
        "                sink.stop()\n"
        "        for c in cores:\n"
        "            getattr(getattr(c, 'plant', None), 'close', lambda: None)()\n"
        "print(statistics.median(res[True]), statistics.median(res[False]))\n")
    p = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True,
                       timeout=3600, env={**os.environ, "PYTHONPATH": str(ROOT)})
    if p.returncode != 0:
        raise RuntimeError(f"in-process runs of {case} failed:\n{p.stderr[-2000:]}")
    with_rec, bare = map(float, p.stdout.strip().splitlines()[-1].split())
    return with_rec, bare


def _timed(cmd: Sequence[str]) -> tuple[float, int]:
    t0 = time.monotonic()
    p = subprocess.run(list(cmd), cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                       text=True, timeout=7200, env={**os.environ, "PYTHONPATH": str(ROOT)})
    return time.monotonic() - t0, p.returncode


def _ok(value: float, target: float, higher: bool = True) -> bool:
    return value >= target if higher else value <= target


def _realtime_rows(out: Path, seconds: float) -> list[Row]:
    rows: list[Row] = []
    cmd = (f"benchmarks/bench_realtime.py --duration {seconds:g} --delays 1 "
           "--profiles ur5 --layouts separate,shared")
    for layout in ("separate", "shared"):
        r = bench_realtime.run_case("ur5", 1.0, seconds, out, layout=layout)
        devs = {n: v.get("period_dev_p99_ns", float("nan")) / MS
                for n, v in r.services.items() if "period_dev_p99_ns" in v}
        worst = max(devs.values(), default=float("nan"))
        rows.append((f"realtime UR5 default ({layout}): p99 period deviation, worst service",
                     cmd, ", ".join(f"{n} {v:.2f}" for n, v in devs.items()) + " ms",
                     "<= 0.5 ms", _ok(worst, 0.5, higher=False)))
        links = {n: r.links[n].p99_ns / MS for n in ("sensor", "command", "state")
                 if n in r.links and r.links[n].n}
        rows.append((f"realtime UR5 default ({layout}): realised - configured link latency p99",
                     cmd, ", ".join(f"{n} {v:.2f}" for n, v in links.items()) + " ms",
                     "<= 0.5 ms", _ok(max(links.values(), default=float("nan")), 0.5,
                                      higher=False)))
    r = bench_realtime.run_case("group3_flat", 1.0, seconds, out, layout="shared")
    dev = max((v.get("period_dev_p99_ns", float("nan")) / MS for v in r.services.values()
               if "period_dev_p99_ns" in v), default=float("nan"))
    cmd = (f"benchmarks/bench_realtime.py --duration {seconds:g} --delays 1 "
           "--profiles group3_flat --layouts shared")
    rows.append(("realtime group3_flat 1 kHz (shared emulator): kept up (sim / wall span)",
                 cmd, f"{r.keep_up:.4f}", ">= 0.99", _ok(r.keep_up, 0.99)))
    rows.append(("realtime group3_flat: plant overruns per step", cmd,
                 f"{100 * r.overrun_share:.2f} %", "<= 0.1 %",
                 _ok(100 * r.overrun_share, 0.1, higher=False)))
    rows.append(("realtime group3_flat: p99 period deviation, worst service", cmd,
                 f"{dev:.2f} ms", "<= 1 ms", _ok(dev, 1.0, higher=False)))
    return rows


def measure_all(seconds: float = 8.0, repeats: int = 2, realtime_s: float = 10.0,
                skip: Sequence[str] = (), out: Path | None = None,
                progress: Callable[[str], None] | None = None) -> list[Row]:
    """Measure every row (see the module doc); ``skip`` leaves out ``paper``, ``suite``
    or ``realtime`` (each several minutes)."""
    # Long: one row after the other, in the order; each block is one figure.
    say = progress or (lambda _m: None)
    base = out if out is not None else Path(tempfile.mkdtemp(prefix="bench_targets_"))
    rows: list[Row] = []
    say("plant alone")
    # Three interleaved measurements each, medians: the figure every ratio hangs on.
    reps = [{n: bench_plant.measure(n, 2000) for n in ("ur5", "xmate7pro")} for _ in range(3)]
    plant = {n: {k: statistics.median(r[n][k] for r in reps) for k in reps[0][n]}
             for n in reps[0]}
    ceiling = {n: m["dt_us"] / m["truth_us"] for n, m in plant.items()}
    strict = {n: m["dt_us"] / m["step_us"] for n, m in plant.items()}
    rows.append(("plant alone, UR5 / Xmate7Pro: µs per 1 ms step with its truth (step and "
                 "reads only)", "benchmarks/bench_plant.py",
                 " / ".join(f"{plant[n]['truth_us']:.0f} ({plant[n]['step_us']:.0f})"
                            for n in plant)
                 + f" = rtf {ceiling['ur5']:.1f} / {ceiling['xmate7pro']:.1f} "
                   f"({strict['ur5']:.1f} / {strict['xmate7pro']:.1f})", "—", None))
    say("in-process")
    lk = f"benchmarks/bench_lockstep.py --repeats {repeats} --seconds {seconds:g}"
    g3, g3_bare = _inprocess_rtf("group3_flat", seconds, repeats)
    ip = f"benchmarks/bench_targets.py --seconds {seconds:g} --repeats {repeats}"
    rows.append(("in-process rtf, group3_flat, recorder on (no sink)", ip,
                 f"{g3:.2f} ({g3_bare:.2f})", ">= 5", _ok(g3, 5.0)))
    ur, ur_bare = _inprocess_rtf("default-pybullet", seconds, repeats)
    rows.append(("in-process / plant-alone rtf, UR5 default: recorder on (no sink); "
                 "against the step and reads only", ip,
                 f"{ur:.2f} / {ceiling['ur5']:.1f} = {ur / ceiling['ur5']:.2f} "
                 f"({ur_bare / ceiling['ur5']:.2f}); {ur / strict['ur5']:.2f} "
                 f"({ur_bare / strict['ur5']:.2f})", ">= 0.8", _ok(ur / ceiling["ur5"], 0.8)))
    say("lockstep")
    for case, target in (("default-pybullet", 8.0), ("group3_flat", 3.0)):
        built = _median_rtf(case, "hosted", seconds, repeats)
        ext = _median_rtf(case, "external", seconds, repeats)
        cmd = f"{lk} --modes hosted,external --only {case}"
        rows.append((f"lockstep rtf, {case}, built-in controller", cmd, f"{built:.2f}",
                     f">= {target:g}", _ok(built, target)))
        rows.append((f"lockstep rtf, {case}, external / built-in", cmd,
                     f"{ext:.2f} / {built:.2f} = {ext / built:.2f}", ">= 0.8",
                     _ok(ext / built, 0.8)))
    if "paper" not in skip:
        say("paper (minutes)")
        wall, rc = _timed([*FORCEHIL, "paper", "--jobs", "2", "--out", str(base / "paper")])
        rows.append(("`forcehil paper --jobs 2`, 21 cases, full length", "same",
                     f"{wall:.0f} s ({wall / 60:.1f} min){'' if rc == 0 else f', exit {rc}'}",
                     "<= 5 min", _ok(wall, 300.0, higher=False) and rc == 0))
    if "suite" not in skip:
        say("suite --quick (minutes)")
        wall, rc = _timed([*FORCEHIL, "suite", "--quick", "--controller", EXTERNAL,
                           "--out", str(base / "suite")])
        rows.append(("`forcehil suite --quick` on the default, external controller",
                     f'forcehil suite --quick --controller "{EXTERNAL}"',
                     f"{wall:.0f} s ({wall / 60:.1f} min), exit {rc}", "<= 2 min",
                     _ok(wall, 120.0, higher=False)))
    if "realtime" not in skip:
        say("realtime")
        rows.extend(_realtime_rows(base / "realtime", realtime_s))
    return rows


def format_rows(rows: Sequence[Row]) -> str:
    lines = ["| figure | command | value | target | met |", "|---|---|---|---|---|"]
    for fig, cmd, value, target, met in rows:
        verdict = "—" if met is None else ("yes" if met else "**no**")
        lines.append(f"| {fig} | `{cmd}` | {value} | {target} | {verdict} |")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("--seconds", type=float, default=8.0, help="simulated s per rtf run")
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--realtime-s", type=float, default=10.0, help="seconds per realtime run")
    ap.add_argument("--skip", default="", help="comma-separated: paper, suite, realtime")
    ap.add_argument("--out", type=Path, default=None)
    a = ap.parse_args(argv)
    skip = [x for x in a.skip.split(",") if x]
    bad = set(skip) - {"paper", "suite", "realtime"}
    if bad:
        ap.error(f"--skip: {sorted(bad)} are not among paper, suite, realtime")
    t0 = time.monotonic()
    rows = measure_all(a.seconds, max(1, a.repeats), a.realtime_s, skip, a.out,
                       progress=lambda m: print(f"... {m}", file=sys.stderr, flush=True))
    table = format_rows(rows)
    load = os.getloadavg()[0]
    print(f"{table}\n\n{len(rows)} rows in {time.monotonic() - t0:.0f} s; nproc "
          f"{os.cpu_count()}, load avg {load:.2f} at the end")
    if a.out is not None:
        a.out.mkdir(parents=True, exist_ok=True)
        (a.out / "targets.md").write_text(table + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
