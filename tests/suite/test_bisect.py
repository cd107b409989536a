"""Bisection on synthetic monotone predicates."""

from __future__ import annotations

import pytest

from services.apps.suite.bisect import bisect_critical


@pytest.mark.parametrize("critical", [1.5, 7.0, 36.0, 108.0, 228.0, 499.0])
@pytest.mark.parametrize("geometric", [False, True])
def test_finds_the_threshold_within_resolution(critical: float, geometric: bool) -> None:
    calls: list[float] = []

    def ok(x: float) -> bool:
        calls.append(x)
        return x < critical

    r = bisect_critical(ok, 1.0, 500.0, resolution=2.0, max_iter=20, quantum=1.0,
                        geometric=geometric)
    assert r.converged
    assert r.last_ok is not None and r.first_bad is not None
    assert r.last_ok < critical <= r.first_bad
    assert r.first_bad - r.last_ok <= 2.0
    assert len(calls) <= 22
    assert r.critical == r.first_bad


def test_whole_range_stable_or_unstable() -> None:
    up = bisect_critical(lambda x: True, 1, 500, resolution=1)
    assert up.first_bad is None and up.critical is None and ">" in up.bound
    assert len(up.probes) == 2
    down = bisect_critical(lambda x: False, 1, 500, resolution=1)
    assert down.last_ok is None and "<" in down.bound and len(down.probes) == 1


def test_iterations_are_bounded() -> None:
    r = bisect_critical(lambda x: x < 123.456, 1, 500, resolution=1e-6, max_iter=5)
    assert len(r.probes) == 2 + 5
    assert not r.converged


def test_quantum_stops_when_it_cannot_split() -> None:
    r = bisect_critical(lambda x: x < 10.5, 1, 500, resolution=0.1, max_iter=50, quantum=1.0)
    assert (r.last_ok, r.first_bad) == (10.0, 11.0)
    assert r.converged and len(r.probes) < 15


def test_bad_arguments() -> None:
    with pytest.raises(ValueError):
        bisect_critical(lambda x: True, 5, 5, resolution=1)
    with pytest.raises(ValueError):
        bisect_critical(lambda x: True, 0, 5, resolution=1, geometric=True)
