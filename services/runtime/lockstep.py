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
from collections.abc import Generator, Sequence
from dataclasses import dataclass, field
from typing import Any

import zenoh

from protocol import ClockTick, Event, StepDone, Topic, decode, encode, key, validate_rig
from services.core import DEFAULT_MAX_PASSES, SERVICE_ORDER
from services.runtime.participants import (
    DEFAULT_ROUND_TIMEOUT_S,
    DEFAULT_START_TIMEOUT_S,
    MASTER_NAME,
    PASSIVE_PREFIX,
    InProcessParticipant,
    LocalDone,
    LockstepError,
    ParticipantSpec,
)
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


class ClockMaster:
    """Drives participants' service hosts through simulated time over Zenoh.

    Use inside an open session; :meth:`run` returns when ``until_ns`` is done
    and every participant was told to stop, or raises :class:`LockstepError`
    after publishing an ``Event(kind="run_failed")``.
    """

    def __init__(self, session: zenoh.Session, rig: str, participants: Sequence[ParticipantSpec],
                 until_ns: int, *, start_ns: int = 0,
                 round_timeout_s: float = DEFAULT_ROUND_TIMEOUT_S,
                 start_timeout_s: float = DEFAULT_START_TIMEOUT_S,
                 max_passes: int = DEFAULT_MAX_PASSES,
                 local: Sequence[InProcessParticipant] = ()) -> None:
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
        self._cond = threading.Condition()
        self._dones: dict[tuple[str, int], StepDone] = {}
        self._lost: list[str] = []
        self._bad: list[str] = []
        self._round = 0
        self._awaiting: tuple[int, Sequence[str]] | None = None
        self._gen: Generator[Any, Any, LockstepSummary] | None = None
        self._driving = False
        self._result: LockstepSummary | None = None
        self._error: LockstepError | None = None
        self._deadline = 0.0
        self._await_t = 0
        self._await_timeout = 0.0
        self._seq_tick = 0
        self._seq_event = 0
        self._remote_wait_s = 0.0
        consumed: set[Topic] = set()
        for p in self.parts:
            consumed.update(p.inputs)
        self._consumed = consumed

    # -- zenoh callbacks ----------------------------------------------------------
    def _on_done(self, sample: zenoh.Sample) -> None:
        try:
            d = decode(sample.payload.to_bytes(), StepDone)
        except ValueError as exc:  # DecodeError: say so, the round will then time out
            with self._cond:
                self._bad.append(f"{sample.key_expr}: {exc}")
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
        r = self._round
        self._round += 1
        msg = ClockTick(seq=self._seq_tick, stamp_ns=t, source=MASTER_NAME, round=r, time_ns=t,
                        manifest=manifest, active=active, stop=stop)
        self._seq_tick += 1
        pub.put(encode(msg))
        return r

    def _fail(self, pub_events: Any, pub_tick: Any, t: int, why: str) -> None:
        ev = Event(seq=self._seq_event, stamp_ns=t, source=MASTER_NAME, kind="run_failed",
                   severity="error", detail=why[:4000])
        self._seq_event += 1
        pub_events.put(encode(ev))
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
        # Long: one generator over the run's shared state (counts, consumed seqs,
        # wake-ups): it yields at each remote wait, so the plan survives being resumed from a
        # zenoh callback; its helpers are closures over that state, not methods.
        parts = self.parts
        names = [p.name for p in parts]
        bit = {p.name: 1 << SERVICE_ORDER.index(p.name) for p in parts}
        summary = LockstepSummary(final_ns=self.start_ns)
        t0_wall = time.perf_counter()
        counts: dict[str, int] = {}  # "<service>/<topic>" -> last seq
        # consumed[(consumer, "<producer>/<topic>")]: last seq the consumer was told to handle
        consumed: dict[tuple[str, str], int] = {}
        wake: dict[str, int | None] = {}
        consumed_topics = {t.value for t in self._consumed}
        undeclared = {p.name: consumed_topics - {t.value for t in p.outputs} for p in parts}

        def absorb(name: str, d: StepDone | LocalDone) -> None:
            bad = undeclared[name]
            for topic, last in d.published.items():
                if topic in bad:
                    raise LockstepError(
                        f"{name} published {topic!r}, consumed by another participant but not "
                        f"declared in its outputs "
                        f"{sorted(consumed_topics - bad)}"
                    )
                if not topic.startswith(PASSIVE_PREFIX):
                    counts[f"{name}/{topic}"] = last
            wake[name] = None if d.next_wakeup_ns < 0 else d.next_wakeup_ns

        # Round 0: every participant starts (core.start) and reports its wake-up and
        # its core's passive inputs. The tick names the local ones too: remote hosts
        # learn the participants from it.
        local = self.local
        remote_names = [n for n in names if n not in local]
        dones_local = {n: lp.start(self.start_ns, names) for n, lp in local.items()}
        r = self._tick(pub_tick, self.start_ns, {n: 0 for n in names}, {})
        summary.ticks_sent += 1
        passive: dict[str, frozenset[Topic]] = {}
        dones0 = yield (r, remote_names, self.start_timeout_s, self.start_ns)
        for p in parts:
            d: StepDone | LocalDone = dones_local[p.name] if p.name in local else dones0[p.name]
            reported = frozenset(Topic(k[len(PASSIVE_PREFIX):]) for k in d.published
                                 if k.startswith(PASSIVE_PREFIX))
            if p.passive and reported and frozenset(p.passive) != reported:
                raise LockstepError(
                    f"{p.name}: the spec's passive inputs {sorted(t.value for t in p.passive)} "
                    f"differ from its core's {sorted(t.value for t in reported)}")
            passive[p.name] = frozenset(p.passive) or reported
            if not passive[p.name] <= set(p.inputs):
                raise LockstepError(f"{p.name}: passive inputs are not all among its inputs")
            absorb(p.name, d)

        # Per participant: every (producer, key) it consumes; the keys of non-lazy
        # producers' non-passive topics (pending ones activate it); the earlier
        # producers of any input (dependencies when both are active) and of a
        # non-passive input (an active one activates it).
        feeds: dict[str, list[str]] = {}
        activating: dict[str, list[str]] = {}
        producers: dict[str, list[tuple[str, bool]]] = {}
        for p in parts:
            feeds[p.name], activating[p.name], producers[p.name] = [], [], []
            for q in parts:
                if q.name == p.name:
                    continue
                for tp in p.inputs:
                    k = f"{q.name}/{tp.value}"
                    feeds[p.name].append(k)
                    if not q.lazy and tp not in passive[p.name]:
                        activating[p.name].append(k)
                if SERVICE_ORDER.index(q.name) < SERVICE_ORDER.index(p.name):
                    outs = set(q.outputs)
                    if outs & set(p.inputs):
                        producers[p.name].append(
                            (q.name, bool(outs & (set(p.inputs) - passive[p.name]))))

        def unhandled(p: str, keys: list[str]) -> bool:
            return any(counts.get(k, -1) > consumed.get((p, k), -1) for k in keys)

        remote_bits = sum(bit[p.name] for p in parts if p.name not in local)
        by_name = {p.name: p for p in parts}

        def run_pass(T: int, active: dict[str, int]) -> _Steps:
            # Local participants first (they all precede the remote ones): each sees
            # what the earlier ones published in this pass, as a remote one would.
            for name in active:
                lp = local.get(name)
                if lp is None:
                    continue
                self._round += 1
                d = lp.run_round(T, self._round, counts)
                summary.ticked += 1
                for k in feeds[name]:
                    consumed[(name, k)] = counts.get(k, -1)
                absorb(name, d)
            remote: dict[str, int] = {}
            for name, deps in active.items():
                if name in local:
                    continue
                p = by_name[name]
                deps &= remote_bits  # local results are in the manifest already
                if deps == 0 and not p.lazy and wake.get(name) != T \
                        and not unhandled(name, activating[name]):
                    continue  # activated by a local producer that had nothing for it
                remote[name] = deps
            if not remote:
                return
            manifest = dict(counts)
            r = self._tick(pub_tick, T, remote, manifest)
            summary.ticks_sent += 1
            summary.ticked += len(remote)
            dones = yield (r, list(remote), self.round_timeout_s, T)
            for name, deps in remote.items():
                pub = {qn: dones[qn].published for qn, _ in producers[name] if deps & bit[qn]}
                for k in feeds[name]:
                    qn, _, tv = k.partition("/")
                    src = pub.get(qn)
                    consumed[(name, k)] = (src.get(tv, -1) if src is not None
                                           else manifest.get(k, -1))
            for name, rd in dones.items():
                absorb(name, rd)

        T = self.start_ns
        while True:
            passes = 0
            while True:
                active: dict[str, int] = {}
                for p in parts:
                    w = wake.get(p.name)
                    if p.lazy:
                        work = passes == 0 and w is not None and w <= T
                    else:
                        if w is not None and w < T:
                            raise LockstepError(
                                f"{p.name} wants a wake-up at {w} ns, before {T} ns")
                        work = w == T or unhandled(p.name, activating[p.name])
                    deps = 0
                    for qn, activates in producers[p.name]:
                        if qn in active:
                            deps |= bit[qn]
                            if activates and not (p.lazy and passes > 0):
                                work = True
                    if work:
                        active[p.name] = deps
                if not active:
                    break
                passes += 1
                if passes > self.max_passes:
                    raise LockstepError(
                        f"more than {self.max_passes} passes at t={T} ns: {list(active)} keep "
                        "re-activating each other"
                    )
                yield from run_pass(T, active)
            if passes:
                summary.instants += 1
                summary.passes += passes
            summary.final_ns = T
            nonlazy = [w for p in parts if not p.lazy and (w := wake.get(p.name)) is not None]
            lazy = [w for p in parts if p.lazy and (w := wake.get(p.name)) is not None]
            nxt = min(nonlazy) if nonlazy else None
            if nxt is not None and nxt <= self.until_ns:
                T = nxt
            elif lazy and min(lazy) <= self.until_ns:
                T = self.until_ns  # flush: lazy participants step up to the end
            else:
                break
        # Final flush: whoever still holds unhandled (passive or lazy-deferred)
        # messages handles them at their own instants; by the contract that
        # publishes nothing another participant consumes, so one pass does.
        flush = {x.name: 0 for x in parts if unhandled(x.name, feeds[x.name])}
        if flush:
            yield from run_pass(T, flush)
            summary.passes += 1
        self._tick(pub_tick, T, {}, dict(counts), stop=True)
        summary.ticks_sent += 1
        # Later participants first: a stand-in hands what it still holds to the
        # host it feeds, which then counts it in its final statistics.
        for name in reversed(list(local)):
            for topic, last in local[name].finish(T).items():
                counts[f"{name}/{topic}"] = last
        summary.wall_s = time.perf_counter() - t0_wall
        summary.remote_wait_s = self._remote_wait_s
        summary.published = {k: v + 1 for k, v in counts.items()}
        return summary
