"""Several rigs at once on one Zenoh network: how cost grows with 1, 2 and 4 rigs.

Each rig is a complete ``forcehil run`` (its own supervisor, recorder and controller
processes; in lockstep the supervisor hosts plant, sensor and robot server, in realtime
each service is a process) with its own rig name (``--rig scN_k``); all of them join one Zenoh
network: every process connects to one hub peer that this benchmark opens (user
``--connect``/``--listen`` flags, so the supervisor's default per-run loopback
topology is replaced). Rigs of one case start together.

* lockstep, ``plant=spring1d`` and ``pybullet`` (the UR5 default): per-rig rtf, measured
  on the hub from the rig's own clock ticks (simulated time advanced / wall time between
  its first and last tick, so process start-up is left out), and the launcher's rtf
  (``metrics.json``: simulated s / wall s of the whole run, start-up included);
* realtime, the UR5 default: per rig, the worst service's timer lateness p99 and the
  sensor link's realised - configured latency p99 (``bench_realtime`` analysis).

Target (issue 9): per-rig rtf with 4 rigs / with 1 rig >= 0.5.

    .venv/bin/python benchmarks/bench_scale.py [--rigs 1,2,4] [--lockstep-s S] [--realtime-s S]
"""

from __future__ import annotations

import argparse
import math
import os
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import zenoh

from protocol import ClockTick, DecodeError, decode
from services.config.scenario import dump_scenario, load_scenario
from services.runtime.participants import MASTER_NAME
from services.runtime.zenoh_session import ZenohOptions, free_tcp_endpoint, open_session

__all__ = ["ScaleResult", "format_tables", "main", "run", "run_case"]

HERE = Path(__file__).resolve().parent
REPO = HERE.parent
if str(HERE) not in sys.path:
    sys.path.insert(0, str(HERE))

import bench_realtime  # noqa: E402  (a sibling script, importable once HERE is on the path)


@dataclass
class _TickClock:
    """First and last (wall, simulated) instant of one rig's clock ticks."""

    first: tuple[int, int] | None = None
    last: tuple[int, int] | None = None
    lock: threading.Lock = field(default_factory=threading.Lock)

    def on_tick(self, sample: zenoh.Sample) -> None:
        now = time.monotonic_ns()
        try:
            t = decode(sample.payload.to_bytes(), ClockTick)
        except DecodeError:
            return
        if t.stop or t.source != MASTER_NAME:
            return  # the supervisor's start / stop ticks are not simulation progress
        with self.lock:
            if self.first is None:
                self.first = (now, t.time_ns)
            self.last = (now, t.time_ns)

    def rtf(self) -> float:
        with self.lock:
            if self.first is None or self.last is None or self.last[0] == self.first[0]:
                return math.nan
            return (self.last[1] - self.first[1]) / (self.last[0] - self.first[0])


@dataclass
class ScaleResult:
    runtime: str
    plant: str
    rigs: int
    tick_rtf: list[float] = field(default_factory=list)
    run_rtf: list[float] = field(default_factory=list)
    late_p99_ns: list[float] = field(default_factory=list)
    sensor_p99_ns: list[float] = field(default_factory=list)
    failures: list[str] = field(default_factory=list)
    loadavg: float = math.nan


def _scenario_file(plant: str, rig: str, duration_s: float, d: Path) -> Path:
    overrides = [f"rig={rig}"] + (["plant=spring1d"] if plant == "spring1d" else [])
    s = load_scenario("default", overrides, duration_s=duration_s)
    p = d / f"{rig}.yaml"
    p.write_text(dump_scenario(s), encoding="utf-8")
    return p


def run_case(runtime: str, plant: str, n_rigs: int, duration_s: float, base: Path,
             ) -> ScaleResult:
    """``n_rigs`` rigs of the default scenario at once, all on one Zenoh hub."""
    res = ScaleResult(runtime, plant, n_rigs)
    hub = free_tcp_endpoint()
    case = base / f"{runtime}_{plant}_{n_rigs}"
    case.mkdir(parents=True, exist_ok=True)
    rigs = [f"sc{os.getpid() % 10000}{runtime[0]}{plant[0]}{n_rigs}x{k}" for k in range(n_rigs)]
    clocks = {r: _TickClock() for r in rigs}
    procs: list[tuple[str, subprocess.Popen[bytes], Any]] = []
    load0 = os.getloadavg()[0]
    with open_session(ZenohOptions(listen=(hub,))) as session:
        subs = [session.declare_subscriber(f"forcehil/{r}/clock/tick", clocks[r].on_tick)
                for r in rigs]
        try:
            for r in rigs:
                f = _scenario_file(plant, r, duration_s, case)
                log = (case / f"{r}.log").open("wb")
                cmd = [sys.executable, "-m", "services.apps.cli", "run", str(f),
                       "--runtime", runtime,
                       "--out", str(case / r), "--quiet", "--connect", hub,
                       "--listen", free_tcp_endpoint()]
                # Own process group: on failure the whole run (its services too) is ended.
                procs.append((r, subprocess.Popen(cmd, cwd=str(REPO), stdout=log,
                                                  stderr=subprocess.STDOUT,
                                                  stdin=subprocess.DEVNULL,
                                                  start_new_session=True), log))
            limit = time.monotonic() + 240.0 + 30.0 * duration_s * n_rigs
            for r, p, _log in procs:
                try:
                    rc = p.wait(timeout=max(1.0, limit - time.monotonic()))
                except subprocess.TimeoutExpired:
                    rc = None
                if rc != 0:
                    res.failures.append(f"{r}: exit {rc}")
        finally:
            for _, p, log in procs:
                if p.poll() is None:
                    _end_group(p)
                log.close()
            for sub in subs:
                sub.undeclare()
    res.loadavg = max(load0, os.getloadavg()[0])
    for r in rigs:
        res.tick_rtf.append(clocks[r].rtf())
        mpath = case / r / "metrics.json"
        if mpath.exists():
            import json

            m = json.loads(mpath.read_text())
            res.run_rtf.append(float(m.get("rtf") or math.nan))
        if runtime == "realtime" and (case / r / "recording.mcap").exists():
            s = load_scenario(str(case / f"{r}.yaml"))
            fid = bench_realtime.analyse_recording(case / r / "recording.mcap", s)
            lat = [v.get("lateness_p99_ns", math.nan) for v in fid.services.values()
                   if "lateness_p99_ns" in v]
            res.late_p99_ns.append(max(lat) if lat else math.nan)
            res.sensor_p99_ns.append(fid.links["sensor"].p99_ns)
    return res


