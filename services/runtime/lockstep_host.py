"""Lockstep: one core driven through simulated time by a clock master's rounds.

:class:`LockstepHost` runs a core in a process of its own (the built-in
controller, or every service with ``--separate-processes``);
:class:`~services.runtime.local_host.LocalHost` runs one in the master's process
(the emulated hardware, by default). Both handle a round the same way (``_handle_at``): the
messages up to the round's targets, sorted by ``(stamp, source order, seq)``, a
lazy core stepped through its wake-ups, then the timer. ``docs/runtimes.md``
has the round protocol.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import zenoh

from protocol import ClockTick, DecodeError, Message, StepDone, Topic, decode, encode, key
from services.core import SERVICE_ORDER, ServiceCore
from services.runtime.host import HostError, HostOptions, ServiceHost, Stopped, percentile
from services.runtime.participants import (
    MASTER_NAME,
    PASSIVE_PREFIX,
)
from services.runtime.schedule import Delivery, sort_deliveries
from services.runtime.zenoh_session import LivelinessWatcher

__all__ = ["Delivery", "LockstepHost"]



class LockstepHost(ServiceHost):
    """One core in simulated time: a round per ``ClockTick`` that names it.

    After round 0 the rounds run in the zenoh callbacks (:meth:`_pump`): every
    arrival (tick, ``StepDone``, data) files itself and runs the current round
    if that arrival completed it, so a hop costs one thread wake-up. The main
    thread only watches for the end, a failure, a stall and a stop request.
    """

    express_data = True

    def __init__(self, core: ServiceCore, session: zenoh.Session, options: HostOptions) -> None:
        if options.runtime != "lockstep":
            raise ValueError("a LockstepHost runs in lockstep only")
        super().__init__(core, session, options)
        self.participants: set[str] = set()
        self._handled: dict[tuple[str, str], int] = {}
        self._wait_ns: list[int] = []  # wall time spent waiting per round
        self._busy_ns: list[int] = []  # wall time handling a round
        self._rounds = 0
        self._input_values = [Topic(t).value for t in core.inputs]
        self._feed_cache: tuple[set[str], list[tuple[str, str, str]]] | None = None
        self._targets: tuple[int, dict[tuple[str, str], int]] | None = None
        # rounds run from the callbacks once round 0 is done (see _pump)
        self._cb_mode = False
        self._pumping = False
        self._finished = False
        self._failure: BaseException | None = None
        self._cur: ClockTick | None = None
        self._cur_since = 0.0
        self._cur_t_wait = 0
        self._last_tick_mono = time.monotonic()  # any tick, ours or not

    # -- arrivals ---------------------------------------------------------------------
    def _deliver(self, topic: Topic, item: Message | DecodeError, arrival_ns: int) -> None:
        inbox = self.inbox
        if isinstance(item, DecodeError):
            inbox.invalid.append((topic, item))
        elif item.source == self.name:
            return
        elif self.participants and item.source not in self.participants:
            inbox.external.append((topic, item))
        else:
            inbox.data.setdefault((item.source, topic.value), {})[item.seq] = item
            self._pump()

    def _accept_tick(self, tick: ClockTick) -> bool:
        if tick.round == 0 and not self.participants:
            self.participants = set(tick.active)
        self._last_tick_mono = time.monotonic()
        # a tick for others only refreshes the idle watchdog: no wake-up for it
        return tick.stop or self.name in tick.active

    def _after_arrival(self) -> None:
        self._pump()

    def _on_done(self, sample: zenoh.Sample) -> None:
        try:
            d = decode(sample.payload.to_bytes(), StepDone)
        except DecodeError:
            return  # the master reports the round as failed; nothing to hand on
        with self.inbox.cond:
            self.inbox.dones[(d.source, d.round)] = d
            self._pump()
            self._notify()

    def _extra_subscriptions(self) -> list[Any]:
        rig = self.opt.rig
        return [self.session.declare_subscriber(key(rig, Topic.CLOCK_DONE, other), self._on_done)
                for other in SERVICE_ORDER[: self.order]]

    def _runtime_stats(self, v: dict[str, float]) -> None:
        v["overruns"] = 0.0
        if self._wait_ns:
            v["rounds"] = float(self._rounds)
            v["wait_p50_ns"] = percentile(self._wait_ns, 50)
            v["wait_p99_ns"] = percentile(self._wait_ns, 99)
            v["busy_p50_ns"] = percentile(self._busy_ns, 50)
            v["busy_p99_ns"] = percentile(self._busy_ns, 99)
            if len(self._wait_ns) > 100_000:  # bounded memory on long runs
                del self._wait_ns[:50_000], self._busy_ns[:50_000]

    def _wait(self, pred: Callable[[], bool], what: str | Callable[[], str]) -> None:
        """Wait (inbox lock held) until ``pred()``; bounded by ``wait_timeout_s``."""
        deadline = time.monotonic() + self.opt.wait_timeout_s
        inbox = self.inbox
        self._waiting = lambda: inbox.stop or pred()
        try:
            while not pred():
                if inbox.stop:
                    raise Stopped(what if isinstance(what, str) else what())
                left = deadline - time.monotonic()
                if left <= 0:
                    text = what if isinstance(what, str) else what()
                    raise HostError(f"waited {self.opt.wait_timeout_s:.1f} s for {text}")
                inbox.cond.wait(left)
        finally:
            self._waiting = None

    def _main(self, watcher: LivelinessWatcher) -> None:
        inbox = self.inbox
        started = False
        # Bounded: the master sends a finite number of ticks and a stop; the wait
        # for each one is bounded by the master's own timeouts (generous here).
        idle_limit = max(self.opt.wait_timeout_s * 6, 60.0)
        while True:
            with inbox.cond:
                self._waiting = lambda: bool(inbox.ticks) or inbox.stop
                while not inbox.ticks and not inbox.stop:
                    # idle = no tick at all (a tick for others only proves the master lives)
                    left = self._last_tick_mono + idle_limit - time.monotonic()
                    if left <= 0:
                        raise HostError(f"no clock tick from the master for {idle_limit:.0f} s")
                    inbox.cond.wait(left)
                self._waiting = None
                if inbox.stop and not inbox.ticks:
                    return
                tick = inbox.ticks.pop(0)
            if tick.stop:
                self._now = tick.time_ns
                if self.opt.stats:
                    self.publish_stats()
                return
            if self.name not in tick.active:
                continue
            if tick.round == 0:
                if not started:
                    others = [*tick.active, MASTER_NAME]
                    if not watcher.wait_for(others, self.opt.wait_timeout_s):
                        raise HostError(
                            f"peers {sorted(set(others) - watcher.alive())} not alive"
                        )
                    self._now = tick.time_ns
                    # declared here, not first in a zenoh callback
                    for t in (*self.core.outputs, Topic.EVENTS):
                        self._pub(Topic(t))
                    self._pub(Topic.CLOCK_DONE, self.name)
                    self._pub(Topic.STATS, self.name)
                    self.publish(self.core.start(tick.time_ns))
                    started = True
                self._done(tick)
                self._run_callbacks(idle_limit)
                return

    def _done(self, tick: ClockTick) -> None:
        d = self._done_msg(tick.time_ns, tick.round)
        self._pub(Topic.CLOCK_DONE, self.name).put(encode(d))

    def _done_msg(self, T: int, rnd: int) -> StepDone:
        w = self.core.next_wakeup_ns()
        published = {t: n - 1 for t, n in self.core.published_counts().items()}
        if rnd == 0:  # the master learns the core's passive inputs from it
            for t in self.core.passive_inputs:
                published[PASSIVE_PREFIX + Topic(t).value] = 0
        return StepDone(seq=self._host_msg_seq("done"), stamp_ns=T, source=self.name,
                        round=rnd, next_wakeup_ns=-1 if w is None else w,
                        published=published)

    def _ready(self, tick: ClockTick) -> dict[tuple[str, str], int] | None:
        """(Inbox lock held.) The round's targets once its dependencies' ``StepDone``s
        and every target message are in; ``None`` while something is missing."""
        return self._ready_for(tick.round, tick.active[self.name], tick.manifest)

    def _ready_for(self, rnd: int, deps_mask: int,
                   manifest: dict[str, int]) -> dict[tuple[str, str], int] | None:
        inbox = self.inbox
        cached = self._targets
        if cached is None or cached[0] != rnd:
            deps = [n for i, n in enumerate(SERVICE_ORDER) if deps_mask >> i & 1]
            if not all((q, rnd) in inbox.dones for q in deps):
                return None
            dones = {q: inbox.dones.pop((q, rnd)) for q in deps}
            targets: dict[tuple[str, str], int] = {}
            handled = self._handled
            for q, tv, k in self._feeds():
                d = dones.get(q)
                last = d.published.get(tv, -1) if d is not None else manifest.get(k, -1)
                if last > handled.get((q, tv), -1):
                    targets[(q, tv)] = last
            cached = self._targets = (rnd, targets)
        for (q, tv), last in cached[1].items():
            got = inbox.data.get((q, tv), {})
            for sq in range(self._handled.get((q, tv), -1) + 1, last + 1):
                if sq not in got:
                    return None
        return cached[1]

    def _feeds(self) -> list[tuple[str, str, str]]:
        """(producer, topic value, manifest key) of every input from another participant."""
        c = self._feed_cache
        if c is None or c[0] is not self.participants:
            keys = [(q, tv, f"{q}/{tv}") for q in sorted(self.participants) if q != self.name
                    for tv in self._input_values]
            c = self._feed_cache = (self.participants, keys)
        return c[1]

    def _missing(self, tick: ClockTick) -> str:
        """What round ``tick`` still waits for (for a timeout's message)."""
        deps = [n for i, n in enumerate(SERVICE_ORDER) if tick.active[self.name] >> i & 1]
        if self._targets is None or self._targets[0] != tick.round:
            return f"StepDone of {deps} in round {tick.round} (t={tick.time_ns} ns)"
        return f"messages {self._targets[1]} in round {tick.round} (t={tick.time_ns} ns)"

    def _take(self, targets: dict[tuple[str, str], int]) -> tuple[
            list[Delivery], list[tuple[Topic, DecodeError]]]:
        """(Inbox lock held.) Pop the round's deliveries (unsorted) and invalid payloads."""
        inbox = self.inbox
        deliveries: list[Delivery] = []
        for (q, tv), last in targets.items():
            got = inbox.data[(q, tv)]
            for sq in range(self._handled.get((q, tv), -1) + 1, last + 1):
                m = got.pop(sq)
                deliveries.append((m.stamp_ns, SERVICE_ORDER.index(q), sq, Topic(tv), m))
            self._handled[(q, tv)] = last
        invalid, inbox.invalid = inbox.invalid, []
        return deliveries, invalid

    def _handle(self, tick: ClockTick, deliveries: list[Delivery],
                invalid: list[tuple[Topic, DecodeError]], t_wait: int) -> None:
        self._handle_at(tick.time_ns, deliveries, invalid, t_wait)

    def _handle_at(self, T: int, deliveries: list[Delivery],
                   invalid: list[tuple[Topic, DecodeError]], t_wait: int) -> None:
        t_busy = time.perf_counter_ns()
        self._wait_ns.append(t_busy - t_wait)
        self._rounds += 1
        sort_deliveries(deliveries)  # the schedule's order
        self._now = T
        for topic, err in invalid:
            self.invalid_count += 1
            self.publish(self.core.on_invalid(topic, err, T))
        if self.core.lazy:
            self._advance_lazy(deliveries, T)
        else:
            self._activate(deliveries, T)
        self._busy_ns.append(time.perf_counter_ns() - t_busy)
        self.maybe_stats()

    def _pump(self) -> None:
        """(Inbox lock held.) Run every queued round whose inputs are all in.

        Called by each arrival (tick, StepDone, data) once the host is started:
        the round runs on the zenoh thread that delivered its last input, which
        saves one thread wake-up per hop. Never blocks; errors go to the main
        thread (``_failure``), which also enforces the timeouts.
        """
        if not self._cb_mode or self._pumping or self._failure is not None or self._finished:
            return
        inbox = self.inbox
        self._pumping = True
        try:
            while True:
                if self._cur is None:
                    if not inbox.ticks:
                        return
                    self._cur = inbox.ticks.pop(0)
                    self._cur_since = time.monotonic()
                    self._cur_t_wait = time.perf_counter_ns()
                tick = self._cur
                if tick.stop:
                    self._now = tick.time_ns
                    if self.opt.stats:
                        self.publish_stats()
                    self._finished = True
                    self._cur = None
                    inbox.cond.notify_all()
                    return
                if tick.round != 0:
                    targets = self._ready(tick)
                    if targets is None:
                        return
                    deliveries, invalid = self._take(targets)
                    self._handle(tick, deliveries, invalid, self._cur_t_wait)
                self._done(tick)
                self._cur = None
        except Exception as exc:  # the main thread reports it (service_error, exit 1)
            self._failure = exc
            inbox.cond.notify_all()
        finally:
            self._pumping = False

    def _run_callbacks(self, idle_limit: float) -> None:
        """After round 0: let the callbacks run rounds; watch for the end, errors, stalls."""
        inbox = self.inbox
        with inbox.cond:
            self._cb_mode = True
            self._waiting = lambda: self._finished or self._failure is not None or inbox.stop
            self._pump()
            while not self._finished and self._failure is None:
                if inbox.stop:
                    self._failure = Stopped("stop requested")
                    break
                now = time.monotonic()
                if self._cur is not None:
                    left = self._cur_since + self.opt.wait_timeout_s - now
                    if left <= 0:
                        what = self._missing(self._cur)
                        self._failure = HostError(
                            f"waited {self.opt.wait_timeout_s:.1f} s for {what}")
                        break
                else:
                    left = self._last_tick_mono + idle_limit - now
                    if left <= 0:
                        self._failure = HostError(
                            f"no clock tick from the master for {idle_limit:.0f} s")
                        break
                inbox.cond.wait(left)
            self._waiting = None
            if self._failure is not None:
                raise self._failure

    def _advance_lazy(self, deliveries: list[Delivery],
                      T: int) -> None:
        """Step a lazy core through every wake-up <= T, with its deferred deliveries."""
        core = self.core
        i = 0
        limit = len(deliveries) + 10_000_000  # bounded: each iteration consumes one event
        for _ in range(limit):
            w = core.next_wakeup_ns()
            d = deliveries[i] if i < len(deliveries) else None
            if d is not None and (w is None or d[0] < w or (d[0] == w and d[1] < self.order)):
                self._now = d[0]
                self.publish(core.on_message(d[3], d[4], d[0]))
                i += 1
            elif w is not None and w <= T:
                self._now = w
                self.publish(core.on_timer(w))
            else:
                return
        raise HostError(f"{self.name}: more than {limit} lazy events before {T} ns")

    def _activate(self, deliveries: list[Delivery], T: int) -> None:
        core = self.core
        now_items = []
        for d in deliveries:
            if d[0] < T:
                # deferred deliveries from a lazy core, at their own instant
                self._now = d[0]
                self.publish(core.on_message(d[3], d[4], d[0]))
            else:
                now_items.append(d)
        self._now = T
        self._external(T)
        for d in now_items:
            self.publish(core.on_message(d[3], d[4], T))
        w = core.next_wakeup_ns()
        if w is not None and w < T:
            raise HostError(f"{self.name} wants a wake-up at {w} ns, before the round at {T} ns")
        if w == T:
            self.publish(core.on_timer(T))

    def _external(self, T: int) -> None:
        """Deliver, at ``T``, messages from sources that are not participants.

        A swapped controller's replies get here through
        :class:`~services.runtime.external.ExternalController` at the instant of the
        sample they answer; anything else that is not a participant (a stray
        publisher on the rig) is delivered at the next round it arrives before.
        """
        inbox = self.inbox
        if not inbox.external:
            return
        with inbox.cond:
            ext, inbox.external = inbox.external, []
        for topic, m in ext:
            self.publish(self.core.on_message(topic, m, T))
