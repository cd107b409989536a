"""Hosted lockstep on the in-process loop: only the controller's rounds cross a process.

The emulated hardware (plant, ft_sensor, robot_server) runs in the launcher's
process on :func:`~services.runtime.inprocess.run_inprocess` itself, the reference
semantics, at its cost. The built-in controller stays a process of its own (a
:class:`~services.runtime.lockstep_host.LockstepHost`); on the loop it is a
:class:`RemoteController`, a :class:`~services.runtime.inprocess.RoundCore`:

* every message the loop delivers to it goes on Zenoh, in delivery order (its
  inputs: the samples and the robot states), from the one session of this process;
* an activation with work (a non-passive delivery, or its timer due) is one
  ``ClockTick`` naming only the controller, whose manifest holds the last seq of
  every ``<producer>/<topic>`` sent to it; the host handles exactly those, as it
  would under a :class:`~services.runtime.lockstep.ClockMaster`, and replies
  ``StepDone``; the commands it published up to the ``StepDone``'s ``published``
  count come back as this activation's output, at its instant;
* a passive-only activation sends nothing: the host handles those messages, at their
  own instants, with its next round (the contract ``run_inprocess`` checks).

So the recording is the in-process one (the tests compare them), and a simulated
second costs the in-process loop plus one round trip per controller activation and
a put per message the controller consumes. The master's other duties stay:
liveliness tokens for the hosted cores and the master (the host waits for them),
``run_failed`` and a stop tick when anything fails, the final flush and the stop
tick at the end, the robot server's unlock queryable (a request applies at its next
activation, as in a lockstep host) and the cores' final ``ServiceStats``.
"""

from __future__ import annotations

import contextlib
import threading
import time
from abc import abstractmethod
from collections.abc import Callable, Sequence
from typing import Any

import zenoh

from protocol import (
    ROBOT_UNLOCK,
    DecodeError,
    Event,
    Message,
    ServiceStats,
    StepDone,
    Topic,
    VelocityCommand,
    decode,
    encode,
    key,
    rig_key,
)
from services.core import Outbound, ServiceCore
from services.runtime.host import answer_unlock, core_stats_values
from services.runtime.inprocess import Publish, RoundCore, Sink, run_inprocess
from services.runtime.lockstep import LockstepSummary
from services.runtime.participants import (
    DEFAULT_ROUND_TIMEOUT_S,
    DEFAULT_START_TIMEOUT_S,
    MASTER_NAME,
    LockstepError,
    ParticipantSpec,
    TickSender,
    read_done,
)
from services.runtime.schedule import Delivery
from services.runtime.zenoh_session import Declared, LivelinessWatcher, announce

__all__ = ["ControllerStandIn", "HostedMaster", "RemoteController"]

#: What a hosted run puts on Zenoh of the hosted cores' own messages, beside the
#: controller's inputs: for whoever watches the rig (rare and small).
WIRE_TOPICS = frozenset((Topic.EVENTS, Topic.STATS))


class ControllerStandIn(Declared, RoundCore):
    """The controller in another process, as a core of the loop: what
    :class:`HostedMaster` needs of it beside :class:`~services.runtime.inprocess.RoundCore`.
    Use as a context manager (its publishers and subscribers)."""

    lazy = False

    def __init__(self, session: zenoh.Session, rig: str, spec: ParticipantSpec,
                 express_topics: frozenset[Topic] = frozenset()) -> None:
        super().__init__()
        if Topic.COMMAND not in spec.outputs:
            raise ValueError(f"spec: {spec.name} must publish {Topic.COMMAND.value}")
        self.name = spec.name
        self.inputs = tuple(spec.inputs)
        self.outputs = tuple(spec.outputs)
        self.passive_inputs = tuple(spec.passive)
        self._passive = frozenset(spec.passive)
        self._session = session
        self._rig = rig
        self._express = express_topics
        self._pubs: dict[Topic, Any] = {}
        #: last seq sent per (producer, topic value)
        self._sent: dict[tuple[str, str], int] = {}
        #: wall time spent waiting for the controller, and the ticks sent
        self.wait_s = 0.0
        self.ticks_sent = 0
        self.rounds = 0

    @abstractmethod
    def _declare(self, stack: contextlib.ExitStack) -> None:
        """Declare the stand-in's publishers and subscribers, undone by ``stack``."""

    def _declare_inputs(self, stack: contextlib.ExitStack) -> None:
        """Publishers for the controller's inputs, toward other processes only. Batched
        (~5 µs a put against ~30-60 µs express) unless in ``express_topics``: an express
        put takes the batch before it out with it."""
        for t in self.inputs:
            pub = self._session.declare_publisher(
                key(self._rig, Topic(t)), express=Topic(t) in self._express,
                congestion_control=zenoh.CongestionControl.BLOCK,
                allowed_destination=zenoh.Locality.REMOTE)
            self._pubs[Topic(t)] = pub
            stack.callback(pub.undeclare)

    def _send(self, deliveries: list[Delivery]) -> bool:
        """Put ``deliveries`` on Zenoh, in order; whether one is not passive (work)."""
        work = False
        passive = self._passive
        for _stamp, _src, seq, topic, msg in deliveries:
            self._pubs[topic].put(encode(msg))
            self._sent[(msg.source, topic.value)] = seq
            work = work or topic not in passive
        return work

    @abstractmethod
    def wait_alive(self, timeout_s: float) -> None:
        """Until the controller can take the first round (bounded; raises if not)."""

    @abstractmethod
    def finish(self, t_ns: int) -> list[tuple[Topic, DecodeError]]:
        """The run ended at ``t_ns``: the controller handles what it still holds.
        Returns payloads for ``handover_to`` that came after the last round (it counts
        them: its statistics then hold every one)."""

    @property
    def payloads_rejected(self) -> int:
        """Payloads from the controller that did not decode (``handover_to`` counts them)."""
        return 0

    @abstractmethod
    def stop(self, t_ns: int) -> None:
        """Tell the controller the run is over (also after a failure)."""

    @abstractmethod
    def published(self) -> dict[str, int]:
        """What the controller published that the recording must hold, topic -> last seq."""


