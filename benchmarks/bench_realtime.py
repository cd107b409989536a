"""Realtime timing fidelity, every service a process of its own or the emulator shared.

For each profile (the Xmate7Pro one: plant 1 kHz, sensor 4 ms, robot 1 ms; and the
UR5 default: sensor 50 ms, robot 8 ms) and each configured link delay (1 ms, the
one-step floor: the loader rejects 0, nothing on a network is instantaneous; 5 ms and
50 ms; on all three links at once), one
``forcehil run --runtime realtime`` (``services.launch.run_scenario``) is made and
its recording analysed. Printed, per run:

* per service (its last ``ServiceStats``, cumulative over the run): timer lateness
  (actual - deadline) p50 / p99 / max, period deviation (achieved - nominal interval
  between consecutive grid timers) p50 / p99 / max of ``|dev|``, overruns;
* per link, from the recording (the recorder's log time in realtime is the arrival on
  the rig's time base, the nearest we have to the consumer's receive time):
  realised minus configured latency p50 / p99 / max, where

  - ``sensor``: arrival - ``sample_ns`` - configured (the sample instant is the send);
  - ``state``: arrival - ``stamp_ns``; the robot server stamps a delivered state
    with its scheduled delivery instant, tick + configured;
  - ``command``: arrival - ``stamp_ns`` of the controller's command. The command
    link's delay is applied *inside* the robot server from the command's arrival
    there, so this is only the hop; the realised command latency is
    hop + configured + the robot server's timer lateness (service table);
  - ``truth`` (no link, plant -> consumers): arrival - ``stamp_ns`` (the step's
    deadline): the plant's lateness plus the hop.

Target (issue 9): p99 <= 0.5 ms for each service and link.

    .venv/bin/python benchmarks/bench_realtime.py [--duration S] [--delays 1,5,50]
        [--profiles xmate7pro,ur5] [--policies rt,nort] [--layouts separate,shared]
        [--set plant=mujoco] [--out DIR]

A profile other than ``xmate7pro`` and ``ur5`` is a scenario name (``group3_flat``).
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from protocol import GroundTruth, RobotState, ServiceStats, VelocityCommand, WrenchSample
from services.config.scenario import Scenario, load_scenario
from services.config.typed import ConfigError
from services.recorder.mcap_writer import read_recording

__all__ = [
    "LINK_NAMES",
    "PROFILES",
    "RunFidelity",
    "analyse_recording",
    "format_tables",
    "load_profile",
    "main",
    "run",
    "run_case",
]

MS = 1_000_000
TARGET_P99_NS = 500_000
LINK_NAMES: tuple[str, ...] = ("sensor", "command", "state")
PROFILES: tuple[str, ...] = ("xmate7pro", "ur5")
XMATE_OVERRIDES = ["robot=xmate7pro", "controller=nvts_xmate7pro",
                   "motion.tangential_velocity_m_s=[0.0065,0,0]"]
SERVICES: tuple[str, ...] = ("plant", "ft_sensor", "robot_server", "controller")


def load_profile(name: str, overrides: Sequence[str] = (), duration_s: float | None = None,
                 ) -> Scenario:
    """The scenario of a profile, with ``overrides`` (``--set`` strings) applied."""
    if name == "ur5":
        return load_scenario("default", list(overrides), duration_s=duration_s)
    if name == "xmate7pro":
        try:
            return load_scenario("default", [*XMATE_OVERRIDES, *overrides], duration_s=duration_s)
        except ConfigError:
            # Config versions that do not resolve a named robot given by --set: the
            # Group 3 scenario is the same stack (Xmate7Pro, 4 ms sensor, 1 ms robot).
            return load_scenario("group3_flat", list(overrides), duration_s=duration_s)
    # Any other name is a scenario (group3_flat: the paper's 1 kHz Xmate7Pro stack).
    return load_scenario(name, list(overrides), duration_s=duration_s)


def delay_overrides(delay_ms: float) -> list[str]:
    return [f"links.{n}.delay_ms={delay_ms:g}" for n in LINK_NAMES]


def _pct(xs: np.ndarray, q: float) -> float:
    return float(np.percentile(xs, q, method="nearest")) if len(xs) else math.nan


@dataclass
class Dist:
    """p50 / p99 / max of a sample of nanosecond values (NaN when empty)."""

    n: int
    p50_ns: float
    p99_ns: float
    max_ns: float

    @classmethod
    def of(cls, xs: Sequence[float] | np.ndarray) -> Dist:
        a = np.asarray(xs, dtype=float)
        return cls(len(a), _pct(a, 50), _pct(a, 99), float(a.max()) if len(a) else math.nan)


@dataclass
class RunFidelity:
    """What one realtime run achieved."""

    profile: str
    delay_ms: float
    services: dict[str, dict[str, float]] = field(default_factory=dict)
    links: dict[str, Dist] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    rtf: float = math.nan
    loadavg: float = math.nan
    #: simulated span / wall span of the plant's truth as the recorder got it: 1.0 when
    #: the rig kept its clock, below when it fell behind (start-up not counted).
    keep_up: float = math.nan
    #: the plant's overruns per physics step of the run.
    overrun_share: float = math.nan


def _stats_last(items: Sequence[Any]) -> dict[str, ServiceStats]:
    last: dict[str, ServiceStats] = {}
    for it in items:
        m = it.message
        if isinstance(m, ServiceStats):
            prev = last.get(m.source)
            if prev is None or (m.stamp_ns, m.seq) >= (prev.stamp_ns, prev.seq):
                last[m.source] = m
    return last


def analyse_recording(path: Path, s: Scenario, *, skip_s: float = 0.5) -> RunFidelity:
    """Per-service timing and per-link realised-minus-configured latency of a recording.

    skip_s: link samples sent in the first ``skip_s`` seconds are left out (process
    warm-up: the first messages of a session pay for route set-up).
    """
    rec = read_recording(path, types=(WrenchSample, VelocityCommand, RobotState, GroundTruth,
                                      ServiceStats))
    step_ns = round(s.physics_step_ms * MS)
    cfg = {n: max(round(getattr(s.links, n).delay_ms * MS), step_ns) for n in LINK_NAMES}
    skip = round(skip_s * 1e9)
    lat: dict[str, list[int]] = {"sensor": [], "command": [], "state": [], "truth": []}
    off_grid = 0
    for it in rec:
        m = it.message
        if isinstance(m, WrenchSample):
            if m.sample_ns >= skip:
                lat["sensor"].append(it.log_time_ns - m.sample_ns - cfg["sensor"])
                if m.stamp_ns - m.sample_ns != cfg["sensor"]:
                    off_grid += 1
        elif isinstance(m, VelocityCommand):
            if m.stamp_ns >= skip:
                lat["command"].append(it.log_time_ns - m.stamp_ns)
        elif isinstance(m, RobotState):
            if m.stamp_ns >= skip:
                lat["state"].append(it.log_time_ns - m.stamp_ns)
        elif isinstance(m, GroundTruth) and m.stamp_ns >= skip:
            lat["truth"].append(it.log_time_ns - m.stamp_ns)
    out = RunFidelity(profile="", delay_ms=math.nan)
    out.links = {k: Dist.of(v) for k, v in lat.items()}
    truth = [(it.message.stamp_ns, it.log_time_ns) for it in rec
             if isinstance(it.message, GroundTruth) and it.message.stamp_ns >= skip]
    if len(truth) > 1 and truth[-1][1] > truth[0][1]:
        out.keep_up = (truth[-1][0] - truth[0][0]) / (truth[-1][1] - truth[0][1])
    if off_grid:
        out.notes.append(f"{off_grid} wrench samples published off their scheduled delivery "
                         "instant (a late sensor timer coalesced deliveries)")
    for name, st in _stats_last(rec).items():
        if name in SERVICES:
            out.services[name] = dict(st.values)
    plant = out.services.get("plant", {})
    if "overruns" in plant and s.duration_s > 0:
        out.overrun_share = plant["overruns"] / (s.duration_s * 1e9 / step_ns)
    if rec.truncated:
        out.notes.append(f"recording truncated: {rec.tail_error}")
    return out


def run_case(profile: str, delay_ms: float, duration_s: float, out: Path,
             policy: str = "default", layout: str = "separate",
             overrides: Sequence[str] = ()) -> RunFidelity:
    """One realtime run of ``profile`` with every link at ``delay_ms``; analysed.

    layout: ``separate`` (a process per service, ``forcehil run``'s default) or
    ``shared`` (``--shared-emulator``: plant, sensor and robot server in one process).

    policy: ``rt`` sets FORCEHIL_RT=1 (SCHED_FIFO, mlockall and affinity even on two
    CPUs); ``nort`` sets FORCEHIL_NO_RT=1 (none of it); ``default`` sets neither (what
    ``forcehil run`` does: FIFO only with more than two CPUs).

    overrides: more ``--set`` strings for the scenario (e.g. ``plant=mujoco``).
    """
    from services.launch import RunFailed, run_scenario

    os.environ.pop("FORCEHIL_NO_RT", None)
    os.environ.pop("FORCEHIL_RT", None)
    if policy == "nort":
        os.environ["FORCEHIL_NO_RT"] = "1"
    elif policy == "rt":
        os.environ["FORCEHIL_RT"] = "1"

    s = load_profile(profile, [*delay_overrides(delay_ms), *overrides,
                               f"rig=rt{os.getpid()}{profile.replace('_', '')}{int(delay_ms)}"],
                     duration_s=duration_s)
    d = out / f"{profile}_{delay_ms:g}ms_{policy}_{layout}"
    label = f"{profile} {policy} {layout}"
    load0 = os.getloadavg()[0]
    try:
        m = run_scenario(s, "realtime", d, quiet=True, shared=layout == "shared")
    except RunFailed as exc:
        r = RunFidelity(profile, delay_ms, notes=[f"run failed: {str(exc)[:300]}"])
        r.profile = label
        return r
    r = analyse_recording(d / "recording.mcap", s)
    r.profile, r.delay_ms = label, delay_ms
    r.rtf = float(m.get("rtf") or math.nan)
    r.loadavg = max(load0, os.getloadavg()[0])
    return r


def run(duration_s: float = 10.0, delays: Sequence[float] = (1.0, 5.0, 50.0),
        profiles: Sequence[str] = PROFILES, out: Path | None = None,
        policies: Sequence[str] = ("default",),
        layouts: Sequence[str] = ("separate",),
        overrides: Sequence[str] = ()) -> list[RunFidelity]:
    """Every (profile, delay, policy, layout) case, one after the other (never two rigs at
    once); the policies and layouts of one case alternate, so they see the same machine."""
    base = out if out is not None else Path(tempfile.mkdtemp(prefix="bench_realtime_"))
    return [run_case(p, d, duration_s, base, pol, lay, overrides) for p in profiles for d in delays
            for pol in policies for lay in layouts]


def _ms(x: float) -> str:
    return "–" if math.isnan(x) else f"{x / MS:.3f}"


def _flag(p99: float) -> str:
    return "" if math.isnan(p99) else (" ok" if p99 <= TARGET_P99_NS else " MISS")


def format_tables(results: Sequence[RunFidelity]) -> str:
    """Markdown tables: services, then links (ms; target p99 <= 0.5 ms)."""
    lines = ["### Services (ms): timer lateness and period deviation |achieved - nominal|",
             "",
             "| profile | links | service | late p50 | late p99 | late max | "
             "period dev p50 | dev p99 | dev max | overruns |",
             "|---|---:|---|---:|---:|---:|---:|---:|---:|---:|"]
    for r in results:
        for name in SERVICES:
            v = r.services.get(name)
            if v is None or "lateness_p99_ns" not in v:
                continue  # the controller in these profiles has no timer

            def g(k: str, v: dict[str, float] = v) -> float:
                return v.get(k, math.nan)

            lines.append(
                f"| {r.profile} | {r.delay_ms:g} | {name} | {_ms(g('lateness_p50_ns'))}"
                f" | {_ms(g('lateness_p99_ns'))}{_flag(g('lateness_p99_ns'))}"
                f" | {_ms(g('lateness_max_ns'))} | {_ms(g('period_dev_p50_ns'))}"
                f" | {_ms(g('period_dev_p99_ns'))} | {_ms(g('period_max_dev_ns'))}"
                f" | {int(g('overruns'))} |")
    lines += ["", "### Links (ms): realised - configured latency, arrival at the recorder",
              "",
              "| profile | configured | link | n | p50 | p99 | max |",
              "|---|---:|---|---:|---:|---:|---:|"]
    for r in results:
        for name in (*LINK_NAMES, "truth"):
            d = r.links.get(name)
            if d is None or d.n == 0:
                continue
            label = {"command": "command (hop)", "truth": "truth (no link)"}.get(name, name)
            conf = "–" if name == "truth" else f"{r.delay_ms:g}"
            lines.append(f"| {r.profile} | {conf} | {label} | {d.n} | {_ms(d.p50_ns)} | "
                         f"{_ms(d.p99_ns)}{_flag(d.p99_ns)} | {_ms(d.max_ns)} |")
    lines += ["", "| profile | links | rtf (with start-up) | kept up (sim / wall span) | "
              "plant overruns / steps | load avg (1 min) | notes |",
              "|---|---:|---:|---:|---:|---:|---|"]
    for r in results:
        lines.append(f"| {r.profile} | {r.delay_ms:g} | {r.rtf:.3f} | {r.keep_up:.4f} | "
                     f"{100 * r.overrun_share:.2f} % | {r.loadavg:.2f} | "
                     f"{'; '.join(r.notes) or ''} |")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    ap.add_argument("--duration", type=float, default=10.0, help="seconds per run")
    ap.add_argument("--delays", default="1,5,50",
                    help="configured link delays, ms (1 = the one-step floor)")
    ap.add_argument("--profiles", default=",".join(PROFILES))
    ap.add_argument("--out", type=Path, default=None)
    ap.add_argument("--policies", default="default",
                    help="default (forcehil run's), rt (FORCEHIL_RT=1: SCHED_FIFO even on two "
                    "CPUs) and/or nort (FORCEHIL_NO_RT=1), comma-separated; they alternate")
    ap.add_argument("--layouts", default="separate",
                    help="separate (a process per service) and/or shared (--shared-emulator: "
                    "the emulated hardware in one process), comma-separated; they alternate")
    ap.add_argument("--set", action="append", default=[], metavar="PATH=VALUE",
                    help="override a scenario value in every run (e.g. plant=mujoco); repeatable")
    a = ap.parse_args(argv)
    delays = [float(x) for x in a.delays.split(",") if x]
    profiles = [p for p in a.profiles.split(",") if p]
    print(f"# realtime fidelity: nproc {os.cpu_count()}, {_cpu_model()}, "
          f"{a.duration:g} s per run", flush=True)
    policies = [p for p in a.policies.split(",") if p in ("default", "rt", "nort")] or ["default"]
    layouts = [x for x in a.layouts.split(",") if x in ("separate", "shared")] or ["separate"]
    res = run(a.duration, delays, profiles, a.out, policies, layouts, a.set)
    print(format_tables(res))
    return 0


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return "unknown CPU"


if __name__ == "__main__":
    sys.exit(main())
