"""Realtime: one core against the wall clock (``CLOCK_MONOTONIC`` minus a shared t0).

Timers are absolute deadlines from the core's ``next_wakeup_ns()`` (the cores'
grids are ``k * period``, so nothing drifts); the host sleeps on its inbox until
:data:`SPIN_NS` before a deadline, then spins. Messages are handled as they
arrive, with ``now`` = their arrival time. ``ServiceStats`` carry the timing
fidelity: timer lateness, achieved periods against the grid, overruns.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from typing import Any

import zenoh

from protocol import ClockTick, DecodeError, Event, Message, Topic, encode
from services.core import Outbound, ServiceCore
from services.runtime.host import (
    HostError,
    HostOptions,
    Inbox,
    ServiceHost,
    Stopped,
)
from services.runtime.looptrace import (
    DELIVERIES,
    ENCODE,
    LOOP,
    PUT,
    SPIN,
    STALL_EVENTS_PER_S,
    STALL_NS,
    STATS,
    STEP,
    WAIT,
    LoopTrace,
    Quantiles,
    describe,
    phase_breakdown,
    read_runqueue_ns,
    read_steal_ns,
    warm_up,
)
from services.runtime.realtime_tx import PutSender, QueuedPublisher
from services.runtime.zenoh_session import LivelinessWatcher, rig_block_zids

__all__ = ["SPIN_NS", "START_T0_KEY", "START_UNTIL_KEY", "RealtimeHost", "wait_until_due"]

#: sleep until this long before a deadline, then spin (notes/zenoh.md)
SPIN_NS = 200_000
#: queued messages beyond which a publish hands over whatever its topics
HAND_OVER_BACKLOG = 8
#: at the end, how long the session's sender may take to hand its queue to Zenoh (s):
#: more than Zenoh's 5 s ``wait_before_close`` on a blocked transport
FLUSH_TIMEOUT_S = 10.0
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

    #: BLOCK, as in lockstep, unless the launcher named the rig's own processes
    #: (:data:`~services.runtime.zenoh_session.ENV_BLOCK_ZIDS`): then DROP, and the
    #: session's egress overwrite makes every put toward those processes (the recorder,
    #: the emulated hardware) BLOCK, so the recording holds everything, while toward any
    #: other subscriber (a swapped controller, a monitor) a put waits at most 0.1 ms and
    #: is dropped for that subscriber alone (services/runtime/zenoh_session.py
    #: ``rig_qos``). DROP for every destination was tried and lost the rig's own messages
    #: toward the recorder under tests/robustness/test_fuzz.py's flood (26533 of 30000);
    #: BLOCK for every destination let a starved swapped controller hold a put for 5.0 s,
    #: Zenoh's block timeout, after which Zenoh closed its transport. The loop itself
    #: never waits in a put either way: its puts go through the session's
    #: :class:`PutSender` thread (services/runtime/realtime_tx.py).
    congestion_control = zenoh.CongestionControl.BLOCK

    def __init__(self, core: ServiceCore, session: zenoh.Session, options: HostOptions) -> None:
        if options.runtime != "realtime":
            raise ValueError("a RealtimeHost runs in realtime only")
        super().__init__(core, session, options)
        if rig_block_zids():
            self.congestion_control = zenoh.CongestionControl.DROP
        # Histograms, not lists: sorting a run's samples at every ServiceStats cost
        # ~1.5 ms per second of run, in one go, on the loop (a 90 ms stall at 60 s).
        self._fire_dev_ns = Quantiles()  # actual - scheduled, per timer
        self._periods_ns = Quantiles()
        self._abs_devs = Quantiles()  # |achieved - nominal period|
        self._last_fire: tuple[int, int] | None = None  # (scheduled, actual), on the grid
        # A core's timer grid (k * period_ns). Link deliveries wake the same timer
        # off the grid; period statistics compare grid timers only, or a sensor with
        # a 5 ms link on a 4 ms grid would report 1 ms / 3 ms "periods".
        grid = getattr(core, "period_ns", None)
        self._grid_ns: int | None = grid if isinstance(grid, int) and grid > 0 else None
        self._grid_phase: int | None = None
        self._overruns = 0
        #: the session's puts, off the loop (a group's members share the group's)
        self.tx = PutSender(name=f"forcehil-tx-{core.name}")
        self._qpubs: dict[tuple[Topic, str], QueuedPublisher] = {}
        #: topics whose puts may wait until the loop next sleeps, or until
        #: HAND_OVER_BACKLOG are queued (a loop behind its deadlines never sleeps: the
        #: backlog then held every later message 2.4 s at p99, measured): a hand-over
        #: costs two thread switches, ~0.1 ms a step at 1 kHz (measured)
        self.hand_over_skip: frozenset[Topic] = frozenset()
        warm_up()  # here, before any t0 is set: it takes a while the first time
        #: where the loop's time goes (a group's members share the group's)
        self.trace = LoopTrace()
        self._trace_at_fire = self.trace.snapshot()
        # The stats window (since the last ServiceStats): lateness, phases, stalls.
        self._win_late = Quantiles()
        self._win_stalls = 0
        self._win_events = 0
        self._win_trace = self._trace_at_fire
        self._win_cb = (0, 0, 0, 0)  # trace's callbacks, callback_ns, gc_ns, gc_full then
        self._gc_at_fire = 0
        self._win_runq = read_runqueue_ns()
        self._win_steal = read_steal_ns()
        self._win_t = time.monotonic_ns()

    def _pub(self, topic: Topic, suffix: str = "") -> Any:
        """The key's publisher, its puts queued to the session's sender thread. Stats and
        events are always queued (they carry the overflow count); data is dropped, and
        counted, only when the queue is full."""
        p = self._qpubs.get((topic, suffix))
        if p is None:
            p = QueuedPublisher(self.tx, super()._pub(topic, suffix),
                                always=topic in (Topic.STATS, Topic.EVENTS))
            self._qpubs[(topic, suffix)] = p
        return p

    def run(self) -> int:
        try:
            return super().run()
        finally:
            # Everything queued reaches Zenoh before the session closes (bounded).
            if not self.tx.close(FLUSH_TIMEOUT_S):
                print(f"service host {self.name}: {self.tx.pending()} messages not sent "
                      f"within {FLUSH_TIMEOUT_S:g} s at the end", file=sys.stderr)

    def publish(self, outs: list[Outbound]) -> None:
        # Encoding and the put timed apart. The put is a queue append (PutSender): a put
        # held by congestion control waits in the sender thread, not here.
        if not outs:
            return
        tr = self.trace
        back = tr.switch(ENCODE)
        for ob in outs:
            data = encode(ob.message)
            tr.switch(PUT)
            self._pub(ob.topic, ob.suffix).put(data)
            tr.switch(ENCODE)
        if self.tx.pending() > HAND_OVER_BACKLOG or any(
                ob.topic not in self.hand_over_skip for ob in outs):
            tr.switch(PUT)
            self.tx.hand_over()  # the puts now (bounded), not after the rest of the instant
        tr.switch(back)

    def _on_input(self, topic: Topic) -> Callable[[zenoh.Sample], None]:
        inner = super()._on_input(topic)
        tr = self.trace

        def handle(sample: zenoh.Sample) -> None:
            t = time.monotonic_ns()
            inner(sample)
            # Unlocked sums from Zenoh's threads: a lost increment is noise, not a fault.
            tr.callbacks += 1
            tr.callback_ns += time.monotonic_ns() - t
        return handle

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
            v["lateness_p50_ns"] = self._fire_dev_ns.percentile(50)
            v["lateness_p99_ns"] = self._fire_dev_ns.percentile(99)
            v["lateness_max_ns"] = float(self._fire_dev_ns.max or 0)
        if self._periods_ns:
            v["period_p50_ns"] = self._periods_ns.percentile(50)
            v["period_p99_ns"] = self._periods_ns.percentile(99)
            v["period_dev_p50_ns"] = self._abs_devs.percentile(50)
            v["period_dev_p99_ns"] = self._abs_devs.percentile(99)
            v["period_max_dev_ns"] = float(self._abs_devs.max or 0)
        v["overruns"] = float(self._overruns)
        v.update(self.tx.figures())
        self._window_stats(v)

    def _window_stats(self, v: dict[str, float]) -> None:
        """``window.*``: the span since the previous ServiceStats, so the recording holds
        a time series of lateness and of what the loop did (the figures above are the
        run's)."""
        tr = self.trace
        snap = tr.snapshot()
        t = time.monotonic_ns()
        late = self._win_late
        v["window.span_ns"] = float(t - self._win_t)
        v["window.timers"] = float(len(late))
        if late:
            v["window.lateness_p99_ns"] = late.percentile(99)
            v["window.lateness_max_ns"] = float(late.max or 0)
        v["window.stalls"] = float(self._win_stalls)
        v.update(phase_breakdown(snap, self._win_trace, "window."))
        v["window.callbacks"] = float(tr.callbacks - self._win_cb[0])
        v["window.callback_ns"] = float(tr.callback_ns - self._win_cb[1])
        v["window.gc_ns"] = float(tr.gc_ns - self._win_cb[2])
        v["window.gc_full"] = float(tr.gc_full - self._win_cb[3])
        rq = read_runqueue_ns()
        if rq is not None and self._win_runq is not None:
            v["window.runqueue_ns"] = float(rq - self._win_runq)
        steal = read_steal_ns()
        if steal is not None and self._win_steal is not None:
            v["window.steal_ns"] = float(steal - self._win_steal)
        self._win_steal = steal
        self._win_late, self._win_stalls, self._win_events = Quantiles(), 0, 0
        self._win_trace, self._win_cb, self._win_runq, self._win_t = \
            snap, (tr.callbacks, tr.callback_ns, tr.gc_ns, tr.gc_full), rq, t

    def _main(self, watcher: LivelinessWatcher) -> None:
        try:
            self._run_realtime()
        finally:
            self.trace.stop()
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
        tr = self.trace
        tr.start()
        self.publish(core.start(self._now))
        until = self.opt.until_ns
        while True:
            w = core.next_wakeup_ns()
            with inbox.cond:
                tr.switch(WAIT)
                wait_until_due(inbox, lambda: bool(inbox.stream) or self.has_queries(), w,
                               until, now)
                tr.switch(LOOP)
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
                tr.switch(SPIN)
                while now() < w:  # spin the last SPIN_NS for a tight deadline
                    pass
                tr.switch(LOOP)
            if w is not None and now() >= w:
                actual = now()
                self._record_fire(w, actual)
                self._now = w
                tr.switch(STEP)
                outs = core.on_timer(w)
                tr.switch(LOOP)
                self.publish(outs)
                nw = core.next_wakeup_ns()
                if nw is not None and nw <= now():
                    self._overruns += 1
            self._now = max(self._now, now())
            tr.switch(STATS)
            self.maybe_stats()
            tr.switch(LOOP)

    def _handle_arrivals(self, items: list[tuple[int, Topic, Message | DecodeError]],
                         t0: int) -> None:
        core = self.core
        if items:
            self.trace.switch(DELIVERIES)
        for arrival, topic, item in items:
            self._now = max(arrival - t0, self._now)
            if isinstance(item, DecodeError):
                self.invalid_count += 1
                self.publish(core.on_invalid(topic, item, self._now))
            elif item.source != self.name:
                self.publish(core.on_message(topic, item, self._now))
        if items:
            self.trace.switch(LOOP)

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

    def _stall(self, scheduled: int, late: int,
               snap: tuple[list[int], list[int]]) -> None:
        """A timer ``late`` ns after its deadline: an event (a few per stats window)
        with what the loop did since this core's previous timer."""
        self._win_stalls += 1
        if self._win_events >= STALL_EVENTS_PER_S or not self.opt.stats:
            return
        self._win_events += 1
        tr = self.trace
        back = tr.switch(STATS)
        since = phase_breakdown(snap, self._trace_at_fire)
        gc_ns = tr.gc_ns - self._gc_at_fire
        if gc_ns:  # inside the phases above, not beside them
            since["gc_ns"] = float(gc_ns)
        ev = Event(seq=self._host_msg_seq("stall"), stamp_ns=scheduled, source=self.name,
                   kind="realtime_stall", severity="warning",
                   detail=f"{self.name}: timer {late / 1e6:.1f} ms late; since its previous "
                          f"timer: {describe(since)}",
                   values={"lateness_ns": float(late), **since})
        # Its own key (own seq): a core's events keep their sequence.
        self._pub(Topic.EVENTS, f"timing/{self.name}").put(encode(ev))
        tr.switch(back)

    def _record_fire(self, scheduled: int, actual: int) -> None:
        # Lateness counts every timer (deliveries too): it is the fidelity figure.
        late = actual - scheduled
        self._fire_dev_ns.add(late)
        self._win_late.add(late)
        snap = self.trace.snapshot()
        if late > STALL_NS:
            self._stall(scheduled, late, snap)
        self._trace_at_fire = snap
        self._gc_at_fire = self.trace.gc_ns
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
                self._periods_ns.add(actual - pa)
                self._abs_devs.add(abs((actual - pa) - (scheduled - ps)))
        self._last_fire = (scheduled, actual)

