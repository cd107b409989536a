"""What a lockstep clock master knows of its participants between rounds.

The master sees no messages, only what each participant's ``StepDone`` says it
published (the last seq of every ``<service>/<topic>``). :class:`RoundPlan` keeps
those counts, what each participant was told to handle, and the wake-ups; from
the specs it knows who feeds and who activates whom. Its :meth:`RoundPlan.has_work`
is the schedule's question (:class:`~services.runtime.schedule.Instant`) asked of
a participant when its turn in a pass comes: the schedule owns the passes and the
order, this module only what "work" means without seeing the messages, and
:class:`~services.runtime.lockstep.ClockMaster` turns each pass into a round.
"""

from __future__ import annotations

from collections.abc import Sequence

from protocol import StepDone, Topic
from services.core import SERVICE_ORDER
from services.runtime.participants import PASSIVE_PREFIX, LocalDone, LockstepError, ParticipantSpec
from services.runtime.schedule import Pass

__all__ = ["RoundPlan"]


class RoundPlan:
    """Counts, consumed seqs and wake-ups of ``parts`` (in ``SERVICE_ORDER``)."""

    def __init__(self, parts: Sequence[ParticipantSpec], consumed_topics: set[Topic]) -> None:
        self.parts = list(parts)
        self.names = [p.name for p in parts]
        self.by_name = {p.name: p for p in parts}
        self.bit = {p.name: 1 << SERVICE_ORDER.index(p.name) for p in parts}
        #: "<service>/<topic>" -> last seq published
        self.counts: dict[str, int] = {}
        #: (consumer, "<producer>/<topic>") -> last seq the consumer was told to handle
        self.consumed: dict[tuple[str, str], int] = {}
        self.wake: dict[str, int | None] = {}
        self.passive: dict[str, frozenset[Topic]] = {}
        topics = {t.value for t in consumed_topics}
        self._topics = topics
        self._undeclared = {p.name: topics - {t.value for t in p.outputs} for p in parts}
        #: per participant: every (producer, key) it consumes ...
        self.feeds: dict[str, list[str]] = {}
        #: ... the keys of non-lazy producers' non-passive topics (pending ones activate it)
        self.activating: dict[str, list[str]] = {}
        #: ... the earlier producers of any input (dependencies when both are active), and
        #: whether they produce a non-passive one (an active one activates it)
        self.producers: dict[str, list[tuple[str, bool]]] = {}
        self._producer_index: list[list[tuple[int, int, bool]]] = []
        #: dependency bitmask of each participant, as its last has_work found it
        self.deps = [0] * len(self.parts)

    def absorb(self, name: str, d: StepDone | LocalDone) -> None:
        """What ``name`` reported after a round: its counts and its next wake-up."""
        bad = self._undeclared[name]
        for topic, last in d.published.items():
            if topic in bad:
                raise LockstepError(
                    f"{name} published {topic!r}, consumed by another participant but not "
                    f"declared in its outputs {sorted(self._topics - bad)}"
                )
            if not topic.startswith(PASSIVE_PREFIX):
                self.counts[f"{name}/{topic}"] = last
        self.wake[name] = None if d.next_wakeup_ns < 0 else d.next_wakeup_ns

    def started(self, dones: dict[str, StepDone | LocalDone]) -> None:
        """Round 0's reports: each participant's passive inputs (its spec's, or its core's
        as reported), then the tables that depend on them."""
        for p in self.parts:
            d = dones[p.name]
            reported = frozenset(Topic(k[len(PASSIVE_PREFIX):]) for k in d.published
                                 if k.startswith(PASSIVE_PREFIX))
            if p.passive and reported and frozenset(p.passive) != reported:
                raise LockstepError(
                    f"{p.name}: the spec's passive inputs {sorted(t.value for t in p.passive)} "
                    f"differ from its core's {sorted(t.value for t in reported)}")
            self.passive[p.name] = frozenset(p.passive) or reported
            if not self.passive[p.name] <= set(p.inputs):
                raise LockstepError(f"{p.name}: passive inputs are not all among its inputs")
            self.absorb(p.name, d)
        self._wire()

    def _wire(self) -> None:
        index = {n: i for i, n in enumerate(self.names)}
        for p in self.parts:
            feeds, activating, producers = [], [], []
            for q in self.parts:
                if q.name == p.name:
                    continue
                for tp in p.inputs:
                    k = f"{q.name}/{tp.value}"
                    feeds.append(k)
                    if not q.lazy and tp not in self.passive[p.name]:
                        activating.append(k)
                if SERVICE_ORDER.index(q.name) < SERVICE_ORDER.index(p.name):
                    outs = set(q.outputs)
                    if outs & set(p.inputs):
                        producers.append(
                            (q.name, bool(outs & (set(p.inputs) - self.passive[p.name]))))
            self.feeds[p.name], self.activating[p.name] = feeds, activating
            self.producers[p.name] = producers
            self._producer_index.append(
                [(index[qn], self.bit[qn], act) for qn, act in producers])

    def unhandled(self, name: str, keys: list[str] | None = None) -> bool:
        """Has ``name`` messages on ``keys`` (default: every key it consumes) not handled?"""
        counts, consumed = self.counts, self.consumed
        return any(counts.get(k, -1) > consumed.get((name, k), -1)
                   for k in (self.feeds[name] if keys is None else keys))

    def has_work(self, i: int, ps: Pass) -> bool:
        """The schedule's question for participant ``i`` in pass ``ps``; sets its
        dependency bitmask (the active earlier producers of its inputs) in ``deps``."""
        p = self.parts[i]
        T = ps.t_ns
        w = self.wake.get(p.name)
        if p.lazy:
            # stepped through its due wake-ups in an instant's first pass only
            work = ps.number == 0 and w is not None and w <= T
        else:
            if w is not None and w < T:
                raise LockstepError(f"{p.name} wants a wake-up at {w} ns, before {T} ns")
            work = w == T or self.unhandled(p.name, self.activating[p.name])
        deps = 0
        for j, b, activates in self._producer_index[i]:
            if j in ps.active:
                deps |= b
                # an active producer may publish for it in this very pass
                if activates and not (p.lazy and ps.number > 0):
                    work = True
        self.deps[i] = deps
        return work

    def told_local(self, name: str) -> None:
        """A local participant ran: it handled everything counted so far."""
        for k in self.feeds[name]:
            self.consumed[(name, k)] = self.counts.get(k, -1)

    def told_remote(self, name: str, deps: int, dones: dict[str, StepDone],
                    manifest: dict[str, int]) -> None:
        """A remote participant ran with ``deps``: it handled its dependencies' messages
        of the pass (their ``published``) and the rest up to the tick's ``manifest``."""
        bit = self.bit
        pub = {qn: dones[qn].published for qn, _ in self.producers[name] if deps & bit[qn]}
        for k in self.feeds[name]:
            qn, _, tv = k.partition("/")
            src = pub.get(qn)
            self.consumed[(name, k)] = (src.get(tv, -1) if src is not None
                                        else manifest.get(k, -1))
