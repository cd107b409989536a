"""Lockstep cores hosted in the clock master's own process: rounds by plain calls.

Hosting the emulated hardware (plant, sensor, robot server) beside the master
leaves Zenoh hops only where a remote participant (the controller) takes part.
A :class:`LocalHost` has the same round semantics as a
:class:`~services.runtime.lockstep_host.LockstepHost` in a process of its own.
"""

from __future__ import annotations

import contextlib
import sys
import time
from collections.abc import Callable, Sequence

import zenoh

from protocol import Message, Topic, encode, key
from services.core import Outbound, ServiceCore
from services.runtime.host import HostError, HostOptions, Inbox
from services.runtime.inprocess import Sink
from services.runtime.lockstep_host import LockstepHost
from services.runtime.participants import InProcessParticipant, LocalDone, spec_of
from services.runtime.zenoh_session import Declared, announce

__all__ = ["LocalHost", "local_hosts"]


class _LocalServiceHost(LockstepHost):
    """A host whose core's messages also go, in memory, to the cores hosted beside it
    (and to the recording beside the master, if there is one)."""

    def __init__(self, core: ServiceCore, session: zenoh.Session, options: HostOptions) -> None:
        super().__init__(core, session, options)
        #: topic -> inboxes of the other local hosts that consume it
        self.local_consumers: dict[Topic, list[Inbox]] = {}
        # Batched puts cost ~5 µs against ~30-60 µs express (one syscall per peer),
        # and a local host puts every message of the emulated hardware; the master's
        # express tick right after a round pushes them out, and unticked batches
        # still leave within tens of µs (notes/zenoh.md: RTT 232 vs 189 µs).
        self.express_data = False
        #: every message of this host, in publish order (the recording beside the
        #: master, the progress line); None: nothing sees them in memory
        self.record: Sink | None = None
        #: the topics put on Zenoh (a remote participant's inputs, events, statistics);
        #: None: every one (a recorder process records them from Zenoh)
        self.wire: frozenset[Topic] | None = None
        self._keys: dict[tuple[Topic, str], str] = {}

    def emit(self, topic: Topic, suffix: str, message: Message) -> None:
        rec = self.record
        if rec is not None:
            k = self._keys.get((topic, suffix))
            if k is None:
                k = self._keys[(topic, suffix)] = (
                    key(self.opt.rig, topic, suffix) if suffix else key(self.opt.rig, topic))
            rec(k, message, b"")
        wire = self.wire
        if wire is None or topic in wire:
            self._pub(topic, suffix).put(encode(message))

    def publish(self, outs: list[Outbound]) -> None:
        for ob in outs:
            self.emit(ob.topic, ob.suffix, ob.message)
            if ob.suffix:
                continue  # suffixed keys are never a core input
            # No lock: only this thread writes these (source, topic) entries and
            # takes from them; zenoh's threads write other sources' (GIL-atomic ops).
            for inbox in self.local_consumers.get(ob.topic, ()):
                inbox.data.setdefault((self.name, ob.topic.value), {})[
                    ob.message.seq] = ob.message


