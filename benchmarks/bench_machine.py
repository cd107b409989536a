"""What this machine allows right now: a bare sleep-then-spin loop against 1 ms deadlines.

The loop is what a realtime host does between its timers and nothing else
(``services/runtime/machine_probe.py``): its lateness is the floor under any realtime
service's here, at this moment. Compare a rig's ``forcehil bench --what realtime``
figures against it: far above it is the rig's own doing, near it is the machine.

    .venv/bin/python benchmarks/bench_machine.py [--duration S] [--periods-ms 1,10] \\
        [--speed-s S]

``--speed-s`` (default 20, 0: none) adds the CPU's speed as a thread sees it: fixed work
per 200 ms of its own CPU time, window after window (``machine_probe.cpu_speed``). A
spread well above 1 is a host that runs this vCPU slower at times without counting it
as steal; a rig's step then costs that much more.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from services.runtime.machine_probe import ProbeResult, SpeedResult, bare_loop, cpu_speed

__all__ = ["format_tables", "main", "run"]


def run(duration_s: float = 10.0, periods_ms: Sequence[float] = (1.0, 10.0)) -> list[ProbeResult]:
    """The bare loop for ``duration_s`` at each period, one after the other."""
    return [bare_loop(duration_s, round(p * 1e6)) for p in periods_ms]


def format_tables(results: Sequence[ProbeResult]) -> str:
    lines = ["### A bare sleep-then-spin loop (ms): lateness against its deadlines", "",
             "| period | deadlines | missed | late p50 | late p99 | late max | load avg (1 min) "
             "| CPU stolen by the hypervisor |",
             "|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for r in results:
        lines.append(f"| {r.period_ns / 1e6:g} | {r.n} | {r.missed} | {r.p50_ns / 1e6:.3f} | "
                     f"{r.p99_ns / 1e6:.3f} | {r.max_ns / 1e6:.3f} | {r.load_avg_1min:.2f} | "
                     f"{100 * r.steal_share:.1f} % |")
    return "\n".join(lines)


def format_speed(r: SpeedResult) -> str:
    return "\n".join([
        f"### The CPU's speed as one thread sees it: kernels per {r.window_ns / 1e6:g} ms of "
        "its CPU time", "",
        "| windows | min | p10 | median | max | max / min |", "|---:|---:|---:|---:|---:|---:|",
        f"| {r.windows} | {r.min:.0f} | {r.p10:.0f} | {r.median:.0f} | {r.max:.0f} | "
        f"{r.spread:.2f} |"])


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    ap.add_argument("--duration", type=float, default=10.0, help="seconds per period")
    ap.add_argument("--periods-ms", default="1,10")
    ap.add_argument("--speed-s", type=float, default=20.0,
                    help="seconds of the CPU speed probe (0: none)")
    a = ap.parse_args(argv)
    periods = [float(x) for x in a.periods_ms.split(",") if x]
    print(format_tables(run(a.duration, periods)))
    if a.speed_s > 0:
        print()
        print(format_speed(cpu_speed(a.speed_s)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
