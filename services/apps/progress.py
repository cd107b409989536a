"""Progress of a batch of runs (``forcehil suite``, ``forcehil paper``): a count, an ETA.

:class:`Progress` counts finished runs against a total that is said up front and
only grows explicitly (:meth:`Progress.add`, e.g. the suite's bisection runs), and
formats one line per finished run::

    [3/14] latency.sensor=50: stable, std 0.31 N, 24.0 s, ETA 1 min 40 s

The ETA is the mean wall time between finishes so far (so parallel workers are
accounted for) times the runs left. :class:`LinePrinter` writes those lines: one
per run when the stream is not a terminal (logs, CI), a single line rewritten in
place (``\\r``) on a terminal.
"""

from __future__ import annotations

import sys
import threading
import time
from collections.abc import Callable
from typing import IO

__all__ = ["LinePrinter", "Progress", "format_duration"]


def format_duration(s: float) -> str:
    """``"45 s"``, ``"1 min 40 s"``, ``"2 h 5 min"``."""
    s = max(0.0, s)
    if s < 60:
        return f"{s:.0f} s"
    m, sec = divmod(round(s), 60)
    if m < 60:
        return f"{m} min {sec} s" if sec else f"{m} min"
    h, m = divmod(m, 60)
    return f"{h} h {m} min" if m else f"{h} h"


class Progress:
    """Finished runs out of ``total``; thread-safe (runs finish on pool threads)."""

    def __init__(self, total: int = 0, *, clock: Callable[[], float] = time.monotonic) -> None:
        self.total = total
        self.done = 0
        self._clock = clock
        self._t0 = clock()
        self._lock = threading.Lock()
        self._added = 0
        self._why = ""

    def add(self, n: int, why: str) -> None:
        """``n`` more runs than announced; the next line says so (``+2 bisection runs``)."""
        if n <= 0:
            return
        with self._lock:
            self.total += n
            self._added += n
            self._why = why

    def eta_s(self) -> float | None:
        """Seconds left, from the mean time between finishes so far (None before one)."""
        with self._lock:
            return self._eta_locked()

    def _eta_locked(self) -> float | None:
        if self.done == 0:
            return None
        per = (self._clock() - self._t0) / self.done
        return per * max(0, self.total - self.done)

    def finished(self, label: str, what: str, wall_s: float) -> str:
        """Count one finished run; its line."""
        with self._lock:
            self.done += 1
            done = self.done
            total = max(self.total, done)
            eta = self._eta_locked()
            note = "" if not self._added else (
                f" (+{self._added} {self._why}{'s' if self._added != 1 else ''}: "
                f"{total} in all)")
            self._added = 0
        left = "" if eta is None or done >= total else f", ETA {format_duration(eta)}"
        return f"[{done}/{total}] {label}: {what}, {wall_s:.1f} s{left}{note}"


class LinePrinter:
    """Prints progress lines: appended when ``stream`` is not a TTY, rewritten in place
    on one line when it is (:meth:`close` ends that line; other output should call
    :meth:`message` so it does not land in the middle of it)."""

    def __init__(self, stream: IO[str] | None = None, tty: bool | None = None) -> None:
        self.stream = stream if stream is not None else sys.stderr
        self.tty = self.stream.isatty() if tty is None else tty
        self._open = False
        self._lock = threading.Lock()

    def __call__(self, line: str) -> None:
        with self._lock:
            if self.tty:
                self.stream.write("\r" + line + "\x1b[K")
                self._open = True
            else:
                self.stream.write(line + "\n")
            self.stream.flush()

    def message(self, text: str) -> None:
        """A line of its own (a note, a warning), kept above the progress line."""
        with self._lock:
            if self._open:
                self.stream.write("\r\x1b[K")
                self._open = False
            self.stream.write(text + "\n")
            self.stream.flush()

    def close(self) -> None:
        with self._lock:
            if self._open:
                self.stream.write("\n")
                self.stream.flush()
                self._open = False
