"""Forces out of a recording: the pressing force from the F/T samples (what the
controller saw) and from the plant's ground truth (what the surface felt, every
physics step), with the windows the metrics apply to them. docs/metrics.md
defines each.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence

import numpy as np

from protocol import GroundTruth, Message, WrenchSample
from services.recorder.mcap_writer import RecordedMessage

__all__ = ["moving_mean", "pressing_force", "time_above", "true_pressing_force", "truth_steps"]

_NS = 1e-9


def _unit(normal: Sequence[float]) -> np.ndarray:
    n = np.asarray(normal, dtype=float)
    if n.shape != (3,):
        raise ValueError(f"normal_sensor: expected 3 components, got {n.shape}")
    norm = float(np.linalg.norm(n))
    if not math.isfinite(norm) or norm == 0.0:
        raise ValueError("normal_sensor: must be a finite non-zero vector")
    return n / norm


def _messages(items: Iterable[RecordedMessage | Message]) -> Iterable[Message]:
    for it in items:
        yield it.message if isinstance(it, RecordedMessage) else it


def pressing_force(
    items: Iterable[RecordedMessage | Message],
    *,
    normal_sensor: Sequence[float] = (0.0, 0.0, 1.0),
    time_field: str = "sample_ns",
    t0_ns: int = 0,
    source: str | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """(times_s, F_p) of the WrenchSample messages among ``items``, sorted by time.

    time_field: ``sample_ns`` (the sensor's sample instant, default) or
        ``stamp_ns`` (when it was published).
    source: keep only samples from this publisher (default: all).
    Duplicates (same source and seq, e.g. a link that duplicates) count once.
    """
    if time_field not in ("sample_ns", "stamp_ns"):
        raise ValueError(f"time_field: {time_field!r} is not 'sample_ns' or 'stamp_ns'")
    n = _unit(normal_sensor)
    seen: set[tuple[str, int]] = set()
    rows: list[tuple[int, float]] = []
    for m in _messages(items):
        if not isinstance(m, WrenchSample) or (source is not None and m.source != source):
            continue
        ident = (m.source, m.seq)
        if ident in seen:
            continue
        seen.add(ident)
        rows.append((getattr(m, time_field), -float(np.dot(m.force_N, n))))
    rows.sort(key=lambda r: r[0])
    t = np.array([(r[0] - t0_ns) * _NS for r in rows], dtype=float)
    f = np.array([r[1] for r in rows], dtype=float)
    return t, f


def true_pressing_force(
    items: Iterable[RecordedMessage | Message],
    *,
    normal_sensor: Sequence[float] = (0.0, 0.0, 1.0),
    t0_ns: int = 0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(times_s, F_p, contact) from GroundTruth ``wrench_sensor``, by ``sim_ns``."""
    n = _unit(normal_sensor)
    rows: dict[int, tuple[float, bool]] = {}
    for m in _messages(items):
        if isinstance(m, GroundTruth):
            rows.setdefault(m.sim_ns, (-float(np.dot(m.wrench_sensor[:3], n)), m.contact))
    keys = sorted(rows)
    t = np.array([(k - t0_ns) * _NS for k in keys], dtype=float)
    f = np.array([rows[k][0] for k in keys], dtype=float)
    c = np.array([rows[k][1] for k in keys], dtype=bool)
    return t, f, c


def truth_steps(
    items: Iterable[RecordedMessage | Message],
    *,
    normal_sensor: Sequence[float] = (0.0, 0.0, 1.0),
    t0_ns: int = 0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(times_s, |F| N, F_p N) at every physics step the GroundTruth messages cover.

    A GroundTruth's ``wrench_trace`` holds the sensor-frame wrench of each step
    since the previous one (evenly spaced between the two ``sim_ns``); the
    force magnitude is frame-free and F_p is taken along ``normal_sensor``.
    Trace steps of the first truth (no previous instant) are left out.
    """
    n = _unit(normal_sensor)
    truths: dict[int, GroundTruth] = {}
    for m in _messages(items):
        if isinstance(m, GroundTruth):
            truths.setdefault(m.sim_ns, m)
    times: list[np.ndarray] = []
    forces: list[np.ndarray] = []
    prev: int | None = None
    for k in sorted(truths):
        m = truths[k]
        tr = np.asarray(m.wrench_trace, dtype=float).reshape(-1, 6)
        if prev is not None and len(tr):
            dt = (k - prev) / (len(tr) + 1)
            times.append(prev + dt * np.arange(1, len(tr) + 1))
            forces.append(tr[:, :3])
        times.append(np.array([float(k)]))
        forces.append(np.asarray(m.wrench_sensor[:3], dtype=float).reshape(1, 3))
        prev = k
    if not times:
        return np.array([]), np.array([]), np.array([])
    t = (np.concatenate(times) - t0_ns) * _NS
    f = np.concatenate(forces)
    return t, np.sqrt(np.sum(f * f, axis=1)), -(f @ n)


def moving_mean(t_s: np.ndarray, F_N: np.ndarray, window_s: float) -> np.ndarray:
    """Trailing mean of ``F_N`` over the samples with ``t_i - window_s < t <= t_i``.

    Near the start the window holds fewer samples; ``window_s = 0`` returns the
    samples themselves.
    """
    if not (math.isfinite(window_s) and window_s >= 0.0):
        raise ValueError("settle_window_s: must be a finite number >= 0")
    t = np.asarray(t_s, dtype=float)
    f = np.asarray(F_N, dtype=float)
    if window_s == 0.0 or len(f) == 0:
        return f.copy()
    cs = np.concatenate([[0.0], np.cumsum(f)])
    lo = np.searchsorted(t, t - window_s, side="right")
    hi = np.arange(1, len(f) + 1)
    out: np.ndarray = (cs[hi] - cs[lo]) / (hi - lo)
    return out


def time_above(t_s: np.ndarray, F_N: np.ndarray, threshold: float) -> float:
    """Time (s) a sample-and-hold series spends above ``threshold``.

    Sample i holds until sample i + 1; the last sample holds for no time.
    """
    t = np.asarray(t_s, dtype=float)
    f = np.asarray(F_N, dtype=float)
    if len(t) < 2:
        return 0.0
    return float(np.sum(np.diff(t)[f[:-1] > threshold]))

