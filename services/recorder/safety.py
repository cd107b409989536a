"""Safety figures of a run: time above the force limit and 2·F_d, each stop's
speed, travel and the peak force until the robot runs again, the time spent
stopped and the unlock requests (docs/metrics.md).
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from protocol import Event, GroundTruth, Message, WrenchSample
from services.recorder.forces import _messages, _unit, time_above, truth_steps
from services.recorder.mcap_writer import RecordedMessage

__all__ = ["STOP_KINDS", "force_limit_from_metadata", "safety_report"]

_NS = 1e-9
#: Event kinds reported as stops (the robot stopped or the run failed).
STOP_KINDS: tuple[str, ...] = ("watchdog_stop", "protective_stop", "run_failed")
#: Robot events that end a stop (the robot runs again): an accepted unlock ends a
#: protective stop, a valid command a watchdog stop (``reenabled``: the zero-twist
#: gesture of recordings made before issue 24).
_RESUME_KINDS = ("unlocked", "running", "reenabled")
#: Robot events that answer an unlock request.
_UNLOCK_KINDS = ("unlocked", "unlock_refused")
#: At most this many stops are listed (a flapping watchdog can emit many).
MAX_LISTED_EVENTS = 100


def safety_report(
    items: Sequence[RecordedMessage | Message],
    events: Sequence[Event],
    *,
    F_d: float,
    force_limit_N: float | None,
    normal_sensor: Sequence[float] = (0.0, 0.0, 1.0),
    t0_ns: int = 0,
) -> dict[str, Any]:
    """Force-limit and stop metrics of a run (``safety`` in metrics.json, docs/metrics.md).

    Forces per physics step from GroundTruth (:func:`truth_steps`), or, when no
    truth was recorded, per F/T sample (``force_source`` says which). Each
    robot stop (``protective_stop``/``watchdog_stop`` event) runs until the
    robot's next ``unlocked``/``running``/stop event, or the end: its travel is
    the largest distance of the tool from where it was at the stop's tick, its
    peak the largest force magnitude in that time. The time stopped sums those
    windows (to the last recorded instant for a stop that lasts to the end).
    """
    ts, fmag, fp = truth_steps(items, normal_sensor=normal_sensor, t0_ns=t0_ns)
    source = "truth"
    if len(ts) == 0:
        source = "sensor"
        n = _unit(normal_sensor)
        rows = sorted({(m.sample_ns, m.source, m.seq): np.asarray(m.force_N, dtype=float)
                       for m in _messages(items) if isinstance(m, WrenchSample)}.items())
        ts = np.array([(k[0] - t0_ns) * _NS for k, _ in rows], dtype=float)
        fmag = np.array([float(np.linalg.norm(v)) for _, v in rows], dtype=float)
        fp = np.array([-float(np.dot(v, n)) for _, v in rows], dtype=float)
    truths: dict[int, GroundTruth] = {}
    for m in _messages(items):
        if isinstance(m, GroundTruth):
            truths.setdefault(m.sim_ns, m)
    keys = sorted(truths)
    tt = np.array([(k - t0_ns) * _NS for k in keys], dtype=float)
    pos = np.array([truths[k].tool_position_m for k in keys], dtype=float).reshape(-1, 3)
    speed = np.array([math.hypot(*truths[k].tool_twist[:3]) for k in keys], dtype=float)

    robot_events = sorted((ev for ev in events if ev.source == "robot_server"),
                          key=lambda ev: (ev.stamp_ns, ev.seq))
    stops: list[dict[str, Any]] = []
    for i, ev in enumerate(robot_events):
        if ev.kind not in ("protective_stop", "watchdog_stop"):
            continue
        t_stop = (ev.stamp_ns - t0_ns) * _NS
        end = next(((e.stamp_ns - t0_ns) * _NS for e in robot_events[i + 1:]
                    if e.kind in (*_RESUME_KINDS, "protective_stop", "watchdog_stop")), None)
        t_end = math.inf if end is None else end
        row: dict[str, Any] = {"t_s": t_stop, "kind": ev.kind, "until_s": end,
                               "speed_at_stop_m_s": None, "travel_m": None,
                               "peak_force_N": None, "peak_time_s": None}
        before = np.flatnonzero(tt <= t_stop)
        if len(before):
            j = int(before[-1])
            row["speed_at_stop_m_s"] = float(speed[j])
            during = (tt >= t_stop) & (tt < t_end)
            d = np.linalg.norm(pos[during] - pos[j], axis=1) if during.any() else np.zeros(1)
            row["travel_m"] = float(np.max(d))
        w = np.flatnonzero((ts >= t_stop) & (ts < t_end))
        if len(w):
            k = int(w[np.argmax(fmag[w])])
            row["peak_force_N"], row["peak_time_s"] = float(fmag[k]), float(ts[k])
        stops.append(row)
    return {
        **_stopped_time(stops, _end_s(ts, tt, robot_events, t0_ns)),
        "unlock": _unlocks(robot_events, t0_ns),
        "force_source": source,
        "force_limit_N": force_limit_N,
        "time_above_force_limit_s": (None if force_limit_N is None
                                     else time_above(ts, fmag, force_limit_N)),
        "time_above_2F_d_s": time_above(ts, fp, 2.0 * F_d),
        "peak_force_magnitude_N": float(np.max(fmag)) if len(fmag) else None,
        "stops": stops[:MAX_LISTED_EVENTS],
    }


def _end_s(ts: np.ndarray, tt: np.ndarray, events: Sequence[Event], t0_ns: int) -> float:
    """The last recorded instant of the run (s): force steps, truths, robot events."""
    ends = [float(a[-1]) for a in (ts, tt) if len(a)]
    ends += [(events[-1].stamp_ns - t0_ns) * _NS] if events else []
    return max(ends, default=0.0)


def _stopped_time(stops: Sequence[Mapping[str, Any]], end_s: float) -> dict[str, Any]:
    """Time spent stopped, per kind and in all, and whether the run ended stopped."""
    by_kind = {"protective_stop": 0.0, "watchdog_stop": 0.0}
    for row in stops:
        until = row["until_s"] if row["until_s"] is not None else max(end_s, row["t_s"])
        by_kind[row["kind"]] += until - row["t_s"]
    return {
        "time_stopped_s": by_kind["protective_stop"] + by_kind["watchdog_stop"],
        "time_in_protective_stop_s": by_kind["protective_stop"],
        "stopped_at_end": bool(stops) and stops[-1]["until_s"] is None,
    }


def _unlocks(events: Sequence[Event], t0_ns: int) -> dict[str, Any]:
    """Unlock requests the robot answered (``unlocked`` / ``unlock_refused`` events)."""
    answers = [ev for ev in events if ev.kind in _UNLOCK_KINDS]
    refused = Counter(ev.detail.partition(": ")[2] for ev in answers
                      if ev.kind == "unlock_refused")
    return {
        "accepted": sum(ev.kind == "unlocked" for ev in answers),
        "refused": sum(refused.values()),
        "refused_reasons": dict(refused),
        "requests": [{"t_s": (ev.stamp_ns - t0_ns) * _NS, "accepted": ev.kind == "unlocked",
                      "by": ev.detail.partition(": ")[0],
                      "reason": ev.detail.partition(": ")[2],
                      "since_stop_s": ev.values.get("since_stop_s")}
                     for ev in answers[:MAX_LISTED_EVENTS]],
    }


def force_limit_from_metadata(meta: Mapping[str, str]) -> float | None:
    """``robot.server.force_limit_N`` of the resolved scenario in the recording."""
    raw = meta.get("config")
    if not raw:
        return None
    import yaml

    try:
        cfg = yaml.safe_load(raw)
        v = cfg["robot"]["server"]["force_limit_N"]
    except (yaml.YAMLError, KeyError, TypeError):
        return None
    return float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) else None

