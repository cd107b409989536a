"""Drive ONE core in its own process over Zenoh, in ``realtime`` or ``lockstep`` mode.

The host subscribes the exact keys of the core's ``inputs``, decodes with
``protocol.decode`` (a :class:`~protocol.DecodeError` goes to
``core.on_invalid`` and is counted, never to the core's state), publishes what
the core returns, holds a liveliness token, publishes ``ServiceStats`` on
``stats/<service>`` about once per second of its time base, stops on
SIGTERM / SIGINT or a ``ClockTick(stop=True)``, and on an unexpected exception
publishes ``Event(kind="service_error")`` and exits non-zero.

Run as ``python -m services.runtime.service_host --factory MODULE:CALLABLE
--kwargs JSON --rig RIG --runtime lockstep|realtime [zenoh options]``.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import json
import signal
import sys
import threading
import time
import traceback
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from types import FrameType
from typing import Any, Literal

import zenoh

from protocol import (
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
    validate_rig,
)
from services.core import SERVICE_ORDER, Outbound, ServiceCore
from services.runtime.lockstep import (
    MASTER_NAME,
    PASSIVE_PREFIX,
    InProcessParticipant,
    LocalDone,
    spec_of,
)
from services.runtime.zenoh_session import (
    LivelinessWatcher,
    add_zenoh_args,
    announce,
    from_args,
    from_env,
    open_session,
)

__all__ = [
    "DEFAULT_WAIT_TIMEOUT_S",
    "START_T0_KEY",
    "START_UNTIL_KEY",
    "HostError",
    "HostOptions",
    "LocalHost",
    "ServiceHost",
    "load_factory",
    "local_hosts",
    "main",
    "percentile",
]

DEFAULT_WAIT_TIMEOUT_S = 10.0
STATS_INTERVAL_NS = 1_000_000_000
#: realtime: sleep until this long before a deadline, then spin (notes/zenoh.md)
SPIN_NS = 200_000


#: Manifest keys of the realtime start tick (``ClockTick`` round 0).
START_T0_KEY = "t0_monotonic_ns"
START_UNTIL_KEY = "until_ns"


class HostError(RuntimeError):
    """The host cannot go on (a lockstep wait timed out, a contract was broken)."""


class _Stopped(Exception):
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
    #: lockstep: the controller is an external process (not a participant); before
    #: its timer this host waits for the reply to ``core.awaiting_reply_to()``
    await_external_reply: bool = False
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
class _Inbox:
    """What the zenoh callbacks hand to the main thread (guarded by ``cond``)."""

    cond: threading.Condition = field(default_factory=threading.Condition)
    # (source, topic value) -> {seq: message}
    data: dict[tuple[str, str], dict[int, Message]] = field(default_factory=dict)
    # realtime: arrival order of (CLOCK_MONOTONIC arrival ns, topic, message | DecodeError)
    stream: list[tuple[int, Topic, Message | DecodeError]] = field(default_factory=list)
    invalid: list[tuple[Topic, DecodeError]] = field(default_factory=list)
    external: list[tuple[Topic, Message]] = field(default_factory=list)
    ticks: list[ClockTick] = field(default_factory=list)
    dones: dict[tuple[str, int], StepDone] = field(default_factory=dict)
    stop: bool = False


class ServiceHost:
    """One core, one Zenoh session. :meth:`run` returns the process exit code."""

    def __init__(self, core: ServiceCore, session: zenoh.Session, options: HostOptions) -> None:
        if core.name not in SERVICE_ORDER:
            raise ValueError(f"core name {core.name!r} is not in SERVICE_ORDER")
        self.core = core
        self.session = session
        self.opt = options
        self.name = core.name
        self.order = SERVICE_ORDER.index(core.name)
        self.inbox = _Inbox()
        self.participants: set[str] = set()
        self.invalid_count = 0
        self._pubs: dict[tuple[Topic, str], Any] = {}
        self._express_data = options.runtime == "lockstep"
        self._handled: dict[tuple[str, str], int] = {}
        self._host_seq: dict[str, int] = {}
        self._now = 0
        self._next_stats_ns = STATS_INTERVAL_NS
        self._fire_dev_ns: list[int] = []  # realtime: actual - scheduled, per timer
        self._periods_ns: list[int] = []
        self._devs: list[int] = []  # realtime: achieved - nominal period
        self._last_fire: tuple[int, int] | None = None  # (scheduled, actual), on the grid
        # A core's timer grid (k * period_ns). Link deliveries wake the same timer
        # off the grid; period statistics compare grid timers only, or a sensor with
        # a 5 ms link on a 4 ms grid would report 1 ms / 3 ms "periods".
        grid = getattr(core, "period_ns", None)
        self._grid_ns: int | None = grid if isinstance(grid, int) and grid > 0 else None
        self._grid_phase: int | None = None
        self._overruns = 0
        self._wait_ns: list[int] = []  # lockstep: wall time spent waiting per round
        self._busy_ns: list[int] = []  # lockstep: wall time handling a round
        self._rounds = 0
        #: lockstep: what the main thread waits for (inbox lock held); None: wake always
        self._waiting: Callable[[], bool] | None = None
        self._input_values = [Topic(t).value for t in core.inputs]
        self._feed_cache: tuple[set[str], list[tuple[str, str, str]]] | None = None
        self._targets: tuple[int, dict[tuple[str, str], int]] | None = None
        # lockstep rounds run from the callbacks (see _pump)
        self._cb_mode = False
        self._pumping = False
        self._finished = False
        self._failure: BaseException | None = None
        self._cur: ClockTick | None = None
        self._cur_since = 0.0
        self._cur_t_wait = 0
        self._last_tick_mono = time.monotonic()  # any tick, ours or not (lockstep)

    # -- publishing ---------------------------------------------------------------------
    def _pub(self, topic: Topic, suffix: str = "") -> Any:
        p = self._pubs.get((topic, suffix))
        if p is None:
            k = key(self.opt.rig, topic, suffix) if suffix else key(self.opt.rig, topic)
            # Lockstep: everything goes express (a round waits on each message; the
            # plant puts truth only at its consumers' instants). Realtime: data goes
            # batched (express costs a syscall per put per peer: the realtime plant
            # puts one GroundTruth per step); clock messages go express.
            express = (self._express_data
                       or topic in (Topic.CLOCK_DONE, Topic.CLOCK_TICK))
            p = self.session.declare_publisher(
                k, congestion_control=zenoh.CongestionControl.BLOCK, express=express)
            self._pubs[(topic, suffix)] = p
        return p

    def publish(self, outs: list[Outbound]) -> None:
        for ob in outs:
            self._pub(ob.topic, ob.suffix).put(encode(ob.message))

    def _host_msg_seq(self, what: str) -> int:
        n = self._host_seq.get(what, 0)
        self._host_seq[what] = n + 1
        return n

    def publish_error(self, detail: str) -> None:
        ev = Event(seq=self._host_msg_seq("event"), stamp_ns=self._now, source=self.name,
                   kind="service_error", severity="error", detail=detail[-4000:])
        self._pub(Topic.EVENTS).put(encode(ev))

    def _stats_values(self) -> dict[str, float]:
        v: dict[str, float] = {"invalid": float(self.invalid_count)}
        for t, n in self.core.rejected.items():
            v[f"rejected.{t}"] = float(n)
        if self._fire_dev_ns:
            v["lateness_p50_ns"] = percentile(self._fire_dev_ns, 50)
            v["lateness_p99_ns"] = percentile(self._fire_dev_ns, 99)
            v["lateness_max_ns"] = float(max(self._fire_dev_ns))
        if self._periods_ns:
            v["period_p50_ns"] = percentile(self._periods_ns, 50)
            v["period_p99_ns"] = percentile(self._periods_ns, 99)
            abs_devs = [abs(p) for p in self._period_devs()]
            v["period_dev_p50_ns"] = percentile(abs_devs, 50)
            v["period_dev_p99_ns"] = percentile(abs_devs, 99)
            v["period_max_dev_ns"] = float(max(abs_devs))
        v["overruns"] = float(self._overruns)
        if self._wait_ns:
            v["rounds"] = float(self._rounds)
            v["wait_p50_ns"] = percentile(self._wait_ns, 50)
            v["wait_p99_ns"] = percentile(self._wait_ns, 99)
            v["busy_p50_ns"] = percentile(self._busy_ns, 50)
            v["busy_p99_ns"] = percentile(self._busy_ns, 99)
            if len(self._wait_ns) > 100_000:  # bounded memory on long runs
                del self._wait_ns[:50_000], self._busy_ns[:50_000]
        latencies = getattr(self.core, "link_latencies", None)
        if callable(latencies):
            for name, val in dict(latencies()).items():
                v[f"link.{name}"] = float(val)
        return v

    def _period_devs(self) -> list[int]:
        return self._devs

    def stats(self) -> ServiceStats:
        return ServiceStats(seq=self._host_msg_seq("stats"), stamp_ns=self._now,
                            source=self.name, values=self._stats_values(),
                            notes=(self.opt.runtime,))

    def maybe_stats(self) -> None:
        if self.opt.stats and self._now >= self._next_stats_ns:
            self._pub(Topic.STATS, self.name).put(encode(self.stats()))
            self._next_stats_ns = (self._now // STATS_INTERVAL_NS + 1) * STATS_INTERVAL_NS

    # -- receiving ------------------------------------------------------------------------
    def _on_input(self, topic: Topic) -> Callable[[zenoh.Sample], None]:
        cls = TOPIC_TYPES[topic]
        tv = topic.value
        inbox = self.inbox
        realtime = self.opt.runtime == "realtime"

        def handle(sample: zenoh.Sample) -> None:
            # Raw CLOCK_MONOTONIC: t0 may not be known yet (a message can arrive before
            # this host has seen the start tick); the realtime loop subtracts it.
            arrival = time.monotonic_ns()
            item: Message | DecodeError
            try:
                item = decode(sample.payload.to_bytes(), cls)
            except DecodeError as exc:
                item = exc
            with inbox.cond:
                if realtime:
                    inbox.stream.append((arrival, topic, item))
                elif isinstance(item, DecodeError):
                    inbox.invalid.append((topic, item))
                elif item.source == self.name:
                    return
                elif self.participants and item.source not in self.participants:
                    inbox.external.append((topic, item))
                else:
                    inbox.data.setdefault((item.source, tv), {})[item.seq] = item
                    self._pump()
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
            if tick.round == 0 and not self.participants:
                self.participants = set(tick.active)
            self._last_tick_mono = time.monotonic()
            if (self.opt.runtime == "lockstep" and not tick.stop
                    and self.name not in tick.active):
                return  # not ours: do not wake the main thread for it
            self.inbox.ticks.append(tick)
            if tick.stop and self.opt.runtime == "realtime":
                self.inbox.stop = True
            self._pump()
            self._notify()

    def _on_done(self, sample: zenoh.Sample) -> None:
        try:
            d = decode(sample.payload.to_bytes(), StepDone)
        except DecodeError:
            return  # the master reports the round as failed; nothing to hand on
        with self.inbox.cond:
            self.inbox.dones[(d.source, d.round)] = d
            self._pump()
            self._notify()

    def _notify(self) -> None:
        """Wake the main thread (inbox lock held) if what it waits for is there.

        Lockstep: most arrivals (truth at a host that is not active, a tick for
        others, the first of two dependencies) complete nothing; waking the main
        thread for them only costs context switches on a loaded machine.
        """
        w = self._waiting
        if w is None or w():
            self.inbox.cond.notify_all()

    def request_stop(self) -> None:
        with self.inbox.cond:
            self.inbox.stop = True
            self.inbox.cond.notify_all()

    # -- the run ------------------------------------------------------------------------------
    def run(self) -> int:
        rig, s = self.opt.rig, self.session
        subs = [s.declare_subscriber(key(rig, t), self._on_input(Topic(t)))
                for t in self.core.inputs]
        subs.append(s.declare_subscriber(key(rig, Topic.CLOCK_TICK), self._on_tick))
        if self.opt.runtime == "lockstep":
            for other in SERVICE_ORDER[: self.order]:
                subs.append(s.declare_subscriber(key(rig, Topic.CLOCK_DONE, other),
                                                 self._on_done))
        try:
            # Subscribers are declared before the token, so whoever sees the token
            # already routes to them (declarations travel in order on a link).
            with announce(s, rig, self.name), LivelinessWatcher(s, rig) as watcher:
                if self.opt.runtime == "lockstep":
                    self._run_lockstep(watcher)
                else:
                    self._run_realtime()
                    if self.opt.stats:  # the final figures, whatever the interval
                        self._pub(Topic.STATS, self.name).put(encode(self.stats()))
            return 0
        except _Stopped:
            return 0
        except Exception as exc:  # report any failure on the bus, then exit non-zero
            detail = f"{self.name}: {type(exc).__name__}: {exc}"
            print(f"service_host {detail}\n{traceback.format_exc()}", file=sys.stderr)
            try:
                self.publish_error(detail)
            except Exception as exc2:  # the session itself may be gone
                print(f"service_host {self.name}: could not publish the error: {exc2}",
                      file=sys.stderr)
            return 1
        finally:
            for sub in subs:
                sub.undeclare()

    # -- lockstep ----------------------------------------------------------------------------
    def _wait(self, pred: Callable[[], bool], what: str | Callable[[], str]) -> None:
        """Wait (inbox lock held) until ``pred()``; bounded by ``wait_timeout_s``."""
        deadline = time.monotonic() + self.opt.wait_timeout_s
        inbox = self.inbox
        self._waiting = lambda: inbox.stop or pred()
        try:
            while not pred():
                if inbox.stop:
                    raise _Stopped(what if isinstance(what, str) else what())
                left = deadline - time.monotonic()
                if left <= 0:
                    text = what if isinstance(what, str) else what()
                    raise HostError(f"waited {self.opt.wait_timeout_s:.1f} s for {text}")
                inbox.cond.wait(left)
        finally:
            self._waiting = None

    def _run_lockstep(self, watcher: LivelinessWatcher) -> None:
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
                    self._pub(Topic.STATS, self.name).put(encode(self.stats()))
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
                if not self.opt.await_external_reply:
                    self._run_callbacks(idle_limit)
                    return
                continue
            self._round(tick)
            self._done(tick)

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
            list[tuple[int, int, int, Topic, Message]], list[tuple[Topic, DecodeError]]]:
        """(Inbox lock held.) Pop the round's deliveries (unsorted) and invalid payloads."""
        inbox = self.inbox
        deliveries: list[tuple[int, int, int, Topic, Message]] = []
        for (q, tv), last in targets.items():
            got = inbox.data[(q, tv)]
            for sq in range(self._handled.get((q, tv), -1) + 1, last + 1):
                m = got.pop(sq)
                deliveries.append((m.stamp_ns, SERVICE_ORDER.index(q), sq, Topic(tv), m))
            self._handled[(q, tv)] = last
        invalid, inbox.invalid = inbox.invalid, []
        return deliveries, invalid

    def _round(self, tick: ClockTick) -> None:
        """One round on the main thread (blocking waits; used with an external controller)."""
        inbox = self.inbox
        t_wait = time.perf_counter_ns()
        with inbox.cond:
            self._wait(lambda: self._ready(tick) is not None, lambda: self._missing(tick))
            targets = self._ready(tick)
            assert targets is not None
            deliveries, invalid = self._take(targets)
        self._handle(tick, deliveries, invalid, t_wait)

    def _handle(self, tick: ClockTick, deliveries: list[tuple[int, int, int, Topic, Message]],
                invalid: list[tuple[Topic, DecodeError]], t_wait: int) -> None:
        self._handle_at(tick.time_ns, deliveries, invalid, t_wait)

    def _handle_at(self, T: int, deliveries: list[tuple[int, int, int, Topic, Message]],
                   invalid: list[tuple[Topic, DecodeError]], t_wait: int) -> None:
        t_busy = time.perf_counter_ns()
        self._wait_ns.append(t_busy - t_wait)
        self._rounds += 1
        deliveries.sort(key=lambda d: (d[0], d[1], d[2]))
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

    # -- lockstep, driven from the zenoh callbacks ----------------------------------------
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
                        self._pub(Topic.STATS, self.name).put(encode(self.stats()))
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
                    self._failure = _Stopped("stop requested")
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

    def _advance_lazy(self, deliveries: list[tuple[int, int, int, Topic, Message]],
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

    def _activate(self, deliveries: list[tuple[int, int, int, Topic, Message]], T: int) -> None:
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
        """Deliver messages from non-participants (an external controller).

        If the core has ``awaiting_reply_to()``, first wait (bounded) for the
        command answering that sample; the core has only seen samples stamped
        before ``T`` at this point, so the wait never involves this round's.
        """
        inbox = self.inbox
        waiting = getattr(self.core, "awaiting_reply_to", None)
        want = waiting() if callable(waiting) and self.opt.await_external_reply else None
        if not inbox.external and want is None:
            return
        with inbox.cond:
            if want is not None:
                def answered() -> bool:
                    return any(getattr(m, "in_reply_to", -1) >= want for _, m in inbox.external)
                self._wait(answered, f"an external reply to sample {want} (t={T} ns)")
                cut = next(i for i, (_, m) in enumerate(inbox.external)
                           if getattr(m, "in_reply_to", -1) >= want) + 1
            else:
                cut = len(inbox.external)
            ext, inbox.external = inbox.external[:cut], inbox.external[cut:]
        for topic, m in ext:
            self.publish(self.core.on_message(topic, m, T))

    # -- realtime ------------------------------------------------------------------------------
    def _run_realtime(self) -> None:
        core = self.core
        inbox = self.inbox
        if self.opt.t0_ns is None and self.opt.wait_start:
            self._wait_start_tick()
        t0 = self.opt.t0_ns if self.opt.t0_ns is not None else time.monotonic_ns()
        self.opt.t0_ns = t0

        def now() -> int:
            return time.monotonic_ns() - t0

        self._now = max(0, now())
        self.publish(core.start(self._now))
        until = self.opt.until_ns
        while True:
            w = core.next_wakeup_ns()
            with inbox.cond:
                # Sleep until the deadline minus SPIN_NS or a message; bounded by
                # the stop flag, `until` and a 1 s ceiling per wait.
                while not inbox.stream and not inbox.stop:
                    left = (w if w is not None else now() + 1_000_000_000) - now() - SPIN_NS
                    if until is not None:
                        left = min(left, until - now())
                    if left <= 0:
                        break
                    inbox.cond.wait(min(left, 1_000_000_000) / 1e9)
                if inbox.stop:
                    return
                items, inbox.stream = inbox.stream, []
            for arrival, topic, item in items:
                self._now = max(arrival - t0, self._now)
                if isinstance(item, DecodeError):
                    self.invalid_count += 1
                    self.publish(core.on_invalid(topic, item, self._now))
                elif item.source != self.name:
                    self.publish(core.on_message(topic, item, self._now))
            if until is not None and now() >= until:
                return
            w = core.next_wakeup_ns()
            if w is not None and not items:
                while now() < w:  # spin the last SPIN_NS for a tight deadline
                    pass
            if w is not None and now() >= w:
                actual = now()
                self._record_fire(w, actual)
                self._now = w
                self.publish(core.on_timer(w))
                nw = core.next_wakeup_ns()
                if nw is not None and nw <= now():
                    self._overruns += 1
            self._now = max(self._now, now())
            self.maybe_stats()

    def _wait_start_tick(self) -> None:
        """Realtime start barrier: wait for the supervisor's round-0 tick.

        Its manifest carries ``t0_monotonic_ns`` (time 0 of the rig on
        CLOCK_MONOTONIC, shared by every process of one host or container set)
        and optionally ``until_ns``.
        """
        deadline = time.monotonic() + self.opt.start_timeout_s
        with self.inbox.cond:
            while True:
                for tick in self.inbox.ticks:
                    if tick.round == 0 and START_T0_KEY in tick.manifest:
                        self.opt.t0_ns = tick.manifest[START_T0_KEY]
                        if START_UNTIL_KEY in tick.manifest and self.opt.until_ns is None:
                            self.opt.until_ns = tick.manifest[START_UNTIL_KEY]
                        self.inbox.ticks.clear()
                        return
                if self.inbox.stop:
                    raise _Stopped("start")
                left = deadline - time.monotonic()
                if left <= 0:
                    raise HostError(f"no start tick within {self.opt.start_timeout_s:.0f} s")
                self.inbox.cond.wait(left)

    def _record_fire(self, scheduled: int, actual: int) -> None:
        # Lateness counts every timer (deliveries too): it is the fidelity figure.
        self._fire_dev_ns.append(actual - scheduled)
        g = self._grid_ns
        if g is not None:
            # The grid's phase is the first timer's (the real cores' grids are
            # k * period; a core started off zero keeps its own phase).
            if self._grid_phase is None:
                self._grid_phase = scheduled % g
            if scheduled % g != self._grid_phase:
                return  # an off-grid wake-up (a link delivery): not a period sample
        if self._last_fire is not None:
            ps, pa = self._last_fire
            # Only consecutive grid instants make a period (a skipped one would
            # read as a double period).
            if g is None or scheduled - ps == g:
                self._periods_ns.append(actual - pa)
                self._devs.append((actual - pa) - (scheduled - ps))
        self._last_fire = (scheduled, actual)
        if len(self._fire_dev_ns) > 100_000:  # bounded memory on long runs
            del self._fire_dev_ns[:50_000]
        if len(self._periods_ns) > 100_000:
            del self._periods_ns[:50_000], self._devs[:50_000]


class _LocalServiceHost(ServiceHost):
    """A host whose core's messages also go, in memory, to the cores hosted beside it."""

    def __init__(self, core: ServiceCore, session: zenoh.Session, options: HostOptions) -> None:
        super().__init__(core, session, options)
        #: topic -> inboxes of the other local hosts that consume it
        self.local_consumers: dict[Topic, list[_Inbox]] = {}
        # Batched puts cost ~5 µs against ~30-60 µs express (one syscall per peer),
        # and a local host puts every message of the emulated hardware; the master's
        # express tick right after a round pushes them out, and unticked batches
        # still leave within tens of µs (notes/zenoh.md: RTT 232 vs 189 µs).
        self._express_data = False

    def publish(self, outs: list[Outbound]) -> None:
        for ob in outs:
            self._pub(ob.topic, ob.suffix).put(encode(ob.message))
            if ob.suffix:
                continue  # suffixed keys are never a core input
            # No lock: only this thread writes these (source, topic) entries and
            # takes from them; zenoh's threads write other sources' (GIL-atomic ops).
            for inbox in self.local_consumers.get(ob.topic, ()):
                inbox.data.setdefault((self.name, ob.topic.value), {})[
                    ob.message.seq] = ob.message


class LocalHost(InProcessParticipant):
    """One core that a :class:`~services.runtime.lockstep.ClockMaster` drives in its own
    process: the same round semantics as a :class:`ServiceHost` in its own process
    (deliveries, lazy stepping, an external controller's reply), with no hop.

    Its messages still go out on Zenoh (the recorder, remote participants); cores
    hosted together also get each other's in memory, so an input that only local
    cores produce is not subscribed at all. Build a set with :func:`local_hosts`
    and use each as a context manager (subscribers and liveliness token).
    """

    def __init__(self, core: ServiceCore, session: zenoh.Session, options: HostOptions,
                 subscribe: Sequence[Topic]) -> None:
        if options.runtime != "lockstep":
            raise ValueError("a LocalHost runs in lockstep only")
        self.host = _LocalServiceHost(core, session, options)
        self.spec = spec_of(core)
        self._subscribe = tuple(subscribe)
        self._stack: contextlib.ExitStack | None = None

    def __enter__(self) -> LocalHost:
        h = self.host
        stack = contextlib.ExitStack()
        try:
            for t in self._subscribe:
                sub = h.session.declare_subscriber(key(h.opt.rig, t), h._on_input(t))
                stack.callback(sub.undeclare)
            stack.enter_context(announce(h.session, h.opt.rig, h.name))
        except BaseException:
            stack.close()
            raise
        self._stack = stack
        return self

    def __exit__(self, *exc: object) -> None:
        if self._stack is not None:
            self._stack.close()
            self._stack = None

    def start(self, t_ns: int, participants: Sequence[str]) -> LocalDone:
        h = self.host
        h.participants = set(participants)
        h._now = t_ns
        for t in (*h.core.outputs, Topic.EVENTS):
            h._pub(Topic(t))
        h._pub(Topic.STATS, h.name)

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

    def finish(self, t_ns: int) -> None:
        h = self.host
        h._now = t_ns
        if h.opt.stats:
            h._pub(Topic.STATS, h.name).put(encode(h.stats()))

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


def local_hosts(cores: Sequence[ServiceCore], session: zenoh.Session,
                options: Callable[[ServiceCore], HostOptions]) -> list[LocalHost]:
    """:class:`LocalHost` s for ``cores`` (one process), wired to each other.

    ``options(core)`` gives each one's :class:`HostOptions`. An input some other
    core here produces is delivered in memory and not subscribed.
    """
    outputs = {c.name: {Topic(t) for t in c.outputs} for c in cores}
    hosts: list[LocalHost] = []
    for c in cores:
        subscribe = [Topic(t) for t in c.inputs
                     if not any(Topic(t) in outs for n, outs in outputs.items() if n != c.name)]
        hosts.append(LocalHost(c, session, options(c), subscribe))
    for h in hosts:
        for other in hosts:
            if other is not h:
                for t in other.host.core.inputs:
                    if Topic(t) in outputs[h.host.name]:
                        h.host.local_consumers.setdefault(Topic(t), []).append(
                            other.host.inbox)
    return hosts


def load_factory(spec: str) -> Callable[..., ServiceCore]:
    """``module:callable`` -> the callable."""
    mod, sep, attr = spec.partition(":")
    if not sep or not mod or not attr:
        raise ValueError(f"--factory: {spec!r} is not MODULE:CALLABLE")
    fn = getattr(importlib.import_module(mod), attr)
    if not callable(fn):
        raise ValueError(f"--factory: {spec!r} is not callable")
    return fn  # type: ignore[no-any-return]


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description="forcehil service host: one core over Zenoh")
    ap.add_argument("--factory", required=True, help="MODULE:CALLABLE returning the core")
    ap.add_argument("--kwargs", default="{}", help="JSON object of factory keyword arguments")
    ap.add_argument("--rig", default=None, help="rig name (default $FORCEHIL_RIG)")
    ap.add_argument("--runtime", choices=("lockstep", "realtime"), default="lockstep")
    ap.add_argument("--wait-timeout-s", type=float, default=DEFAULT_WAIT_TIMEOUT_S)
    ap.add_argument("--t0-ns", type=int, default=None,
                    help="realtime: CLOCK_MONOTONIC ns of time 0 shared by the rig")
    ap.add_argument("--until-ns", type=int, default=None, help="realtime: stop at this time")
    ap.add_argument("--await-external-reply", action="store_true",
                    help="lockstep: wait for an external controller's reply before the timer")
    add_zenoh_args(ap)
    a = ap.parse_args(argv)
    rig = a.rig or from_env()[0]
    if rig is None:
        print("service_host: no rig: pass --rig or set FORCEHIL_RIG", file=sys.stderr)
        return 2
    core = load_factory(a.factory)(**json.loads(a.kwargs))
    opts = HostOptions(rig=rig, runtime=a.runtime, wait_timeout_s=a.wait_timeout_s,
                       t0_ns=a.t0_ns, until_ns=a.until_ns,
                       await_external_reply=a.await_external_reply)
    with open_session(from_args(a)) as session:
        host = ServiceHost(core, session, opts)

        def on_signal(signum: int, frame: FrameType | None) -> None:
            host.request_stop()

        signal.signal(signal.SIGTERM, on_signal)
        signal.signal(signal.SIGINT, on_signal)
        return host.run()


if __name__ == "__main__":
    sys.exit(main())
