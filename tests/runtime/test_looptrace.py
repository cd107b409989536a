"""The realtime loop's trace (phases, stall events, windows) and its bounded histograms."""

from __future__ import annotations

import random
import time
from typing import Any

from protocol import Event, decode
from services.runtime import HostOptions
from services.runtime.host import percentile
from services.runtime.looptrace import (
    PHASES,
    STALL_EVENTS_PER_S,
    STALL_NS,
    STATS,
    STEP,
    LoopTrace,
    Quantiles,
    phase_breakdown,
)
from services.runtime.realtime import RealtimeHost
from tests.support.toycores import MS, ToySensor


def test_quantiles_match_the_exact_percentiles_to_three_digits() -> None:
    rng = random.Random(7)
    xs = [int(rng.lognormvariate(11, 1.5)) for _ in range(20_000)]
    q = Quantiles(xs)
    assert len(q) == len(xs) and q.max == max(xs)
    for p in (0, 1, 50, 90, 99, 99.9, 100):
        exact = percentile(xs, p)
        assert exact * 0.99 - 1 <= q.percentile(p) <= exact, p


def test_quantiles_are_exact_for_few_digits_and_small_values() -> None:
    q = Quantiles([30_000, 90_000, 4_050_000, 999, -1234])
    assert q.percentile(0) == 0 and q.percentile(100) == 4_050_000 == q.max
    assert q.percentile(50) == 30_000
    assert Quantiles().percentile(99) == 0.0 and Quantiles().max is None


def test_trace_charges_the_phase_it_leaves() -> None:
    tr = LoopTrace()
    tr.start()
    t0 = tr.snapshot()
    tr.switch(STEP)
    cpu_end = time.thread_time_ns() + 3 * MS
    wall_end = time.monotonic() + 10.0
    while time.thread_time_ns() < cpu_end and time.monotonic() < wall_end:
        pass  # 3 ms of this thread's CPU in "step" (bounded in wall time too)
    tr.switch(STATS)
    time.sleep(0.003)  # off CPU in "stats"
    b = phase_breakdown(tr.snapshot(), t0)
    assert b["step_ns"] - b["step_offcpu_ns"] >= 3 * MS  # the CPU it used
    assert b["stats_ns"] >= 3 * MS and b["stats_offcpu_ns"] >= 2 * MS
    assert set(k[:-len("_ns")] for k in b if not k.endswith("_offcpu_ns")) <= set(PHASES)


class _Put:
    def __init__(self, sent: list[tuple[str, bytes]], k: str) -> None:
        self.sent, self.k = sent, k

    def put(self, data: bytes) -> None:
        self.sent.append((self.k, data))


class _Session:
    """Records what a host puts: the host's own publishing path, no network needed."""

    def __init__(self) -> None:
        self.sent: list[tuple[str, bytes]] = []

    def declare_publisher(self, k: str, **_: Any) -> _Put:
        return _Put(self.sent, k)


def test_a_late_timer_is_an_event_naming_the_phase_and_a_window() -> None:
    session = _Session()
    host = RealtimeHost(ToySensor(period_ns=4 * MS), session,  # type: ignore[arg-type]
                        HostOptions(rig="trace", runtime="realtime"))
    host._record_fire(4 * MS, 4 * MS + 10_000)
    tr = host.trace
    back = tr.switch(STATS)
    time.sleep(0.004)  # the loop held up in "stats"
    tr.switch(back)
    host._record_fire(8 * MS, 8 * MS + STALL_NS + 1)
    assert host.tx.flush(10.0)  # puts leave through the session's sender thread
    events = [decode(d, Event) for k, d in session.sent if "/events/timing/" in k]
    assert len(events) == 1
    ev = events[0]
    assert ev.kind == "realtime_stall" and ev.values["lateness_ns"] == STALL_NS + 1
    assert ev.values["stats_ns"] >= 4 * MS and "stats" in ev.detail
    for k in range(3, 3 + 2 * STALL_EVENTS_PER_S):  # rate-limited per window
        host._record_fire(4 * k * MS, 4 * k * MS + 3 * STALL_NS)
    assert host.tx.flush(10.0)
    sent = sum("/events/timing/" in k for k, _ in session.sent)
    assert sent == STALL_EVENTS_PER_S
    v = host._stats_values()
    assert v["window.timers"] == 2 + 2 * STALL_EVENTS_PER_S
    assert v["window.stalls"] == 1 + 2 * STALL_EVENTS_PER_S
    assert v["window.lateness_max_ns"] == 3 * STALL_NS and v["window.stats_ns"] >= 4 * MS
    assert host._stats_values()["window.timers"] == 0  # a new window
