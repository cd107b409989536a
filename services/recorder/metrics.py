"""Run metrics: the paper's eq. 34 statistics and what else a run report needs.

Force convention. The pressing force is the contact force along the surface
normal, positive when the tool presses: ``F_p = -(force_N · n_sensor)``, where
``n_sensor`` is the unit vector, in the sensor frame, pointing from the tool
*into* the surface. By default the sensor z axis points into the surface, so
``F_p = -force_N[2]`` (the surface pushes back along -z). Pass another
``normal_sensor`` for other mountings.

Safety (``safety`` in the report): per physics step from GroundTruth (its
``wrench_trace`` carries the steps between published truths), the time the
force magnitude spends above the robot's force limit and the time the true
pressing force spends above 2·F_d; per robot stop, the tool's speed when it
began, its travel and the peak force until the robot ran again. See
``docs/metrics.md``.

Statistics (paper eq. 34) over the steady window ``t >= steady_from_s``:
mean ``F̄_p``, sample standard deviation ``s_p`` (n-1), and maximum ``F_pmax``.
The peak is over the whole run (the contact overshoot lives before the steady
window). Times are seconds on the run's time base minus ``t0_ns`` (0 for the
simulated time bases; a realtime launcher records its start as ``t0_ns``).

settle time: the earliest sample time after which the trailing moving mean
of F_p over ``settle_window_s`` (default 1 s) stays within ``settle_band_N``
(default 0.5 N) of F_d to the end; ``None`` if the last mean is outside.
The mean keeps sensor noise (std 0.15-0.45 N) from crossing the band at
random; ``settle_time_raw_s`` is the same on the raw samples. contact time: the first sample with
``F_p >= contact_threshold_N`` (default 1 N); the ground-truth contact time
(first ``GroundTruth.contact``) is reported alongside when truth was recorded.
"""

from __future__ import annotations

import json
import math
import os
import re
from collections import Counter
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from protocol import Event, GroundTruth, Message, ServiceStats, WrenchSample
from services.recorder.forces import (
    _unit,
    moving_mean,
    pressing_force,
    time_above,
    true_pressing_force,
    truth_steps,
)
from services.recorder.mcap_writer import SCENARIO_METADATA, RecordedMessage, Recording
from services.recorder.rig_clock import is_rig_message, topic_of_key
from services.recorder.safety import (
    MAX_LISTED_EVENTS,
    STOP_KINDS,
    force_limit_from_metadata,
    safety_report,
)

__all__ = [
    "DEFAULT_CONTACT_THRESHOLD_N",
    "DEFAULT_SETTLE_BAND_N",
    "DEFAULT_SETTLE_WINDOW_S",
    "METRICS_TYPES",
    "STOP_KINDS",
    "ForceStats",
    "compute_metrics",
    "force_statistics",
    "moving_mean",
    "pressing_force",
    "safety_report",
    "settle_time",
    "time_above",
    "true_pressing_force",
    "truth_steps",
    "write_metrics",
]

DEFAULT_SETTLE_BAND_N = 0.5
#: The message types :func:`compute_metrics` reads; the others it only counts, so a
#: recording read with ``read_recording(path, types=METRICS_TYPES)`` gives the same
#: report without decoding the commands and robot states (half of a 1 kHz rig's file).
METRICS_TYPES: tuple[type[Message], ...] = (WrenchSample, GroundTruth, Event, ServiceStats)
#: Trailing moving-mean window (s) the settle band is applied to.
DEFAULT_SETTLE_WINDOW_S = 1.0
DEFAULT_CONTACT_THRESHOLD_N = 1.0

_NS = 1e-9












def settle_time(t_s: np.ndarray, F_N: np.ndarray, F_d: float, band_N: float) -> float | None:
    """Earliest sample time after which ``|F - F_d| <= band_N`` holds to the end."""
    if band_N < 0:
        raise ValueError("settle_band_N: must be >= 0")
    if len(t_s) == 0:
        return None
    outside = np.flatnonzero(np.abs(np.asarray(F_N) - F_d) > band_N)
    if len(outside) == 0:
        return float(t_s[0])
    last = int(outside[-1])
    if last == len(t_s) - 1:
        return None
    return float(t_s[last + 1])






