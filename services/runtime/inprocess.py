"""The in-process runtime: every core in one process on a discrete-event loop.

This is the reference semantics the lockstep and realtime runtimes reproduce
(see ``docs/runtimes.md``):

* Instants are visited in ascending time, from ``start_ns`` to ``until_ns``
  inclusive. At each instant ``T`` services are activated in ``SERVICE_ORDER``;
  a service is activated if its timer is due at ``T`` or it has pending
  deliveries. An activated service first handles its pending deliveries,
  sorted by ``(stamp_ns, source order, seq)``, then its timer if due at ``T``.
* A message published at ``T`` is delivered at ``T`` to every *other* core that
  lists its topic in ``inputs``: to services later in the order within the same
  pass, to earlier ones in the next pass at the same instant. Passes repeat
  until no service has work at ``T``; more than ``max_passes`` raises
  :class:`CascadeError`.
* ``start(start_ns)`` is called on every core in order first; what they publish
  is pending at ``start_ns``.

The rules themselves (which instant, who in which pass, deliveries before timers,
the pass limit) are :mod:`services.runtime.schedule`'s; this module hands messages
over in memory and checks the contract.

With ``check_contract`` (the default) the loop also enforces what lockstep
needs to reproduce a run exactly (``LockstepContractError``): messages are
stamped with the instant they are published at; handling a message from a lazy
core, or a lazy core handling any message, publishes nothing another core
consumes and moves no wake-up earlier; the same for a core handling one of
its ``passive_inputs``; and a core's passive-only activations (lockstep defers
them to its next activation) never change the order it handles messages in.
"""

from __future__ import annotations

from abc import abstractmethod
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

from protocol import DecodeError, Message, Topic, encode, key
from services.core import DEFAULT_MAX_PASSES, Outbound, ServiceCore
from services.runtime.schedule import (
    CascadeError,
    Delivery,
    Instant,
    Pass,
    RuntimeContractError,
    delivery_key,
    next_instant,
    order_cores,
    sort_deliveries,
)

__all__ = [
    "CascadeError",
    "InprocessSummary",
    "LockstepContractError",
    "Publish",
    "RoundCore",
    "RuntimeContractError",
    "Sink",
    "order_cores",
    "run_inprocess",
]

#: ``sink(key, message, encoded_bytes)``: receives every published message.
Sink = Callable[[str, Message, bytes], None]
#: Publishes a core's messages at the current instant (handed to an activation hook).
Publish = Callable[[list[Outbound]], None]


class RoundCore(ServiceCore):
    """A stand-in for a core that runs elsewhere (another process): each activation is
    one call, :meth:`run_round`, with the activation's deliveries, sorted, and whether
    its timer is due; what it returns is published at that instant, as the core's own.

    The contract checks are the real core's host's to make, not this loop's: they
    need the core's state between deliveries, which a stand-in does not have.
    """

    #: the core that gets :meth:`take_handover`'s messages (None: none)
    handover_to: str | None = None

    @abstractmethod
    def run_round(self, deliveries: list[Delivery], now_ns: int,
                  timer_due: bool) -> list[Outbound]:
        """One activation at ``now_ns`` (``deliveries`` sorted by the schedule's order)."""

    def take_handover(self) -> tuple[list[tuple[Topic, Message]],
                                     list[tuple[Topic, DecodeError]]]:
        """After :meth:`run_round`: messages for ``handover_to`` that are not this
        core's publications (a swapped controller's replies, already recorded as they
        arrived, on its own clock), delivered at this instant in the next pass; and
        payloads that did not decode, which that core counts first at its activation."""
        return [], []

    def on_message(self, topic: Topic, message: Message, now_ns: int) -> list[Outbound]:
        raise TypeError(f"{self.name}: a RoundCore is driven by run_round only")

    def on_timer(self, now_ns: int) -> list[Outbound]:
        raise TypeError(f"{self.name}: a RoundCore is driven by run_round only")


