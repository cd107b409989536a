"""Butterworth low-pass: coefficients give the analytic response; state and validation."""

from __future__ import annotations

import math

import numpy as np
import pytest

from services.ft_sensor import ButterworthLowpass, butterworth_magnitude

FS = 1000.0


def measured_gain(filt: ButterworthLowpass, f_hz: float, n: int = 2000, settle: int = 600) -> float:
    """Steady-state amplitude of the response to a unit sinusoid (least-squares fit)."""
    t = np.arange(n) / FS
    x = np.sin(2 * math.pi * f_hz * t)
    filt.reset(np.zeros(filt.channels))
    y = np.array([filt.step(np.full(filt.channels, xi))[0] for xi in x])
    tt = t[settle:]
    basis = np.column_stack([np.sin(2 * math.pi * f_hz * tt), np.cos(2 * math.pi * f_hz * tt),
                             np.ones_like(tt)])
    coef, *_ = np.linalg.lstsq(basis, y[settle:], rcond=None)
    return float(math.hypot(coef[0], coef[1]))


@pytest.mark.parametrize("order", [1, 2, 3, 4])
def test_gain_matches_the_discretised_butterworth(order: int) -> None:
    filt = ButterworthLowpass(order, 20.0, FS, channels=1)
    for f in (2.0, 10.0, 20.0, 50.0, 150.0):
        assert measured_gain(filt, f) == pytest.approx(filt.magnitude(f), rel=0.01, abs=1e-4)


def test_cutoff_is_minus_3_db_and_response_tracks_the_analog_one_below_nyquist() -> None:
    for order in (1, 2, 5):
        assert butterworth_magnitude(20.0, 20.0, order, FS) == pytest.approx(1 / math.sqrt(2))
        for f in (5.0, 20.0, 40.0):
            analog = 1 / math.sqrt(1 + (f / 20.0) ** (2 * order))
            assert butterworth_magnitude(f, 20.0, order, FS) == pytest.approx(analog, rel=0.03)
    # Above the cutoff each order attenuates more: 4th order at 5 fc is ~ -56 dB.
    assert butterworth_magnitude(100.0, 20.0, 4, FS) < 2e-3


def test_dc_gain_is_one_and_reset_starts_in_steady_state() -> None:
    filt = ButterworthLowpass(3, 30.0, FS)
    x = np.array([1.0, -2.0, 3.0, 0.1, -0.2, 0.3])
    filt.reset(x)
    for _ in range(50):
        y = filt.step(x)
    np.testing.assert_allclose(y, x, rtol=1e-12)


def test_order_zero_passes_through() -> None:
    filt = ButterworthLowpass(0, 0.0, FS)
    x = np.arange(6.0)
    np.testing.assert_array_equal(filt.step(x), x)


@pytest.mark.parametrize(("order", "cutoff", "field"),
                         [(9, 10.0, "order"), (-1, 10.0, "order"), (2, 0.0, "cutoff_hz"),
                          (2, 500.0, "cutoff_hz")])
def test_invalid_filter(order: int, cutoff: float, field: str) -> None:
    with pytest.raises(ValueError, match=rf"^{field}: "):
        ButterworthLowpass(order, cutoff, FS)


@pytest.mark.parametrize("order", [0, 1, 2, 3, 4])
def test_step_floats_is_step_bit_for_bit(order: int) -> None:
    rng = np.random.default_rng(order)
    a = ButterworthLowpass(order, 100.0, 1000.0)
    b = ButterworthLowpass(order, 100.0, 1000.0)
    x0 = rng.standard_normal(6)
    a.reset(x0)
    b.reset(x0)
    for _ in range(200):
        x = rng.standard_normal(6) * 10.0
        want = a.step(x)
        b.step_floats(x.tolist())
        assert np.array_equal(b.output, want) and np.array_equal(a.output, want)
    with pytest.raises(ValueError):
        b.step_floats([0.0] * 5)
