"""Realised link latency where the rig consumes a message (realtime only).

The recorder's arrival stamp is not the consumer's: the recorder's own lateness (its
GIL, its writer thread, its scheduler) is in it. A realtime host therefore measures, per
input topic, three figures on the wall clock of the rig's time base:

- ``transport.<topic>``: the Zenoh callback's arrival - the message's ``stamp_ns``;
- ``arrival.<topic>``: the instant the host handed it to its core - ``stamp_ns``
  (transport plus the loop's own wake-up and whatever it was busy with);
- ``applied.<topic>``: for an input whose link delays at the receiver (the robot
  server's command link), the instant the core's timer that applied it fired - the
  instant it was meant to take effect (``stamp_ns`` + the delay its link drew).

``stamp_ns`` is the instant a message was meant to arrive wherever the delay is at the
sender: the sensor stamps a wrench with its delivery instant (``sample_ns`` + the
sensor link's delay) and the robot server restamps a state on its delivery from the
state link. So ``arrival.wrench`` and ``arrival.robot_state`` are realised - configured
latency at the controller, and ``applied.command`` at the robot server. A command's
``arrival`` is only its transport to the robot server (its link's delay comes after).

Nothing here reaches a recording except through ``ServiceStats`` (realtime only), so
in-process and lockstep recordings do not change.
"""

from __future__ import annotations

from protocol import Topic
from services.runtime.looptrace import Quantiles

__all__ = ["KINDS", "Arrivals", "topic_label"]

#: the three figures, in the order a message meets them
KINDS: tuple[str, ...] = ("transport", "arrival", "applied")


def topic_label(topic: Topic) -> str:
    """The stats key's name of ``topic``: ``wrench``, ``robot_state``, ``command``, ..."""
    return topic.name.lower()


class Arrivals:
    """Histograms (:class:`Quantiles`, O(1) per sample) of the figures above, per topic."""

    __slots__ = ("_q",)

    def __init__(self) -> None:
        self._q: dict[tuple[str, Topic], Quantiles] = {}

    def _add(self, kind: str, topic: Topic, late_ns: int) -> None:
        q = self._q.get((kind, topic))
        if q is None:
            q = self._q[(kind, topic)] = Quantiles()
        q.add(late_ns)

    def handled(self, topic: Topic, stamp_ns: int, arrival_ns: int, handled_ns: int) -> None:
        """A message of ``topic`` stamped ``stamp_ns`` reached the host at ``arrival_ns``
        and its core at ``handled_ns`` (all on the rig's time base)."""
        self._add("transport", topic, arrival_ns - stamp_ns)
        self._add("arrival", topic, handled_ns - stamp_ns)

    def applied(self, topic: Topic, meant_ns: int, applied_ns: int) -> None:
        """A message a receiver-side link delivered, meant for ``meant_ns``, took effect
        at ``applied_ns``."""
        self._add("applied", topic, applied_ns - meant_ns)

    def figures(self) -> dict[str, float]:
        """``<kind>.<topic>.n / p50_ns / p99_ns / max_ns`` of every histogram with samples
        (a negative sample, a clock's rounding, counts as 0 in the percentiles)."""
        v: dict[str, float] = {}
        for (kind, topic), q in sorted(self._q.items(), key=lambda kv: (
                KINDS.index(kv[0][0]), kv[0][1].value)):
            if not q:
                continue
            p = f"{kind}.{topic_label(topic)}."
            v[p + "n"] = float(len(q))
            v[p + "p50_ns"] = q.percentile(50)
            v[p + "p99_ns"] = q.percentile(99)
            v[p + "max_ns"] = float(q.max or 0)
        return v
