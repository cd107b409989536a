"""Realtime: one core against the wall clock (``CLOCK_MONOTONIC`` minus a shared t0).

Timers are absolute deadlines from the core's ``next_wakeup_ns()`` (the cores'
grids are ``k * period``, so nothing drifts); the host sleeps on its inbox until
:data:`SPIN_NS` before a deadline, then spins. Messages are handled as they
arrive, with ``now`` = their arrival time. ``ServiceStats`` carry the timing
fidelity: timer lateness, achieved periods against the grid, overruns.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import zenoh

from protocol import ClockTick, DecodeError, Message, Topic
from services.core import ServiceCore
from services.runtime.host import (
    HostError,
    HostOptions,
    Inbox,
    ServiceHost,
    Stopped,
    percentile,
)
from services.runtime.zenoh_session import LivelinessWatcher

__all__ = ["SPIN_NS", "START_T0_KEY", "START_UNTIL_KEY", "RealtimeHost", "wait_until_due"]

#: sleep until this long before a deadline, then spin (notes/zenoh.md)
SPIN_NS = 200_000
#: Manifest keys of the realtime start tick (``ClockTick`` round 0).
START_T0_KEY = "t0_monotonic_ns"
START_UNTIL_KEY = "until_ns"


def wait_until_due(inbox: Inbox, arrived: Callable[[], bool], wakeup_ns: int | None,
                   until_ns: int | None, now: Callable[[], int]) -> None:
    """(``inbox.cond`` held.) Sleep until :data:`SPIN_NS` before ``wakeup_ns``, an arrival
    (``arrived()``) or a stop; bounded by ``until_ns`` and a 1 s ceiling per wait."""
    while not arrived() and not inbox.stop:
        left = (wakeup_ns if wakeup_ns is not None else now() + 1_000_000_000) - now() - SPIN_NS
        if until_ns is not None:
            left = min(left, until_ns - now())
        if left <= 0:
            return
        inbox.cond.wait(min(left, 1_000_000_000) / 1e9)


class RealtimeHost(ServiceHost):
    """One core on wall-clock deadlines; stops at ``until_ns``, a stop tick or a signal."""

    def __init__(self, core: ServiceCore, session: zenoh.Session, options: HostOptions) -> None:
        if options.runtime != "realtime":
            raise ValueError("a RealtimeHost runs in realtime only")
        super().__init__(core, session, options)
        self._fire_dev_ns: list[int] = []  # actual - scheduled, per timer
        self._periods_ns: list[int] = []
        self._devs: list[int] = []  # achieved - nominal period
        self._last_fire: tuple[int, int] | None = None  # (scheduled, actual), on the grid
        # A core's timer grid (k * period_ns). Link deliveries wake the same timer
        # off the grid; period statistics compare grid timers only, or a sensor with
        # a 5 ms link on a 4 ms grid would report 1 ms / 3 ms "periods".
        grid = getattr(core, "period_ns", None)
        self._grid_ns: int | None = grid if isinstance(grid, int) and grid > 0 else None
        self._grid_phase: int | None = None
        self._overruns = 0

    def _deliver(self, topic: Topic, item: Message | DecodeError, arrival_ns: int) -> None:
        self.inbox.stream.append((arrival_ns, topic, item))

    def _accept_tick(self, tick: ClockTick) -> bool:
        if tick.stop:
            self.inbox.stop = True
        return True

    def _after_arrival(self) -> None:
        """Nothing to run: the host's loop takes the stream when it wakes."""

    def _runtime_stats(self, v: dict[str, float]) -> None:
        if self._fire_dev_ns:
            v["lateness_p50_ns"] = percentile(self._fire_dev_ns, 50)
            v["lateness_p99_ns"] = percentile(self._fire_dev_ns, 99)
            v["lateness_max_ns"] = float(max(self._fire_dev_ns))
        if self._periods_ns:
            v["period_p50_ns"] = percentile(self._periods_ns, 50)
            v["period_p99_ns"] = percentile(self._periods_ns, 99)
            abs_devs = [abs(p) for p in self._devs]
            v["period_dev_p50_ns"] = percentile(abs_devs, 50)
            v["period_dev_p99_ns"] = percentile(abs_devs, 99)
            v["period_max_dev_ns"] = float(max(abs_devs))
        v["overruns"] = float(self._overruns)

    def _main(self, watcher: LivelinessWatcher) -> None:
        self._run_realtime()
        if self.opt.stats:  # the final figures, whatever the interval
            self.publish_stats()

    def _run_realtime(self) -> None:
        core = self.core
        inbox = self.inbox
        if self.opt.t0_ns is None and self.opt.wait_start:
            self._wait_start_tick()
        t0 = self.opt.t0_ns if self.opt.t0_ns is not None else time.monotonic_ns()
        self.opt.t0_ns = t0

        def now() -> int:
            return time.monotonic_ns() - t0

        self._now = max(0, now())
        self.publish(core.start(self._now))
        until = self.opt.until_ns
        while True:
            w = core.next_wakeup_ns()
            with inbox.cond:
                wait_until_due(inbox, lambda: bool(inbox.stream) or self.has_queries(), w,
                               until, now)
                if inbox.stop:
                    return
                items, inbox.stream = inbox.stream, []
            self._handle_arrivals(items, t0)
            self.answer_queries()  # an unlock request, at its arrival
            if until is not None and now() >= until:
                self._handle_arrivals(self._arrived_before(t0 + until), t0)
                return
            w = core.next_wakeup_ns()
            if w is not None and not items:
                while now() < w:  # spin the last SPIN_NS for a tight deadline
                    pass
            if w is not None and now() >= w:
                actual = now()
                self._record_fire(w, actual)
                self._now = w
                self.publish(core.on_timer(w))
                nw = core.next_wakeup_ns()
                if nw is not None and nw <= now():
                    self._overruns += 1
            self._now = max(self._now, now())
            self.maybe_stats()

    def _handle_arrivals(self, items: list[tuple[int, Topic, Message | DecodeError]],
                         t0: int) -> None:
        core = self.core
        for arrival, topic, item in items:
            self._now = max(arrival - t0, self._now)
            if isinstance(item, DecodeError):
                self.invalid_count += 1
                self.publish(core.on_invalid(topic, item, self._now))
            elif item.source != self.name:
                self.publish(core.on_message(topic, item, self._now))

    def _arrived_before(self, end_monotonic_ns: int) -> list[tuple[int, Topic,
                                                                   Message | DecodeError]]:
        """At the run's end: what arrived before it and is not handled yet. A host that
        lags its input (a loaded machine) still handles, and counts, every message that
        reached it during the run."""
        with self.inbox.cond:
            items, self.inbox.stream = self.inbox.stream, []
        return [it for it in items if it[0] < end_monotonic_ns]

    def _wait_start_tick(self) -> None:
        """Realtime start barrier: wait for the supervisor's round-0 tick.

        Its manifest carries ``t0_monotonic_ns`` (time 0 of the rig on
        CLOCK_MONOTONIC, shared by every process of one host or container set)
        and optionally ``until_ns``.
        """
        deadline = time.monotonic() + self.opt.start_timeout_s
        with self.inbox.cond:
            while True:
                for tick in self.inbox.ticks:
                    if tick.round == 0 and START_T0_KEY in tick.manifest:
                        self.opt.t0_ns = tick.manifest[START_T0_KEY]
                        if START_UNTIL_KEY in tick.manifest and self.opt.until_ns is None:
                            self.opt.until_ns = tick.manifest[START_UNTIL_KEY]
                        self.inbox.ticks.clear()
                        return
                if self.inbox.stop:
                    raise Stopped("start")
                left = deadline - time.monotonic()
                if left <= 0:
                    raise HostError(f"no start tick within {self.opt.start_timeout_s:.0f} s")
                self.inbox.cond.wait(left)

    def _record_fire(self, scheduled: int, actual: int) -> None:
        # Lateness counts every timer (deliveries too): it is the fidelity figure.
        self._fire_dev_ns.append(actual - scheduled)
        g = self._grid_ns
        if g is not None:
            # The grid's phase is the first timer's (the real cores' grids are
            # k * period; a core started off zero keeps its own phase).
            if self._grid_phase is None:
                self._grid_phase = scheduled % g
            if scheduled % g != self._grid_phase:
                return  # an off-grid wake-up (a link delivery): not a period sample
        if self._last_fire is not None:
            ps, pa = self._last_fire
            # Only consecutive grid instants make a period (a skipped one would
            # read as a double period).
            if g is None or scheduled - ps == g:
                self._periods_ns.append(actual - pa)
                self._devs.append((actual - pa) - (scheduled - ps))
        self._last_fire = (scheduled, actual)
        if len(self._fire_dev_ns) > 100_000:  # bounded memory on long runs
            del self._fire_dev_ns[:50_000]
        if len(self._periods_ns) > 100_000:
            del self._periods_ns[:50_000], self._devs[:50_000]

