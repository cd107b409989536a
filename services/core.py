"""The one abstraction every service core implements.

A core is a deterministic state machine. A runtime (realtime, lockstep,
inprocess) feeds it decoded messages and timer expiries together with the
current time, publishes what it returns, and asks it when it next wants to
run. Cores never read a clock, never import zenoh, and draw randomness only
from a ``numpy.random.Generator`` handed to them.

Ordering contract (all runtimes): events are handled in ascending time; at
equal times, deliveries before timers, and between services in
:data:`SERVICE_ORDER`. A message published at time ``t`` is delivered at ``t``
(no transport delay: modelled latency belongs to the links inside the cores).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections import Counter
from dataclasses import dataclass

from protocol import DecodeError, Event, Message, Topic

__all__ = ["CORE_NAMES", "DEFAULT_MAX_PASSES", "EMULATOR_CORES", "EMULATOR_PROCESS",
           "SERVICE_ORDER", "Outbound", "ServiceCore"]

#: Deterministic order of services handling events at the same instant.
SERVICE_ORDER: tuple[str, ...] = ("plant", "ft_sensor", "robot_server", "controller", "recorder")
#: The services that are cores (the recorder is a runtime part, not a core).
CORE_NAMES: tuple[str, ...] = SERVICE_ORDER[:4]
#: The emulated hardware: what a lockstep run hosts beside its clock master.
EMULATOR_CORES: tuple[str, ...] = CORE_NAMES[:3]
#: The one process that hosts :data:`EMULATOR_CORES` in realtime when asked to
#: (``forcehil run --runtime realtime --shared-emulator``, ``forcehil service emulator``).
EMULATOR_PROCESS = "emulator"
#: Same-instant passes after which a runtime reports a cascade (cores that keep
#: re-activating each other) instead of looping on.
DEFAULT_MAX_PASSES = 64

#: At most one ``rejected_message`` event per topic per this many ns.
REJECT_EVENT_INTERVAL_NS = 1_000_000_000


@dataclass(frozen=True)
class Outbound:
    """A message a core wants published on ``topic`` (with an optional key suffix)."""

    topic: Topic
    message: Message
    suffix: str = ""


class ServiceCore(ABC):
    """Base of the plant, ft_sensor, robot_server and controller cores.

    Subclasses set ``name``, ``inputs`` and ``outputs`` and implement the four abstract
    methods. ``lazy`` cores (the plant) may be advanced in bulk: a lockstep
    runtime does not start a round for their wake-ups alone, and calls
    ``on_timer`` for each due wake-up when some other service needs time to
    advance. ``passive_inputs`` (a subset of ``inputs``) never need a round of
    their own: see the attribute.
    """

    name: str = ""
    inputs: tuple[Topic, ...] = ()
    #: Every topic the core may publish (a lockstep master plans rounds from it).
    outputs: tuple[Topic, ...] = (Topic.EVENTS,)
    lazy: bool = False
    #: Inputs whose handling only updates state: it publishes nothing another core
    #: consumes and moves no wake-up earlier (checked by ``run_inprocess``). A
    #: lockstep master never activates a core for these alone; the core handles
    #: them, at their own instants, the next time it is active.
    passive_inputs: tuple[Topic, ...] = ()

    def __init__(self) -> None:
        self._seq: Counter[str] = Counter()
        self.rejected: Counter[str] = Counter()
        self._last_reject_event_ns: dict[str, int] = {}

    # -- helpers for subclasses -------------------------------------------------
    def next_seq(self, topic: Topic) -> int:
        """Next sequence number on ``topic`` (0, 1, 2, ... per topic)."""
        key = topic._value_  # .value without the enum property's lookup (per message)
        n = self._seq[key]
        self._seq[key] = n + 1
        return n

    def published_counts(self) -> dict[str, int]:
        """Messages published so far per topic value."""
        return dict(self._seq)

    def event(self, now_ns: int, kind: str, severity: str, detail: str = "",
              **values: float) -> Outbound:
        """An :class:`~protocol.Event` ready to publish on the events key."""
        msg = Event(
            seq=self.next_seq(Topic.EVENTS),
            stamp_ns=now_ns,
            source=self.name,
            kind=kind,
            severity=severity,
            detail=detail,
            values={k: float(v) for k, v in values.items()},
        )
        return Outbound(Topic.EVENTS, msg)

    # -- the interface -----------------------------------------------------------
    @abstractmethod
    def start(self, now_ns: int) -> list[Outbound]:
        """Called once before any other call; returns initial messages."""

    @abstractmethod
    def on_message(self, topic: Topic, message: Message, now_ns: int) -> list[Outbound]:
        """Handle one valid message that arrived on ``topic``."""

    @abstractmethod
    def on_timer(self, now_ns: int) -> list[Outbound]:
        """Handle the wake-up previously announced by :meth:`next_wakeup_ns`."""

    @abstractmethod
    def next_wakeup_ns(self) -> int | None:
        """Earliest time the core wants :meth:`on_timer`; ``None`` for none."""

    def on_invalid(self, topic: Topic, error: DecodeError, now_ns: int) -> list[Outbound]:
        """A payload on ``topic`` failed to decode: count it, and say so at a bounded rate.

        The payload itself never reaches the core's state.
        """
        self.rejected[topic.value] += 1
        last = self._last_reject_event_ns.get(topic.value)
        if last is not None and now_ns - last < REJECT_EVENT_INTERVAL_NS:
            return []
        self._last_reject_event_ns[topic.value] = now_ns
        return [
            self.event(
                now_ns,
                "rejected_message",
                "warning",
                f"{self.name} rejected a payload on {topic.value}: {error}",
                count=self.rejected[topic.value],
            )
        ]
