"""The lockstep recording beside the clock master: no recorder process.

In lockstep the launcher's process hosts the emulated hardware and the clock
master, and by default it records there too:

- the hosted cores' messages and the master's own (ticks, ``run_failed``) reach
  the sink in memory, in publish order, as in-process: they
  are never encoded for the recording, and only what another process subscribes
  to goes on Zenoh at all;
- what other processes publish (the controller's commands, events, statistics
  and ``StepDone`` s; every service with ``--separate-processes``) arrives on one
  ``forcehil/<rig>/**`` subscriber that takes remote samples only; except the keys
  a hosted consumer subscribes to itself (the command key): those reach
  :meth:`BesideRecording.tap` from that consumer's own subscriber, before it files
  them, so the recording holds every command the robot server can have applied.

Every message gets the log time a recorder process would give it (the rig's
clock, :class:`~services.recorder.rig_clock.RigClock`), so the recording holds what
``--recorder-process`` records (``benchmarks/recording_digest.py``).
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Iterable, Mapping
from typing import Any

import zenoh

from protocol import Message
from services.recorder.outputs import RecorderSink, subscription_key
from services.runtime.inprocess import Sink

__all__ = ["BesideRecording", "fan_out"]


def fan_out(*sinks: Sink | None) -> Sink | None:
    """One sink that hands each message to every one of ``sinks`` (None: none given)."""
    live = [s for s in sinks if s is not None]
    if not live:
        return None
    if len(live) == 1:
        return live[0]

    def each(key: str, message: Message, data: bytes) -> None:
        for s in live:
            s(key, message, data)
    return each


class BesideRecording:
    """A :class:`RecorderSink` fed in memory (``sink`` itself, the runtime's sink) and
    from Zenoh (:meth:`tap`, and the subscriber of :meth:`subscribe`); see the module
    docstring."""

    def __init__(self, sink: RecorderSink) -> None:
        self.sink = sink
        self._sub: Any = None
        self._skip: frozenset[str] = frozenset()

    def tap(self, key: str, payload: bytes) -> None:
        """A payload from another process (decoded here, as a recorder process would)."""
        self.sink.record_payload(key, payload)

    def subscribe(self, session: zenoh.Session, rig: str, skip: Iterable[str]) -> None:
        """Record what other processes publish on the rig, but the keys in ``skip``
        (which reach :meth:`tap` from the consumer that subscribes to them)."""
        self._skip = frozenset(skip)
        self._sub = session.declare_subscriber(subscription_key(rig), self._on_sample,
                                               allowed_origin=zenoh.Locality.REMOTE)

    def _on_sample(self, sample: zenoh.Sample) -> None:
        k = str(sample.key_expr)
        if k not in self._skip:
            self.sink.record_payload(k, sample.payload.to_bytes())

    def wait_holds(self, expected: Mapping[str, int], timeout_s: float) -> bool:
        """Until the recording holds ``expected`` (full key -> messages), bounded."""
        deadline = time.monotonic() + timeout_s
        while self.sink.missing(expected):
            if time.monotonic() >= deadline:
                return False
            time.sleep(0.01)
        return True

    def wait_quiet(self, quiet_s: float, timeout_s: float) -> None:
        """Until nothing new has arrived for ``quiet_s`` (bounded by ``timeout_s``)."""
        deadline = time.monotonic() + timeout_s
        last = self.sink.counts()
        t_last = time.monotonic()
        while time.monotonic() < deadline:
            time.sleep(min(quiet_s / 4, 0.05))
            now = self.sink.counts()
            if now != last:
                last, t_last = now, time.monotonic()
            elif time.monotonic() - t_last >= quiet_s:
                return

    def close(self, stop_ns: int | None) -> None:
        """Stop taking messages and close the file (idempotent)."""
        if self._sub is not None:
            with contextlib.suppress(Exception):  # the session may be closed already
                self._sub.undeclare()
            self._sub = None
        self.sink.stop(stop_ns)
