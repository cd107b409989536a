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

With ``check_contract`` (the default) the loop also enforces what lockstep
needs to reproduce a run exactly (``LockstepContractError``): messages are
stamped with the instant they are published at; handling a message from a lazy
core, or a lazy core handling any message, publishes nothing another core
consumes and moves no wake-up earlier; the same for a core handling one of
its ``passive_inputs``; and a core's passive-only activations (lockstep defers
them to its next activation) never change the order it handles messages in.
"""

from __future__ import annotations

import heapq
import operator
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

from protocol import Message, Topic, encode, key
from services.core import DEFAULT_MAX_PASSES, SERVICE_ORDER, Outbound, ServiceCore

__all__ = [
    "CascadeError",
    "InprocessSummary",
    "LockstepContractError",
    "RuntimeContractError",
    "Sink",
    "order_cores",
    "run_inprocess",
]

#: ``sink(key, message, encoded_bytes)``: receives every published message.
Sink = Callable[[str, Message, bytes], None]



class RuntimeContractError(RuntimeError):
    """A core broke a rule every runtime relies on."""


class CascadeError(RuntimeContractError):
    """Same-instant publications kept re-activating services past the limit."""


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


def order_cores(cores: Sequence[ServiceCore]) -> list[ServiceCore]:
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
) -> InprocessSummary:
    """Run ``cores`` from ``start_ns`` to ``until_ns`` (inclusive); see the module doc.

    stop: asked after every instant; True ends the run there (a decided run,
    ``services.recorder.decided``), with ``summary.stopped_early`` set."""
    # Long: the reference scheduler is one loop over the run's shared state
    # (pending deliveries, wake-ups, pass counters) with its contract checks beside the rules
    # they guard; split up, the same-instant rules would be spread over several functions.
    if until_ns < start_ns:
        raise ValueError(f"until_ns {until_ns} is before start_ns {start_ns}")
    ordered = order_cores(cores)
    sink_bytes = bool(getattr(sink, "needs_bytes", True))
    n = len(ordered)
    lazy = [c.lazy for c in ordered]
    passive = [frozenset(Topic(t) for t in c.passive_inputs) for c in ordered]
    for c, ps in zip(ordered, passive, strict=True):
        extra = ps - {Topic(t) for t in c.inputs}
        if extra:
            raise ValueError(f"{c.name}: passive_inputs {sorted(t.value for t in extra)} "
                             "are not among its inputs")
    # Keys of deliveries a core handled in passive-only activations (no timer, only
    # passive inputs) since its last other activation: lockstep handles those then.
    deferred: list[list[tuple[int, int, int]]] = [[] for _ in range(n)]
    consumers: dict[Topic, list[int]] = {}
    for j, c in enumerate(ordered):
        for t in c.inputs:
            consumers.setdefault(Topic(t), []).append(j)
    consumed = frozenset(consumers)
    pending: list[list[tuple[int, int, int, Topic, Message]]] = [[] for _ in range(n)]
    wake: list[int | None] = [None] * n
    heap: list[tuple[int, int]] = []
    #: (publisher, topic, suffix) -> (full key, indices of the cores it is delivered to).
    routes: dict[tuple[int, Topic, str], tuple[str, tuple[int, ...]]] = {}
    published: dict[str, int] = {}
    summary = InprocessSummary(final_ns=start_ns)

    def publish(i: int, outs: list[Outbound], now: int) -> None:
        for ob in outs:
            msg = ob.message
            if check_contract and msg.stamp_ns != now:
                raise LockstepContractError(
                    f"{ordered[i].name} published {ob.topic.value} stamped {msg.stamp_ns} "
                    f"at {now}: stamp_ns must be the publish instant"
                )
            route = routes.get((i, ob.topic, ob.suffix))
            if route is None:
                k = key(rig, ob.topic, ob.suffix) if ob.suffix else key(rig, ob.topic)
                # Suffixed keys are never a core input; a core never gets its own message.
                targets = () if ob.suffix else tuple(
                    j for j in consumers.get(ob.topic, ()) if j != i)
                route = routes[(i, ob.topic, ob.suffix)] = (k, targets)
            k, targets = route
            published[k] = published.get(k, 0) + 1
            if sink is not None:
                # A sink that records the message itself (``needs_bytes = False``,
                # the recorder) is spared an encode per message.
                sink(k, msg, encode(msg) if sink_bytes else b"")
            if targets:
                d = (msg.stamp_ns, i, msg.seq, ob.topic, msg)
                for j in targets:
                    pending[j].append(d)

    def why_deferred(i: int, topic: Topic) -> str:
        """Why lockstep defers core ``i``'s handling of a ``topic`` message (for errors)."""
        if lazy[i]:
            return f"being lazy and handling {topic.value}"
        if topic in passive[i]:
            return f"handling its passive input {topic.value}"
        return f"handling {topic.value} from a lazy core"

    def check_lazy_outputs(i: int, outs: list[Outbound], topic: Topic) -> None:
        for ob in outs:
            if not ob.suffix and ob.topic in consumed:
                raise LockstepContractError(
                    f"{ordered[i].name} published {ob.topic.value} (consumed by another core) "
                    f"while {why_deferred(i, topic)}; lockstep defers that handling and cannot "
                    "reproduce it"
                )

    def set_wake(i: int, now: int) -> None:
        set_wake_to(i, ordered[i].next_wakeup_ns(), now)

    def set_wake_to(i: int, w: int | None, now: int) -> None:
        if w is not None:
            if w < now:
                raise RuntimeContractError(
                    f"{ordered[i].name} asked for a wake-up at {w} ns, before now ({now} ns)"
                )
            if w != wake[i]:
                heapq.heappush(heap, (w, i))
        wake[i] = w

    def check_deferred_order(i: int, p: list[tuple[int, int, int, Topic, Message]],
                             now: int) -> None:
        # ``p`` is sorted (the caller sorts it): its keys are in order already, so
        # the merged list is sorted iff the deferred keys are and the last of them
        # does not sort after the first of this batch.
        if wake[i] != now and all(d[3] in passive[i] for d in p):
            deferred[i].extend(_delivery_key(d) for d in p)  # lockstep: at the next activation
            return
        earlier = deferred[i]
        if not earlier:
            return
        deferred[i] = []
        merged = earlier + [_delivery_key(d) for d in p]
        if merged != sorted(merged):
            raise LockstepContractError(
                f"{ordered[i].name} at t={now} ns: passive deliveries handled in an earlier "
                "pass would sort after later ones; lockstep (which handles them together, "
                "sorted) cannot reproduce the order"
            )

    for i, c in enumerate(ordered):
        publish(i, c.start(start_ns), start_ns)
    for i in range(n):
        set_wake(i, start_ns)

    T = start_ns
    while True:
        passes = 0
        while True:
            if not any(pending) and T not in wake:
                break
            passes += 1
            if passes > max_passes:
                busy = [ordered[i].name for i in range(n) if pending[i] or wake[i] == T]
                raise CascadeError(
                    f"more than {max_passes} passes at t={T} ns: {busy} keep re-activating "
                    "each other with same-instant messages"
                )
            for i in range(n):
                p = pending[i]
                if not p and wake[i] != T:
                    continue
                core = ordered[i]
                summary.activations += 1
                if p:
                    pending[i] = []
                    if len(p) > 1:
                        p.sort(key=_delivery_key)
                    if check_contract and not lazy[i]:
                        check_deferred_order(i, p, T)
                    summary.deliveries += len(p)
                    # The wake-up the contract check read after the last delivery, if
                    # it did: nothing runs between it and set_wake (the sink only records).
                    w_after: int | None = None
                    checked_last = False
                    passive_i = passive[i]
                    lazy_i = lazy[i]
                    # src is the local index: ``ordered`` follows SERVICE_ORDER.
                    for _stamp, src, _seq, topic, msg in p:
                        before = wake[i]
                        outs = core.on_message(topic, msg, T)
                        checked_last = False
                        if check_contract and (lazy_i or lazy[src] or topic in passive_i):
                            if outs:
                                check_lazy_outputs(i, outs, topic)
                            if not lazy_i:
                                w_after = core.next_wakeup_ns()
                                checked_last = True
                                if w_after is not None and (before is None or w_after < before):
                                    raise LockstepContractError(
                                        f"{core.name} moved its wake-up earlier (to {w_after} ns)"
                                        f" while {why_deferred(i, topic)}"
                                    )
                        if outs:
                            publish(i, outs, T)
                    if checked_last:
                        set_wake_to(i, w_after, T)
                    else:
                        set_wake(i, T)
                if wake[i] == T:
                    summary.timers += 1
                    outs = core.on_timer(T)
                    if outs:
                        publish(i, outs, T)
                    set_wake(i, T)
        if passes:
            summary.instants += 1
            summary.max_passes = max(summary.max_passes, passes)
        summary.final_ns = T
        if stop is not None and stop():
            summary.stopped_early = T < until_ns
            break
        while heap and (heap[0][0] <= T or wake[heap[0][1]] != heap[0][0]):
            heapq.heappop(heap)
        if not heap or heap[0][0] > until_ns:
            break
        T = heap[0][0]
    summary.published = published
    return summary


#: ``(stamp_ns, source order, seq)`` of a pending delivery: the order they are handled in.
_delivery_key: Callable[[tuple[int, int, int, Topic, Message]], tuple[int, int, int]] = \
    operator.itemgetter(0, 1, 2)
