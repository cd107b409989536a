"""``forcehil bench``: run the benchmark scripts and print their tables.

``--what`` (repeatable) picks from plant | speed | transport | realtime | scale |
machine | targets (``machine``: a bare 1 ms loop's lateness, what this machine allows
now; default: transport and realtime, the quick timing figures); ``targets`` is
every row of issue 16's table in one sequence (about 20 minutes: it runs the paper
and a suite). Each benchmark is a
script in ``benchmarks/`` that prints figures measured side by side in one run;
``plant`` and ``speed`` are run as scripts (subprocess, their own output), the other
three are imported and called so their tables are also written to ``--out``.
"""

from __future__ import annotations

import argparse
import importlib
import os
import subprocess
import sys
from pathlib import Path
from types import ModuleType

__all__ = ["BENCHES", "bench_command"]

BENCHES: tuple[str, ...] = ("plant", "speed", "transport", "realtime", "scale", "machine",
                             "targets")
REPO = Path(__file__).resolve().parents[2]
BENCH_DIR = REPO / "benchmarks"


def _module(name: str) -> ModuleType:
    # The scripts import their siblings by plain name (bench_scale -> bench_realtime).
    if str(BENCH_DIR) not in sys.path:
        sys.path.insert(0, str(BENCH_DIR))
    return importlib.import_module(f"bench_{name}")


def _machine() -> str:
    model = "unknown CPU"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"nproc {os.cpu_count()}, {model}, load avg {os.getloadavg()[0]:.2f}"


def _script(name: str) -> int:
    """Run ``benchmarks/bench_<name>.py`` as a script; its output goes to ours."""
    return subprocess.call([sys.executable, str(BENCH_DIR / f"bench_{name}.py")], cwd=str(REPO),
                           env={**os.environ, "PYTHONPATH": str(REPO)})


def bench_command(args: argparse.Namespace) -> int:
    what = list(args.what) or ["transport", "realtime"]
    unknown = [w for w in what if w not in BENCHES]
    if unknown:
        print(f"forcehil bench: unknown --what {unknown}; choose from {list(BENCHES)}",
              file=sys.stderr)
        return 2
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    print(f"# forcehil bench: {_machine()}", flush=True)
    status = 0
    for w in what:
        print(f"\n## {w}\n", flush=True)
        if w in ("plant", "speed", "targets"):
            rc = _script(w)
            if rc != 0:
                print(f"bench_{w}.py exited with status {rc}", file=sys.stderr)
                status = 1
            continue
        mod = _module(w)
        if w == "transport":
            table = mod.format_table(mod.run())
        elif w == "realtime":
            # Both layouts side by side: docs/BENCHMARKS.md quotes them together.
            table = mod.format_tables(mod.run(out=out / "realtime",
                                              layouts=("separate", "shared")))
        elif w == "machine":  # the bare loop, then the CPU's own speed over 20 s
            table = mod.format_tables(mod.run()) + "\n\n" + mod.format_speed(
                mod.cpu_speed(20.0))
        else:
            table = mod.format_tables(mod.run(out=out / "scale"))
        print(table, flush=True)
        (out / f"{w}.md").write_text(f"{_machine()}\n\n{table}\n", encoding="utf-8")
    return status