class LocalHost(Declared, InProcessParticipant):
    """One core that a :class:`~services.runtime.lockstep.ClockMaster` drives in its own
    process: the same round semantics as a :class:`ServiceHost` in its own process
    (deliveries, lazy stepping, an external controller's reply), with no hop.

    Its messages go on Zenoh for other processes (all of them for a recorder
    process; else only the topics in ``host.wire``: a remote participant's inputs,
    events, statistics) and, in memory, to ``host.record`` (the recording beside the
    master); cores hosted together also get each other's in memory, so an input
    that only local cores produce is not subscribed at all. Build a set with :func:`local_hosts`
    and use each as a context manager (subscribers and liveliness token).
    """

    def __init__(self, core: ServiceCore, session: zenoh.Session, options: HostOptions,
                 subscribe: Sequence[Topic]) -> None:
        if options.runtime != "lockstep":
            raise ValueError("a LocalHost runs in lockstep only")
        self.host = _LocalServiceHost(core, session, options)
        self.spec = spec_of(core)
        self._subscribe = tuple(subscribe)
        #: ``tap(key, payload)``: sees every payload this host's subscribers receive
        #: (from other processes), before the host files it (the recording)
        self.tap: Callable[[str, bytes], None] | None = None
        #: participants whose messages reach this host through a stand-in (an
        #: external controller's), delivered at the round's instant
        self._proxied: set[str] = set()

    def proxied_by(self, source: str, topic: Topic) -> Inbox:
        """``source``'s ``topic`` reaches this host through a stand-in, not Zenoh: it is
        not subscribed, and its messages are handled at the round's instant (before
        :meth:`__enter__`). Returns the inbox the stand-in hands them to."""
        if self._stack is not None:
            raise RuntimeError("proxied_by: call it before entering the host")
        self._subscribe = tuple(t for t in self._subscribe if t != topic)
        self._proxied.add(source)
        return self.host.inbox

    def _declare(self, stack: contextlib.ExitStack) -> None:
        h = self.host
        for t in self._subscribe:
            sub = h.session.declare_subscriber(key(h.opt.rig, t),
                                               _tapped(self.tap, h._on_input(t)))
            stack.callback(sub.undeclare)
        for qbl in h.declare_queryables():
            stack.callback(qbl.undeclare)
        stack.enter_context(announce(h.session, h.opt.rig, h.name))

    def subscribed_keys(self) -> list[str]:
        """The keys this host subscribes to (what reaches it from other processes)."""
        return [key(self.host.opt.rig, t) for t in self._subscribe]

    def start(self, t_ns: int, participants: Sequence[str]) -> LocalDone:
        h = self.host
        h.participants = set(participants) - self._proxied
        h._now = t_ns
        for t in (*h.core.outputs, Topic.EVENTS, Topic.STATS):
            if h.wire is None or Topic(t) in h.wire:
                h._pub(Topic(t), h.name if Topic(t) is Topic.STATS else "")

        def go() -> LocalDone:
            h.publish(h.core.start(t_ns))
            d = h._done_msg(t_ns, 0)
            return LocalDone(d.next_wakeup_ns, dict(d.published))
        return self._guard(go)

    def run_round(self, t_ns: int, rnd: int, manifest: dict[str, int]) -> LocalDone:
        h = self.host

        def go() -> LocalDone:
            t_wait = time.perf_counter_ns()
            with h.inbox.cond:
                # Remote producers' messages were put before their StepDone; wait
                # (bounded) in case the transport hands them over later.
                h._wait(lambda: h._ready_for(rnd, 0, manifest) is not None,
                        lambda: f"messages {h._targets[1] if h._targets else {}} "
                                f"in round {rnd} (t={t_ns} ns)")
                targets = h._ready_for(rnd, 0, manifest)
                assert targets is not None
                deliveries, invalid = h._take(targets)
            h._handle_at(t_ns, deliveries, invalid, t_wait)
            w = h.core.next_wakeup_ns()
            return LocalDone(-1 if w is None else w,
                             {t: n - 1 for t, n in h.core.published_counts().items()})
        return self._guard(go)

    def finish(self, t_ns: int) -> dict[str, int]:
        h = self.host
        h._now = t_ns
        # Payloads rejected after this host's last round (a swapped controller's
        # last, invalid, reply) are still counted, so the statistics hold every one.
        with h.inbox.cond:
            invalid, h.inbox.invalid = h.inbox.invalid, []
        for topic, err in invalid:
            h.invalid_count += 1
            h.publish(h.core.on_invalid(topic, err, t_ns))
        if h.opt.stats:
            h.publish_stats()
        published = {t: n - 1 for t, n in h.core.published_counts().items()}
        # The final statistics too: the launcher waits until the recorder holds them.
        n_stats = h.published_stats_count()
        if n_stats:
            published[f"{Topic.STATS.value}/{h.name}"] = n_stats - 1
        return published

    def _guard(self, fn: Callable[[], LocalDone]) -> LocalDone:
        """Run ``fn``; a failure is also said on the bus, like a host process would."""
        try:
            return fn()
        except Exception as exc:
            detail = f"{self.host.name}: {type(exc).__name__}: {exc}"
            try:
                self.host.publish_error(detail)
            except Exception as exc2:  # the session itself may be gone
                print(f"local host {self.host.name}: could not publish the error: {exc2}",
                      file=sys.stderr)
            raise HostError(detail) from exc


def _tapped(tap: Callable[[str, bytes], None] | None,
            handler: Callable[[zenoh.Sample], None]) -> Callable[[zenoh.Sample], None]:
    if tap is None:
        return handler

    def both(sample: zenoh.Sample) -> None:
        tap(str(sample.key_expr), sample.payload.to_bytes())
        handler(sample)
    return both


def local_hosts(cores: Sequence[ServiceCore], session: zenoh.Session,
                options: Callable[[ServiceCore], HostOptions], *,
                record: Sink | None = None, tap: Callable[[str, bytes], None] | None = None,
                wire: frozenset[Topic] | None = None) -> list[LocalHost]:
    """:class:`LocalHost` s for ``cores`` (one process), wired to each other.

    ``options(core)`` gives each one's :class:`HostOptions`. An input some other
    core here produces is delivered in memory and not subscribed. ``record`` sees
    every message they publish, in publish order (and then this session's own
    subscribers get none of them); ``tap`` every payload they receive from other
    processes; ``wire``: the topics they put on Zenoh (None: all).
    """
    outputs = {c.name: {Topic(t) for t in c.outputs} for c in cores}
    hosts: list[LocalHost] = []
    for c in cores:
        subscribe = [Topic(t) for t in c.inputs
                     if not any(Topic(t) in outs for n, outs in outputs.items() if n != c.name)]
        h = LocalHost(c, session, options(c), subscribe)
        h.host.record, h.host.wire, h.tap = record, wire, tap
        if record is not None:
            # Toward other processes only: this process gets every message from ``record``.
            h.host.destination = zenoh.Locality.REMOTE
        hosts.append(h)
    for h in hosts:
        for other in hosts:
            if other is not h:
                for t in other.host.core.inputs:
                    if Topic(t) in outputs[h.host.name]:
                        h.host.local_consumers.setdefault(Topic(t), []).append(
                            other.host.inbox)
    return hosts

