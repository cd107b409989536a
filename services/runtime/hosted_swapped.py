"""A swapped controller process as a core of hosted lockstep's in-process loop.

The process speaks only PROTOCOL.md (it answers each ``WrenchSample`` with a
``VelocityCommand`` whose ``in_reply_to`` is the sample's ``seq``) and knows nothing
of rounds. :class:`SwappedController` is its stand-in on the loop of
:class:`~services.runtime.hosted.HostedMaster`, exactly where the built-in
controller would be:

* what the loop delivers to it goes on Zenoh in delivery order, the samples
  express (no tick follows to flush the batch: a sample takes the states batched
  before it out with it);
* an activation in which the sensor published a sample waits (bounded) for the
  reply to the latest one, as :class:`~services.runtime.external.ExternalController`
  waits, and hands everything the process sent up to and including that reply to
  the robot server, at this instant, in the next pass: the in-process order of the
  built-in controller's command. Those replies were recorded as they arrived, on the
  rig's receive time; they are the robot server's inputs, not this core's
  publications (their stamps are the process's own);
* payloads that did not decode go to the robot server too, which counts them.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable

import zenoh

from protocol import DecodeError, Message, Topic
from services.core import Outbound
from services.runtime.external import ExternalController
from services.runtime.host import Inbox
from services.runtime.hosted import ControllerStandIn
from services.runtime.participants import ParticipantSpec
from services.runtime.schedule import Delivery

__all__ = ["SwappedController"]


class SwappedController(ControllerStandIn):
    """Stand-in for a swapped controller process (see the module docstring).

    target: the core that gets its replies (the robot server). tap: sees every payload
    on the command key as it arrives (the recording). alive: whether the process still
    runs; a wait ends at once when it is gone.
    """

    def __init__(self, session: zenoh.Session, rig: str, spec: ParticipantSpec, target: str,
                 *, timeout_s: float, alive: Callable[[], bool] = lambda: True,
                 tap: Callable[[str, bytes], None] | None = None) -> None:
        super().__init__(session, rig, spec, express_topics=frozenset((Topic.WRENCH,)))
        self.handover_to = target
        self._box = Inbox()
        self._ext = ExternalController(session, rig, spec, self._box, timeout_s=timeout_s,
                                       alive=alive, tap=tap)
        self._rnd = 0

    def _declare(self, stack: contextlib.ExitStack) -> None:
        self._declare_inputs(stack)
        stack.enter_context(self._ext)

    def wait_alive(self, timeout_s: float) -> None:
        """The launcher waited for the process's token before the run."""

    def start(self, now_ns: int) -> list[Outbound]:
        return []

    def run_round(self, deliveries: list[Delivery], now_ns: int,
                  timer_due: bool) -> list[Outbound]:
        self._send(deliveries)
        if any(d[3] is Topic.WRENCH for d in deliveries):
            self.rounds += 1
            self._rnd += 1
            manifest = {f"{q}/{tv}": n for (q, tv), n in self._sent.items()}
            w = self._ext.wait_s
            self._ext.run_round(now_ns, self._rnd, manifest)
            self.wait_s += self._ext.wait_s - w
        return []

    def take_handover(self) -> tuple[list[tuple[Topic, Message]],
                                     list[tuple[Topic, DecodeError]]]:
        box = self._box
        with box.cond:
            valid, box.external = box.external, []
            invalid, box.invalid = box.invalid, []
        return valid, invalid

    def next_wakeup_ns(self) -> int | None:
        return None

    def finish(self, t_ns: int) -> list[tuple[Topic, DecodeError]]:
        self._ext.finish(t_ns)
        return self.take_handover()[1]

    def stop(self, t_ns: int) -> None:
        """Nothing to tell: the process knows no rounds (the launcher ends it)."""

    @property
    def payloads_rejected(self) -> int:
        return self._ext.rejected

    def published(self) -> dict[str, int]:
        # Every reply is recorded as it arrives; the launcher waits until it holds them.
        n = self._ext.forwarded
        return {Topic.COMMAND.value: n - 1} if n else {}
