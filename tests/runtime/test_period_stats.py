"""Realtime period statistics compare grid timers only; lateness counts every timer."""

from __future__ import annotations

from typing import Any

from services.runtime import HostOptions
from services.runtime.realtime import RealtimeHost
from tests.support.toycores import MS, ToySensor


def _host(core: Any) -> RealtimeHost:
    # _record_fire and _stats_values never touch the session.
    return RealtimeHost(core, session=None, options=HostOptions(rig="periods",  # type: ignore[arg-type]
                                                               runtime="realtime"))


def test_link_delivery_wakeups_are_not_periods() -> None:
    host = _host(ToySensor(period_ns=4 * MS))
    # A 4 ms grid with a 5 ms link: deliveries wake the timer at 4k + 1 ms.
    for k in range(1, 50):
        grid = 4 * k * MS
        host._record_fire(grid, grid + 30_000)          # grid timer, 30 µs late
        host._record_fire(grid + MS, grid + MS + 90_000)  # delivery, 90 µs late
    v = host._stats_values()
    assert v["period_p50_ns"] == 4 * MS
    assert v["period_p99_ns"] == 4 * MS
    assert v["period_max_dev_ns"] == 0.0 and v["period_dev_p99_ns"] == 0.0
    # lateness keeps the delivery wake-ups: half the timers are 90 µs late
    assert v["lateness_p99_ns"] == 90_000 and v["lateness_p50_ns"] in (30_000, 90_000)


def test_skipped_grid_instant_is_not_a_double_period() -> None:
    host = _host(ToySensor(period_ns=4 * MS))
    for t, late in ((4, 0), (8, 100_000), (16, 0), (20, 50_000)):  # 12 ms skipped
        host._record_fire(t * MS, t * MS + late)
    v = host._stats_values()
    # periods 4 - 0.1 ... : (8.1 - 4) and (20.05 - 16); never the 8 ms gap
    assert sorted([v["period_p50_ns"], v["period_p99_ns"]]) == [4_050_000, 4_100_000]
    assert v["period_max_dev_ns"] == 100_000


def test_core_without_period_uses_every_timer() -> None:
    core = ToySensor(period_ns=4 * MS)
    del core.period_ns  # like the plant: every wake-up is a step
    host = _host(core)
    for t in (1, 2, 3, 5):
        host._record_fire(t * MS, t * MS)
    v = host._stats_values()
    assert v["period_max_dev_ns"] == 0.0 and v["period_p99_ns"] == 2 * MS