class LockstepContractError(RuntimeContractError):
    """A core did something the lockstep runtime could not reproduce exactly."""


@dataclass
class InprocessSummary:
    """What a run did. ``published`` counts messages per full key."""

    final_ns: int
    instants: int = 0
    activations: int = 0
    deliveries: int = 0
    timers: int = 0
    max_passes: int = 0
    published: dict[str, int] = field(default_factory=dict)
    #: ``stop`` ended the run at ``final_ns``, before ``until_ns``.
    stopped_early: bool = False


def run_inprocess(
    cores: Sequence[ServiceCore],
    until_ns: int,
    sink: Sink | None = None,
    *,
    rig: str = "local",
    start_ns: int = 0,
    max_passes: int = DEFAULT_MAX_PASSES,
    check_contract: bool = True,
    stop: Callable[[], bool] | None = None,
    before: Mapping[str, Callable[[int, Publish], None]] | None = None,
) -> InprocessSummary:
    """Run ``cores`` from ``start_ns`` to ``until_ns`` (inclusive); see the module doc.

    The schedule (:mod:`.schedule`) says which instant comes next and who is active in
    which pass; this loop hands the deliveries over in memory.

    stop: asked after every instant; True ends the run there (a decided run,
    ``services.recorder.decided``), with ``summary.stopped_early`` set.
    before: ``{core name: hook(now_ns, publish)}``, called at the start of each of that
    core's activations (an operator's request, such as an unlock, taking effect at the
    instant it is seen); what it publishes is the core's own.
    A :class:`RoundCore` among ``cores`` is activated by one ``run_round`` call.
    """
    if until_ns < start_ns:
        raise ValueError(f"until_ns {until_ns} is before start_ns {start_ns}")
    run = _Run(order_cores(cores), sink, rig, check_contract)
    for name, hook in (before or {}).items():
        run.before[names_index(run.ordered, name)] = hook
    for i, c in enumerate(run.ordered):
        if isinstance(c, RoundCore) and c.handover_to is not None:
            run.handover[i] = names_index(run.ordered, c.handover_to)
    summary = run.summary
    summary.final_ns = start_ns
    names = [c.name for c in run.ordered]
    for i, c in enumerate(run.ordered):
        run.publish(i, c.start(start_ns), start_ns)
    for i in range(len(names)):
        run.set_wake(i, start_ns)
    T: int | None = start_ns
    while T is not None:
        instant = Instant(T, names, run.has_work, max_passes=max_passes)
        for ps in instant:
            for i in ps:
                run.activate(i, T)
        if instant.passes:
            summary.instants += 1
            summary.max_passes = max(summary.max_passes, instant.passes)
        summary.final_ns = T
        if stop is not None and stop():
            summary.stopped_early = T < until_ns
            break
        # Every wake-up at T fired in the passes, none is before it: the earliest is next.
        T = next_instant(run.wake, until_ns)
    summary.published = run.published
    return summary


