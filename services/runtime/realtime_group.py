"""Realtime with several cores in one process: one thread, one clock, one loop.

For small machines. With one process per service, a 1 kHz rig on two CPUs has
three emulator processes that each spin before every deadline and hand each
other truth, wrench and state through Zenoh; hosted together (as lockstep hosts
them beside its clock master) they spin once and hand those over in memory.

Each core keeps what it has as a process of its own: its timers and their
statistics (``stats/<name>``: lateness, periods, overruns), its liveliness
token, and its messages on Zenoh for the recorder and the controller. So the
launcher, the recorder and a swapped controller see the same rig either way.

Delivery. What a core here publishes reaches the cores here that consume it at
the instant it was published (a link's latency is inside the publishing core,
so that instant is the delivery), and each instant is visited as the schedule
(:mod:`services.runtime.schedule`) says, as in-process: passes in
``SERVICE_ORDER``, deliveries before the timer. A timer that fires late is
still handled at its own instant. So a group that holds every core of a rig
publishes exactly what the in-process runtime does, however loaded the machine
(tests/runtime/test_realtime_group.py); what it cannot reproduce is what comes
over Zenoh (the controller's command), handled at its arrival, as a
:class:`RealtimeHost` does.
"""

from __future__ import annotations

import contextlib
import sys
import time
import traceback
from collections.abc import Callable, Sequence

import zenoh

from protocol import DecodeError, Message, Topic, key
from services.core import DEFAULT_MAX_PASSES, Outbound, ServiceCore
from services.runtime.host import STATS_INTERVAL_NS, HostOptions, Inbox, Stopped
from services.runtime.looptrace import (
    DELIVERIES,
    LOOP,
    SPIN,
    STATS,
    STEP,
    WAIT,
    LoopTrace,
)
from services.runtime.realtime import FLUSH_TIMEOUT_S, RealtimeHost, wait_until_due
from services.runtime.realtime_tx import PutSender
from services.runtime.schedule import (
    Delivery,
    Instant,
    Pass,
    next_instant,
    order_cores,
    sort_deliveries,
)
from services.runtime.zenoh_session import announce

__all__ = ["RealtimeGroup"]

#: Instants visited in one turn of the loop before it looks at its inbox again (a
#: group far behind catches up over several turns, never starving its input).
_MAX_INSTANTS_PER_PASS = 16


class _Member(RealtimeHost):
    """One core of a group: a :class:`RealtimeHost`'s publishing and statistics, fed
    by the group's loop; what it publishes also goes, in memory, to the group."""

    def __init__(self, core: ServiceCore, session: zenoh.Session, options: HostOptions,
                 group: RealtimeGroup) -> None:
        super().__init__(core, session, options)
        self.group = group
        self.inbox = group.inbox  # the zenoh callbacks wake the group's one loop
        self.trace = group.trace  # one thread: one loop's phases for every member
        self.tx = group.tx  # one session: one sender, so publish order is kept
        # The 1 kHz truth goes only to the recorder from here (the cores here get it in
        # memory): it leaves when the loop next sleeps, without a hand-over per step.
        self.hand_over_skip = frozenset({Topic.TRUTH})
        self._trace_at_fire = self._win_trace = self.trace.snapshot()
        #: inputs that only processes elsewhere produce: subscribed on Zenoh
        self.subscribe: list[Topic] = []
        #: topic -> the members here that consume it
        self.local_consumers: dict[Topic, list[_Member]] = {}
        #: in-memory deliveries not handled yet: (stamp_ns, source order, seq, topic, msg)
        self.pending: list[Delivery] = []

    def _deliver(self, topic: Topic, item: Message | DecodeError, arrival_ns: int) -> None:
        self.group.stream.append((arrival_ns, self, topic, item))

    def publish(self, outs: list[Outbound]) -> None:
        super().publish(outs)
        for ob in outs:
            if ob.suffix:
                continue  # suffixed keys are never a core input
            msg = ob.message
            for m in self.local_consumers.get(ob.topic, ()):
                m.pending.append((msg.stamp_ns, self.order, msg.seq, ob.topic, msg))


