"""Lockstep speed on real scenarios: real-time factor, instants/s and ticks/s.

    .venv/bin/python benchmarks/bench_lockstep.py [--repeats 3] [--seconds 10]
        [--modes hosted,external,recproc,separate,inprocess]
        [--baseline /path/to/other/checkout]
        [--only default-spring1d,...]

Each run is ``run_scenario(...)`` in a fresh interpreter (the same supervisor,
hosts and recorder as ``forcehil run``). Modes, interleaved in every repetition so
they see the same machine load: ``hosted`` = lockstep as ``forcehil run`` does it
(plant, ft_sensor, robot_server beside the clock master, which also records;
the controller remote), ``external`` = hosted with the built-in law in an external
process that speaks only the wire (the swapped-controller path), ``recproc`` =
hosted with ``--recorder-process`` (the recorder remote, every message on Zenoh),
``separate`` =
``--separate-processes`` (one process per service), and
``inprocess`` = the in-process runtime with the MCAP recorder (the ceiling a
lockstep run approaches; its wall time is ``run_inprocess`` alone). Lockstep wall
time is the clock master's own ``wall_s`` (round 0 to the stop tick: process
start-up excluded). With ``--baseline`` every case is also run with ``PYTHONPATH``
set to that checkout. Prints medians and each mode's rtf as a ratio of the
in-process one; figures, not assertions.

Columns: rtf = simulated s / wall s; /ip = rtf / the in-process rtf; wait =
share of the master's wall time spent waiting for remote participants (hosted
mode); inst/s and hops/s (``ClockTick`` messages
sent, one per pass with a remote participant) per wall second; act/i =
participant activations per instant; then per host (plant, sensor, robot,
controller) rounds and the p50 wait / busy per round in ms, from the hosts' final
``ServiceStats``.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from typing import Any

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)

__all__ = ["CASES", "main"]

#: name -> (scenario, overrides)
CASES: dict[str, tuple[str, list[str]]] = {
    "default-spring1d": ("default", ["plant=spring1d"]),
    "default-pybullet": ("default", []),
    "group3_flat": ("group3_flat", []),
}
HOSTS = ("plant", "ft_sensor", "robot_server", "controller")


MODES = ("hosted", "external", "recproc", "separate", "inprocess")
#: ``external``: hosted lockstep with the built-in law in a process that speaks only the
#: wire (tests/support/controllers/builtin_law.py), behind the ExternalController stand-in.
EXTERNAL_CMD = (f"{sys.executable} "
                f"{os.path.join(ROOT, 'tests', 'support', 'controllers', 'builtin_law.py')}")


def _worker(case: str, seconds: float, out: str, mode: str = "hosted") -> dict[str, Any]:
    """One run in this interpreter; returns its figures."""
    import time

    from services.config.scenario import load_scenario
    from services.launch import run_scenario
    from services.recorder.mcap_writer import read_recording
    from services.runtime import inprocess as ip
    from services.runtime import lockstep as ls

    captured: dict[str, Any] = {}
    name, overrides = CASES[case]
    s = load_scenario(name, overrides, duration_s=seconds)
    if mode == "inprocess":
        orig_ip = ip.run_inprocess

        def run_ip(*a: Any, **k: Any) -> Any:
            t0 = time.perf_counter()
            summ = orig_ip(*a, **k)
            captured["wall"] = time.perf_counter() - t0
            captured["summary"] = summ
            return summ

        import services.launch.run as launch_run

        launch_run.run_inprocess = run_ip  # type: ignore[assignment]
        run_scenario(s, "inprocess", out)
        summ = captured["summary"]
        wall = captured["wall"]
        return {"rtf": seconds / wall, "inst_s": summ.instants / wall, "ticks_s": 0.0,
                "act_inst": summ.activations / max(1, summ.instants),
                "inst_per_sim_s": summ.instants / seconds, "wall_s": wall, "remote_wait": 0.0,
                "hosts": {}}
    def capturing(orig: Any) -> Any:
        def run(self: Any) -> Any:
            s = orig(self)
            captured["summary"] = s
            return s
        return run

    # hosted with the built-in controller: HostedMaster; the other modes: ClockMaster
    ls.ClockMaster.run = capturing(ls.ClockMaster.run)  # type: ignore[method-assign]
    try:
        from services.runtime import hosted
    except ImportError:  # a --baseline tree from before HostedMaster
        pass
    else:
        hosted.HostedMaster.run = capturing(  # type: ignore[method-assign]
            hosted.HostedMaster.run)
    kw: dict[str, Any] = {"recorder_process": True} if mode == "recproc" else {}
    run_scenario(s, "lockstep", out, separate=mode == "separate",
                 controller_cmd=EXTERNAL_CMD if mode == "external" else None, **kw)
    summ = captured["summary"]
    stats: dict[str, dict[str, float]] = {}
    from protocol import ServiceStats

    for m in read_recording(os.path.join(out, "recording.mcap"), types=[ServiceStats]):
        msg = m.message
        if isinstance(msg, ServiceStats) and msg.source in HOSTS:
            stats[msg.source] = dict(msg.values)  # the last one wins: the final figures
    wall = summ.wall_s
    return {
        "rtf": seconds / wall,
        "inst_s": summ.instants / wall,
        "ticks_s": summ.ticks_sent / wall,
        "act_inst": summ.ticked / max(1, summ.instants),
        "inst_per_sim_s": summ.instants / seconds,
        "wall_s": wall,
        "remote_wait": summ.remote_wait_s / wall,
        "hosts": {h: {"rounds": v.get("rounds", 0.0),
                      "wait_ms": v.get("wait_p50_ns", 0.0) / 1e6,
                      "busy_ms": v.get("busy_p50_ns", 0.0) / 1e6}
                  for h, v in stats.items()},
    }


def _run(case: str, seconds: float, tree: str | None, mode: str) -> dict[str, Any]:
    env = dict(os.environ)
    if tree:
        env["PYTHONPATH"] = tree + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH")
                                    else "")
    with tempfile.TemporaryDirectory(prefix="bench_ls_") as out:
        p = subprocess.run(
            [sys.executable, os.path.abspath(__file__), "--worker", case,
             "--seconds", str(seconds), "--out", out, "--mode", mode],
            env=env, cwd=tree or ROOT, capture_output=True, text=True, timeout=3600)
        if p.returncode != 0:
            raise RuntimeError(f"{case} ({tree or 'this tree'}) failed:\n{p.stderr[-3000:]}")
        return dict(json.loads(p.stdout.strip().splitlines()[-1]))


def _median(runs: list[dict[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {k: statistics.median(r[k] for r in runs)
                           for k in ("rtf", "inst_s", "ticks_s", "act_inst", "inst_per_sim_s",
                                     "remote_wait")}
    out["hosts"] = {h: {f: statistics.median(r["hosts"].get(h, {}).get(f, 0.0) for r in runs)
                        for f in ("rounds", "wait_ms", "busy_ms")} for h in HOSTS}
    return out


def _row(label: str, m: dict[str, Any]) -> str:
    hs = m["hosts"]
    hosts = "  ".join(
        f"{hs[h]['rounds']:6.0f} {hs[h]['wait_ms']:5.2f}/{hs[h]['busy_ms']:5.2f}" for h in HOSTS)
    return (f"{label:38s} {m['rtf']:6.2f} {m['inst_s']:7.0f} {m['ticks_s']:7.0f} "
            f"{m['act_inst']:5.2f} {m['inst_per_sim_s']:6.0f} {m.get('ratio', 1.0):5.2f} "
            f"{m['remote_wait']:5.2f}  {hosts}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--seconds", type=float, default=10.0, help="simulated seconds per run")
    ap.add_argument("--baseline", default=None, help="another checkout to compare against")
    ap.add_argument("--only", default=",".join(CASES), help="comma-separated cases")
    ap.add_argument("--modes", default=",".join(MODES),
                    help=f"comma-separated, from {','.join(MODES)}")
    ap.add_argument("--worker", default=None, help=argparse.SUPPRESS)
    ap.add_argument("--mode", default="hosted", choices=MODES, help=argparse.SUPPRESS)
    ap.add_argument("--out", default=None, help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.worker:
        print(json.dumps(_worker(a.worker, a.seconds, a.out, a.mode)))
        return 0
    modes = [m for m in a.modes.split(",") if m]
    bad = [m for m in modes if m not in MODES]
    if bad:
        ap.error(f"--modes: unknown {bad}; choose from {list(MODES)}")
    trees: list[tuple[str, str | None]] = [("this tree", None)]
    if a.baseline:
        trees.insert(0, ("baseline", os.path.abspath(a.baseline)))
    print(f"load average {os.getloadavg()[0]:.2f}, nproc {os.cpu_count()}")
    print(f"{'case':38s} {'rtf':>6s} {'inst/s':>7s} {'hops/s':>7s} {'act/i':>5s} "
          f"{'i/simS':>6s} {'/ip':>5s} {'wait':>5s}  "
          + "  ".join(f"{h[:12]:>18s}" for h in HOSTS))
    print(f"{'':38s} {'':6s} {'':7s} {'':7s} {'':5s} {'':6s} {'':5s} {'':5s}  "
          + "  ".join(f"{'rounds wait/busy':>18s}" for _ in HOSTS))
    for case in a.only.split(","):
        runs: dict[tuple[str, str], list[dict[str, Any]]] = {
            (label, mode): [] for label, _ in trees for mode in modes}
        for _ in range(a.repeats):
            for label, tree in trees:  # alternate: every variant sees the same load
                for mode in modes:
                    runs[(label, mode)].append(_run(case, a.seconds, tree, mode))
        for label, _ in trees:
            med = {mode: _median(runs[(label, mode)]) for mode in modes}
            ref = med.get("inprocess")
            for mode in modes:
                if ref is not None:
                    med[mode]["ratio"] = med[mode]["rtf"] / ref["rtf"]
                print(_row(f"{case} {mode} [{label}]", med[mode]), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