class RemoteController(ControllerStandIn):
    """The built-in controller's :class:`~services.runtime.lockstep_host.LockstepHost`
    in another process, round by round (see the module docstring).

    participants: every participant's name (round 0 tells the host who they are).
    record: sees the ticks this sends (the recording); tap: every ``StepDone``
    payload before it is used. alive: whether the controller's process still runs.
    """

    def __init__(self, session: zenoh.Session, rig: str, spec: ParticipantSpec,
                 participants: Sequence[str], *,
                 round_timeout_s: float = DEFAULT_ROUND_TIMEOUT_S,
                 start_timeout_s: float = DEFAULT_START_TIMEOUT_S,
                 record: Sink | None = None,
                 tap: Callable[[str, bytes], None] | None = None,
                 alive: Callable[[], bool] = lambda: True) -> None:
        super().__init__(session, rig, spec)
        self._participants = list(participants)
        self._round_timeout_s = round_timeout_s
        self._start_timeout_s = start_timeout_s
        self._tap = tap
        self._alive = alive
        self._cond = threading.Condition()
        self._dones: dict[int, StepDone] = {}
        self._commands: dict[int, VelocityCommand] = {}
        self._bad: list[str] = []
        self._lost = False
        self._given = -1  # seq of the last command handed to the loop
        #: what the host was last told of (the manifest)
        self._told: dict[tuple[str, str], int] = {}
        self._ticks = TickSender(rig, record)
        self._wake: int | None = None
        self._last_done: StepDone | None = None

    # -- zenoh --------------------------------------------------------------------------
    def _declare(self, stack: contextlib.ExitStack) -> None:
        s, rig = self._session, self._rig
        for sub in (
            s.declare_subscriber(key(rig, Topic.CLOCK_DONE, self.name), self._on_done),
            s.declare_subscriber(key(rig, Topic.COMMAND), self._on_command),
        ):
            stack.callback(sub.undeclare)
        # Batched: the express tick that follows them takes them out with it.
        self._declare_inputs(stack)
        tick = s.declare_publisher(self._ticks.key, express=True,
                                   congestion_control=zenoh.CongestionControl.BLOCK)
        self._pubs[Topic.CLOCK_TICK] = tick
        stack.callback(tick.undeclare)
        self._watcher = stack.enter_context(LivelinessWatcher(s, rig, self._on_alive))

    def _on_done(self, sample: zenoh.Sample) -> None:
        d = read_done(str(sample.key_expr), sample.payload.to_bytes(), self._tap)
        if isinstance(d, str):  # the round then times out, naming this
            with self._cond:
                self._bad.append(d)
            return
        with self._cond:
            self._dones[d.round] = d
            self._cond.notify_all()

    def _on_command(self, sample: zenoh.Sample) -> None:
        try:
            cmd = decode(sample.payload.to_bytes(), VelocityCommand)
        except DecodeError as exc:
            with self._cond:
                self._bad.append(f"{sample.key_expr}: {exc}")
            return
        if cmd.source != self.name:
            return  # not the participant's: a stray publisher is no round's output
        with self._cond:
            self._commands[cmd.seq] = cmd
            self._cond.notify_all()

    def _on_alive(self, name: str, alive: bool) -> None:
        if name == self.name and not alive:
            with self._cond:
                self._lost = True
                self._cond.notify_all()

    def wait_alive(self, timeout_s: float) -> None:
        """Until the controller's host has declared its subscribers and token."""
        if not self._watcher.wait_for([self.name], timeout_s):
            raise LockstepError(f"participants ['{self.name}'] not alive within {timeout_s} s")

    # -- the rounds ---------------------------------------------------------------------
    def _tick(self, t: int, active: dict[str, int], manifest: dict[str, int],
              stop: bool = False) -> int:
        self.ticks_sent += 1
        return self._ticks.send(self._pubs[Topic.CLOCK_TICK], t, active, manifest, stop)

    def _manifest(self) -> dict[str, int]:
        self._told = dict(self._sent)
        return {f"{q}/{tv}": n for (q, tv), n in self._sent.items()}

    def _await(self, r: int, t: int, timeout_s: float) -> tuple[StepDone, list[Outbound]]:
        """The ``StepDone`` of round ``r`` and the commands up to its count (bounded)."""
        t_wait = time.perf_counter()
        deadline = time.monotonic() + timeout_s
        cmd_key = Topic.COMMAND.value
        with self._cond:
            while True:
                d = self._dones.get(r)
                if d is not None:
                    last = d.published.get(cmd_key, -1)
                    if all(n in self._commands for n in range(self._given + 1, last + 1)):
                        break
                if self._lost or not self._alive():
                    raise LockstepError(f"participant {self.name} disappeared (liveliness "
                                        f"lost) at t={t} ns")
                left = deadline - time.monotonic()
                if left <= 0:
                    what = ("its commands" if d is not None else "StepDone")
                    extra = f"; undecodable: {self._bad[-1]}" if self._bad else ""
                    raise LockstepError(f"round {r} at t={t} ns: no {what} from "
                                        f"['{self.name}'] within {timeout_s:.1f} s{extra}")
                self._cond.wait(min(left, 0.2))
            del self._dones[r]
            outs = [Outbound(Topic.COMMAND, self._commands.pop(n))
                    for n in range(self._given + 1, last + 1)]
        self._given = max(self._given, last)
        self.wait_s += time.perf_counter() - t_wait
        self._last_done = d
        self._wake = None if d.next_wakeup_ns < 0 else d.next_wakeup_ns
        return d, outs

    def start(self, now_ns: int) -> list[Outbound]:
        r = self._tick(now_ns, {n: 0 for n in self._participants}, {})
        return self._await(r, now_ns, self._start_timeout_s)[1]

    def run_round(self, deliveries: list[Delivery], now_ns: int,
                  timer_due: bool) -> list[Outbound]:
        work = self._send(deliveries) or timer_due
        if not work:
            return []  # the host takes them with its next round, at their own instants
        self.rounds += 1
        r = self._tick(now_ns, {self.name: 0}, self._manifest())
        return self._await(r, now_ns, self._round_timeout_s)[1]

    def next_wakeup_ns(self) -> int | None:
        return self._wake

    def finish(self, t_ns: int) -> list[tuple[Topic, DecodeError]]:
        """The final flush (the host handles what it still holds, at its instants: by
        the contract that publishes nothing the loop consumes), then the stop tick."""
        if self._sent != self._told:
            r = self._tick(t_ns, {self.name: 0}, self._manifest())
            self._await(r, t_ns, self._round_timeout_s)
        self.stop(t_ns)
        return []

    def stop(self, t_ns: int) -> None:
        """The stop tick: the host publishes its final statistics and exits."""
        self._tick(t_ns, {}, {f"{q}/{tv}": n for (q, tv), n in self._sent.items()}, stop=True)

    def published(self) -> dict[str, int]:
        """What the host reported it published, topic value -> last seq."""
        return dict(self._last_done.published) if self._last_done is not None else {}