class RealtimeGroup:
    """Cores (of distinct services) on wall-clock deadlines in one thread.

    ``options`` is shared by every member (``rig``, ``t0_ns``, ``until_ns``,
    ``wait_start``, ``stats``). :meth:`run` returns the process exit code.
    """

    def __init__(self, cores: Sequence[ServiceCore], session: zenoh.Session,
                 options: HostOptions, *, max_passes: int = DEFAULT_MAX_PASSES) -> None:
        if options.runtime != "realtime":
            raise ValueError("a RealtimeGroup runs in realtime only")
        names = [c.name for c in cores]
        if not cores or len(set(names)) != len(names):
            raise ValueError(f"a RealtimeGroup needs distinct cores, got {names}")
        self.session = session
        self.opt = options
        self.max_passes = max_passes
        self.inbox = Inbox()
        self.trace = LoopTrace()
        #: the session's puts, off the loop (services/runtime/realtime_tx.py)
        self.tx = PutSender(name="forcehil-tx-group")
        #: (CLOCK_MONOTONIC arrival ns, member, topic, message | decode error), guarded by
        #: the inbox's lock
        self.stream: list[tuple[int, _Member, Topic, Message | DecodeError]] = []
        self.members = [_Member(c, session, options, self) for c in order_cores(cores)]
        self.names = [m.name for m in self.members]
        for i, m in enumerate(self.members):  # one member's stats per loop turn at most
            m.stats_phase_ns = i * STATS_INTERVAL_NS // len(self.members)
            m._next_stats_ns = STATS_INTERVAL_NS + m.stats_phase_ns
        self._wire()
        self._current: _Member | None = None

    def _wire(self) -> None:
        produced = {m.name: {Topic(t) for t in m.core.outputs} for m in self.members}
        for m in self.members:
            for t in map(Topic, m.core.inputs):
                producers = [p for p in self.members if p is not m and t in produced[p.name]]
                for p in producers:
                    p.local_consumers.setdefault(t, []).append(m)
                if not producers:
                    m.subscribe.append(t)

    def request_stop(self) -> None:
        with self.inbox.cond:
            self.inbox.stop = True
            self.inbox.cond.notify_all()

    # -- one instant, as the schedule says ------------------------------------------------
    def _instant(self, t_ns: int, now: Callable[[], int], *, timers: bool = True) -> None:
        """The schedule's passes at ``t_ns`` (:class:`~.schedule.Instant`), each active core
        handling its deliveries, then its timer if due; at the instant, even when the wall
        clock is past it (late). ``timers=False``: the deliveries only (after an arrival,
        which may come while timers are overdue; those fire at their own instants next)."""
        members = self.members

        def has_work(i: int, _ps: Pass) -> bool:
            m = members[i]
            return bool(m.pending) or (timers and self._due(m, t_ns))

        for ps in Instant(t_ns, self.names, has_work, max_passes=self.max_passes):
            for i in ps:
                m = members[i]
                self._current = m
                m._now = max(m._now, t_ns)
                if m.pending:
                    p, m.pending = m.pending, []
                    for _stamp, _src, _seq, topic, msg in sort_deliveries(p):
                        m.publish(m.core.on_message(topic, msg, t_ns))
                w = m.core.next_wakeup_ns()
                if timers and w is not None and w <= t_ns:
                    m._record_fire(w, now())
                    m.publish(m.core.on_timer(w))
                    nw = m.core.next_wakeup_ns()
                    if nw is not None and nw <= now():
                        m._overruns += 1

    @staticmethod
    def _due(m: _Member, t_ns: int) -> bool:
        w = m.core.next_wakeup_ns()
        return w is not None and w <= t_ns

    def _next_wakeup(self) -> int | None:
        return next_instant((m.core.next_wakeup_ns() for m in self.members), None)

    def _handle_arrivals(self, items: list[tuple[int, _Member, Topic, Message | DecodeError]],
                         t0: int, now: Callable[[], int]) -> None:
        """What came over Zenoh, each at its arrival (later than any instant handled)."""
        if items:
            self.trace.switch(DELIVERIES)
        for arrival, m, topic, item in items:
            self._current = m
            m._now = max(arrival - t0, m._now)
            if isinstance(item, DecodeError):
                m.invalid_count += 1
                m.publish(m.core.on_invalid(topic, item, m._now))
            elif item.source != m.name:
                m.publish(m.core.on_message(topic, item, m._now))
            if any(x.pending for x in self.members):
                self._instant(m._now, now, timers=False)
        if items:
            self.trace.switch(LOOP)

    def _fire_due(self, until_ns: int, now: Callable[[], int]) -> None:
        """Every instant with a timer due by ``until_ns``, in order (bounded: a core far
        behind catches up over several calls, the inbox looked at in between)."""
        for _ in range(_MAX_INSTANTS_PER_PASS):
            w = self._next_wakeup()
            if w is None or w > until_ns:
                return
            self._instant(w, now)

    # Long: one wall-clock loop (wait, arrivals, spin, instants), as RealtimeHost's.
    def _loop(self) -> None:
        opt, inbox = self.opt, self.inbox
        if opt.t0_ns is None and opt.wait_start:
            self.members[0]._wait_start_tick()  # the shared inbox holds the ticks
        t0 = opt.t0_ns if opt.t0_ns is not None else time.monotonic_ns()
        opt.t0_ns = t0

        def now() -> int:
            return time.monotonic_ns() - t0

        until = opt.until_ns
        start = max(0, now())
        tr = self.trace
        tr.start()
        for m in self.members:
            self._current = m
            m._now = start
            m.publish(m.core.start(start))
        # The start instant's timers fire on the clock too (t0 may lie ahead: the
        # launcher's start tick sets it a little in the future).
        with inbox.cond:
            wait_until_due(inbox, lambda: False, start, until, now)
        while now() < start and not inbox.stop:  # bounded by `start`
            pass
        self._instant(start, now)
        while True:
            w = self._next_wakeup()
            with inbox.cond:
                tr.switch(WAIT)
                wait_until_due(inbox, lambda: bool(self.stream) or any(
                    m.has_queries() for m in self.members), w, until, now)
                tr.switch(LOOP)
                if inbox.stop:
                    return
                items, self.stream = self.stream, []
            self._handle_arrivals(items, t0, now)
            for m in self.members:
                m.answer_queries()  # an unlock request, at its arrival
            if until is not None and now() >= until:
                # What arrived during the run is handled (and counted), however late.
                with inbox.cond:
                    items, self.stream = self.stream, []
                self._handle_arrivals([it for it in items if it[0] - t0 < until], t0, now)
                # The run's last instants, up to `until` inclusive (as in-process).
                for _ in range(len(self.members) * 1000):
                    nw = self._next_wakeup()
                    if nw is None or nw > until:
                        return
                    self._instant(nw, now)
                return
            w = self._next_wakeup()
            if w is not None and not items:
                tr.switch(SPIN)
                while now() < w:  # spin the last SPIN_NS for a tight deadline
                    pass
            tr.switch(STEP)  # the cores' timers and in-memory deliveries (puts apart)
            self._fire_due(now(), now)
            t = now()
            tr.switch(STATS)
            for m in self.members:
                m._now = max(m._now, t)
                m.maybe_stats()
            tr.switch(LOOP)

    def run(self) -> int:
        rig, s = self.opt.rig, self.session
        subs = [s.declare_subscriber(key(rig, t), m._on_input(t))
                for m in self.members for t in m.subscribe]
        # One tick subscriber: the start tick's t0 and the stop are the group's.
        subs.append(s.declare_subscriber(key(rig, Topic.CLOCK_TICK), self.members[0]._on_tick))
        subs += [q for m in self.members for q in m.declare_queryables()]
        try:
            # Subscribers before tokens: whoever sees a token already reaches them.
            with contextlib.ExitStack() as stack:
                for m in self.members:
                    stack.enter_context(announce(s, rig, m.name))
                try:
                    self._loop()
                finally:
                    self.trace.stop()
                if self.opt.stats:  # the final figures, whatever the interval
                    for m in self.members:
                        m.publish_stats()
            return 0
        except Stopped:
            return 0
        except Exception as exc:  # report any failure on the bus, then exit non-zero
            who = self._current or self.members[0]
            detail = f"{who.name}: {type(exc).__name__}: {exc}"
            print(f"realtime group {detail}\n{traceback.format_exc()}", file=sys.stderr)
            try:
                who.publish_error(detail)
            except Exception as exc2:  # the session itself may be gone
                print(f"realtime group: could not publish the error: {exc2}", file=sys.stderr)
            return 1
        finally:
            # Everything queued reaches Zenoh before the session closes (bounded).
            if not self.tx.close(FLUSH_TIMEOUT_S):
                print(f"realtime group: {self.tx.pending()} messages not sent within "
                      f"{FLUSH_TIMEOUT_S:g} s at the end", file=sys.stderr)
            for sub in subs:
                sub.undeclare()
