"""Who takes part in a lockstep run, as the clock master sees them.

A participant is a core in the topic graph: what it consumes, what it may
publish, whether it is lazy (stepped in bulk) and which inputs never activate
it. Remote participants are hosts in processes of their own
(:class:`~services.runtime.lockstep_host.LockstepHost`); in-process ones are
driven by plain calls (:class:`InProcessParticipant`).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, NamedTuple

from protocol import ClockTick, DecodeError, Message, StepDone, Topic, decode, encode, key
from services.core import SERVICE_ORDER, ServiceCore

__all__ = [
    "DEFAULT_ROUND_TIMEOUT_S",
    "DEFAULT_START_TIMEOUT_S",
    "MASTER_NAME",
    "PASSIVE_PREFIX",
    "InProcessParticipant",
    "LocalDone",
    "LockstepError",
    "ParticipantSpec",
    "TickSender",
    "read_done",
    "spec_of",
]

#: Liveliness / source name of the clock master.
MASTER_NAME = "clock_master"
DEFAULT_ROUND_TIMEOUT_S = 10.0
DEFAULT_START_TIMEOUT_S = 30.0
#: Round-0 ``StepDone.published`` keys ``PASSIVE_PREFIX + topic`` carry the core's
#: ``passive_inputs`` (value 0); they are not topics.
PASSIVE_PREFIX = "~passive:"


class LockstepError(RuntimeError):
    """The lockstep run failed (timeout, participant lost, contract broken)."""


@dataclass(frozen=True)
class ParticipantSpec:
    """What the master must know of a participant: its place in the topic graph.

    outputs: topics it may publish that another participant consumes; the master
        uses them to tick consumers in the same pass. Publishing a consumed
        topic not declared here fails the run.
    passive: inputs that never activate it (``ServiceCore.passive_inputs``); it
        handles them the next time it is active. A host also reports its core's
        own declaration in round 0 (``PASSIVE_PREFIX`` keys of its StepDone),
        which the master uses when the spec leaves ``passive`` empty.
    """

    name: str
    inputs: tuple[Topic, ...]
    outputs: tuple[Topic, ...]
    lazy: bool = False
    passive: tuple[Topic, ...] = ()

    def __post_init__(self) -> None:
        if self.name not in SERVICE_ORDER:
            raise ValueError(f"name: {self.name!r} is not in SERVICE_ORDER {list(SERVICE_ORDER)}")

    def to_json(self) -> dict[str, Any]:
        return {"name": self.name, "inputs": [t.value for t in self.inputs],
                "outputs": [t.value for t in self.outputs], "lazy": self.lazy,
                "passive": [t.value for t in self.passive]}

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> ParticipantSpec:
        return cls(d["name"], tuple(Topic(t) for t in d.get("inputs", ())),
                   tuple(Topic(t) for t in d.get("outputs", ())), bool(d.get("lazy", False)),
                   tuple(Topic(t) for t in d.get("passive", ())))


def spec_of(core: ServiceCore | type[ServiceCore]) -> ParticipantSpec:
    """The spec of ``core`` (an instance or a class): its ``outputs`` and ``passive_inputs``."""
    outputs = tuple(Topic(t) for t in getattr(core, "outputs", ()))
    passive = tuple(Topic(t) for t in getattr(core, "passive_inputs", ()))
    return ParticipantSpec(core.name, tuple(Topic(t) for t in core.inputs), outputs, core.lazy,
                           passive)


class LocalDone(NamedTuple):
    """What an in-process participant reports after a round: a ``StepDone``'s content
    (``next_wakeup_ns`` -1 for none; ``published``: topic -> last seq), unvalidated."""

    next_wakeup_ns: int
    published: dict[str, int]


class InProcessParticipant(ABC):
    """A participant the master drives by plain calls in its own process: no hop.

    Hosting the emulated hardware (plant, sensor, robot server) beside the master
    leaves Zenoh hops only where a remote participant (the controller) takes part:
    instants where only local participants act cost no message round trip at all.
    Its rounds have the same semantics as a remote host's (``ServiceHost``); local
    participants must all come before every remote one in ``SERVICE_ORDER``.
    ``services.runtime.lockstep_host.LocalHost`` and
    ``services.runtime.external.ExternalController`` are the implementations.
    """

    spec: ParticipantSpec

    @abstractmethod
    def start(self, t_ns: int, participants: Sequence[str]) -> LocalDone:
        """Round 0: start the core; ``participants`` names every participant."""

    @abstractmethod
    def run_round(self, t_ns: int, rnd: int, manifest: dict[str, int]) -> LocalDone:
        """Handle, at ``t_ns``, every message up to the seqs of ``manifest``
        (``"<producer>/<topic>" -> last seq``), then a due timer; report like a host."""

    @abstractmethod
    def finish(self, t_ns: int) -> dict[str, int]:
        """The run is over at ``t_ns`` (final statistics); returns what it has published
        by then, topic -> last seq, like a round's ``published``."""


class TickSender:
    """The master's ``clock/tick``: ticks numbered by ``round`` (+1 each), each handed to
    ``record`` (the recording beside the master) as it is sent."""

    def __init__(self, rig: str, record: Callable[[str, Message, bytes], None] | None) -> None:
        self.key = key(rig, Topic.CLOCK_TICK)
        self.round = 0
        self._seq = 0
        self._record = record

    def send(self, pub: Any, t: int, active: dict[str, int], manifest: dict[str, int],
             stop: bool = False) -> int:
        """Put one tick at simulated ``t`` on ``pub``; returns its round."""
        r = self.round
        self.round += 1
        msg = ClockTick(seq=self._seq, stamp_ns=t, source=MASTER_NAME, round=r, time_ns=t,
                        manifest=manifest, active=active, stop=stop)
        self._seq += 1
        pub.put(encode(msg))
        if self._record is not None:
            self._record(self.key, msg, b"")
        return r


def read_done(key_expr: str, payload: bytes,
              tap: Callable[[str, bytes], None] | None) -> StepDone | str:
    """A ``StepDone`` payload as the master takes it: ``tap`` sees it first (the
    recording); the decoded message, or why it did not decode (the round then times
    out, naming it)."""
    if tap is not None:
        tap(key_expr, payload)
    try:
        return decode(payload, StepDone)
    except DecodeError as exc:
        return f"{key_expr}: {exc}"
