"""What the two networked hosts share: one core, one Zenoh session.

A host subscribes the exact keys of its core's ``inputs``, decodes with
``protocol.decode`` (a :class:`~protocol.DecodeError` goes to ``core.on_invalid``
and is counted, never to the core's state), publishes what the core returns,
holds a liveliness token, publishes ``ServiceStats`` on ``stats/<service>``,
stops on a stop request (signal) or a ``ClockTick(stop=True)``, and on an
unexpected exception publishes ``Event(kind="service_error")`` and returns
non-zero. The host of a core with ``unlock`` (the robot server) answers the
``robot/unlock`` query: the runtime's loop calls :meth:`ServiceHost.answer_queries`
at its next instant (lockstep) or at once (realtime).

The two runtimes subclass :class:`ServiceHost`:
:class:`~services.runtime.lockstep_host.LockstepHost` (simulated time, rounds
driven by a clock master) and :class:`~services.runtime.realtime.RealtimeHost`
(wall-clock deadlines). :func:`make_host` picks one from :class:`HostOptions`.
"""

from __future__ import annotations

import sys
import threading
import time
import traceback
from abc import ABC, abstractmethod
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import zenoh

from protocol import (
    ROBOT_UNLOCK,
    TOPIC_TYPES,
    ClockTick,
    DecodeError,
    Event,
    Message,
    ServiceStats,
    StepDone,
    Topic,
    decode,
    encode,
    key,
    rig_key,
    validate_rig,
)
from services.core import SERVICE_ORDER, Outbound, ServiceCore
from services.runtime.zenoh_session import LivelinessWatcher, announce

__all__ = [
    "DEFAULT_WAIT_TIMEOUT_S",
    "STATS_INTERVAL_NS",
    "HostError",
    "HostOptions",
    "ServiceHost",
    "Stopped",
    "answer_unlock",
    "core_stats_values",
    "percentile",
]

DEFAULT_WAIT_TIMEOUT_S = 10.0
STATS_INTERVAL_NS = 1_000_000_000


class HostError(RuntimeError):
    """The host cannot go on (a lockstep wait timed out, a contract was broken)."""


class Stopped(Exception):
    """A stop was requested (signal) while waiting: leave cleanly."""


def percentile(xs: Sequence[float], q: float) -> float:
    """Nearest-rank percentile (0 for an empty sequence)."""
    if not xs:
        return 0.0
    s = sorted(xs)
    i = min(len(s) - 1, max(0, round(q / 100.0 * (len(s) - 1))))
    return float(s[i])


@dataclass
class HostOptions:
    rig: str
    runtime: Literal["lockstep", "realtime"] = "lockstep"
    wait_timeout_s: float = DEFAULT_WAIT_TIMEOUT_S
    #: realtime: CLOCK_MONOTONIC instant (ns) that is time 0 of the rig's time base
    t0_ns: int | None = None
    #: realtime: stop at this time of the time base (None: run until stopped)
    until_ns: int | None = None
    stats: bool = True
    #: realtime without ``t0_ns``: wait for the supervisor's start tick (round 0)
    wait_start: bool = False
    start_timeout_s: float = 120.0

    def __post_init__(self) -> None:
        validate_rig(self.rig)
        if self.runtime not in ("lockstep", "realtime"):
            raise ValueError(f"runtime: {self.runtime!r} is not lockstep or realtime")
        if not self.wait_timeout_s > 0:
            raise ValueError(f"wait_timeout_s: {self.wait_timeout_s} must be > 0")


