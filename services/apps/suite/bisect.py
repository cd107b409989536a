"""Bisection for critical values: where a stable/unstable predicate flips, either way.

The suite asks "over which sensor-link latencies (or sensor periods) does this
controller stay stable?". The stable region need not lie below the boundary:
the UR5 NVTS loop is unstable at *short* sensor periods (1-8 ms) and stable from
16 ms on, and a region can be a band (unstable at both ends). So nothing is
assumed about the direction:

1. scan: probe both ends and the ``seeds`` inside the range (the suite passes its
   sweep points, which have run already and so cost nothing);
2. every neighbouring pair of scanned values with different verdicts brackets a
   boundary; each bracket is bisected on its own;
3. the result names the stable side (:attr:`BisectResult.stable_side`: ``below``,
   ``above``, ``band``, ``none``, ``all``, or ``mixed`` for more than two
   boundaries) and every boundary as ``(stable value, unstable value)``.

A stable band narrower than the scan's spacing between two unstable seeds is not
found; every probed point is returned, so a report can show what was tried.

Resolution: a bracket is bisected until at most ``resolution`` wide, or after
``max_iter`` probes inside it, whichever comes first; values are snapped to a
grid of ``quantum`` (the physics step: a 1 ms step cannot resolve a 0.3 ms
latency difference).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field

__all__ = ["BisectResult", "Boundary", "bisect_critical"]


@dataclass(frozen=True)
class Boundary:
    """One flip of the predicate: ``stable_at`` was stable, ``unstable_at`` was not,
    and no probe lies between them. The stable side is where ``stable_at`` is."""

    stable_at: float
    unstable_at: float

    @property
    def stable_above(self) -> bool:
        return self.stable_at > self.unstable_at

    @property
    def estimate(self) -> float:
        """The boundary's estimate: the middle of the bracket."""
        return (self.stable_at + self.unstable_at) / 2.0

    @property
    def width(self) -> float:
        return abs(self.stable_at - self.unstable_at)


@dataclass(frozen=True)
class BisectResult:
    """Where the predicate flips over ``[lo, hi]``.

    boundaries: in increasing order of value.
    probes: every (value, ok) in probing order (seeds included).
    converged: every bracket is within ``resolution`` (or the quantum).
    """

    lo: float
    hi: float
    resolution: float
    boundaries: tuple[Boundary, ...] = ()
    probes: tuple[tuple[float, bool], ...] = field(default_factory=tuple)
    converged: bool = False

    @property
    def stable_side(self) -> str:
        """``below`` / ``above`` (one boundary), ``band`` (stable between two),
        ``none`` / ``all`` (no boundary), ``mixed`` (more than two boundaries)."""
        b = self.boundaries
        if not b:
            return "all" if any(ok for _, ok in self.probes) else "none"
        if len(b) == 1:
            return "above" if b[0].stable_above else "below"
        if len(b) == 2 and b[0].stable_above and not b[1].stable_above:
            return "band"
        return "mixed"

    @property
    def last_ok(self) -> float | None:
        """Stable below one boundary: its last stable value (``hi`` when all stable)."""
        side = self.stable_side
        if side == "below":
            return self.boundaries[0].stable_at
        return self.hi if side == "all" else None

    @property
    def first_bad(self) -> float | None:
        """Stable below one boundary: its first unstable value (``lo`` when none stable)."""
        side = self.stable_side
        if side == "below":
            return self.boundaries[0].unstable_at
        return self.lo if side == "none" else None

    @property
    def critical(self) -> float | None:
        """The critical value where there is exactly one boundary: its first
        unstable value when stable below, its first stable value when stable above."""
        side = self.stable_side
        if side == "below":
            return self.boundaries[0].unstable_at
        if side == "above":
            return self.boundaries[0].stable_at
        return None

    @property
    def bound(self) -> str:
        """Human-readable statement of the result (no unit)."""
        return self.stated()

    def stated(self, unit: str = "", what: str = "values") -> str:
        """The result in words, e.g. ``stable for sensor periods >= ~12 ms (8 ms
        unstable, 16 ms stable)``; ``what`` names the parameter in the plural."""
        u = f" {unit}" if unit else ""

        def v(x: float) -> str:
            return f"{x:g}{u}"

        def est(b: Boundary) -> str:
            return f"~{b.estimate:.3g}{u}"

        def brk(b: Boundary) -> str:
            return f"{v(b.stable_at)} stable, {v(b.unstable_at)} unstable"

        side, bs = self.stable_side, self.boundaries
        if side == "all":
            return f"stable for all {what} in [{v(self.lo)}, {v(self.hi)}]"
        if side == "none":
            return (f"unstable for all {what} in [{v(self.lo)}, {v(self.hi)}] "
                    "(no stable value found)")
        if side == "below":
            return f"stable for {what} <= {est(bs[0])} ({brk(bs[0])})"
        if side == "above":
            return f"stable for {what} >= {est(bs[0])} ({brk(bs[0])})"
        if side == "band":
            return (f"stable for {what} between {est(bs[0])} and {est(bs[1])} "
                    f"({brk(bs[0])}; {brk(bs[1])})")
        flips = "; ".join(f"{'stable above' if b.stable_above else 'stable below'} "
                          f"{est(b)}" for b in bs)
        return f"not monotone: {len(bs)} boundaries ({flips})"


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
    seeds: Iterable[float] = (),
) -> BisectResult:
    """Find every value between ``lo`` and ``hi`` where ``ok`` (True = stable) flips.

    Probes ``lo``, ``hi`` and the ``seeds`` within (lo, hi) first, then at most
    ``max_iter`` midpoints per bracket. ``geometric`` bisects in log space (for
    ranges like 1-500 ms where the relative resolution matters more at the low
    end); the stop condition stays the absolute ``resolution``.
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

    scan = sorted({lo, hi, *(float(s) for s in seeds if lo < float(s) < hi)})
    seen = [(x, probe(x)) for x in scan]
    boundaries: list[Boundary] = []
    converged = True
    for (xa, oka), (xb, okb) in itertools.pairwise(seen):
        if oka == okb:
            continue
        a, b = xa, xb  # invariant: ok(a) == oka, ok(b) == okb
        for _ in range(max_iter):
            if b - a <= resolution:
                break
            m = _snap(math.sqrt(a * b) if geometric else (a + b) / 2.0, quantum)
            if not a < m < b:
                break  # the quantum cannot split the bracket further
            if probe(m) == oka:
                a = m
            else:
                b = m
        converged = converged and (b - a <= resolution
                                   or (quantum > 0 and b - a <= quantum + 1e-12))
        boundaries.append(Boundary(a, b) if oka else Boundary(b, a))
    return BisectResult(lo, hi, resolution, tuple(boundaries), tuple(probes), converged)
