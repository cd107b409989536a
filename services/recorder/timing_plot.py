"""Realtime timing over a run: each service's timer lateness against time (``lateness.png``).

The series come from the ``window.*`` figures of each realtime service's
``ServiceStats`` (one a second: the span since the previous one) and its
``realtime_stall`` events (a timer later than
:data:`~services.runtime.looptrace.STALL_NS`, with what the loop did before it).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

from protocol import Event, ServiceStats
from services.recorder.mcap_writer import RecordedMessage, read_recording

__all__ = ["STALL_KIND", "TimingSeries", "plot_lateness", "stall_cause", "timing_series",
           "timing_summary", "write_lateness_plot"]

STALL_KIND = "realtime_stall"


@dataclass
class TimingSeries:
    """One service's windows: time (s), lateness p99 and max (ms), and its stall events."""

    t_s: list[float] = field(default_factory=list)
    timers: list[int] = field(default_factory=list)
    #: per window: timers later than STALL_NS (events are rate-limited, this is not)
    stalls_n: list[int] = field(default_factory=list)
    span_ms: list[float] = field(default_factory=list)
    p99_ms: list[float] = field(default_factory=list)
    max_ms: list[float] = field(default_factory=list)
    #: per window: the phases' wall time (ms), keyed by phase name
    phases_ms: list[dict[str, float]] = field(default_factory=list)
    stalls: list[Event] = field(default_factory=list)


def timing_series(recording: Iterable[RecordedMessage], t0_ns: int = 0,
                  ) -> dict[str, TimingSeries]:
    """Per service (realtime ``ServiceStats`` with ``window.*`` figures), its series."""
    out: dict[str, TimingSeries] = {}
    for it in recording:
        m = it.message
        if isinstance(m, ServiceStats) and "window.timers" in m.values:
            s = out.setdefault(m.source, TimingSeries())
            s.t_s.append((m.stamp_ns - t0_ns) / 1e9)
            s.timers.append(int(m.values["window.timers"]))
            s.stalls_n.append(int(m.values.get("window.stalls", 0)))
            s.span_ms.append(m.values.get("window.span_ns", 0.0) / 1e6)
            s.p99_ms.append(m.values.get("window.lateness_p99_ns", 0.0) / 1e6)
            s.max_ms.append(m.values.get("window.lateness_max_ns", 0.0) / 1e6)
            s.phases_ms.append({k[len("window."):-len("_ns")]: v / 1e6
                                for k, v in m.values.items()
                                if k.startswith("window.") and k.endswith("_ns")
                                and "lateness" not in k and k != "window.span_ns"})
        elif isinstance(m, Event) and m.kind == STALL_KIND:
            out.setdefault(m.source, TimingSeries()).stalls.append(m)
    return out


def stall_cause(s: TimingSeries) -> dict[str, float | str]:
    """What the loop did before a service's late timers, summed over its stall events:
    the phase with the most wall time, the share of that time off CPU, and over the
    run's windows the share of off-CPU time that was on the OS run queue."""
    wall: dict[str, float] = {}
    off = gc_total = 0.0
    for ev in s.stalls:
        for k, v in ev.values.items():
            if k.endswith("_offcpu_ns"):
                off += v
            elif k == "gc_ns":
                gc_total += v
            elif k.endswith("_ns") and k not in ("lateness_ns", "wait_ns"):
                wall[k[:-3]] = wall.get(k[:-3], 0.0) + v
    total = sum(wall.values())
    out: dict[str, float | str] = {"stalls": float(sum(s.stalls_n)),
                                   "stall_events": float(len(s.stalls))}
    if total > 0:
        top = max(wall, key=lambda k: wall[k])
        out.update(phase=top, phase_share=wall[top] / total, offcpu_share=off / total,
                   gc_share=gc_total / total)
    win_off = sum(v for ph in s.phases_ms for k, v in ph.items()
                  if k.endswith("_offcpu") and not k.startswith("wait"))
    win_rq = sum(ph.get("runqueue", 0.0) for ph in s.phases_ms)
    if win_off > 0:
        out["runqueue_share_of_offcpu"] = min(1.0, win_rq / win_off)
    steal = sum(ph.get("steal", 0.0) for ph in s.phases_ms)
    span = sum(s.span_ms)
    if span > 0 and any("steal" in ph for ph in s.phases_ms):
        out["steal_share"] = steal / span
    return out


def timing_summary(series: Mapping[str, TimingSeries]) -> dict[str, dict[str, float | str]]:
    """:func:`stall_cause` of every service with timers (for metrics.json and warnings)."""
    return {name: stall_cause(s) for name, s in sorted(series.items())
            if any(s.timers) or s.stalls}


def plot_lateness(series: Mapping[str, TimingSeries], path: Path, title: str = "",
                  t0_ns: int = 0) -> Path:
    """Lateness max (line) and p99 (dashed) per window, stall events as dots."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 4))
    for name, s in sorted(series.items()):
        if not any(s.timers) and not s.stalls:
            continue  # no timers of its own (an event-driven controller)
        (line,) = ax.plot(s.t_s, s.max_ms, label=f"{name} max")
        ax.plot(s.t_s, s.p99_ms, "--", color=line.get_color(), label=f"{name} p99")
        if s.stalls:
            ax.plot([(e.stamp_ns - t0_ns) / 1e9 for e in s.stalls],
                    [e.values.get("lateness_ns", 0.0) / 1e6 for e in s.stalls], ".",
                    color=line.get_color(), alpha=0.5)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("timer lateness per 1 s window (ms)")
    ax.set_yscale("symlog", linthresh=0.1)
    ax.grid(True, alpha=0.3)
    ax.set_title(title or "realtime timer lateness (dots: stall events)")
    ax.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def write_lateness_plot(recording_path: Path, out_dir: Path, title: str = "", t0_ns: int = 0,
                        ) -> dict[str, dict[str, float | str]]:
    """``lateness.png`` beside ``force.png`` when the recording has realtime windows;
    returns the :func:`timing_summary` (empty without windows)."""
    rec = read_recording(recording_path, types=(ServiceStats, Event))
    series = timing_series(rec, t0_ns)
    if not any(any(s.timers) for s in series.values()):
        return {}
    plot_lateness(series, out_dir / "lateness.png", title, t0_ns)
    return timing_summary(series)
