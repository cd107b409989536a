"""A swapped controller process as the lockstep master's controller participant.

The external process speaks only PROTOCOL.md: it answers each ``WrenchSample``
with a ``VelocityCommand`` whose ``in_reply_to`` is the sample's ``seq``. It
knows nothing of rounds. :class:`ExternalController` stands in for it in the
master's plan, exactly where the built-in controller participant would be:

* the master activates it in the pass in which the sensor published a sample
  (its ``RobotState`` input is passive, as the built-in controller's is);
* its round waits (bounded) until the process's reply to the latest sample has
  arrived, then hands everything the process sent up to and including that
  reply, in arrival order, to the robot server, to be handled at the sample's
  instant, in the next pass of the same instant: the in-process order of the
  built-in controller's command;
* a reply that carries ``in_reply_to`` but fails validation (NaN, out of range)
  is still the answer: the robot server counts it as rejected and time goes on.
  Only silence, or payloads that are not even a MessagePack map with an integer
  ``in_reply_to``, makes the round wait and then fail, naming the last rejected
  payload and why.

What arrives after the reply stays here until the next reply, so arrival
timing never decides at which instant a message is handled. All of the
emulated hardware publishes through one session, so the samples and states
leave, and reach the process, in the order they were published.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Sequence
from typing import Any

import msgpack
import zenoh

from protocol import DecodeError, Message, Topic, VelocityCommand, decode, key
from services.runtime.host import Inbox
from services.runtime.participants import (
    InProcessParticipant,
    LocalDone,
    LockstepError,
    ParticipantSpec,
)

__all__ = ["ControllerSilent", "ExternalController"]


class ControllerSilent(LockstepError):
    """No reply to a sample within the timeout, or the controller process exited."""

#: One arrival: the decoded command, or the decode error with the raw payload.
_Arrival = tuple[VelocityCommand | DecodeError, bytes, int]


def _reply_to(payload: bytes) -> int:
    """``in_reply_to`` of a payload that failed validation, or -1 if it carries none."""
    try:
        data = msgpack.unpackb(payload, raw=False, strict_map_key=False)
    except Exception:  # not MessagePack at all: no answer to anything
        return -1
    if isinstance(data, dict):
        v = data.get("in_reply_to")
        if isinstance(v, int) and not isinstance(v, bool):
            return v
    return -1


class ExternalController(InProcessParticipant):
    """Stand-in for a swapped controller process (see the module docstring).

    target: the inbox of the robot server's host, whose core gets the commands
        (``Inbox.external``, handled at the round's instant) and the rejected
        payloads (``Inbox.invalid``, counted by its core).
    alive: whether the process still runs; a wait ends at once when it is gone.
    tap: ``tap(key, payload)`` sees every payload on the command key as it arrives,
        before anything is handed to the robot server (the recording beside the
        master: it holds every command the robot can have applied).
    """

    def __init__(self, session: zenoh.Session, rig: str, spec: ParticipantSpec, target: Inbox,
                 *, timeout_s: float, alive: Callable[[], bool] = lambda: True,
                 tap: Callable[[str, bytes], None] | None = None) -> None:
        if Topic.COMMAND not in spec.outputs or Topic.WRENCH not in spec.inputs:
            raise ValueError(f"spec: {spec.name} must consume {Topic.WRENCH.value} and "
                             f"publish {Topic.COMMAND.value}")
        self.spec = spec
        self._session = session
        self._rig = rig
        self._target = target
        self._timeout_s = timeout_s
        self._alive = alive
        self._tap = tap
        self._cond = threading.Condition()
        self._arrived: list[_Arrival] = []
        self._answered = -1  # seq of the latest sample answered
        self._forwarded = 0  # valid commands handed to the robot server
        self._rejected = 0
        self._last_bad: tuple[bytes, str] | None = None
        self._sub: Any = None
        self._sample_keys: tuple[str, ...] = ()
        #: wall time spent waiting for replies (s)
        self.wait_s = 0.0

    # -- zenoh side ---------------------------------------------------------------------
    def __enter__(self) -> ExternalController:
        self._sub = self._session.declare_subscriber(self.command_key, self._on_command)
        return self

    def __exit__(self, *exc: object) -> None:
        if self._sub is not None:
            self._sub.undeclare()
            self._sub = None

    @property
    def command_key(self) -> str:
        """The key this stand-in subscribes to (the swapped controller's commands)."""
        return key(self._rig, Topic.COMMAND)

    def _on_command(self, sample: zenoh.Sample) -> None:
        payload = sample.payload.to_bytes()
        if self._tap is not None:
            self._tap(str(sample.key_expr), payload)
        item: VelocityCommand | DecodeError
        try:
            item = decode(payload, VelocityCommand)
            reply = item.in_reply_to
        except DecodeError as exc:
            item = exc
            reply = _reply_to(payload)
        with self._cond:
            self._arrived.append((item, payload, reply))
            self._cond.notify_all()

    # -- the participant ----------------------------------------------------------------
    def start(self, t_ns: int, participants: Sequence[str]) -> LocalDone:
        return LocalDone(-1, {})

    def run_round(self, t_ns: int, rnd: int, manifest: dict[str, int]) -> LocalDone:
        if not self._sample_keys:
            self._sample_keys = tuple(k for k in manifest
                                      if k.endswith("/" + Topic.WRENCH.value))
        want = max((manifest.get(k, -1) for k in self._sample_keys), default=-1)
        if want > self._answered:
            self._hand_over(self._wait_reply(want, t_ns))
            self._answered = want
        published = {Topic.COMMAND.value: self._forwarded - 1} if self._forwarded else {}
        return LocalDone(-1, published)

    def finish(self, t_ns: int) -> dict[str, int]:
        """Hand over the rejected payloads that came after the last reply, so the robot
        server counts every one (valid commands then would find no round to act in)."""
        with self._cond:
            rest, self._arrived = self._arrived, []
        self._hand_over([a for a in rest if isinstance(a[0], DecodeError)])
        return {Topic.COMMAND.value: self._forwarded - 1} if self._forwarded else {}

    @property
    def rejected(self) -> int:
        """Payloads on the command key that failed validation, so far."""
        return self._rejected

    @property
    def forwarded(self) -> int:
        """Valid commands handed to the robot server, so far."""
        return self._forwarded

    def _wait_reply(self, want: int, t_ns: int) -> list[_Arrival]:
        """Block (bounded) until the reply to sample ``want``; pop what came up to it."""
        t0 = time.perf_counter()
        deadline = time.monotonic() + self._timeout_s
        with self._cond:
            while True:
                for i, (_, _, reply) in enumerate(self._arrived):
                    if reply >= want:
                        got, self._arrived = self._arrived[: i + 1], self._arrived[i + 1:]
                        self.wait_s += time.perf_counter() - t0
                        return got
                left = deadline - time.monotonic()
                gone = not self._alive()
                if left <= 0 or gone:
                    raise ControllerSilent(self._silence(want, t_ns, gone))
                self._cond.wait(min(left, 0.2))

    def _silence(self, want: int, t_ns: int, gone: bool) -> str:
        why = ("the controller process exited" if gone
               else f"no reply within {self._timeout_s:.1f} s")
        text = (f"controller: {why}: waiting for a {Topic.COMMAND.value} with in_reply_to >= "
                f"{want} (the wrench sample at t={t_ns} ns)")
        for item, payload, _ in reversed(self._arrived):
            if isinstance(item, DecodeError):
                self._last_bad = (payload, str(item))
                break
        if self._last_bad is not None:
            payload, err = self._last_bad
            text += (f"; last rejected payload from it ({len(payload)} bytes, "
                     f"{payload[:48].hex()}{'...' if len(payload) > 48 else ''}): {err}")
        return text

    def _hand_over(self, arrivals: list[_Arrival]) -> None:
        valid: list[tuple[Topic, Message]] = []
        invalid: list[tuple[Topic, DecodeError]] = []
        for item, payload, _ in arrivals:
            if isinstance(item, DecodeError):
                invalid.append((Topic.COMMAND, item))
                self._rejected += 1
                self._last_bad = (payload, str(item))
            else:
                valid.append((Topic.COMMAND, item))
        self._forwarded += len(valid)
        target = self._target
        with target.cond:
            target.external.extend(valid)
            target.invalid.extend(invalid)
