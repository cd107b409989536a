"""Runtime benchmark: rounds/s and real-time factor of lockstep and inprocess, realtime periods.

    .venv/bin/python benchmarks/bench_runtime.py [--seconds 3] [--repeats 3]

Toy cores from tests/runtime (same traffic patterns as the real ones). Prints
medians of ``--repeats`` runs, side by side. Figures, not assertions.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, ".."))

from services.runtime.inprocess import run_inprocess  # noqa: E402
from services.runtime.zenoh_session import (  # noqa: E402
    ZenohOptions,
    free_tcp_endpoint,
    open_session,
)
from tests.support.harness import Recorder, host_command, start_hosts  # noqa: E402
from tests.support.toy_rig import ENV, run_lockstep_rig, toy_kwargs  # noqa: E402
from tests.support.toycores import MS, ToyPlant, toy_set  # noqa: E402

__all__ = ["main"]


def plant_alone(sim_s: float) -> float:
    p = ToyPlant()
    p.start(0)
    n = int(sim_s * 1000)
    t = time.perf_counter()
    for k in range(1, n + 1):
        p.on_timer(k * MS)
    return sim_s / (time.perf_counter() - t)


def inprocess_rtf(robot_ms: int, sensor_ms: int, sim_s: float) -> float:
    t = time.perf_counter()
    run_inprocess(toy_set(robot_ms, sensor_ms), int(sim_s * 1e9))
    return sim_s / (time.perf_counter() - t)


def lockstep(robot_ms: int, sensor_ms: int, sim_s: float, i: int) -> tuple[float, float]:
    run = run_lockstep_rig(f"bench{os.getpid()}_{robot_ms}_{i}", robot_ms, sensor_ms,
                           int(sim_s * 1e9))
    return run.summary.passes / run.summary.wall_s, sim_s / run.summary.wall_s


def realtime(sim_s: float, i: int) -> dict[str, dict[str, float]]:
    rig = f"benchrt{os.getpid()}_{i}"
    ep = free_tcp_endpoint()
    t0 = time.monotonic_ns() + 1_500 * MS
    cmds = {c.name: host_command("tests.support.toycores:make",
                                 {"service": c.name, **toy_kwargs(c.name, 8, 50)}, rig,
                                 "realtime",
                                 ZenohOptions(connect=(ep,), listen=(free_tcp_endpoint(),)),
                                 ["--t0-ns", str(t0), "--until-ns", str(int(sim_s * 1e9))])
            for c in toy_set()}
    with open_session(ZenohOptions(listen=(ep,))) as s:
        rec = Recorder(s, rig)
        with start_hosts(cmds, env=ENV) as procs:
            for p in procs.values():
                p.proc.wait(sim_s + 60)
        out = {k.rsplit("/", 1)[1]: v[-1].values  # type: ignore[attr-defined]
               for k, v in rec.by_key.items() if "/stats/" in k}
        rec.close()
    return out


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=3.0, help="simulated seconds per run")
    ap.add_argument("--repeats", type=int, default=3)
    a = ap.parse_args()
    med = statistics.median
    r = range(a.repeats)
    print(f"toy cores, {a.seconds} simulated s per run, median of {a.repeats}")
    pa = med(plant_alone(a.seconds * 3) for _ in r)
    print(f"plant stepping alone           rtf {pa:8.1f}")
    for label, rm, sm in (("UR5-like   (8 ms / 50 ms)", 8, 50), ("Xmate-like (1 ms / 4 ms)", 1, 4)):
        ip = med(inprocess_rtf(rm, sm, a.seconds * 3) for _ in r)
        res = [lockstep(rm, sm, a.seconds, i) for i in r]
        print(f"{label}  inprocess rtf {ip:8.1f} ({100 * ip / pa:.0f}% of plant alone) | "
              f"lockstep rounds/s {med(x[0] for x in res):7.0f}  rtf {med(x[1] for x in res):6.2f}")
    rts = [realtime(max(2.0, a.seconds), i) for i in r]
    for name in ("plant", "robot_server", "ft_sensor"):
        vals = [x[name] for x in rts if name in x]
        if not vals:
            print(f"realtime {name}: no stats")
            continue

        def m(k: str, vals: list[dict[str, float]] = vals) -> float:
            return med(v.get(k, float("nan")) for v in vals) / 1e3

        print(f"realtime {name:13s} period p50 {m('period_p50_ns'):8.1f} us  "
              f"p99 {m('period_p99_ns'):8.1f} us  lateness p99 {m('lateness_p99_ns'):7.1f} us  "
              f"max dev {m('period_max_dev_ns'):8.1f} us")
    return 0


if __name__ == "__main__":
    sys.exit(main())
