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
    assert up.first_bad is None and up.critical is None and up.stable_side == "all"
    assert up.boundaries == () and len(up.probes) == 2
    assert up.stated("ms") == "stable for all values in [1 ms, 500 ms]"
    down = bisect_critical(lambda x: False, 1, 500, resolution=1, seeds=(5, 50))
    assert down.last_ok is None and down.critical is None and down.stable_side == "none"
    # both ends and the seeds are tried: a stable region may lie anywhere
    assert [x for x, _ in down.probes] == [1, 5, 50, 500]
    assert down.stated("ms", "sensor periods").startswith(
        "unstable for all sensor periods in [1 ms, 500 ms]")


def test_stable_below() -> None:
    r = bisect_critical(lambda x: x < 37.0, 1, 500, resolution=2, max_iter=20, quantum=1,
                        geometric=True)
    assert r.stable_side == "below" and len(r.boundaries) == 1
    b = r.boundaries[0]
    assert b.stable_at < 37.0 <= b.unstable_at and b.width <= 2 and not b.stable_above
    assert r.critical == b.unstable_at == r.first_bad and r.last_ok == b.stable_at
    assert "stable for latencies <= ~" in r.stated("ms", "latencies")


def test_stable_above_like_the_ur5_sensor_period() -> None:
    """UR5 NVTS: unstable at 1-8 ms sensor periods, stable from 16 ms (issue 18)."""
    calls: list[float] = []

    def ok(x: float) -> bool:
        calls.append(x)
        return x >= 12.0

    r = bisect_critical(ok, 1, 200, resolution=1, max_iter=10, quantum=1, geometric=True,
                        seeds=(4, 50))
    assert r.stable_side == "above" and len(r.boundaries) == 1
    b = r.boundaries[0]
    assert (b.unstable_at, b.stable_at) == (11.0, 12.0) and b.stable_above
    assert r.critical == 12.0 and r.last_ok is None and r.first_bad is None
    assert r.stated("ms", "sensor periods") == (
        "stable for sensor periods >= ~11.5 ms (12 ms stable, 11 ms unstable)")
    assert r.converged and len(calls) == len(set(calls))  # nothing probed twice


def test_band_gives_two_boundaries() -> None:
    r = bisect_critical(lambda x: 10.0 <= x < 80.0, 1, 500, resolution=2, max_iter=20,
                        quantum=1, geometric=True, seeds=(5, 50, 200))
    assert r.stable_side == "band" and len(r.boundaries) == 2
    low, high = r.boundaries
    assert low.stable_above and low.unstable_at < 10.0 <= low.stable_at
    assert not high.stable_above and high.stable_at < 80.0 <= high.unstable_at
    assert r.critical is None
    text = r.stated("ms", "latencies")
    assert text.startswith("stable for latencies between ~") and " and ~" in text


def test_a_band_between_unstable_ends_needs_a_stable_seed() -> None:
    band = lambda x: 10.0 <= x < 80.0  # noqa: E731
    assert bisect_critical(band, 1, 500, resolution=2).stable_side == "none"
    assert bisect_critical(band, 1, 500, resolution=2, seeds=(50,)).stable_side == "band"


def test_more_than_two_boundaries_are_all_reported() -> None:
    r = bisect_critical(lambda x: x < 10 or 40 <= x < 100, 1, 500, resolution=1, max_iter=20,
                        seeds=(20, 50, 200))
    assert r.stable_side == "mixed" and len(r.boundaries) == 3
    assert "not monotone: 3 boundaries" in r.stated()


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
