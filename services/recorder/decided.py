"""Decided runs stop: the verdicts that are final before a run ends, seen as it runs.

Some of the suite's instability conditions (``services/apps/suite/criterion.py``)
cannot be undone by anything later in the run:

- a failing stop event (``protective_stop``, ``run_failed``);
- a pressing force above ``peak_factor * F_d`` (the whole-run peak only grows);
- the ``max_contact_losses``-th contact loss (the count only grows).

:class:`DecidedWatch` sits in front of the recorder's sink, sees every message as
it is published, and says when one of them has happened; the run loop then ends
the run at that instant (``stopped_early_at_s`` in the metrics). The pressing force
is the recorder's (``-F · normal_sensor`` of each WrenchSample, duplicates once)
and the contact losses count with the criterion's hysteresis, so the decisive
condition is the one the full run's verdict would report.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from protocol import Event, Message, WrenchSample

__all__ = ["DecidedRule", "DecidedWatch"]


@dataclass(frozen=True)
class DecidedRule:
    """When a run's verdict is final (thresholds relative to ``F_d``, as the criterion's)."""

    F_d_N: float
    peak_factor: float = 3.0
    contact_on_factor: float = 0.5
    contact_off_factor: float = 0.1
    max_contact_losses: int = 2
    fail_stops: tuple[str, ...] = ("protective_stop", "run_failed")
    normal_sensor: tuple[float, float, float] = (0.0, 0.0, 1.0)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.F_d_N) and self.F_d_N > 0):
            raise ValueError(f"F_d_N: {self.F_d_N} must be > 0")
        if not 0 <= self.contact_off_factor < self.contact_on_factor:
            raise ValueError("contact_off_factor: must be >= 0 and below contact_on_factor")
        if self.max_contact_losses < 1:
            raise ValueError("max_contact_losses: must be >= 1")


class DecidedWatch:
    """A sink wrapper: forwards every message to ``sink`` and watches for a decided
    verdict (:class:`DecidedRule`). ``decided_ns``: the stamp of the message that
    decided it (None while undecided); ``why``: which condition."""

    def __init__(self, rule: DecidedRule, sink: Any = None) -> None:
        self.rule = rule
        self._sink = sink
        self.needs_bytes = bool(getattr(sink, "needs_bytes", True)) if sink else False
        n = rule.normal_sensor
        norm = math.sqrt(sum(x * x for x in n))
        self._n = tuple(x / norm for x in n)
        self._peak = rule.peak_factor * rule.F_d_N
        self._on = rule.contact_on_factor * rule.F_d_N
        self._off = rule.contact_off_factor * rule.F_d_N
        self._seen: set[tuple[str, int]] = set()
        self._in_contact = False
        self.losses = 0
        self.decided_ns: int | None = None
        self.why = ""

    def __call__(self, key: str, msg: Message, data: bytes) -> None:
        if self._sink is not None:
            self._sink(key, msg, data)
        if self.decided_ns is None:
            self._watch(msg)

    def _watch(self, msg: Message) -> None:
        if isinstance(msg, WrenchSample):
            ident = (msg.source, msg.seq)
            if ident in self._seen:
                return
            self._seen.add(ident)
            fx, fy, fz = msg.force_N
            n = self._n
            f = -(fx * n[0] + fy * n[1] + fz * n[2])
            if not math.isfinite(f) or f > self._peak:
                self._decide(msg.sample_ns, "peak" if math.isfinite(f) else "not finite")
            elif self._in_contact and f < self._off:
                self._in_contact = False
                self.losses += 1
                if self.losses >= self.rule.max_contact_losses:
                    self._decide(msg.sample_ns, f"contact lost {self.losses} times")
            elif not self._in_contact and f > self._on:
                self._in_contact = True
        elif isinstance(msg, Event) and msg.kind in self.rule.fail_stops:
            self._decide(msg.stamp_ns, msg.kind)

    def _decide(self, t_ns: int, why: str) -> None:
        self.decided_ns, self.why = t_ns, why

    def decided(self) -> bool:
        """The verdict is final: the run may end now."""
        return self.decided_ns is not None
