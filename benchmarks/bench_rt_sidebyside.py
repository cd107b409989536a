"""Realtime runs of two trees side by side, interleaved, one table (issue 27).

    .venv/bin/python benchmarks/bench_rt_sidebyside.py --trees base=/tmp/base,new=. \\
        [--cases shared,separate,controller] [--duration 60] [--rounds 1] \\
        [--policy rt|default] [--out DIR]

Each case is ``forcehil run default --runtime realtime --duration D`` run from each
tree in turn (``python -m services.apps.cli`` with the tree first on ``PYTHONPATH``,
this interpreter's environment), so both see the same machine; cases:

- ``shared``: ``--shared-emulator``, the built-in controller;
- ``separate``: a process per service;
- ``controller``: ``--shared-emulator --controller`` the built-in law in a process of
  its own (the tree's ``tests/support/controllers/builtin_law.py``), at the default
  priority; ``controller_fifo``: the same started under ``chrt -f 40`` (the built-in
  controller's SCHED_FIFO priority).

``--policy rt`` sets ``FORCEHIL_RT=1`` (SCHED_FIFO for the rig's processes).

Per run: timer lateness p99 (plant / sensor / robot) and the worst max (each service's
last ``ServiceStats``), realised - configured link latency p99 at the recorder
(``bench_realtime.analyse_recording``), kept up, the controller's commands and the
wrench samples, what the swapped controller process got from the OS (CPU time and
time waiting on a run queue, ``/proc/<pid>/schedstat``, sampled every 0.5 s), the
sender's figures where the tree has one (``tx.*``: the longest put, puts held over
1 ms, overflow), the bare loop beside the run (``machine_probe`` p99) and the load
average at the start and the end.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(HERE.parent))

import bench_realtime  # noqa: E402

from protocol import VelocityCommand, WrenchSample  # noqa: E402
from services.config.scenario import load_scenario  # noqa: E402
from services.recorder.mcap_writer import read_recording  # noqa: E402

__all__ = ["CASES", "RunRow", "main", "run_one"]

CASES: tuple[str, ...] = ("shared", "separate", "controller", "controller_fifo")
MS = 1e6


@dataclass
class RunRow:
    case: str
    tree: str
    p99_ms: dict[str, float] = field(default_factory=dict)
    max_ms: float = math.nan
    links_ms: dict[str, float] = field(default_factory=dict)
    keep_up: float = math.nan
    commands: int = 0
    samples: int = 0
    ctl_cpu_s: float = math.nan
    ctl_runq_s: float = math.nan
    tx: dict[str, float] = field(default_factory=dict)
    probe_p99_ms: float = math.nan
    load: tuple[float, float] = (math.nan, math.nan)
    note: str = ""


def _descendants(root: int) -> list[int]:
    """PIDs under ``root`` (from /proc's parent links)."""
    parent: dict[int, int] = {}
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                with open(f"/proc/{d}/stat", encoding="ascii", errors="replace") as f:
                    parent[int(d)] = int(f.read().rsplit(")", 1)[1].split()[1])
            except (OSError, ValueError, IndexError):
                continue
    out, todo = [], [root]
    while todo:
        p = todo.pop()
        kids = [c for c, pp in parent.items() if pp == p]
        out += kids
        todo += kids
    return out


def _sample_controller(root: int, stop: threading.Event, got: dict[int, tuple[int, int]]
                       ) -> None:
    """Every 0.5 s: (cpu ns, run-queue wait ns) of each descendant running builtin_law.py,
    summed over its threads (``/proc/<pid>/task/*/schedstat``)."""
    while not stop.wait(0.5):
        for pid in _descendants(root):
            try:
                with open(f"/proc/{pid}/cmdline", "rb") as f:
                    if b"builtin_law.py" not in f.read():
                        continue
                cpu = runq = 0
                for tid in os.listdir(f"/proc/{pid}/task"):
                    with open(f"/proc/{pid}/task/{tid}/schedstat", encoding="ascii") as f:
                        a, b, _ = f.read().split()
                    cpu, runq = cpu + int(a), runq + int(b)
                got[pid] = (cpu, runq)
            except (OSError, ValueError):
                continue


def run_one(tree: Path, label: str, case: str, duration_s: float, out: Path, policy: str
            ) -> RunRow:
    """One realtime run of the default scenario from ``tree``; analysed."""
    d = out / f"{case}_{label}_{int(time.time())}"
    rig = f"sbs{os.getpid()}{label}{case.replace('_', '')}"
    cmd = [sys.executable, "-m", "services.apps.cli", "run", "default", "--runtime", "realtime",
           "--duration", f"{duration_s:g}", "--out", str(d), "--rig", rig, "--quiet"]
    if case != "separate":
        cmd.append("--shared-emulator")
    if case.startswith("controller"):
        law = f"{sys.executable} {tree / 'tests/support/controllers/builtin_law.py'}"
        cmd += ["--controller", ("chrt -f 40 " + law) if case == "controller_fifo" else law]
    env = {k: v for k, v in os.environ.items() if k not in ("FORCEHIL_RT", "FORCEHIL_NO_RT")}
    env["PYTHONPATH"] = str(tree)
    if policy == "rt":
        env["FORCEHIL_RT"] = "1"
    row = RunRow(case, label)
    l0 = os.getloadavg()[0]
    proc = subprocess.Popen(cmd, cwd=tree, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    stop, got = threading.Event(), {}
    th = threading.Thread(target=_sample_controller, args=(proc.pid, stop, got), daemon=True)
    th.start()
    try:
        _, err = proc.communicate(timeout=duration_s * 4 + 300)
    finally:
        stop.set()
        th.join(5)
        if proc.poll() is None:
            proc.kill()
            proc.wait(30)
    row.load = (l0, os.getloadavg()[0])
    if proc.returncode not in (0, 1):
        row.note = f"exit {proc.returncode}: {err.strip().splitlines()[-1:]}"
    if got:
        cpu, runq = max(got.values())
        row.ctl_cpu_s, row.ctl_runq_s = cpu / 1e9, runq / 1e9
    rec_path = d / "recording.mcap"
    if not rec_path.exists():
        row.note = row.note or "no recording"
        return row
    s = load_scenario("default", [f"rig={rig}"], duration_s=duration_s)
    r = bench_realtime.analyse_recording(rec_path, s)
    for n in ("plant", "ft_sensor", "robot_server"):
        v = r.services.get(n, {})
        row.p99_ms[n] = v.get("lateness_p99_ns", math.nan) / MS
        row.max_ms = max(row.max_ms, v.get("lateness_max_ns", math.nan) / MS) \
            if not math.isnan(row.max_ms) else v.get("lateness_max_ns", math.nan) / MS
        for k, x in v.items():
            if k.startswith("tx.") and (k not in row.tx or x > row.tx[k]):
                row.tx[k] = x
    row.links_ms = {n: r.links[n].p99_ns / MS for n in ("sensor", "state", "command")
                    if n in r.links and r.links[n].n}
    row.keep_up = r.keep_up
    rec = read_recording(rec_path, types=(VelocityCommand, WrenchSample))
    row.commands = sum(1 for it in rec if isinstance(it.message, VelocityCommand)
                       and it.message.source != "robot_server")
    row.samples = sum(1 for it in rec if isinstance(it.message, WrenchSample))
    try:
        m = json.loads((d / "metrics.json").read_text())
        row.probe_p99_ms = float((m.get("machine_probe") or {}).get("p99_ns", math.nan)) / MS
    except (OSError, ValueError, TypeError):
        pass
    return row


def _f(x: float, nd: int = 2) -> str:
    return "–" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.{nd}f}"


def format_rows(rows: Sequence[RunRow]) -> str:
    lines = ["| case | tree | timer p99 plant / sensor / robot ms | max ms | link p99 sensor / "
             "state / command ms | kept up | commands / samples | controller CPU / run queue s"
             " | longest put ms, puts > 1 ms, overflow | bare loop p99 ms | load start-end |"
             " note |",
             "|---|---|---|---:|---|---:|---|---|---|---:|---|---|"]
    for r in rows:
        p = " / ".join(_f(r.p99_ms.get(n, math.nan)) for n in ("plant", "ft_sensor",
                                                              "robot_server"))
        lk = " / ".join(_f(r.links_ms.get(n, math.nan)) for n in ("sensor", "state", "command"))
        tx = (f"{_f(r.tx.get('tx.put_max_ns', math.nan) / MS, 1)}, "
              f"{r.tx.get('tx.blocked', 0):.0f}, {r.tx.get('tx.overflow', 0):.0f}"
              if r.tx else "– (puts on the loop)")
        ctl = f"{_f(r.ctl_cpu_s)} / {_f(r.ctl_runq_s)}" if not math.isnan(r.ctl_cpu_s) else "–"
        lines.append(f"| {r.case} | {r.tree} | {p} | {_f(r.max_ms, 1)} | {lk} | "
                     f"{_f(r.keep_up, 3)} | {r.commands} / {r.samples} | {ctl} | {tx} | "
                     f"{_f(r.probe_p99_ms)} | {r.load[0]:.1f}-{r.load[1]:.1f} | {r.note} |")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("--trees", required=True, help="label=path,label=path (run in turn)")
    ap.add_argument("--cases", default="shared,separate,controller")
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--rounds", type=int, default=1)
    ap.add_argument("--policy", choices=("rt", "default"), default="rt")
    ap.add_argument("--out", type=Path, default=None)
    a = ap.parse_args(argv)
    trees = [(lab, Path(p).resolve()) for lab, _, p in
             (t.partition("=") for t in a.trees.split(",") if t)]
    cases = [c for c in a.cases.split(",") if c]
    bad = set(cases) - set(CASES)
    if bad:
        ap.error(f"--cases: {sorted(bad)} not among {list(CASES)}")
    out = a.out or Path(tempfile.mkdtemp(prefix="rt_sbs_"))
    out.mkdir(parents=True, exist_ok=True)
    print(f"# {len(trees)} trees x {len(cases)} cases x {a.rounds} rounds, {a.duration:g} s, "
          f"policy {a.policy}, nproc {os.cpu_count()}, out {out}", flush=True)
    rows: list[RunRow] = []
    for _ in range(max(1, a.rounds)):
        for case in cases:
            for i, (lab, tree) in enumerate(trees):
                # interleaved, and the order swapped every case: neither tree always first
                lab, tree = trees[(i + len(rows) // len(trees)) % len(trees)]
                r = run_one(tree, lab, case, a.duration, out, a.policy)
                rows.append(r)
                print(format_rows([r]).splitlines()[-1], flush=True)
    print()
    print(format_rows(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
