"""The stability criterion on synthetic force traces."""

from __future__ import annotations

import numpy as np
import pytest

from services.apps.suite.criterion import StabilityCriterion, contact_losses, judge

F_D = 10.0
T = np.arange(0.0, 60.0, 0.05)


def _noise(seed: int = 1, std: float = 0.2) -> np.ndarray:
    return np.random.default_rng(seed).normal(0.0, std, T.shape)


def _settling() -> np.ndarray:
    # Contact at 2 s, overshoot to ~16 N, decaying 20 s ringing, sensor noise.
    f = np.where(T < 2, 0.0,
                 F_D * (1 - np.exp(-(T - 2) / 1.5)) + 6.5 * np.exp(-(T - 2) / 12)
                 * np.sin(2 * np.pi * (T - 2) / 20))
    return np.maximum(f + _noise(), 0.0)


def test_settling_trace_is_stable() -> None:
    v = judge(T, _settling(), F_d=F_D, steady_from_s=40)
    assert v.stable, v.reasons
    assert v.contact_losses == 0
    assert v.mean_force_N is not None and abs(v.mean_force_N - F_D) < 0.5


def test_bouncing_limit_cycle_is_unstable() -> None:
    # ~1 Hz, 0 <-> 30 N after contact (notes: past the critical latency).
    f = np.where(T < 2, 0.0, np.maximum(0.0, 30 * np.sin(2 * np.pi * T)) ) + np.abs(_noise())
    v = judge(T, f, F_d=F_D, steady_from_s=40)
    assert not v.stable and v.limit_cycle
    assert v.contact_losses > 10
    assert any("bouncing" in r for r in v.reasons)


def test_runaway_is_unbounded() -> None:
    f = np.where(T < 2, 0.0, np.exp((T - 2) / 8))
    v = judge(T, f, F_d=F_D, steady_from_s=40)
    assert not v.stable and not v.bounded
    assert any("peak" in r for r in v.reasons)


def test_static_error_is_not_settled() -> None:
    # VTS as written settles at kp/(1+kp) F_d = 2.86 N; here a milder 8 N.
    f = np.where(T < 2, 0.0, 8.0) + _noise()
    v = judge(T, np.maximum(f, 0), F_d=F_D, steady_from_s=40)
    assert not v.stable and not v.settled and v.bounded and not v.limit_cycle
    assert any("steady mean" in r for r in v.reasons)


def test_sustained_oscillation_in_contact_is_a_limit_cycle() -> None:
    # Stays in contact (never back to 0) but oscillates +-5 N: amplitude check.
    f = np.where(T < 2, 0.0, F_D + 5 * np.sin(2 * np.pi * 0.5 * T)) + _noise()
    v = judge(T, f, F_d=F_D, steady_from_s=40)
    assert v.contact_losses == 0
    assert v.limit_cycle and not v.stable
    assert v.amplitude_N is not None and v.amplitude_N > 4


def test_protective_stop_fails_but_watchdog_only_reports() -> None:
    f = _settling()
    assert not judge(T, f, F_d=F_D, steady_from_s=40, stops={"protective_stop": 1}).stable
    v = judge(T, f, F_d=F_D, steady_from_s=40, stops={"watchdog_stop": 2})
    assert v.stable and v.stops == {"watchdog_stop": 2}


def test_never_reaching_the_surface_is_not_stable() -> None:
    v = judge(T, np.abs(_noise()), F_d=F_D, steady_from_s=40)
    assert not v.stable and not v.settled


def test_non_finite_force_is_unbounded() -> None:
    f = _settling()
    f[100] = np.nan
    v = judge(T, f, F_d=F_D, steady_from_s=40)
    assert not v.bounded and not v.stable


def test_contact_losses_hysteresis() -> None:
    # Noise around 0 and around F_d never counts; a real drop does.
    assert contact_losses(np.array([0, 0.8, 0.2, 0.9, 6, 1.5, 6, 0.5, 6]), 5, 1) == 1
    assert contact_losses(np.array([0.0, 0.4, 0.1]), 5, 1) == 0


def test_criterion_validation() -> None:
    with pytest.raises(ValueError, match="contact_off_factor"):
        StabilityCriterion(contact_on_factor=0.1, contact_off_factor=0.2)
    with pytest.raises(ValueError, match="peak_factor"):
        StabilityCriterion(peak_factor=0)


def test_a_decaying_ring_in_a_short_window_is_told_from_a_sustained_one() -> None:
    """Issue 28: the same amplitude failure, once a transient the window is too short
    for, once a cycle that never ends; the verdict says which."""
    ring = np.where(T < 2, 0.0, F_D + 8.0 * np.exp(-(T - 2) / 12) * np.sin(2 * np.pi * T / 5))
    v = judge(T, ring + _noise(), F_d=F_D, steady_from_s=8)
    assert not v.stable and v.oscillation == "decaying"
    assert any("not settled within the window" in r for r in v.reasons), v.reasons
    # The same ring, run long enough: stable.
    assert judge(T, ring + _noise(), F_d=F_D, steady_from_s=50).stable
    steady = np.where(T < 2, 0.0, F_D + 4.0 * np.sin(2 * np.pi * T / 5))
    w = judge(T, steady + _noise(), F_d=F_D, steady_from_s=12)
    assert not w.stable and w.oscillation == "sustained"
    assert any("diverging or bouncing" in r for r in w.reasons), w.reasons
    assert judge(T, _settling(), F_d=F_D, steady_from_s=40).oscillation is None
