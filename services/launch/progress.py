"""The progress line of a networked run: simulated time, wall time, current force.

Fed over Zenoh (``on_wrench``, ``on_event``) or, when the messages are in this
process (hosted lockstep), as a runtime sink (``see``).
"""

from __future__ import annotations

import sys
import threading
import time
from typing import Any

from protocol import DecodeError, Event, Message, WrenchSample, decode
from services.config.scenario import Scenario

__all__ = ["Progress"]


class Progress:
    """One status line on a terminal: simulated time, wall time, current force."""

    def __init__(self, s: Scenario, enabled: bool) -> None:
        self.s = s
        self.enabled = enabled and sys.stderr.isatty()
        self.t_wall0 = time.monotonic()
        self.sim_s = 0.0
        self.force_N = float("nan")
        self.events: list[Event] = []
        self._last_print = 0.0
        self._lock = threading.Lock()

    def on_wrench(self, sample: Any) -> None:
        self._decoded(sample, WrenchSample)

    def on_event(self, sample: Any) -> None:
        self._decoded(sample, Event)

    def _decoded(self, sample: Any, cls: type[Message]) -> None:
        try:
            m = decode(sample.payload.to_bytes(), cls)
        except DecodeError:
            return
        self.see("", m, b"")

    def see(self, _key: str, m: Message, _data: bytes) -> None:
        """A sample or an event, handed over in memory (a runtime's sink) or decoded."""
        if isinstance(m, WrenchSample):
            with self._lock:
                self.sim_s = m.sample_ns / 1e9
                self.force_N = -m.force_N[2]
        elif isinstance(m, Event):
            with self._lock:
                self.events.append(m)

    def show(self, final: bool = False) -> None:
        if not self.enabled:
            return
        now = time.monotonic()
        if not final and now - self._last_print < 0.5:
            return
        self._last_print = now
        with self._lock:
            line = (f"\r{self.s.name}: sim {self.sim_s:6.1f}/{self.s.duration_s:g} s  "
                    f"wall {now - self.t_wall0:6.1f} s  force {self.force_N:6.2f} N")
        sys.stderr.write(line + ("\n" if final else ""))
        sys.stderr.flush()
