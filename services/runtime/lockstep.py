"""The lockstep clock master: simulated time advances only when every participant is done.

Round protocol (``docs/runtimes.md`` has the full story): the master visits
the same instants as :func:`~services.runtime.inprocess.run_inprocess` — the
earliest next wake-up of any non-lazy participant (never idle ticks), plus a
final flush at ``until_ns`` for lazy ones — and runs each instant in *passes*
that mirror the in-process passes. One pass is one :class:`~protocol.ClockTick`
on ``clock/tick`` naming the active participants, each with a bitmask of the
participants (earlier in ``SERVICE_ORDER``, active, producing one of its
inputs) whose :class:`~protocol.StepDone` it must see first. The tick's
manifest holds the last seq of every ``<service>/<topic>`` published before the
pass; a participant handles exactly the messages up to those (or up to its
dependencies' ``published`` counts of this pass) — never more — so delivery
timing across sessions cannot change a run. Dependencies are waited for
directly between participants (a data-flow pipeline), so a pass costs one hop
per dependency level, not two per participant.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Generator, Sequence
from dataclasses import dataclass, field
from typing import Any

import zenoh

from protocol import Event, StepDone, Topic, encode, key, validate_rig
from services.core import DEFAULT_MAX_PASSES, SERVICE_ORDER
from services.runtime.inprocess import Sink
from services.runtime.lockstep_plan import RoundPlan
from services.runtime.participants import (
    DEFAULT_ROUND_TIMEOUT_S,
    DEFAULT_START_TIMEOUT_S,
    MASTER_NAME,
    InProcessParticipant,
    LocalDone,
    LockstepError,
    ParticipantSpec,
    TickSender,
    read_done,
)
from services.runtime.schedule import CascadeError, Instant, next_round_instant
from services.runtime.zenoh_session import LivelinessWatcher, announce

__all__ = ["ClockMaster", "LockstepSummary"]

#: What :meth:`ClockMaster._plan` yields (round, names, timeout, t) and is sent (dones).
_Steps = Generator[tuple[int, Sequence[str], float, int], dict[str, StepDone], None]


@dataclass
class LockstepSummary:
    """What a run did: ``ticked`` counts participant activations (local ones too),
    ``ticks_sent`` the ``ClockTick`` messages (the hops that cost)."""

    final_ns: int = 0
    instants: int = 0
    passes: int = 0
    ticked: int = 0
    ticks_sent: int = 0
    #: with local participants: wall time the master spent waiting for remote ones
    remote_wait_s: float = 0.0
    wall_s: float = 0.0
    published: dict[str, int] = field(default_factory=dict)
    #: ``stop`` ended the run at ``final_ns``, before ``until_ns`` (a decided run)
    stopped_early: bool = False


class ClockMaster:
    """Drives participants' service hosts through simulated time over Zenoh.

    Use inside an open session; :meth:`run` returns when ``until_ns`` is done
    and every participant was told to stop, or raises :class:`LockstepError`
    after publishing an ``Event(kind="run_failed")``.

    record: ``record(key, message, b"")`` sees every message the master itself
    sends (ticks, ``run_failed``): the recording beside it; tap: ``tap(key,
    payload)`` every remote ``StepDone`` before the plan goes on. stop: asked after every
    instant, as :func:`~services.runtime.inprocess.run_inprocess` asks it; True ends
    the run there (the final flush and the stop tick still follow), with
    ``summary.stopped_early`` set.
    """

    def __init__(self, session: zenoh.Session, rig: str, participants: Sequence[ParticipantSpec],
                 until_ns: int, *, start_ns: int = 0,
                 round_timeout_s: float = DEFAULT_ROUND_TIMEOUT_S,
                 start_timeout_s: float = DEFAULT_START_TIMEOUT_S,
                 max_passes: int = DEFAULT_MAX_PASSES,
                 local: Sequence[InProcessParticipant] = (),
                 record: Sink | None = None,
                 tap: Callable[[str, bytes], None] | None = None,
                 stop: Callable[[], bool] | None = None) -> None:
        validate_rig(rig)
        names = [p.name for p in participants] + [lp.spec.name for lp in local]
        if len(set(names)) != len(names):
            raise ValueError(f"participants: duplicate names in {names}")
        if until_ns < start_ns:
            raise ValueError(f"until_ns {until_ns} is before start_ns {start_ns}")
        self.session = session
        self.rig = rig
        self.parts = sorted([*participants, *(lp.spec for lp in local)],
                            key=lambda p: SERVICE_ORDER.index(p.name))
        self.local = {lp.spec.name: lp for lp in local}
        if local and participants:
            last_local = max(SERVICE_ORDER.index(n) for n in self.local)
            first_remote = min(SERVICE_ORDER.index(p.name) for p in participants)
            if last_local > first_remote:
                raise ValueError(
                    f"local participants {sorted(self.local)} must all come before the remote "
                    f"ones {[p.name for p in participants]} in SERVICE_ORDER")
        self.remote = [p for p in self.parts if p.name not in self.local]
        self.until_ns = until_ns
        self.start_ns = start_ns
        self.round_timeout_s = round_timeout_s
        self.start_timeout_s = start_timeout_s
        self.max_passes = max_passes
        self._record = record
        self._tap = tap
        self._stop = stop
        self._ticks = TickSender(rig, record)
        self._cond = threading.Condition()
        self._dones: dict[tuple[str, int], StepDone] = {}
        self._lost: list[str] = []
        self._bad: list[str] = []
        self._awaiting: tuple[int, Sequence[str]] | None = None
        self._gen: Generator[Any, Any, LockstepSummary] | None = None
        self._driving = False
        self._result: LockstepSummary | None = None
        self._error: LockstepError | None = None
        self._deadline = 0.0
        self._await_t = 0
        self._await_timeout = 0.0
        self._seq_event = 0
        self._remote_wait_s = 0.0
        self._pub_tick: Any = None  # the plan's clock/tick publisher, while it runs
        consumed: set[Topic] = set()
        for p in self.parts:
            consumed.update(p.inputs)
        self._consumed = consumed

    # -- zenoh callbacks ----------------------------------------------------------
    def _on_done(self, sample: zenoh.Sample) -> None:
        d = read_done(str(sample.key_expr), sample.payload.to_bytes(), self._tap)
        if isinstance(d, str):  # undecodable: say so, the round will then time out
            with self._cond:
                self._bad.append(d)
                self._cond.notify_all()
            return
        with self._cond:
            self._dones[(d.source, d.round)] = d
            if self.local:  # _run_here waits for it
                self._cond.notify_all()
                return
            aw = self._awaiting
            if aw is not None and self._gen is not None and not self._driving \
                    and self._error is None and all((n, aw[0]) in self._dones for n in aw[1]):
                # the round is complete: run the plan on, from this thread
                self._drive({n: self._dones.pop((n, aw[0])) for n in aw[1]})

    def _on_alive(self, name: str, alive: bool) -> None:
        if not alive and any(p.name == name for p in self.parts):
            with self._cond:
                self._lost.append(name)
                self._cond.notify_all()

    # -- helpers ------------------------------------------------------------------------
    def _tick(self, pub: Any, t: int, active: dict[str, int], manifest: dict[str, int],
              stop: bool = False) -> int:
        return self._ticks.send(pub, t, active, manifest, stop)

    def _fail(self, pub_events: Any, pub_tick: Any, t: int, why: str) -> None:
        ev = Event(seq=self._seq_event, stamp_ns=t, source=MASTER_NAME, kind="run_failed",
                   severity="error", detail=why[:4000])
        self._seq_event += 1
        pub_events.put(encode(ev))
        if self._record is not None:
            self._record(key(self.rig, Topic.EVENTS), ev, b"")
        self._tick(pub_tick, t, {}, {}, stop=True)

    # -- the run --------------------------------------------------------------------------
    def run(self) -> LockstepSummary:
        rig, s = self.rig, self.session
        subs = [s.declare_subscriber(key(rig, Topic.CLOCK_DONE, p.name), self._on_done)
                for p in self.remote]
        pub_tick = s.declare_publisher(key(rig, Topic.CLOCK_TICK), express=True,
                                       congestion_control=zenoh.CongestionControl.BLOCK)
        pub_events = s.declare_publisher(key(rig, Topic.EVENTS))
        t = self.start_ns
        try:
            with announce(s, rig, MASTER_NAME), LivelinessWatcher(s, rig, self._on_alive) as w:
                names = [p.name for p in self.remote]
                if not w.wait_for(names, self.start_timeout_s):
                    missing = sorted(set(names) - w.alive())
                    raise LockstepError(
                        f"participants {missing} not alive within {self.start_timeout_s} s"
                    )
                try:
                    return self._run_here(pub_tick) if self.local else self._run(pub_tick)
                except LockstepError as exc:
                    self._fail(pub_events, pub_tick, t, str(exc))
                    raise
        finally:
            for sub in subs:
                sub.undeclare()
            pub_tick.undeclare()
            pub_events.undeclare()

    def _run(self, pub_tick: Any) -> LockstepSummary:
        """Drive :meth:`_plan`: it yields each round's wait, the ``StepDone`` callback
        that completes a round resumes it (so the next tick leaves from the zenoh
        thread that delivered the last done: one thread wake-up less per pass);
        this thread only watches for the end, a lost participant and timeouts."""
        gen = self._plan(pub_tick)
        with self._cond:
            self._gen = gen
            self._drive(None)
            while self._result is None and self._error is None:
                if self._lost:
                    self._error = LockstepError(
                        f"participant {self._lost[0]} disappeared (liveliness lost) at "
                        f"t={self._await_t} ns")
                    break
                aw = self._awaiting
                left = self._deadline - time.monotonic()
                if aw is not None and left <= 0:
                    missing = [n for n in aw[1] if (n, aw[0]) not in self._dones]
                    extra = f"; undecodable StepDone: {self._bad[-1]}" if self._bad else ""
                    self._error = LockstepError(
                        f"round {aw[0]} at t={self._await_t} ns: no StepDone from {missing} "
                        f"within {self._await_timeout:.1f} s{extra}")
                    break
                self._cond.wait(max(left, 0.001))
            self._gen = None  # callbacks stop driving
            if self._error is not None:
                raise self._error
            assert self._result is not None
            return self._result

    def _run_here(self, pub_tick: Any) -> LockstepSummary:
        """With local participants: drive :meth:`_plan` from this thread. A local round
        may wait for messages that arrive on Zenoh's threads, so it never runs on one."""
        gen = self._plan(pub_tick)
        value: dict[str, StepDone] | None = None
        while True:
            try:
                r, names, timeout_s, t = gen.send(value)  # type: ignore[arg-type]
            except StopIteration as stop:
                return stop.value  # type: ignore[no-any-return]
            except LockstepError:
                raise
            except Exception as exc:  # a local core failed, or the plan itself
                raise LockstepError(f"{type(exc).__name__}: {exc}") from exc
            t_wait = time.perf_counter()
            deadline = time.monotonic() + timeout_s
            with self._cond:
                while not all((n, r) in self._dones for n in names):
                    if self._lost:
                        raise LockstepError(f"participant {self._lost[0]} disappeared "
                                            f"(liveliness lost) at t={t} ns")
                    left = deadline - time.monotonic()
                    if left <= 0:
                        missing = [n for n in names if (n, r) not in self._dones]
                        extra = f"; undecodable StepDone: {self._bad[-1]}" if self._bad else ""
                        raise LockstepError(f"round {r} at t={t} ns: no StepDone from "
                                            f"{missing} within {timeout_s:.1f} s{extra}")
                    self._cond.wait(left)
                value = {n: self._dones.pop((n, r)) for n in names}
            self._remote_wait_s += time.perf_counter() - t_wait

    def _drive(self, value: dict[str, StepDone] | None) -> None:
        """(Lock held.) Resume the plan with ``value`` until it waits for missing dones."""
        gen = self._gen
        if gen is None or self._driving:
            return
        self._driving = True
        try:
            while True:
                try:
                    r, names, timeout_s, t = gen.send(value)  # type: ignore[arg-type]
                except StopIteration as stop:
                    self._result = stop.value
                    self._awaiting = None
                    self._cond.notify_all()
                    return
                except LockstepError as exc:
                    self._error = exc
                    self._cond.notify_all()
                    return
                self._awaiting = (r, list(names))
                self._await_t = t
                self._await_timeout = timeout_s
                self._deadline = time.monotonic() + timeout_s
                if not all((n, r) in self._dones for n in names):
                    return
                value = {n: self._dones.pop((n, r)) for n in names}
        except Exception as exc:  # anything else in the plan: fail the run loudly
            self._error = LockstepError(f"{type(exc).__name__}: {exc}")
            self._cond.notify_all()
        finally:
            self._driving = False

    def _plan(self, pub_tick: Any) -> Generator[tuple[int, Sequence[str], float, int],
                                                dict[str, StepDone], LockstepSummary]:
        """The schedule's instants and passes (:mod:`.schedule`) as rounds: each pass
        with an active participant is one round (a tick for the remote ones, plain calls
        for the local ones). Yields at each remote wait, so the plan survives being
        resumed from a zenoh callback. What counts as work is :class:`RoundPlan`'s."""
        parts = self.parts
        self._pub_tick = pub_tick
        plan = RoundPlan(parts, self._consumed)
        summary = LockstepSummary(final_ns=self.start_ns)
        t0_wall = time.perf_counter()
        yield from self._start_round(plan, summary)
        names, lazy = plan.names, [p.lazy for p in parts]
        T: int | None = self.start_ns
        last = self.start_ns
        while T is not None:
            instant = Instant(T, names, plan.has_work, max_passes=self.max_passes)
            try:
                for ps in instant:
                    active = {names[i]: plan.deps[i] for i in ps}
                    if active:
                        yield from self._run_pass(plan, summary, T, active)
            except CascadeError as exc:
                raise LockstepError(str(exc)) from exc
            if instant.passes:
                summary.instants += 1
                summary.passes += instant.passes
            summary.final_ns = last = T
            if self._stop is not None and self._stop():
                summary.stopped_early = T < self.until_ns
                break
            T = next_round_instant([plan.wake.get(n) for n in names], lazy, self.until_ns)
        # Final flush: whoever still holds unhandled (passive or lazy-deferred)
        # messages handles them at their own instants; by the contract that
        # publishes nothing another participant consumes, so one pass does.
        flush = {x.name: 0 for x in parts if plan.unhandled(x.name)}
        if flush:
            yield from self._run_pass(plan, summary, last, flush)
            summary.passes += 1
        self._tick(self._pub_tick, last, {}, dict(plan.counts), stop=True)
        summary.ticks_sent += 1
        # Later participants first: a stand-in hands what it still holds to the
        # host it feeds, which then counts it in its final statistics.
        for name in reversed(list(self.local)):
            for topic, n in self.local[name].finish(last).items():
                plan.counts[f"{name}/{topic}"] = n
        summary.wall_s = time.perf_counter() - t0_wall
        summary.remote_wait_s = self._remote_wait_s
        summary.published = {k: v + 1 for k, v in plan.counts.items()}
        return summary

    def _start_round(self, plan: RoundPlan, summary: LockstepSummary) -> _Steps:
        """Round 0: every participant starts (core.start) and reports its wake-up and
        its core's passive inputs. The tick names the local ones too: remote hosts
        learn the participants from it."""
        names = plan.names
        local = self.local
        dones: dict[str, StepDone | LocalDone] = {
            n: lp.start(self.start_ns, names) for n, lp in local.items()}
        r = self._tick(self._pub_tick, self.start_ns, {n: 0 for n in names}, {})
        summary.ticks_sent += 1
        remote = yield (r, [n for n in names if n not in local], self.start_timeout_s,
                        self.start_ns)
        dones.update(remote)
        plan.started(dones)

    def _run_pass(self, plan: RoundPlan, summary: LockstepSummary, T: int,
                  active: dict[str, int]) -> _Steps:
        """One pass at ``T``: local participants first, by plain calls (they all precede
        the remote ones: each sees what the earlier ones published in this pass, as a
        remote one would), then one tick for the remote ones that have work."""
        local = self.local
        for name in active:
            lp = local.get(name)
            if lp is None:
                continue
            self._ticks.round += 1  # a local round has a number, no tick
            d = lp.run_round(T, self._ticks.round, plan.counts)
            summary.ticked += 1
            plan.told_local(name)
            plan.absorb(name, d)
        remote: dict[str, int] = {}
        remote_bits = sum(plan.bit[n] for n in plan.names if n not in local)
        for name, deps in active.items():
            if name in local:
                continue
            deps &= remote_bits  # local results are in the manifest already
            if deps == 0 and not plan.by_name[name].lazy and plan.wake.get(name) != T \
                    and not plan.unhandled(name, plan.activating[name]):
                continue  # activated by a local producer that had nothing for it
            remote[name] = deps
        if not remote:
            return
        manifest = dict(plan.counts)
        r = self._tick(self._pub_tick, T, remote, manifest)
        summary.ticks_sent += 1
        summary.ticked += len(remote)
        dones = yield (r, list(remote), self.round_timeout_s, T)
        for name, deps in remote.items():
            plan.told_remote(name, deps, dones, manifest)
        for name, rd in dones.items():
            plan.absorb(name, rd)