@dataclass(frozen=True)
class ForceStats:
    """Statistics of one pressing-force series (``None`` where undefined)."""

    n_samples: int
    n_steady: int
    mean_force_N: float | None
    std_force_N: float | None
    max_force_N: float | None
    mean_error_N: float | None
    peak_force_N: float | None
    peak_time_s: float | None
    settle_time_s: float | None
    settle_time_raw_s: float | None
    contact_time_s: float | None
    settle_after_contact_s: float | None


def force_statistics(
    t_s: np.ndarray,
    F_N: np.ndarray,
    *,
    F_d: float,
    steady_from_s: float,
    settle_band_N: float = DEFAULT_SETTLE_BAND_N,
    contact_threshold_N: float = DEFAULT_CONTACT_THRESHOLD_N,
    settle_window_s: float = DEFAULT_SETTLE_WINDOW_S,
) -> ForceStats:
    """Eq. 34 statistics over ``t >= steady_from_s``, plus peak, settle and contact time."""
    t = np.asarray(t_s, dtype=float)
    f = np.asarray(F_N, dtype=float)
    if t.shape != f.shape or t.ndim != 1:
        raise ValueError(f"times and forces must be 1-D of equal length, got {t.shape}, {f.shape}")
    steady = f[t >= steady_from_s]
    mean = float(np.mean(steady)) if len(steady) else None
    std = float(np.std(steady, ddof=1)) if len(steady) >= 2 else None
    mx = float(np.max(steady)) if len(steady) else None
    peak: float | None = None
    peak_t: float | None = None
    if len(f):
        k = int(np.argmax(f))
        peak, peak_t = float(f[k]), float(t[k])
    touching = np.flatnonzero(f >= contact_threshold_N)
    contact = float(t[touching[0]]) if len(touching) else None
    settle = settle_time(t, moving_mean(t, f, settle_window_s), F_d, settle_band_N)
    return ForceStats(
        n_samples=len(f),
        n_steady=len(steady),
        mean_force_N=mean,
        std_force_N=std,
        max_force_N=mx,
        mean_error_N=None if mean is None else mean - F_d,
        peak_force_N=peak,
        peak_time_s=peak_t,
        settle_time_s=settle,
        settle_time_raw_s=settle_time(t, f, F_d, settle_band_N),
        contact_time_s=contact,
        settle_after_contact_s=(
            None if settle is None or contact is None else max(settle - contact, 0.0)
        ),
    )






_REJECT_TOPIC = re.compile(r" on (\S+):")


def _rejected(events: list[Event], stats_last: dict[str, ServiceStats]) -> dict[str, Any]:
    """Rejected payloads per service and topic.

    A service's own ``rejected.<topic>`` counters (ServiceStats, from the service
    host) are exact and win;
    for a service without them, the highest ``count`` among its rate-limited
    ``rejected_message`` events per topic is a lower bound.
    """
    by_service: dict[str, dict[str, float]] = {}
    for src, st in stats_last.items():
        counters = {k[len("rejected."):]: v for k, v in st.values.items()
                    if k.startswith("rejected.")}
        if counters:
            by_service[src] = counters
    from_events: dict[str, dict[str, float]] = {}
    for ev in events:
        if ev.kind != "rejected_message":
            continue
        m = _REJECT_TOPIC.search(ev.detail)
        topic = m.group(1) if m else "?"
        n = float(ev.values.get("count", 1.0))
        cur = from_events.setdefault(ev.source, {})
        cur[topic] = max(cur.get(topic, 0.0), n)
    for src, counters in from_events.items():
        by_service.setdefault(src, counters)
    # Payloads a service host could not decode (``invalid`` in its stats).
    undecodable = {src: st.values["invalid"] for src, st in stats_last.items()
                   if "invalid" in st.values}
    return {
        "by_service": by_service,
        "undecodable": undecodable,
        "total": float(sum(sum(c.values()) for c in by_service.values())),
        "events": sum(1 for ev in events if ev.kind == "rejected_message"),
    }


