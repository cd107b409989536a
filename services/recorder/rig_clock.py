"""The rig's clock as the recorder sees it: whose stamps are the rig's own time.

A swapped controller is outside the rig: its ``stamp_ns`` is whatever it wrote
(its own clock, zero, 2**62), and the robot server rejects a command whose stamp
is not on the rig's clock. Nothing the rig reports about itself may come from
such a stamp, so:

- the rig's own streams (:data:`RIG_TOPICS`: samples, robot states, ground
  truth, joint targets, the lockstep clock; events and stats of :data:`RIG_SOURCES`)
  carry the rig's time in their stamps: their log time is their stamp, and the
  run's ``sim_s`` is the latest of them;
- a command (and an event or stats message of any other source) is logged at the
  rig's *receive time*: the instant the robot server handles it, which in
  simulated time is the instant of the sample it answers (``in_reply_to``), or,
  for a sample the recorder has not seen, the latest rig time it has seen. Its
  own ``stamp_ns`` stays in the message (and in MCAP ``publish_time``) as data.

The built-in controller stamps each command with the instant of the sample it
answers, so for it (and any controller that follows PROTOCOL.md) the receive
time *is* the stamp, and recordings of conforming runs are unchanged.
"""

from __future__ import annotations

from protocol import Message, Topic, VelocityCommand, WrenchSample
from services.core import EMULATOR_CORES, EMULATOR_PROCESS

__all__ = ["RIG_SOURCES", "RIG_TOPICS", "RigClock", "is_rig_message", "is_rig_topic",
           "topic_of_key"]

#: Streams only the rig's own services publish (``clock/done/<service>`` included).
RIG_TOPICS: frozenset[str] = frozenset(t.value for t in (
    Topic.WRENCH, Topic.ROBOT_STATE, Topic.TRUTH, Topic.JOINT_TARGETS, Topic.CLOCK_TICK,
    Topic.CLOCK_DONE))
#: Sources whose events and stats are the rig's (the built-in ``controller`` too:
#: it runs on the rig's clock; a swapped one names itself as it likes, see below).
RIG_SOURCES: frozenset[str] = frozenset(
    (*EMULATOR_CORES, EMULATOR_PROCESS, "controller", "recorder", "clock_master", "supervisor"))
_SOURCED = frozenset((Topic.EVENTS.value, Topic.STATS.value))
#: Sample stamps kept for ``in_reply_to`` look-ups (a reply answers a recent sample).
SAMPLE_WINDOW = 4096


def topic_of_key(key: str) -> str:
    """``ft/wrench`` of ``forcehil/<rig>/ft/wrench`` (suffixes such as ``stats/<svc>`` kept)."""
    parts = key.split("/", 2)
    return parts[2] if len(parts) == 3 else key


def is_rig_topic(topic: str) -> bool:
    """Whether a rig-relative topic is one of the rig's own streams (:data:`RIG_TOPICS`)."""
    return topic in RIG_TOPICS or topic.rpartition("/")[0] in RIG_TOPICS


def is_rig_message(topic: str, message: Message) -> bool:
    """Whether ``message`` on rig-relative ``topic`` carries the rig's time in its stamp.

    A swapped controller that calls itself ``controller`` in its events is taken at
    its word there; its commands never are.
    """
    if is_rig_topic(topic):
        return True
    base = topic.split("/", 1)[0]
    return base in _SOURCED and message.source in RIG_SOURCES


#: Commands held for a sample not seen yet; beyond this many, the oldest are logged
#: at the latest rig time (a controller answering samples that never come).
MAX_PENDING = 1024


class RigClock:
    """The log time of each recorded message (see the module doc); not thread-safe.

    Over Zenoh a command can reach the recorder before the sample it answers (they
    come from two sessions): it is held until that sample arrives, so its log time
    never depends on arrival order. :meth:`admit` says what to record now.
    """

    def __init__(self) -> None:
        #: The latest stamp of the rig's own streams so far.
        self.now_ns = 0
        self._sample_stamp: dict[int, int] = {}
        self._last_sample_seq = -1
        self._pending: dict[int, list[tuple[str, Message]]] = {}
        self._n_pending = 0
        self._kind: dict[str, tuple[str, bool]] = {}

    def admit(self, key: str, message: Message) -> list[tuple[str, Message, int]]:
        """``(key, message, log time)`` to record now, in order, for ``message`` on ``key``."""
        kind = self._kind.get(key)
        if kind is None:
            topic = topic_of_key(key)
            kind = self._kind[key] = (topic, is_rig_topic(topic))
        topic, rig = kind
        if rig or is_rig_message(topic, message):
            stamp = message.stamp_ns
            if stamp > self.now_ns:
                self.now_ns = stamp
            out = [(key, message, stamp)]
            if type(message) is WrenchSample:
                self._sample(message.seq, stamp, out)
            return out
        if isinstance(message, VelocityCommand):
            reply_to = message.in_reply_to
            handled = self._sample_stamp.get(reply_to)
            if handled is not None:
                return [(key, message, handled)]
            if reply_to > self._last_sample_seq:
                self._pending.setdefault(reply_to, []).append((key, message))
                self._n_pending += 1
                return self._overflow()
        return [(key, message, self.now_ns)]

    def _sample(self, seq: int, stamp: int, out: list[tuple[str, Message, int]]) -> None:
        samples = self._sample_stamp
        samples[seq] = stamp
        if len(samples) > SAMPLE_WINDOW:
            del samples[next(iter(samples))]
        if seq > self._last_sample_seq:
            self._last_sample_seq = seq
        if self._pending:
            # Held answers to this sample, and to samples that will not come (skipped seqs).
            for s in sorted(q for q in self._pending if q <= seq):
                at = stamp if s == seq else self.now_ns
                for k, m in self._pending.pop(s):
                    out.append((k, m, at))
                    self._n_pending -= 1

    def _overflow(self) -> list[tuple[str, Message, int]]:
        out: list[tuple[str, Message, int]] = []
        while self._n_pending > MAX_PENDING:
            oldest = min(self._pending)
            for k, m in self._pending.pop(oldest):
                out.append((k, m, self.now_ns))
                self._n_pending -= 1
        return out

    def drain(self) -> list[tuple[str, Message, int]]:
        """Everything still held (the run is over): logged at the latest rig time."""
        out = [(k, m, self.now_ns) for s in sorted(self._pending) for k, m in self._pending[s]]
        self._pending.clear()
        self._n_pending = 0
        return out

    def pending_counts(self) -> dict[str, int]:
        """Held messages per key (the recorder has them; they are not written yet)."""
        out: dict[str, int] = {}
        for items in self._pending.values():
            for k, _ in items:
                out[k] = out.get(k, 0) + 1
        return out

    def log_time(self, key: str, message: Message) -> int:
        """The log time of ``message`` if it were recorded now (no holding; for tests)."""
        got = self.admit(key, message)
        return got[0][2] if got else self.now_ns
