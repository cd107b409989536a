"""Butterworth low-pass as cascaded biquads, discretised by the bilinear transform.

The cutoff is pre-warped, so the digital magnitude response is exactly
``1 / sqrt(1 + (tan(pi f / fs) / tan(pi fc / fs)) ** (2 N))``: the analog
Butterworth's, with frequencies mapped by the bilinear transform.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["MAX_ORDER", "ButterworthLowpass", "butterworth_magnitude"]

MAX_ORDER = 8


def butterworth_magnitude(
    f_hz: float, cutoff_hz: float, order: int, sample_rate_hz: float
) -> float:
    """|H| of the discretised filter at ``f_hz`` (0 <= f < fs / 2)."""
    if order == 0:
        return 1.0
    warped = math.tan(math.pi * cutoff_hz / sample_rate_hz)
    ratio = math.tan(math.pi * f_hz / sample_rate_hz) / warped
    return 1.0 / math.sqrt(1.0 + ratio ** (2 * order))


class ButterworthLowpass:
    """An ``order``-th order Butterworth low-pass over ``channels`` parallel signals.

    Even orders are ``order / 2`` biquads; odd orders add one first-order
    section. Direct form II transposed, float64. ``order == 0`` passes through.
    """

    def __init__(
        self, order: int, cutoff_hz: float, sample_rate_hz: float, channels: int = 6
    ) -> None:
        if isinstance(order, bool) or not isinstance(order, int) or not 0 <= order <= MAX_ORDER:
            raise ValueError(f"order: {order!r} must be an int in 0..{MAX_ORDER}")
        if not (math.isfinite(sample_rate_hz) and sample_rate_hz > 0):
            raise ValueError(f"sample_rate_hz: {sample_rate_hz!r} must be > 0")
        if order > 0 and not (math.isfinite(cutoff_hz) and 0 < cutoff_hz < sample_rate_hz / 2):
            raise ValueError(
                f"cutoff_hz: {cutoff_hz!r} must be in (0, {sample_rate_hz / 2:g}) "
                f"(below half the {sample_rate_hz:g} Hz sample rate)"
            )
        self.order = order
        self.cutoff_hz = cutoff_hz
        self.sample_rate_hz = sample_rate_hz
        self.channels = channels
        # Each section: (b0, b1, b2, a1, a2); a first-order section has b2 = a2 = 0.
        self.sections: list[tuple[float, float, float, float, float]] = []
        if order > 0:
            k = math.tan(math.pi * cutoff_hz / sample_rate_hz)
            for i in range(order // 2):
                inv_q = 2.0 * math.sin(math.pi * (2 * i + 1) / (2 * order))
                norm = 1.0 / (1.0 + k * inv_q + k * k)
                b0 = k * k * norm
                self.sections.append(
                    (b0, 2.0 * b0, b0, 2.0 * (k * k - 1.0) * norm, (1.0 - k * inv_q + k * k) * norm)
                )
            if order % 2:
                norm = 1.0 / (1.0 + k)
                self.sections.append((k * norm, k * norm, 0.0, (k - 1.0) * norm, 0.0))
        # State as plain float lists, one per section: a 6-channel numpy update costs
        # ~15 µs per physics step in array-call overhead, the same float operations
        # on Python floats (same order, so bit-identical results) a few µs.
        self._s1: list[list[float]] = [[0.0] * channels for _ in self.sections]
        self._s2: list[list[float]] = [[0.0] * channels for _ in self.sections]
        self._y: list[float] = [0.0] * channels

    def _as_list(self, x: np.ndarray | list[float]) -> list[float]:
        values = np.asarray(x, dtype=np.float64)
        if values.shape != (self.channels,):
            raise ValueError(f"x: shape {values.shape}, expected ({self.channels},)")
        out: list[float] = values.tolist()
        return out

    def reset(self, x: np.ndarray) -> np.ndarray:
        """Set the state to steady state at constant input ``x`` (DC gain is 1); returns ``x``."""
        xs = self._as_list(x)
        for i, (_b0, b1, b2, a1, a2) in enumerate(self.sections):
            # Steady state of DF2T with y = x: s2 = (b2 - a2) x, s1 = (b1 - a1) x + s2.
            g2, g1 = b2 - a2, b1 - a1
            s2 = [g2 * v for v in xs]
            self._s2[i] = s2
            self._s1[i] = [g1 * v + w for v, w in zip(xs, s2, strict=True)]
        self._y = xs
        return np.array(xs)

    def step(self, x: np.ndarray) -> np.ndarray:
        """Feed one sample per channel; returns the filtered output."""
        self.step_floats(self._as_list(x))
        return np.array(self._y)

    def step_floats(self, y: list[float]) -> None:
        """:meth:`step` for one sample given as ``channels`` Python floats; no return
        value (read :attr:`output`). Same operations, same order: same results."""
        if len(y) != self.channels:
            raise ValueError(f"x: {len(y)} values, expected {self.channels}")
        s1s, s2s = self._s1, self._s2
        for i, (b0, b1, b2, a1, a2) in enumerate(self.sections):
            s1, s2 = s1s[i], s2s[i]
            out = [b0 * u + a for u, a in zip(y, s1, strict=True)]
            s1s[i] = [b1 * u - a1 * v + b for u, v, b in zip(y, out, s2, strict=True)]
            s2s[i] = [b2 * u - a2 * v for u, v in zip(y, out, strict=True)]
            y = out
        self._y = y

    @property
    def output(self) -> np.ndarray:
        """The last output."""
        return np.array(self._y)

    def magnitude(self, f_hz: float) -> float:
        """Analytic |H| of this filter at ``f_hz``."""
        return butterworth_magnitude(f_hz, self.cutoff_hz, self.order, self.sample_rate_hz)
