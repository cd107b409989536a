"""What this machine allows right now: a bare sleep-then-spin loop against 1 ms deadlines.

The loop is what a realtime host does between its timers and nothing else
(``services/runtime/machine_probe.py``): its lateness is the floor under any realtime
service's here, at this moment. Compare a rig's ``forcehil bench --what realtime``
figures against it: far above it is the rig's own doing, near it is the machine.

    .venv/bin/python benchmarks/bench_machine.py [--duration S] [--periods-ms 1,10]
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from services.runtime.machine_probe import ProbeResult, bare_loop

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


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    ap.add_argument("--duration", type=float, default=10.0, help="seconds per period")
    ap.add_argument("--periods-ms", default="1,10")
    a = ap.parse_args(argv)
    periods = [float(x) for x in a.periods_ms.split(",") if x]
    print(format_tables(run(a.duration, periods)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