def _end_group(p: subprocess.Popen[bytes]) -> None:
    """SIGTERM, then SIGKILL, the process group of a run this benchmark started."""
    import signal

    for sig in (signal.SIGTERM, signal.SIGKILL):
        try:
            os.killpg(p.pid, sig)
        except ProcessLookupError:
            return
        try:
            p.wait(timeout=10)
            return
        except subprocess.TimeoutExpired:
            continue


def run(rigs: Sequence[int] = (1, 2, 4), lockstep_s: float = 10.0, realtime_s: float = 8.0,
        plants: Sequence[str] = ("spring1d", "pybullet"), realtime: bool = True,
        out: Path | None = None) -> list[ScaleResult]:
    base = out if out is not None else Path(tempfile.mkdtemp(prefix="bench_scale_"))
    results = [run_case("lockstep", p, n, lockstep_s, base) for p in plants for n in rigs]
    if realtime:
        results += [run_case("realtime", "pybullet", n, realtime_s, base) for n in rigs]
    return results


def _mean(xs: Sequence[float]) -> float:
    ok = [x for x in xs if not math.isnan(x)]
    return statistics.fmean(ok) if ok else math.nan


def _fmt(x: float, spec: str = ".2f") -> str:
    return "–" if math.isnan(x) else format(x, spec)


def format_tables(results: Sequence[ScaleResult]) -> str:
    lines = ["| runtime | plant | rigs | per-rig rtf (ticks) mean / min | vs 1 rig | "
             "per-rig rtf (run, start-up incl.) | load avg | failures |",
             "|---|---|---:|---:|---:|---:|---:|---|"]
    one: dict[tuple[str, str], float] = {}
    for r in results:
        if r.runtime != "lockstep":
            continue
        m = _mean(r.tick_rtf)
        if r.rigs == 1:
            one[(r.runtime, r.plant)] = m
        base = one.get((r.runtime, r.plant), math.nan)
        ratio = m / base if base and not math.isnan(base) else math.nan
        flag = "" if math.isnan(ratio) or r.rigs == 1 else (" ok" if ratio >= 0.5 else " MISS")
        mn = min((x for x in r.tick_rtf if not math.isnan(x)), default=math.nan)
        lines.append(f"| {r.runtime} | {r.plant} | {r.rigs} | {_fmt(m)} / {_fmt(mn)} | "
                     f"{_fmt(ratio)}{flag} | {_fmt(_mean(r.run_rtf))} | {r.loadavg:.1f} | "
                     f"{'; '.join(r.failures)} |")
    rt = [r for r in results if r.runtime == "realtime"]
    if rt:
        lines += ["", "| realtime | rigs | worst service lateness p99 ms (per rig) | "
                  "sensor link realised - configured p99 ms (per rig) | load avg | failures |",
                  "|---|---:|---|---|---:|---|"]
        for r in rt:
            late = ", ".join(_fmt(x / 1e6, ".3f") for x in r.late_p99_ns)
            sens = ", ".join(_fmt(x / 1e6, ".3f") for x in r.sensor_p99_ns)
            lines.append(f"| {r.plant} | {r.rigs} | {late} | {sens} | {r.loadavg:.1f} | "
                         f"{'; '.join(r.failures)} |")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    ap.add_argument("--rigs", default="1,2,4")
    ap.add_argument("--lockstep-s", type=float, default=10.0, help="simulated s per lockstep rig")
    ap.add_argument("--realtime-s", type=float, default=8.0, help="s per realtime rig")
    ap.add_argument("--plants", default="spring1d,pybullet")
    ap.add_argument("--no-realtime", action="store_true")
    ap.add_argument("--out", type=Path, default=None)
    a = ap.parse_args(argv)
    rigs = [int(x) for x in a.rigs.split(",") if x]
    print(f"# scale: nproc {os.cpu_count()}, load {os.getloadavg()[0]:.2f}", flush=True)
    res = run(rigs, a.lockstep_s, a.realtime_s, [p for p in a.plants.split(",") if p],
              not a.no_realtime, a.out)
    print(format_tables(res))
    return 0


if __name__ == "__main__":
    sys.exit(main())