@dataclass
class Inbox:
    """What the zenoh callbacks hand to the host's rounds (guarded by ``cond``)."""

    cond: threading.Condition = field(default_factory=threading.Condition)
    # (source, topic value) -> {seq: message}
    data: dict[tuple[str, str], dict[int, Message]] = field(default_factory=dict)
    # realtime: arrival order of (CLOCK_MONOTONIC arrival ns, topic, message | DecodeError)
    stream: list[tuple[int, Topic, Message | DecodeError]] = field(default_factory=list)
    invalid: list[tuple[Topic, DecodeError]] = field(default_factory=list)
    #: lockstep: messages from sources that are not participants, for the next round
    external: list[tuple[Topic, Message]] = field(default_factory=list)
    ticks: list[ClockTick] = field(default_factory=list)
    dones: dict[tuple[str, int], StepDone] = field(default_factory=dict)
    stop: bool = False


class ServiceHost(ABC):
    """One core, one Zenoh session. :meth:`run` returns the process exit code."""

    #: Lockstep puts data express (a round waits on each message); realtime batches it.
    express_data = False
    #: Lockstep waits for every message (BLOCK); realtime overrides it (DROP).
    congestion_control = zenoh.CongestionControl.BLOCK
    #: Who gets this host's messages (None: Zenoh's default, this session's subscribers too).
    destination: zenoh.Locality | None = None

    def __init__(self, core: ServiceCore, session: zenoh.Session, options: HostOptions) -> None:
        if core.name not in SERVICE_ORDER:
            raise ValueError(f"core name {core.name!r} is not in SERVICE_ORDER")
        self.core = core
        self.session = session
        self.opt = options
        self.name = core.name
        self.order = SERVICE_ORDER.index(core.name)
        self.inbox = Inbox()
        self.invalid_count = 0
        self._pubs: dict[tuple[Topic, str], Any] = {}
        self._host_seq: dict[str, int] = {}
        self._now = 0
        #: ServiceStats go out at phase + k * STATS_INTERVAL_NS (a realtime group
        #: staggers its members' phases: no burst of several stats in one loop turn)
        self.stats_phase_ns = 0
        self._next_stats_ns = STATS_INTERVAL_NS
        #: what the waiting thread waits for (inbox lock held); None: wake always
        self._waiting: Callable[[], bool] | None = None
        #: topics put express even when data is batched: a batched put waits in the
        #: batch until something flushes it, an express one takes the batch out with it
        self.express_topics: set[Topic] = {Topic.CLOCK_DONE, Topic.CLOCK_TICK}
        #: unlock queries not answered yet: (CLOCK_MONOTONIC arrival ns, zenoh.Query),
        #: guarded by the inbox lock
        self._queries: list[tuple[int, Any]] = []

    # -- publishing ---------------------------------------------------------------------
    def _pub(self, topic: Topic, suffix: str = "") -> Any:
        p = self._pubs.get((topic, suffix))
        if p is None:
            k = key(self.opt.rig, topic, suffix) if suffix else key(self.opt.rig, topic)
            # Express costs a syscall per put per peer; batching holds a message until
            # the batch leaves. Clock messages always go express: a round waits on them.
            express = self.express_data or topic in self.express_topics
            p = self.session.declare_publisher(
                k, congestion_control=self.congestion_control, express=express,
                allowed_destination=self.destination)
            self._pubs[(topic, suffix)] = p
        return p

    def publish(self, outs: list[Outbound]) -> None:
        for ob in outs:
            self.emit(ob.topic, ob.suffix, ob.message)

    def emit(self, topic: Topic, suffix: str, message: Message) -> None:
        """Send one message of this host (its core's, its statistics, its errors)."""
        self._pub(topic, suffix).put(encode(message))

    def _host_msg_seq(self, what: str) -> int:
        n = self._host_seq.get(what, 0)
        self._host_seq[what] = n + 1
        return n

    def publish_error(self, detail: str) -> None:
        ev = Event(seq=self._host_msg_seq("event"), stamp_ns=self._now, source=self.name,
                   kind="service_error", severity="error", detail=detail[-4000:])
        self.emit(Topic.EVENTS, "", ev)

    def _stats_values(self) -> dict[str, float]:
        v = core_stats_values(self.core, self.invalid_count)
        self._runtime_stats(v)
        return v

    @abstractmethod
    def _runtime_stats(self, v: dict[str, float]) -> None:
        """Add the runtime's own figures (timer lateness, round waits) to ``v``."""

    def stats(self) -> ServiceStats:
        return ServiceStats(seq=self._host_msg_seq("stats"), stamp_ns=self._now,
                            source=self.name, values=self._stats_values(),
                            notes=(self.opt.runtime,))

    def published_stats_count(self) -> int:
        """``ServiceStats`` messages this host has published."""
        return self._host_seq.get("stats", 0)

    def publish_stats(self) -> None:
        self.emit(Topic.STATS, self.name, self.stats())

    def maybe_stats(self) -> None:
        if self.opt.stats and self._now >= self._next_stats_ns:
            self.publish_stats()
            ph = self.stats_phase_ns
            self._next_stats_ns = ((self._now - ph) // STATS_INTERVAL_NS + 1) * STATS_INTERVAL_NS \
                + ph

    # -- receiving ------------------------------------------------------------------------
    @abstractmethod
    def _deliver(self, topic: Topic, item: Message | DecodeError, arrival_ns: int) -> None:
        """(Inbox lock held.) File one decoded input (or its decode error) for the core."""

    @abstractmethod
    def _accept_tick(self, tick: ClockTick) -> bool:
        """(Inbox lock held.) Whether ``tick`` goes into the inbox at all."""

    @abstractmethod
    def _after_arrival(self) -> None:
        """(Inbox lock held.) Called after every arrival was filed (lockstep pumps rounds)."""

    def _on_input(self, topic: Topic) -> Callable[[zenoh.Sample], None]:
        cls = TOPIC_TYPES[topic]
        inbox = self.inbox

        def handle(sample: zenoh.Sample) -> None:
            # Raw CLOCK_MONOTONIC: t0 may not be known yet (a message can arrive before
            # the realtime host has seen the start tick); its loop subtracts it.
            arrival = time.monotonic_ns()
            item: Message | DecodeError
            try:
                item = decode(sample.payload.to_bytes(), cls)
            except DecodeError as exc:
                item = exc
            with inbox.cond:
                self._deliver(topic, item, arrival)
                self._notify()
        return handle

    def _on_tick(self, sample: zenoh.Sample) -> None:
        try:
            tick = decode(sample.payload.to_bytes(), ClockTick)
        except DecodeError as exc:
            with self.inbox.cond:
                self.invalid_count += 1
                self.inbox.invalid.append((Topic.CLOCK_TICK, exc))
                self.inbox.cond.notify_all()
            return
        with self.inbox.cond:
            if not self._accept_tick(tick):
                return
            self.inbox.ticks.append(tick)
            self._after_arrival()
            self._notify()

    def _notify(self) -> None:
        """Wake the waiting thread (inbox lock held) if what it waits for is there.

        Most lockstep arrivals (truth at a host that is not active, a tick for
        others, the first of two dependencies) complete nothing; waking a thread
        for them only costs context switches on a loaded machine.
        """
        w = self._waiting
        if w is None or w():
            self.inbox.cond.notify_all()

    # -- the unlock query -------------------------------------------------------------
    def declare_queryables(self) -> list[Any]:
        """The ``robot/unlock`` queryable when the core has ``unlock`` (else none);
        undeclare them when the host ends."""
        if not callable(getattr(self.core, "unlock", None)):
            return []
        return [self.session.declare_queryable(rig_key(self.opt.rig, ROBOT_UNLOCK),
                                               self._on_unlock)]

    def _on_unlock(self, query: Any) -> None:
        arrival = time.monotonic_ns()
        with self.inbox.cond:
            self._queries.append((arrival, query))
            self.inbox.cond.notify_all()

    def has_queries(self) -> bool:
        """(Inbox lock held, or a glance.) An unlock request waits for an answer."""
        return bool(self._queries)

    def answer_queries(self, at_ns: int | None = None) -> None:
        """(The host's thread.) Apply the waiting unlock requests to the core and reply.

        ``at_ns``: the rig instant they take effect (lockstep: the round's); None:
        each at its arrival on the rig's time base (realtime), never before what the
        host has handled. Events go out before the reply, so whoever got an accepted
        reply finds the ``unlocked`` event already published.
        """
        if not self._queries:
            return
        with self.inbox.cond:
            queries, self._queries = self._queries, []
        t0 = self.opt.t0_ns or 0
        for arrival, query in queries:
            now = at_ns if at_ns is not None else max(arrival - t0, self._now)
            self._now = max(self._now, now)
            answer_unlock(self.core, query, now, self.publish)

    def request_stop(self) -> None:
        with self.inbox.cond:
            self.inbox.stop = True
            self.inbox.cond.notify_all()

    # -- the run ------------------------------------------------------------------------------
    def _extra_subscriptions(self) -> list[Any]:
        """Subscribers beyond the inputs and the tick (lockstep: earlier hosts' StepDones)."""
        return []

    @abstractmethod
    def _main(self, watcher: LivelinessWatcher) -> None:
        """The runtime's loop, with the subscribers and the liveliness token in place."""

    def run(self) -> int:
        rig, s = self.opt.rig, self.session
        subs = [s.declare_subscriber(key(rig, t), self._on_input(Topic(t)))
                for t in self.core.inputs]
        subs.append(s.declare_subscriber(key(rig, Topic.CLOCK_TICK), self._on_tick))
        subs += self._extra_subscriptions()
        subs += self.declare_queryables()
        try:
            # Subscribers are declared before the token, so whoever sees the token
            # already routes to them (declarations travel in order on a link).
            with announce(s, rig, self.name), LivelinessWatcher(s, rig) as watcher:
                self._main(watcher)
            return 0
        except Stopped:
            return 0
        except Exception as exc:  # report any failure on the bus, then exit non-zero
            detail = f"{self.name}: {type(exc).__name__}: {exc}"
            print(f"service host {detail}\n{traceback.format_exc()}", file=sys.stderr)
            try:
                self.publish_error(detail)
            except Exception as exc2:  # the session itself may be gone
                print(f"service host {self.name}: could not publish the error: {exc2}",
                      file=sys.stderr)
            return 1
        finally:
            for sub in subs:
                sub.undeclare()


def core_stats_values(core: ServiceCore, invalid: int) -> dict[str, float]:
    """What every host reports of its core in ``ServiceStats``: payloads that did not
    decode, messages the core rejected per topic, the core's own counters
    (``count.<name>``: the sensor's samples dropped for a stale truth, say), its links'
    realised latencies."""
    v: dict[str, float] = {"invalid": float(invalid)}
    for t, n in core.rejected.items():
        v[f"rejected.{t}"] = float(n)
    counters = getattr(core, "counters", None)
    if isinstance(counters, dict):
        for name, n in counters.items():
            v[f"count.{name}"] = float(n)
    latencies = getattr(core, "link_latencies", None)
    if callable(latencies):
        for name, val in dict(latencies()).items():
            v[f"link.{name}"] = float(val)
    return v


def answer_unlock(core: ServiceCore, query: Any, now_ns: int,
                  publish: Callable[[list[Outbound]], None]) -> None:
    """Apply one ``robot/unlock`` request to ``core`` at ``now_ns`` and reply. Its events
    go out (``publish``) before the reply, so whoever got an accepted reply finds the
    ``unlocked`` event already published."""
    reply, outs = core.unlock(now_ns, "request")  # type: ignore[attr-defined]
    publish(outs)
    try:
        query.reply(query.key_expr, encode(reply))
    except Exception as exc:  # the asker may be gone: the unlock stands
        print(f"service host {core.name}: unlock reply failed: "
              f"{type(exc).__name__}: {exc}", file=sys.stderr)
    finally:
        query.drop()
