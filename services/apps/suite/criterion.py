"""The suite's stability criterion: one documented verdict per run from its force trace.

A run of a force controller is **stable** when all of these hold (thresholds are
multiples of the desired force ``F_d`` so one criterion serves every task; the
defaults are in :class:`StabilityCriterion` and ``docs/suite.md``):

1. *bounded*: every force sample is finite and the whole-run peak is at most
   ``peak_factor * F_d`` (default 3: a stable NVTS contact overshoots to
   1.5-1.9 F_d, the post-critical bouncing limit cycle reaches 2.2-4.5 F_d);
2. *no protective stop and no failed run* (``fail_stops``): a robot that stops
   itself on excess force is not a controller that held the force;
3. *no bouncing limit cycle*: after the first contact the force does not
   repeatedly fall back to ~0 (``contact_losses < max_contact_losses``;
   a loss is counted with hysteresis: in contact above ``contact_on_factor *
   F_d``, lost below ``contact_off_factor * F_d``, so sensor noise near zero
   never counts), and the oscillation amplitude in the steady window, half
   the spread between its 1st and 99th percentiles, is at most
   ``amplitude_factor * F_d``;
4. *settled*: over the steady window ``|mean - F_d| <= mean_tol_factor * F_d``
   and ``std <= std_factor * F_d``, with at least ``min_steady_samples``
   samples (a controller that never reaches the surface has none above 0).

An amplitude over the limit is told apart (``Verdict.oscillation``): *decaying*
when the second half of the steady window swings less than
``decay_ratio`` x the first half's (a transient the window was too short for: not
settled within the window, a longer ``--duration`` may settle it), else
*sustained* (the loop is diverging or bouncing).

Watchdog stops are reported but do not make a run unstable by themselves: they
are the robot's reaction to a command stream that stalls (e.g. under burst loss),
and a user can require their absence with the ``no_stops`` property.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

__all__ = [
    "DEFAULT_CRITERION",
    "StabilityCriterion",
    "Verdict",
    "contact_losses",
    "judge",
]


@dataclass(frozen=True)
class StabilityCriterion:
    """Thresholds of the stability verdict (see the module doc), relative to F_d."""

    peak_factor: float = 3.0
    contact_on_factor: float = 0.5
    contact_off_factor: float = 0.1
    max_contact_losses: int = 2
    amplitude_factor: float = 0.3
    mean_tol_factor: float = 0.05
    std_factor: float = 0.15
    min_steady_samples: int = 10
    decay_ratio: float = 0.7
    fail_stops: tuple[str, ...] = ("protective_stop", "run_failed")

    def __post_init__(self) -> None:
        for name in ("peak_factor", "amplitude_factor", "mean_tol_factor", "std_factor"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"{name}: {v!r} must be a finite number > 0")
        if not 0 <= self.contact_off_factor < self.contact_on_factor:
            raise ValueError("contact_off_factor: must be >= 0 and below contact_on_factor "
                             "(hysteresis)")
        if self.max_contact_losses < 1:
            raise ValueError("max_contact_losses: must be >= 1")
        if self.min_steady_samples < 2:
            raise ValueError("min_steady_samples: must be >= 2 (a std needs two samples)")


DEFAULT_CRITERION = StabilityCriterion()


@dataclass(frozen=True)
class Verdict:
    """The stability verdict of one run and the numbers it rests on.

    stable: all of bounded, no failing stop, no limit cycle, settled.
    reasons: one line per failed condition (empty when stable).
    mean_force_N, std_force_N, max_force_N: eq. 34 over the steady window.
    peak_force_N: whole-run maximum. amplitude_N: steady-window half spread (P1-P99).
    contact_losses: times contact was lost after the first contact.
    n_steady: samples in the steady window. F_d_N: the desired force.
    oscillation: see the module doc.
    settle_time_s: from the run's metrics (0.5 N band), None if never.
    stops: counts of stop events by kind.
    """

    stable: bool
    bounded: bool
    limit_cycle: bool
    settled: bool
    stopped: bool
    reasons: tuple[str, ...]
    mean_force_N: float | None
    std_force_N: float | None
    max_force_N: float | None
    peak_force_N: float | None
    amplitude_N: float | None
    contact_losses: int
    n_steady: int
    F_d_N: float
    settle_time_s: float | None = None
    stops: Mapping[str, int] = field(default_factory=dict)
    #: Of an amplitude over the limit: "decaying" (not settled within the window) or
    #: "sustained" (diverging or bouncing); None when the amplitude is within it.
    oscillation: str | None = None

    @property
    def mean_error_N(self) -> float | None:
        """Steady mean minus F_d (N)."""
        return None if self.mean_force_N is None else self.mean_force_N - self.F_d_N

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready mapping (with ``mean_error_N``)."""
        d = asdict(self)
        d["reasons"] = list(self.reasons)
        d["stops"] = dict(self.stops)
        d["mean_error_N"] = self.mean_error_N
        return d