class _UnlockDesk:
    """The robot server's ``robot/unlock`` queryable: a request applies at the robot
    server's next activation, before its deliveries (as in a lockstep host)."""

    def __init__(self, session: zenoh.Session, rig: str, core: ServiceCore) -> None:
        self._core = core
        self._lock = threading.Lock()
        self._queries: list[Any] = []
        self._q = session.declare_queryable(rig_key(rig, ROBOT_UNLOCK), self._on_query)

    def _on_query(self, query: Any) -> None:
        with self._lock:
            self._queries.append(query)

    def __call__(self, now_ns: int, publish: Publish) -> None:
        if not self._queries:
            return
        with self._lock:
            queries, self._queries = self._queries, []
        for q in queries:
            answer_unlock(self._core, q, now_ns, publish)

    def close(self) -> None:
        self._q.undeclare()


class _Wire:
    """A sink that puts the hosted cores' events and statistics on Zenoh."""

    def __init__(self, session: zenoh.Session, rig: str) -> None:
        self._session = session
        self._events = key(rig, Topic.EVENTS)
        self._stats = key(rig, Topic.STATS)
        self._pubs: dict[str, Any] = {}

    def __call__(self, k: str, message: Message, data: bytes) -> None:
        if k != self._events and not k.startswith(self._stats):
            return
        pub = self._pubs.get(k)
        if pub is None:
            pub = self._pubs[k] = self._session.declare_publisher(
                k, allowed_destination=zenoh.Locality.REMOTE)
        pub.put(data or encode(message))

    def close(self) -> None:
        for p in self._pubs.values():
            p.undeclare()
        self._pubs.clear()


