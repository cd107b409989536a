"""Where a realtime run's time went: each service's lateness per 1 s window, beside the
loop's phases in that window, and its stall events by the phase that dominated them.

    .venv/bin/python benchmarks/rt_timeline.py out/default/recording.mcap [--every N]

Phases (services/runtime/looptrace.py): wall ms per window; ``off`` is wall minus the
loop thread's CPU time (ready but not running, or blocked: GIL, a held put); ``runq``
is the part spent on the OS run queue (``/proc/thread-self/schedstat``).
"""

from __future__ import annotations

import argparse
import sys
from collections import Counter
from collections.abc import Sequence
from pathlib import Path

from protocol import Event, ServiceStats
from services.recorder.mcap_writer import read_recording
from services.recorder.timing_plot import timing_series
from services.runtime.looptrace import NOT_PHASES

__all__ = ["dominant_phase", "format_timeline", "main"]

SHOWN = ("stats", "put", "step", "deliveries", "encode", "spin", "wait", "loop", "gc")


def dominant_phase(ev: Event) -> str:
    """The phase with the most wall time since the late timer's previous one."""
    walls = {k[:-3]: v for k, v in ev.values.items()
             if k.endswith("_ns") and not k.endswith("_offcpu_ns") and k not in NOT_PHASES
             and not k.startswith("wait")}
    return max(walls, key=lambda k: walls[k]) if walls else "?"


def format_timeline(path: Path, every: int = 1) -> str:
    rec = read_recording(path, types=(ServiceStats, Event))
    lines = []
    for name, s in sorted(timing_series(rec).items()):
        lines += [f"## {name}: {len(s.t_s)} windows, {len(s.stalls)} stall events", "",
                  "| t s | late p99 | late max | " + " | ".join(SHOWN) + " | off (non-wait) "
                  "| runq | steal | callbacks ms |",
                  "|" + "---:|" * (len(SHOWN) + 7)]
        for i in range(0, len(s.t_s), max(1, every)):
            ph = s.phases_ms[i]
            off = sum(v for k, v in ph.items() if k.endswith("_offcpu"))
            lines.append(
                f"| {s.t_s[i]:.1f} | {s.p99_ms[i]:.2f} | {s.max_ms[i]:.2f} | "
                + " | ".join(f"{ph.get(k, 0.0):.1f}" for k in SHOWN)
                + f" | {off:.1f} | {ph.get('runqueue', float('nan')):.1f} | "
                  f"{ph.get('steal', float('nan')):.1f} | "
                  f"{ph.get('callback', 0.0):.1f} |")
        dom = Counter(dominant_phase(e) for e in s.stalls)
        lines += ["", f"stall events by dominant phase: {dict(dom.most_common())}", ""]
        for e in s.stalls[:3]:
            lines.append(f"- t={e.stamp_ns / 1e9:.3f} s: {e.detail}")
        lines.append("")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    ap.add_argument("recording", type=Path)
    ap.add_argument("--every", type=int, default=1, help="print every Nth window")
    a = ap.parse_args(argv)
    print(format_timeline(a.recording, a.every))
    return 0


if __name__ == "__main__":
    sys.exit(main())