def contact_losses(f: np.ndarray, on_N: float, off_N: float) -> int:
    """How many times the force dropped below ``off_N`` after having been above ``on_N``.

    Hysteresis between the two thresholds keeps noise around either from counting.
    """
    if off_N >= on_N:
        raise ValueError("off_N must be below on_N")
    in_contact = False
    losses = 0
    # A plain loop: traces are at most a few 1e5 samples and this is O(n).
    for x in f:
        if in_contact:
            if x < off_N:
                in_contact = False
                losses += 1
        elif x > on_N:
            in_contact = True
    return losses


def _finite(x: float | None) -> float | None:
    return None if x is None or not math.isfinite(x) else float(x)


def _half_spread(x: np.ndarray) -> float:
    return float(np.percentile(x, 99) - np.percentile(x, 1)) / 2.0 if len(x) >= 2 else 0.0


def _oscillation(steady: np.ndarray, decay_ratio: float) -> tuple[str, str]:
    """("decaying" | "sustained", a note with the two halves' amplitudes)."""
    half = len(steady) // 2
    a1, a2 = _half_spread(steady[:half]), _half_spread(steady[half:])
    kind = "decaying" if a2 < decay_ratio * a1 else "sustained"
    return kind, f"amplitude {a1:.2f} N in the window's first half, {a2:.2f} N in its second"


def judge(
    t_s: np.ndarray,
    F_N: np.ndarray,
    *,
    F_d: float,
    steady_from_s: float,
    stops: Mapping[str, int] | None = None,
    settle_time_s: float | None = None,
    criterion: StabilityCriterion = DEFAULT_CRITERION,
) -> Verdict:
    """The verdict of one pressing-force trace (times in s, forces in N)."""
    # Long: one verdict from one run's metrics, rule after rule in the order
    # docs/suite.md states them.
    t = np.asarray(t_s, dtype=float)
    f = np.asarray(F_N, dtype=float)
    if t.shape != f.shape or t.ndim != 1:
        raise ValueError(f"times and forces must be 1-D of equal length, got {t.shape}, {f.shape}")
    if not F_d > 0:
        raise ValueError(f"F_d: {F_d} must be > 0")
    c = criterion
    stops = dict(stops or {})
    reasons: list[str] = []

    finite = bool(np.all(np.isfinite(f)))
    peak = float(np.max(f)) if len(f) and finite else None
    bounded = finite and (peak is None or peak <= c.peak_factor * F_d)
    if not finite:
        reasons.append("force is not finite")
    elif not bounded:
        reasons.append(f"peak {peak:.2f} N > {c.peak_factor:g} x F_d = {c.peak_factor * F_d:.2f} N")

    failing = {k: n for k, n in stops.items() if k in c.fail_stops and n > 0}
    stopped = bool(failing)
    if stopped:
        reasons.append("stops: " + ", ".join(f"{k} x{n}" for k, n in sorted(failing.items())))

    g = np.where(np.isfinite(f), f, 0.0)
    losses = contact_losses(g, c.contact_on_factor * F_d, c.contact_off_factor * F_d)
    steady = g[t >= steady_from_s]
    n_steady = len(steady)
    mean = float(np.mean(steady)) if n_steady else None
    std = float(np.std(steady, ddof=1)) if n_steady >= 2 else None
    mx = float(np.max(steady)) if n_steady else None
    amp = (float(np.percentile(steady, 99) - np.percentile(steady, 1)) / 2.0
           if n_steady >= 2 else None)
    limit_cycle = losses >= c.max_contact_losses or (
        amp is not None and amp > c.amplitude_factor * F_d)
    if losses >= c.max_contact_losses:
        reasons.append(f"contact lost {losses} times after first contact (bouncing)")
    oscillation = None
    if amp is not None and amp > c.amplitude_factor * F_d:
        oscillation, halves = _oscillation(steady, c.decay_ratio)
        what = ("decaying: not settled within the window (a longer run may settle)"
                if oscillation == "decaying" else "sustained: diverging or bouncing")
        reasons.append(f"steady oscillation amplitude {amp:.2f} N > "
                       f"{c.amplitude_factor:g} x F_d = {c.amplitude_factor * F_d:.2f} N, "
                       f"{what} ({halves})")

    settled = True
    if n_steady < c.min_steady_samples:
        settled = False
        reasons.append(f"only {n_steady} samples in the steady window (t >= {steady_from_s:g} s)")
    else:
        assert mean is not None and std is not None
        if abs(mean - F_d) > c.mean_tol_factor * F_d:
            settled = False
            reasons.append(f"steady mean {mean:.2f} N is {mean - F_d:+.2f} N from F_d "
                           f"(tolerance {c.mean_tol_factor * F_d:.2f} N)")
        if std > c.std_factor * F_d:
            settled = False
            reasons.append(f"steady std {std:.2f} N > {c.std_factor * F_d:.2f} N")

    stable = bounded and not stopped and not limit_cycle and settled
    return Verdict(
        stable=stable,
        bounded=bounded,
        limit_cycle=limit_cycle,
        settled=settled,
        stopped=stopped,
        reasons=tuple(reasons),
        mean_force_N=_finite(mean),
        std_force_N=_finite(std),
        max_force_N=_finite(mx),
        peak_force_N=peak,
        amplitude_N=_finite(amp),
        contact_losses=losses,
        n_steady=n_steady,
        F_d_N=F_d,
        settle_time_s=settle_time_s,
        stops=stops,
        oscillation=oscillation,
    )