class HostedMaster:
    """Hosted lockstep's driver: ``cores`` (the emulated hardware, in service order) on
    the in-process loop with ``controller`` (entered by the caller). :meth:`run`
    returns when the run is done and the controller was told to stop, or raises
    :class:`LockstepError` after publishing an ``Event(kind="run_failed")`` and a stop
    tick.

    record: every message of the run (the recording beside the master); stop: asked
    after every instant, True ends the run there (a decided run).
    """

    def __init__(self, session: zenoh.Session, rig: str, cores: Sequence[ServiceCore],
                 controller: ControllerStandIn, until_ns: int, *,
                 record: Sink | None = None, stop: Callable[[], bool] | None = None,
                 start_timeout_s: float = DEFAULT_START_TIMEOUT_S) -> None:
        self.session = session
        self.rig = rig
        self.cores = list(cores)
        self.controller = controller
        self.until_ns = until_ns
        self._record = record
        self._stop = stop
        self.start_timeout_s = start_timeout_s

    def run(self) -> LockstepSummary:
        s, rig, ctl = self.session, self.rig, self.controller
        wire = _Wire(s, rig)
        record = self._record

        def sink(k: str, message: Message, data: bytes) -> None:
            if record is not None:
                record(k, message, data)
            wire(k, message, data)

        sink.needs_bytes = False  # type: ignore[attr-defined]
        robot = next((c for c in self.cores if callable(getattr(c, "unlock", None))), None)
        t_end = 0
        with contextlib.ExitStack() as stack:
            stack.callback(wire.close)
            for c in self.cores:
                stack.enter_context(announce(s, rig, c.name))
            stack.enter_context(announce(s, rig, MASTER_NAME))
            desk = _UnlockDesk(s, rig, robot) if robot is not None else None
            if desk is not None:
                stack.callback(desk.close)
            try:
                ctl.wait_alive(self.start_timeout_s)
                t0 = time.perf_counter()
                ip = run_inprocess([*self.cores, ctl], self.until_ns, sink, rig=rig,
                                   stop=self._stop,
                                   before={robot.name: desk} if robot and desk else None)
                t_end = ip.final_ns
                late = ctl.finish(t_end)
                wall = time.perf_counter() - t0
                target = next((c for c in self.cores if c.name == ctl.handover_to), None)
                for topic, err in late if target is not None else ():
                    for ob in target.on_invalid(topic, err, t_end):  # type: ignore[union-attr]
                        sink(key(rig, ob.topic), ob.message, b"")
            except LockstepError as exc:
                self._fail(sink, t_end, str(exc))
                raise
            except Exception as exc:  # a hosted core failed, or the loop itself
                self._fail(sink, t_end, f"{type(exc).__name__}: {exc}")
                raise LockstepError(f"{type(exc).__name__}: {exc}") from exc
            for c in self.cores:
                sink(key(rig, Topic.STATS, c.name), ServiceStats(
                    seq=0, stamp_ns=t_end, source=c.name,
                    values=core_stats_values(c, ctl.payloads_rejected if c.name == ctl.handover_to
                                             else 0), notes=("lockstep",)), b"")
        published = {f"{c.name}/{t}": n for c in self.cores
                     for t, n in c.published_counts().items()}
        published.update({f"{ctl.name}/{t}": last + 1 for t, last in ctl.published().items()})
        return LockstepSummary(
            final_ns=t_end, instants=ip.instants, passes=ip.instants, ticked=ip.activations,
            ticks_sent=ctl.ticks_sent, remote_wait_s=ctl.wait_s, wall_s=wall,
            published=published,
            stopped_early=ip.stopped_early)

    def _fail(self, sink: Sink, t: int, why: str) -> None:
        ev = Event(seq=0, stamp_ns=t, source=MASTER_NAME, kind="run_failed",
                   severity="error", detail=why[:4000])
        with contextlib.suppress(Exception):  # the session may be going: the raise stands
            sink(key(self.rig, Topic.EVENTS), ev, b"")
            self.controller.stop(t)
