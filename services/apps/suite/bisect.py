"""Bisection for a critical value: the boundary of a monotone stable/unstable predicate.

The suite asks "up to which sensor-link latency (or sensor period) does this
controller stay stable?". Stability is assumed monotone in the parameter
(stable below the critical value, unstable above), which is what the notes'
1-D analysis shows for latency and sample period; a non-monotone result is
not hidden: every probed point is returned, so a report can show it.

Resolution: bisection stops when the bracket ``[stable, unstable]`` is at
most ``resolution`` wide, or after ``max_iter`` probes inside the bracket,
whichever comes first; values are snapped to a grid of ``quantum`` (the
physics step: a 1 ms step cannot resolve a 0.3 ms latency difference).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

__all__ = ["BisectResult", "bisect_critical"]


@dataclass(frozen=True)
class BisectResult:
    """Where the predicate flips.

    last_ok: the largest probed value found stable (None: even ``lo`` failed).
    first_bad: the smallest probed value found unstable (None: even ``hi`` passed).
    probes: every (value, ok) in probing order.
    converged: the bracket is within ``resolution`` (or an end was out of range).
    """

    lo: float
    hi: float
    resolution: float
    last_ok: float | None
    first_bad: float | None
    probes: tuple[tuple[float, bool], ...] = field(default_factory=tuple)
    converged: bool = False

    @property
    def critical(self) -> float | None:
        """Estimate of the critical value: the first unstable value probed.

        None when the whole range is stable (the critical value is above ``hi``)
        or the low end already fails (below ``lo``); see :attr:`bound`.
        """
        if self.last_ok is None or self.first_bad is None:
            return None
        return self.first_bad

    @property
    def bound(self) -> str:
        """Human-readable statement of the result (no unit)."""
        return self.stated()

    def stated(self, unit: str = "") -> str:
        """The result with ``unit`` after the numbers: ``> 500 ms (stable over ...)``."""
        u = f" {unit}" if unit else ""
        if self.last_ok is None:
            return f"< {self.lo:g}{u} (unstable at the lowest value)"
        if self.first_bad is None:
            return f"> {self.hi:g}{u} (stable over the whole range)"
        return f"in ({self.last_ok:g}, {self.first_bad:g}]{u}"


def _snap(x: float, quantum: float) -> float:
    return round(x / quantum) * quantum if quantum > 0 else x


def bisect_critical(
    ok: Callable[[float], bool],
    lo: float,
    hi: float,
    *,
    resolution: float,
    max_iter: int = 12,
    quantum: float = 0.0,
    geometric: bool = False,
) -> BisectResult:
    """Find where ``ok`` (True = stable) turns False between ``lo`` and ``hi``.

    Probes ``lo`` and ``hi`` first (two calls), then at most ``max_iter``
    midpoints. ``geometric`` bisects in log space (for ranges like 1-500 ms
    where the relative resolution matters more at the low end); the stop
    condition stays the absolute ``resolution``.
    """
    if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
        raise ValueError(f"need finite lo < hi, got {lo}, {hi}")
    if not resolution > 0:
        raise ValueError(f"resolution: {resolution} must be > 0")
    if max_iter < 0:
        raise ValueError(f"max_iter: {max_iter} must be >= 0")
    if geometric and lo <= 0:
        raise ValueError("geometric bisection needs lo > 0")
    probes: list[tuple[float, bool]] = []

    def probe(x: float) -> bool:
        r = bool(ok(x))
        probes.append((x, r))
        return r

    if not probe(lo):
        return BisectResult(lo, hi, resolution, None, lo, tuple(probes), True)
    if probe(hi):
        return BisectResult(lo, hi, resolution, hi, None, tuple(probes), True)
    a, b = lo, hi  # invariant: ok(a), not ok(b)
    for _ in range(max_iter):
        if b - a <= resolution:
            break
        m = math.sqrt(a * b) if geometric else (a + b) / 2.0
        m = _snap(m, quantum)
        if not a < m < b:
            break  # the quantum cannot split the bracket further
        if probe(m):
            a = m
        else:
            b = m
    converged = b - a <= resolution or (quantum > 0 and b - a <= quantum + 1e-12)
    return BisectResult(lo, hi, resolution, a, b, tuple(probes), converged)
