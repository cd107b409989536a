"""What one round of ``ServiceStats`` costs a realtime loop, against the run's length.

A realtime host publishes its ``ServiceStats`` from its loop once a second; whatever
that costs, the loop's next timers wait for. This builds the UR5 ``default`` emulator
cores in a :class:`~services.runtime.realtime_group.RealtimeGroup` (a stand-in session
that only takes puts), feeds each member the timer samples of ``T`` seconds of run
(plant 1 kHz, robot server 125 Hz plus its deliveries, sensor 20 Hz), and times one
``publish_stats`` of every member: the stall a ``--shared-emulator`` loop takes at
second ``T`` (a separate process pays its own share). Run it from a tree's root
to measure that tree (issue 27: the tree before the fix sorted every sample so far):

    .venv/bin/python benchmarks/bench_rt_stats.py [--at 10,30,60] [--repeat 5]
"""

from __future__ import annotations

import argparse
import random
import statistics
import sys
import time
from collections.abc import Sequence
from typing import Any

from services.assembly import build_cores
from services.config.scenario import load_scenario
from services.runtime import HostOptions
from services.runtime.realtime_group import RealtimeGroup

__all__ = ["main", "stats_cost_ms"]

#: timer fires per second of run, per member (UR5 default)
RATES = {"plant": 1000, "robot_server": 250, "ft_sensor": 40}


class _Put:
    def put(self, payload: bytes) -> None:
        pass


class _Session:
    def declare_publisher(self, k: str, **_: Any) -> _Put:
        return _Put()


def stats_cost_ms(at_s: Sequence[int], repeat: int = 5, seed: int = 1) -> dict[int, float]:
    """Median wall ms of one publish_stats of every member, after ``T`` s of samples."""
    s = load_scenario("default", [], duration_s=max(at_s))
    cores = [c for c in build_cores(s, runtime="realtime") if c.name != "controller"]
    g = RealtimeGroup(cores, _Session(), HostOptions(rig="statscost",  # type: ignore[arg-type]
                                                     runtime="realtime"))
    rng = random.Random(seed)
    done = 0
    out: dict[int, float] = {}
    for t in sorted(at_s):
        for m in g.members:
            rate = RATES.get(m.name, 100)
            period = 1_000_000_000 // rate
            for k in range(done * rate, t * rate):
                m._record_fire(k * period, k * period + int(rng.expovariate(1 / 40_000)))
        done = t
        times = []
        for _ in range(repeat):
            t0 = time.perf_counter()
            for m in g.members:
                m.publish_stats()
            times.append((time.perf_counter() - t0) * 1e3)
        out[t] = statistics.median(times)
    return out


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    ap.add_argument("--at", default="10,30,60", help="seconds of run, comma-separated")
    ap.add_argument("--repeat", type=int, default=5)
    a = ap.parse_args(argv)
    res = stats_cost_ms([int(x) for x in a.at.split(",") if x], a.repeat)
    print("| seconds of run | one round of ServiceStats, 3 members (ms, median) |")
    print("|---:|---:|")
    for t, ms in res.items():
        print(f"| {t} | {ms:.2f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
