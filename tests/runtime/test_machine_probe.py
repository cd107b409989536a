"""The machine probe: a bare sleep-then-spin loop's lateness, alone and beside a run."""

from __future__ import annotations

import pytest

from services.runtime.machine_probe import (
    BESIDE_PERIOD_NS,
    bare_loop,
    collect,
    machine_line,
    start_beside,
)


def test_bare_loop_counts_every_deadline() -> None:
    r = bare_loop(0.05, 1_000_000)
    # every deadline is met late or skipped (a loaded machine skips some), none twice
    assert r.n + r.missed == 50 and r.n >= 1 and r.period_ns == 1_000_000
    assert 0 <= r.p50_ns <= r.p99_ns <= r.max_ns
    assert f"{r.n} deadlines" in machine_line(r)
    with pytest.raises(ValueError):
        bare_loop(0.0)


def test_the_probe_beside_a_run_is_a_process_that_reports() -> None:
    r = collect(start_beside(3.0), timeout_s=30.0)
    # it ends at the instant given, however long its interpreter took to start
    assert r is not None and r.period_ns == BESIDE_PERIOD_NS and r.n + r.missed <= 300


def test_the_probe_spins_as_the_hosts_do() -> None:
    from services.runtime import machine_probe, realtime

    assert machine_probe.SPIN_NS == realtime.SPIN_NS


def test_cpu_speed_counts_fixed_work_per_window_of_cpu_time() -> None:
    from services.runtime.machine_probe import cpu_speed

    r = cpu_speed(0.3, window_ns=50_000_000)
    assert r.windows >= 1 and r.window_ns == 50_000_000
    assert 0 < r.min <= r.p10 <= r.median <= r.max and r.spread >= 1.0
    one = cpu_speed(0.0, window_ns=20_000_000)  # at least one window, however short
    assert one.windows == 1 and one.spread == 1.0
