"""The same-instant rules, in one place: the one module to change to change the ordering.

Every runtime executes the plan this module makes: :func:`~.inprocess.run_inprocess`
directly, :meth:`~.lockstep.ClockMaster._plan` as rounds for its hosts,
:class:`~.realtime_group.RealtimeGroup` at wall-clock instants. Each of them keeps
only what is its own (transport, waiting, clocks, contract checks). The rules
(``docs/runtimes.md``, "The reference semantics"):

* **Which instant.** The first is ``start_ns``; then the earliest wake-up of any
  member, up to ``until_ns`` inclusive (:func:`next_instant`). A lockstep master
  gives a lazy member no instant of its own: it visits the non-lazy members'
  instants and one flush at ``until_ns`` (:func:`next_round_instant`).
* **Passes.** An instant runs in passes (:class:`Instant`); in each pass the members
  are visited in ``SERVICE_ORDER`` and a member with work is active (what counts
  as work is the runtime's ``has_work``: a delivery pending or its timer due, or in
  lockstep what may be). A message published in a pass reaches later members in the
  same pass, earlier ones in the next. Passes repeat until one has no active member;
  a pass after ``max_passes`` that still has one raises :class:`CascadeError`.
* **Deliveries before timers.** An active member handles its pending deliveries in
  :func:`delivery_key` order (stamp, source's ``SERVICE_ORDER`` index, seq), then its
  timer if it is due once they are handled.

Pure: no clock, no transport, no cores' state; the runtimes call in with theirs.
"""

from __future__ import annotations

import operator
from collections.abc import Callable, Iterable, Iterator, Sequence
from typing import TypeVar

from protocol import Message, Topic
from services.core import DEFAULT_MAX_PASSES, SERVICE_ORDER, ServiceCore

__all__ = [
    "CascadeError",
    "Delivery",
    "Instant",
    "Pass",
    "RuntimeContractError",
    "delivery_key",
    "next_instant",
    "next_round_instant",
    "order_cores",
    "order_of",
    "sort_deliveries",
]

#: One pending delivery: (stamp ns, source's ``SERVICE_ORDER`` index, seq, topic, message).
Delivery = tuple[int, int, int, Topic, Message]

#: ``(stamp_ns, source order, seq)`` of a delivery: the order deliveries are handled in.
delivery_key: Callable[[Delivery], tuple[int, int, int]] = operator.itemgetter(0, 1, 2)

_C = TypeVar("_C", bound=ServiceCore)


class RuntimeContractError(RuntimeError):
    """A core broke a rule every runtime relies on."""


class CascadeError(RuntimeContractError):
    """Same-instant publications kept re-activating services past the limit."""


def order_of(name: str) -> int:
    """``name``'s index in ``SERVICE_ORDER`` (the source order of its deliveries)."""
    return SERVICE_ORDER.index(name)


def order_cores(cores: Sequence[_C]) -> list[_C]:
    """``cores`` sorted by ``SERVICE_ORDER``; names must be known and unique."""
    seen: set[str] = set()
    for c in cores:
        if c.name not in SERVICE_ORDER:
            raise ValueError(
                f"core name {c.name!r} is not in SERVICE_ORDER {list(SERVICE_ORDER)}"
            )
        if c.name in seen:
            raise ValueError(f"two cores are named {c.name!r}")
        seen.add(c.name)
    return sorted(cores, key=lambda c: SERVICE_ORDER.index(c.name))


def sort_deliveries(pending: list[Delivery]) -> list[Delivery]:
    """``pending`` in the order a member handles it (sorted in place, and returned)."""
    if len(pending) > 1:
        pending.sort(key=delivery_key)
    return pending


def next_instant(wakeups: Iterable[int | None], until_ns: int | None) -> int | None:
    """The next instant: the earliest wake-up, if any is at most ``until_ns`` (``None``:
    no end)."""
    best: int | None = None
    for w in wakeups:
        if w is not None and (best is None or w < best):
            best = w
    if best is None or (until_ns is not None and best > until_ns):
        return None
    return best


def next_round_instant(wakeups: Sequence[int | None], lazy: Sequence[bool],
                       until_ns: int) -> int | None:
    """The next instant a lockstep master visits: the earliest non-lazy wake-up; else,
    while a lazy member has one at most ``until_ns``, ``until_ns`` itself (the flush
    that steps lazy members to the end); else ``None``."""
    nxt = next_instant((w for w, lz in zip(wakeups, lazy, strict=True) if not lz), until_ns)
    if nxt is not None:
        return nxt
    if next_instant((w for w, lz in zip(wakeups, lazy, strict=True) if lz), until_ns) is None:
        return None
    return until_ns


#: ``has_work(index, pass)``: does member ``index`` have work at this point of the pass?
HasWork = Callable[[int, "Pass"], bool]


class Pass:
    """One pass of an instant. Iterating yields the indices (into the members, in
    ``SERVICE_ORDER``) of the active members, asking ``has_work`` for each only when
    its turn comes, so what the ones before it did in this pass counts. Iterate it to
    the end before asking :class:`Instant` for the next pass."""

    __slots__ = ("_instant", "active", "number")

    def __init__(self, instant: Instant, number: int) -> None:
        self._instant = instant
        #: 0 for an instant's first pass
        self.number = number
        #: the members active so far in this pass, in order
        self.active: list[int] = []

    @property
    def t_ns(self) -> int:
        return self._instant.t_ns

    def __iter__(self) -> Iterator[int]:
        inst = self._instant
        has_work = inst.has_work
        for i in range(len(inst.names)):
            if has_work(i, self):
                if self.number >= inst.max_passes:
                    inst.cascade(self)
                self.active.append(i)
                yield i


class Instant:
    """The passes at ``t_ns`` over ``names`` (in ``SERVICE_ORDER``) until one is quiet.

    ``passes`` counts the passes that had an active member.
    """

    __slots__ = ("has_work", "max_passes", "names", "passes", "t_ns")

    def __init__(self, t_ns: int, names: Sequence[str], has_work: HasWork, *,
                 max_passes: int = DEFAULT_MAX_PASSES) -> None:
        if max_passes < 1:
            raise ValueError(f"max_passes: {max_passes} must be >= 1")
        self.t_ns = t_ns
        self.names = names
        self.has_work = has_work
        self.max_passes = max_passes
        self.passes = 0

    def __iter__(self) -> Iterator[Pass]:
        while True:
            p = Pass(self, self.passes)
            yield p
            if not p.active:
                return
            self.passes += 1

    def cascade(self, p: Pass) -> None:
        busy = [n for i, n in enumerate(self.names) if self.has_work(i, p)]
        raise CascadeError(
            f"more than {self.max_passes} passes at t={self.t_ns} ns: {busy} keep "
            "re-activating each other with same-instant messages"
        )