def _service_stats(stats_last: dict[str, ServiceStats]) -> dict[str, Any]:
    """Pass through each service's last ServiceStats, plus latency and period views."""
    services: dict[str, Any] = {}
    links: dict[str, dict[str, float]] = {}
    periods: dict[str, dict[str, float]] = {}
    for src in sorted(stats_last):
        st = stats_last[src]
        services[src] = {"stamp_ns": st.stamp_ns, "values": dict(st.values),
                         "notes": list(st.notes)}
        for k, v in st.values.items():
            if k.startswith("link."):
                name, _, stat = k[len("link."):].rpartition(".")
                if name:
                    links.setdefault(name, {})[stat] = v
            elif k.startswith(("period_", "lateness_")) or k == "overruns":
                periods.setdefault(src, {})[k] = v
    return {"services": services, "link_latency": links, "service_period": periods}


def _finite_or_none(x: Any) -> Any:
    """JSON has no NaN/inf: undefined numbers become null."""
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, dict):
        return {k: _finite_or_none(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_finite_or_none(v) for v in x]
    return x


def _meta_value(meta: Mapping[str, str], key: str) -> Any:
    raw = meta.get(key)
    if raw is None:
        return None
    try:
        return json.loads(raw)
    except ValueError:
        return raw


def compute_metrics(
    recording: Iterable[RecordedMessage],
    *,
    F_d: float,
    steady_from_s: float,
    scenario: str | None = None,
    runtime: str | None = None,
    seed: int | None = None,
    duration_s: float | None = None,
    wall_s: float | None = None,
    t0_ns: int | None = None,
    settle_band_N: float = DEFAULT_SETTLE_BAND_N,
    contact_threshold_N: float = DEFAULT_CONTACT_THRESHOLD_N,
    normal_sensor: Sequence[float] = (0.0, 0.0, 1.0),
    time_field: str = "sample_ns",
    recorder_invalid: Mapping[str, int] | None = None,
    settle_window_s: float = DEFAULT_SETTLE_WINDOW_S,
    force_limit_N: float | None = None,
) -> dict[str, Any]:
    """The run report written to ``metrics.json`` (every field: docs/metrics.md).

    force_limit_N defaults to the robot's ``force_limit_N`` in the recording's
    resolved scenario (metadata ``config``).

    scenario, runtime, seed, duration_s and t0_ns default to the recording's
    ``forcehil.scenario`` metadata (keys of the same names) when ``recording``
    is a :class:`Recording`. ``wall_s`` is the run's wall-clock duration as the
    launcher measured it (this module reads no clock); ``rtf = sim_s / wall_s``.
    """
    # Long: metrics.json field by field, in the order docs/metrics.md defines
    # them; each block is a few lines reading the same decoded recording.
    items = list(recording)
    meta: Mapping[str, str] = {}
    if isinstance(recording, Recording):
        meta = recording.metadata.get(SCENARIO_METADATA, {})
    # Names stay raw strings (a scenario called "123" is not a number).
    if scenario is None:
        scenario = meta.get("scenario")
    if runtime is None:
        runtime = meta.get("runtime")
    if seed is None:
        seed = _meta_value(meta, "seed")
    if duration_s is None:
        duration_s = _meta_value(meta, "duration_s")
    if t0_ns is None:
        t0 = _meta_value(meta, "t0_ns")
        t0_ns = int(t0) if isinstance(t0, (int, float)) else 0

    msgs = [it.message for it in items]
    if isinstance(recording, Recording):
        # Also the messages a reader with ``types=METRICS_TYPES`` counted but skipped.
        # The rig's clock only: a swapped controller's stamps say nothing of it.
        last = recording.rig_last_stamp_ns()
        topic_counts = recording.counts()
    else:
        rig = [it.message.stamp_ns for it in items
               if is_rig_message(topic_of_key(it.topic), it.message)]
        last = max(rig or [m.stamp_ns for m in msgs], default=None)
        topic_counts = dict(Counter(it.topic for it in items))
    sim_s = (last - t0_ns) * _NS if last is not None else 0.0
    if duration_s is None:
        duration_s = sim_s

    t, f = pressing_force(items, normal_sensor=normal_sensor, time_field=time_field, t0_ns=t0_ns)
    fs = force_statistics(t, f, F_d=F_d, steady_from_s=steady_from_s,
                          settle_band_N=settle_band_N, contact_threshold_N=contact_threshold_N,
                          settle_window_s=settle_window_s)
    if force_limit_N is None:
        force_limit_N = force_limit_from_metadata(meta)

    truth: dict[str, Any] | None = None
    tt, tf, tc = true_pressing_force(items, normal_sensor=normal_sensor, t0_ns=t0_ns)
    if len(tt):
        ts = force_statistics(tt, tf, F_d=F_d, steady_from_s=steady_from_s,
                              settle_band_N=settle_band_N,
                              contact_threshold_N=contact_threshold_N)
        first_contact = np.flatnonzero(tc)
        truth = {
            "mean_force_N": ts.mean_force_N,
            "std_force_N": ts.std_force_N,
            "max_force_N": ts.max_force_N,
            "peak_force_N": ts.peak_force_N,
            "peak_time_s": ts.peak_time_s,
            "contact_time_s": float(tt[first_contact[0]]) if len(first_contact) else None,
            "n_samples": ts.n_samples,
        }

    events = [m for m in msgs if isinstance(m, Event)]
    stats_last: dict[str, ServiceStats] = {}
    for m in msgs:
        if isinstance(m, ServiceStats):
            prev = stats_last.get(m.source)
            if prev is None or (m.stamp_ns, m.seq) >= (prev.stamp_ns, prev.seq):
                stats_last[m.source] = m
    stops = sorted((ev for ev in events if ev.kind in STOP_KINDS),
                   key=lambda ev: (ev.stamp_ns, ev.source, ev.seq))
    rejected = _rejected(events, stats_last)
    if recorder_invalid:
        rejected["recorder_invalid"] = dict(recorder_invalid)

    out: dict[str, Any] = {
        "scenario": scenario,
        "runtime": runtime,
        "seed": seed,
        "duration_s": duration_s,
        "steady_from_s": steady_from_s,
        "t0_ns": t0_ns,
        "F_d_N": F_d,
        "settle_band_N": settle_band_N,
        "settle_window_s": settle_window_s,
        "contact_threshold_N": contact_threshold_N,
        "normal_sensor": [float(x) for x in _unit(normal_sensor)],
        **{k: v for k, v in asdict(fs).items()},
        "truth": truth,
        "safety": safety_report(items, events, F_d=F_d, force_limit_N=force_limit_N,
                                normal_sensor=normal_sensor, t0_ns=t0_ns),
        "sim_s": sim_s,
        "wall_s": wall_s,
        "rtf": (sim_s / wall_s) if wall_s else None,
        "messages": dict(sorted(topic_counts.items())),
        "rejected": rejected,
        "stop_events": [
            {"t_s": (ev.stamp_ns - t0_ns) * _NS, "source": ev.source, "kind": ev.kind,
             "severity": ev.severity, "detail": ev.detail, "values": dict(ev.values)}
            for ev in stops[:MAX_LISTED_EVENTS]
        ],
        "stop_event_counts": dict(sorted(Counter(ev.kind for ev in stops).items())),
        "event_counts": dict(sorted(Counter(ev.kind for ev in events).items())),
        **_service_stats(stats_last),
    }
    if isinstance(recording, Recording):
        # "recovered" only means something for a file a killed writer left (no footer).
        out["recording"] = {"truncated": recording.truncated, "tail_error": recording.tail_error,
                            "messages_read": recording.recovered,
                            "recovered": recording.recovered if recording.truncated else 0}
    result: dict[str, Any] = _finite_or_none(out)
    return result


def write_metrics(metrics: Mapping[str, Any], path: str | os.PathLike[str]) -> Path:
    """Write ``metrics`` as pretty, strict JSON (no NaN) and return the path."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    text = json.dumps(_finite_or_none(dict(metrics)), indent=2, sort_keys=False,
                      allow_nan=False)
    p.write_text(text + "\n")
    return p
