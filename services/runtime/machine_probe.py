"""What this machine allows right now: a bare loop's lateness against its deadlines.

The loop does what a realtime host does between its timers, and nothing else:
sleep until :data:`~services.runtime.realtime.SPIN_NS` before an absolute
deadline on ``CLOCK_MONOTONIC``, spin to it, note how late it got there. Its
lateness is the floor of any realtime service's on the same machine at the
same moment (scheduling, VM stalls, other load); a rig's lateness far above it
is the rig's own doing.

``forcehil bench --what machine`` runs it alone (1 kHz, like the plant); a
realtime run (``forcehil run --runtime realtime``) runs it beside the rig in a
process of its own at :data:`BESIDE_PERIOD_NS` (a lighter load than the rig's
own loops) and prints its figures with the rig's.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import time
from dataclasses import asdict, dataclass

__all__ = ["BESIDE_PERIOD_NS", "SPIN_NS", "ProbeResult", "SpeedResult", "bare_loop", "collect",
           "cpu_speed", "machine_line", "print_json", "read_steal_ns", "start_beside"]

#: The period of the probe that runs beside a realtime rig (10 ms: ~2 % of a core).
BESIDE_PERIOD_NS = 10_000_000
#: The hosts' spin before a deadline (``services.runtime.realtime.SPIN_NS``, equal by
#: test). Standard library only in this module: the probe beside a run loads this file
#: alone, not the runtime package (1.2 s of imports on a loaded machine, at the run's
#: start).
SPIN_NS = 200_000

_USER_HZ = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100


def read_steal_ns() -> int | None:
    """Time the hypervisor ran something else on this VM's CPUs (``steal`` in
    ``/proc/stat``), per CPU, ns; None where not provided. A thread that is neither
    running nor on a run queue while its wall clock moves was on a stolen CPU."""
    try:
        with open("/proc/stat", encoding="ascii") as f:
            fields = f.readline().split()
        n = os.cpu_count() or 1
        return int(fields[8]) * 1_000_000_000 // (_USER_HZ * n)
    except (OSError, ValueError, IndexError):
        return None


@dataclass(frozen=True)
class ProbeResult:
    """Lateness (actual - deadline, ns) of a bare sleep-then-spin loop."""

    period_ns: int
    n: int
    p50_ns: float
    p99_ns: float
    max_ns: float
    load_avg_1min: float
    #: share of the VM's CPU time the hypervisor gave to others meanwhile (NaN: unknown)
    steal_share: float = float("nan")
    #: deadlines skipped because the loop woke after them (each counts once in ``n``'s
    #: lateness, at the wake-up that missed it)
    missed: int = 0


def _pct(xs: list[int], q: float) -> float:
    s = sorted(xs)
    return float(s[min(len(s) - 1, max(0, round(q / 100.0 * (len(s) - 1))))]) if s else 0.0


def bare_loop(duration_s: float, period_ns: int = 1_000_000,
              spin_ns: int = SPIN_NS, end_ns: int | None = None) -> ProbeResult:
    """Run the bare loop for ``duration_s`` on deadlines ``k * period_ns`` (one it is too
    late for is skipped, so it ends on time however loaded the machine); ``end_ns``: stop
    at this CLOCK_MONOTONIC instant instead (a probe beside a run ends with the run,
    however long its interpreter took to start)."""
    if duration_s <= 0 or period_ns <= 0:
        raise ValueError("duration_s and period_ns must be > 0")
    late: list[int] = []
    steal0 = read_steal_ns()
    t0 = time.monotonic_ns()
    end = end_ns if end_ns is not None else t0 + round(duration_s * 1e9)
    k = 1
    while t0 + k * period_ns <= end:  # bounded by `end`: missed deadlines are skipped
        deadline = t0 + k * period_ns
        left = deadline - spin_ns - time.monotonic_ns()
        if left > 0:
            time.sleep(left / 1e9)
        while time.monotonic_ns() < deadline:  # the last spin_ns
            pass
        now = time.monotonic_ns()
        late.append(now - deadline)
        # The next deadline still ahead (a loop that overran skips the ones it missed).
        k = max(k + 1, (now - t0) // period_ns + 1)
    span = time.monotonic_ns() - t0
    steal1 = read_steal_ns()
    steal = (steal1 - steal0) / span if steal0 is not None and steal1 is not None else math.nan
    total = max(0, (end - t0) // period_ns)
    return ProbeResult(period_ns, len(late), _pct(late, 50), _pct(late, 99),
                       float(max(late, default=0)), os.getloadavg()[0], steal,
                       int(total - len(late)))


def start_beside(duration_s: float) -> subprocess.Popen[str]:
    """The probe in a process of its own for ``duration_s`` (its JSON on stdout)."""
    end = time.monotonic_ns() + round(duration_s * 1e9)
    code = ("import importlib.util as u; "
            f"s = u.spec_from_file_location('machine_probe', {__file__!r}); "
            "m = u.module_from_spec(s); import sys; sys.modules[s.name] = m; "
            "s.loader.exec_module(m); "
            f"m.print_json({float(duration_s)!r}, {BESIDE_PERIOD_NS}, {end})")
    return subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE,
                            stderr=subprocess.DEVNULL, text=True)


def collect(proc: subprocess.Popen[str], timeout_s: float = 10.0) -> ProbeResult | None:
    """The probe's result, or None if it failed or did not finish in ``timeout_s``."""
    try:
        out, _ = proc.communicate(timeout=timeout_s)
        return ProbeResult(**json.loads(out))
    except (subprocess.TimeoutExpired, ValueError, TypeError):
        proc.kill()
        proc.wait(timeout=5.0)
        return None