class _Run:
    """One in-process run's shared state (pending deliveries, wake-ups, routes, counts)
    and the contract checks, beside the rules they guard."""

    def __init__(self, ordered: list[ServiceCore], sink: Sink | None, rig: str,
                 check_contract: bool) -> None:
        self.ordered = ordered
        self.sink = sink
        self.rig = rig
        self.check_contract = check_contract
        self.sink_bytes = bool(getattr(sink, "needs_bytes", True))
        n = len(ordered)
        self.lazy = [c.lazy for c in ordered]
        self.round_core = [isinstance(c, RoundCore) for c in ordered]
        self.before: list[Callable[[int, Publish], None] | None] = [None] * n
        #: a RoundCore's handover target, and payloads a core counts at its activation
        self.handover: list[int | None] = [None] * n
        self.invalid: list[list[tuple[Topic, DecodeError]]] = [[] for _ in range(n)]
        self._handed = 0
        self.passive = [frozenset(Topic(t) for t in c.passive_inputs) for c in ordered]
        for c, ps in zip(ordered, self.passive, strict=True):
            extra = ps - {Topic(t) for t in c.inputs}
            if extra:
                raise ValueError(f"{c.name}: passive_inputs {sorted(t.value for t in extra)} "
                                 "are not among its inputs")
        # Keys of deliveries a core handled in passive-only activations (no timer, only
        # passive inputs) since its last other activation: lockstep handles those then.
        self.deferred: list[list[tuple[int, int, int]]] = [[] for _ in range(n)]
        consumers: dict[Topic, list[int]] = {}
        for j, c in enumerate(ordered):
            for t in c.inputs:
                consumers.setdefault(Topic(t), []).append(j)
        self.consumers = consumers
        self.consumed = frozenset(consumers)
        self.pending: list[list[Delivery]] = [[] for _ in range(n)]
        self.wake: list[int | None] = [None] * n
        #: (publisher, topic, suffix) -> (full key, indices of the cores it is delivered to).
        self.routes: dict[tuple[int, Topic, str], tuple[str, tuple[int, ...]]] = {}
        self.published: dict[str, int] = {}
        self.summary = InprocessSummary(final_ns=0)

    def has_work(self, i: int, ps: Pass) -> bool:
        return bool(self.pending[i]) or self.wake[i] == ps.t_ns or bool(self.invalid[i])

    def publish(self, i: int, outs: list[Outbound], now: int) -> None:
        for ob in outs:
            msg = ob.message
            if self.check_contract and msg.stamp_ns != now:
                raise LockstepContractError(
                    f"{self.ordered[i].name} published {ob.topic.value} stamped {msg.stamp_ns} "
                    f"at {now}: stamp_ns must be the publish instant"
                )
            route = self.routes.get((i, ob.topic, ob.suffix))
            if route is None:
                k = key(self.rig, ob.topic, ob.suffix) if ob.suffix else key(self.rig, ob.topic)
                # Suffixed keys are never a core input; a core never gets its own message.
                targets = () if ob.suffix else tuple(
                    j for j in self.consumers.get(ob.topic, ()) if j != i)
                route = self.routes[(i, ob.topic, ob.suffix)] = (k, targets)
            k, targets = route
            self.published[k] = self.published.get(k, 0) + 1
            if self.sink is not None:
                # A sink that records the message itself (``needs_bytes = False``,
                # the recorder) is spared an encode per message.
                self.sink(k, msg, encode(msg) if self.sink_bytes else b"")
            if targets:
                d = (msg.stamp_ns, i, msg.seq, ob.topic, msg)
                for j in targets:
                    self.pending[j].append(d)

    def activate(self, i: int, T: int) -> None:
        """Core ``i`` at ``T``: its deliveries in the schedule's order, then its timer if
        it is due once they are handled."""
        core = self.ordered[i]
        summary = self.summary
        summary.activations += 1
        hook = self.before[i]
        if hook is not None:
            hook(T, lambda outs: self.publish(i, outs, T))
        if self.invalid[i]:
            bad, self.invalid[i] = self.invalid[i], []
            for topic, err in bad:
                outs = core.on_invalid(topic, err, T)
                if outs:
                    self.publish(i, outs, T)
        if self.round_core[i]:
            self.run_round(i, T)
            return
        p = self.pending[i]
        if p:
            self.pending[i] = []
            sort_deliveries(p)
            if self.check_contract and not self.lazy[i]:
                self.check_deferred_order(i, p, T)
            summary.deliveries += len(p)
            self.deliver(i, p, T)
        if self.wake[i] == T:
            summary.timers += 1
            outs = core.on_timer(T)
            if outs:
                self.publish(i, outs, T)
            self.set_wake(i, T)

    def run_round(self, i: int, T: int) -> None:
        core = self.ordered[i]
        assert isinstance(core, RoundCore)
        p, self.pending[i] = self.pending[i], []
        sort_deliveries(p)
        self.summary.deliveries += len(p)
        due = self.wake[i] == T
        self.summary.timers += due
        outs = core.run_round(p, T, due)
        if outs:
            self.publish(i, outs, T)
        j = self.handover[i]
        if j is not None:
            msgs, bad = core.take_handover()
            for topic, m in msgs:
                self.pending[j].append((T, i, self._handed, topic, m))
                self._handed += 1
            self.invalid[j].extend(bad)
        self.set_wake(i, T)

    def deliver(self, i: int, p: list[Delivery], T: int) -> None:
        core = self.ordered[i]
        check = self.check_contract
        lazy = self.lazy
        # The wake-up the contract check read after the last delivery, if it did:
        # nothing runs between it and set_wake (the sink only records).
        w_after: int | None = None
        checked_last = False
        passive_i = self.passive[i]
        lazy_i = lazy[i]
        # src is the local index: ``ordered`` follows SERVICE_ORDER.
        for _stamp, src, _seq, topic, msg in p:
            before = self.wake[i]
            outs = core.on_message(topic, msg, T)
            checked_last = False
            if check and (lazy_i or lazy[src] or topic in passive_i):
                if outs:
                    self.check_lazy_outputs(i, outs, topic)
                if not lazy_i:
                    w_after = core.next_wakeup_ns()
                    checked_last = True
                    if w_after is not None and (before is None or w_after < before):
                        raise LockstepContractError(
                            f"{core.name} moved its wake-up earlier (to {w_after} ns)"
                            f" while {self.why_deferred(i, topic)}"
                        )
            if outs:
                self.publish(i, outs, T)
        if checked_last:
            self.set_wake_to(i, w_after, T)
        else:
            self.set_wake(i, T)

    def why_deferred(self, i: int, topic: Topic) -> str:
        """Why lockstep defers core ``i``'s handling of a ``topic`` message (for errors)."""
        if self.lazy[i]:
            return f"being lazy and handling {topic.value}"
        if topic in self.passive[i]:
            return f"handling its passive input {topic.value}"
        return f"handling {topic.value} from a lazy core"

    def check_lazy_outputs(self, i: int, outs: list[Outbound], topic: Topic) -> None:
        for ob in outs:
            if not ob.suffix and ob.topic in self.consumed:
                raise LockstepContractError(
                    f"{self.ordered[i].name} published {ob.topic.value} (consumed by another "
                    f"core) while {self.why_deferred(i, topic)}; lockstep defers that handling "
                    "and cannot reproduce it"
                )

    def set_wake(self, i: int, now: int) -> None:
        self.set_wake_to(i, self.ordered[i].next_wakeup_ns(), now)

    def set_wake_to(self, i: int, w: int | None, now: int) -> None:
        if w is not None and w < now:
            raise RuntimeContractError(
                f"{self.ordered[i].name} asked for a wake-up at {w} ns, before now ({now} ns)"
            )
        self.wake[i] = w

    def check_deferred_order(self, i: int, p: list[Delivery], now: int) -> None:
        # ``p`` is sorted (the caller sorts it): its keys are in order already, so
        # the merged list is sorted iff the deferred keys are and the last of them
        # does not sort after the first of this batch.
        if self.wake[i] != now and all(d[3] in self.passive[i] for d in p):
            self.deferred[i].extend(delivery_key(d) for d in p)  # lockstep: next activation
            return
        earlier = self.deferred[i]
        if not earlier:
            return
        self.deferred[i] = []
        merged = earlier + [delivery_key(d) for d in p]
        if merged != sorted(merged):
            raise LockstepContractError(
                f"{self.ordered[i].name} at t={now} ns: passive deliveries handled in an "
                "earlier pass would sort after later ones; lockstep (which handles them "
                "together, sorted) cannot reproduce the order"
            )


def names_index(ordered: Sequence[ServiceCore], name: str) -> int:
    """The index of the core called ``name`` in ``ordered`` (a clear error if none)."""
    for i, c in enumerate(ordered):
        if c.name == name:
            return i
    raise ValueError(f"no core named {name!r} among {[c.name for c in ordered]}")