def machine_line(r: ProbeResult | dict[str, float]) -> str:
    """One line: what the machine allowed (for a run's warnings)."""
    d = asdict(r) if isinstance(r, ProbeResult) else r
    missed = f", {int(d['missed'])} missed" if d.get("missed") else ""
    steal = d.get("steal_share")
    stolen = (f", {100 * steal:.0f} % of the CPUs stolen by the hypervisor"
              if isinstance(steal, float) and math.isfinite(steal) else "")
    return (f"machine: a bare sleep-then-spin loop (every {d['period_ns'] / 1e6:g} ms, "
            f"{int(d['n'])} deadlines{missed}) was late by {d['p99_ns'] / 1e6:.3f} ms at p99, "
            f"max {d['max_ns'] / 1e6:.1f} ms (load avg {d['load_avg_1min']:.2f}{stolen})")


def print_json(duration_s: float, period_ns: int, end_ns: int | None = None) -> None:
    """The probe process's body: run the loop, print its result as one JSON line."""
    print(json.dumps(asdict(bare_loop(duration_s, period_ns, end_ns=end_ns))), flush=True)


@dataclass(frozen=True)
class SpeedResult:
    """How much fixed work one thread got done per ``window_ns`` of its own CPU time,
    window after window (kernels: a 2000-term integer sum each)."""

    window_ns: int
    windows: int
    min: float
    p10: float
    median: float
    max: float

    @property
    def spread(self) -> float:
        """Fastest window over the slowest: 1.0 on a machine whose CPU time is fixed work."""
        return self.max / self.min if self.min > 0 else math.inf


def cpu_speed(duration_s: float, window_ns: int = 200_000_000) -> SpeedResult:
    """The machine's speed as a thread sees it, over ``duration_s`` of wall time.

    Steal counts the time the hypervisor runs other guests instead of this one; it does
    not count a vCPU that runs, but slower (a busy sibling hyperthread on the host, a
    shared cache, the clock). Then the same work costs more CPU time. On this project's
    2-core VM, idle, one 40 s run of this gave 238-640 kernels per 200 ms of CPU time
    (a 2.7x spread, steal about 1 %): the rig's steps cost that much more at times, which
    no scheduling setting in the guest can give back (docs/BENCHMARKS.md, session 11).
    """
    out: list[int] = []
    end = time.monotonic() + duration_s
    while time.monotonic() < end or not out:  # bounded: duration_s, at least one window
        c0 = time.thread_time_ns()
        n = 0
        while time.thread_time_ns() - c0 < window_ns:
            x = 0
            for i in range(2000):
                x += i * i
            n += 1
        out.append(n)
    out.sort()
    return SpeedResult(window_ns, len(out), float(out[0]), float(out[len(out) // 10]),
                       float(out[len(out) // 2]), float(out[-1]))
