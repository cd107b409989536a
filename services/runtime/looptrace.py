"""Where a realtime loop's time goes, and what it was doing when a timer ran late.

A realtime loop (a :class:`~services.runtime.realtime.RealtimeHost`'s, or a
:class:`~services.runtime.realtime_group.RealtimeGroup`'s shared by its cores) is
always in exactly one :data:`PHASES` entry; :meth:`LoopTrace.switch` charges the
wall and this thread's CPU time since the last switch to the phase it leaves. Wall
minus CPU in a phase other than ``wait`` is time the thread was ready but not
running: on the OS run queue (``/proc/thread-self/schedstat`` tells that part),
or blocked on a lock (the GIL, a Zenoh put held by congestion control).

:class:`Quantiles` keeps a run's whole distribution of lateness or period samples
in a bounded histogram, so a percentile costs the same at the 60th second as at
the 1st (the lists it replaced were sorted at every ``ServiceStats``: see
docs/BENCHMARKS.md, issue 27).
"""

from __future__ import annotations

import gc
import time
from collections.abc import Iterable

import numpy as np

from services.runtime.machine_probe import read_steal_ns

__all__ = [
    "NOT_PHASES",
    "PHASES",
    "STALL_EVENTS_PER_S",
    "STALL_NS",
    "LoopTrace",
    "Quantiles",
    "describe",
    "phase_breakdown",
    "read_runqueue_ns",
    "read_steal_ns",
    "warm_up",
]

#: What a realtime loop can be doing. ``wait``: asleep on its inbox (between timers);
#: ``spin``: the last :data:`~services.runtime.realtime.SPIN_NS` before a deadline;
#: ``deliveries``: a core handling messages; ``step``: a core's timer;
#: ``encode``: messages to bytes; ``put``: Zenoh puts (may block: congestion control);
#: ``stats``: ServiceStats and stall events; ``loop``: the loop's own bookkeeping.
PHASES: tuple[str, ...] = ("wait", "spin", "deliveries", "step", "encode", "put", "stats",
                           "loop")
WAIT, SPIN, DELIVERIES, STEP, ENCODE, PUT, STATS, LOOP = range(len(PHASES))

#: Stall-event values ending in ``_ns`` that are not a phase's wall time.
NOT_PHASES = frozenset({"lateness_ns", "gc_ns"})

#: A timer this late is a stall: it gets an event naming where the time went (ns).
STALL_NS = 2_000_000
#: At most this many stall events per service and stats interval (the rest counted):
#: a loop far behind must not add a put per late timer to its load.
STALL_EVENTS_PER_S = 5


def warm_up() -> None:
    """First-call costs paid before the clock runs, not in the loop: numpy's percentile
    (the links' statistics) imports ``numpy.ma`` on first use, measured 100-300 ms on a
    loaded 2-core machine, in one go, at a service's first ServiceStats."""
    np.percentile(np.array([0.0, 1.0]), [50.0, 99.0])
    Quantiles([1]).percentile(99)


def read_runqueue_ns() -> int | None:
    """Time the calling thread has spent ready on a run queue, not running (ns), from
    ``/proc/thread-self/schedstat``; None where the kernel does not provide it."""
    try:
        with open("/proc/thread-self/schedstat", encoding="ascii") as f:
            return int(f.read().split()[1])
    except (OSError, ValueError, IndexError):
        return None


class LoopTrace:
    """Wall and CPU time per phase of one loop thread (cumulative, ns)."""

    __slots__ = ("_c", "_gc_t", "_t", "callback_ns", "callbacks", "cpu", "gc_full", "gc_ns",
                 "phase", "wall")

    def __init__(self) -> None:
        self.wall = [0] * len(PHASES)
        self.cpu = [0] * len(PHASES)
        self.phase = LOOP
        self._t = time.monotonic_ns()
        self._c = time.thread_time_ns()
        #: Zenoh callbacks into this loop's inbox: count and wall time in them. They
        #: run on Zenoh's threads, holding the GIL the loop needs.
        self.callbacks = 0
        self.callback_ns = 0
        #: the garbage collector's pauses (any thread of the process: it stops them all)
        #: and its full (generation 2) collections
        self.gc_ns = 0
        self.gc_full = 0
        self._gc_t = 0

    def start(self) -> None:
        """Begin timing on the calling thread (the loop's), in ``loop``; time the GC."""
        self._t = time.monotonic_ns()
        self._c = time.thread_time_ns()
        self.phase = LOOP
        if self._on_gc not in gc.callbacks:
            gc.callbacks.append(self._on_gc)

    def stop(self) -> None:
        """Stop timing the GC (the loop is over)."""
        if self._on_gc in gc.callbacks:
            gc.callbacks.remove(self._on_gc)

    def _on_gc(self, phase: str, info: dict[str, int]) -> None:
        if phase == "start":
            self._gc_t = time.monotonic_ns()
        else:
            self.gc_ns += time.monotonic_ns() - self._gc_t
            if info.get("generation") == 2:
                self.gc_full += 1

    def switch(self, phase: int) -> int:
        """Enter ``phase``; returns the phase left (to switch back to)."""
        t = time.monotonic_ns()
        c = time.thread_time_ns()
        p = self.phase
        self.wall[p] += t - self._t
        self.cpu[p] += c - self._c
        self._t, self._c, self.phase = t, c, phase
        return p

    def snapshot(self) -> tuple[list[int], list[int]]:
        """Copies of the cumulative (wall, cpu) per phase, the current phase charged."""
        self.switch(self.phase)
        return list(self.wall), list(self.cpu)


def phase_breakdown(now: tuple[list[int], list[int]], then: tuple[list[int], list[int]],
                    prefix: str = "") -> dict[str, float]:
    """``{prefix}<phase>_ns`` (wall) and ``{prefix}<phase>_offcpu_ns`` (wall - CPU) of the
    span between two snapshots; phases with no time left out."""
    out: dict[str, float] = {}
    for i, name in enumerate(PHASES):
        wall = now[0][i] - then[0][i]
        if wall <= 0:
            continue
        out[f"{prefix}{name}_ns"] = float(wall)
        if i != WAIT:  # asleep is off CPU by design
            out[f"{prefix}{name}_offcpu_ns"] = float(max(0, wall - (now[1][i] - then[1][i])))
    return out


def describe(breakdown: dict[str, float], top: int = 3) -> str:
    """The largest phases of a :func:`phase_breakdown`, in words (ms)."""
    walls = sorted(((v, k[:-3]) for k, v in breakdown.items() if k.endswith("_ns")
                    and not k.endswith("_offcpu_ns") and k not in NOT_PHASES), reverse=True)
    parts = []
    for v, name in walls[:top]:
        off = breakdown.get(f"{name}_offcpu_ns")
        parts.append(f"{name} {v / 1e6:.1f} ms" + (f" ({off / 1e6:.1f} off CPU)"
                                                   if off is not None else ""))
    gc_ns = breakdown.get("gc_ns")
    return ", ".join(parts) + (f"; garbage collection {gc_ns / 1e6:.1f} ms of it" if gc_ns
                               else "")


#: Values below this are their own bucket (ns); above, 3 significant digits.
_EXACT = 1000
#: Buckets per decade above _EXACT (mantissas 100..999), decades kept (up to 10^13 ns).
_PER_DECADE, _DECADES = 900, 11
_N_BUCKETS = _EXACT + _PER_DECADE * _DECADES


def _bucket(v: int) -> int:
    """The bucket of ``v`` >= 0: exact below 1000, else truncated to 3 significant digits."""
    if v < _EXACT:
        return v if v > 0 else 0
    e = len(str(v)) - 3
    return min(_N_BUCKETS - 1, _EXACT + (e - 1) * _PER_DECADE + v // 10 ** e - 100)


def _bucket_value(i: int) -> int:
    if i < _EXACT:
        return i
    e, m = divmod(i - _EXACT, _PER_DECADE)
    return (m + 100) * 10 ** (e + 1)


class Quantiles:
    """A fixed histogram of integer samples >= 0 (ns; a negative one counts as 0): count,
    exact max, nearest-rank percentiles exact below 1 µs and to 3 significant digits
    (truncated) above. Adding is O(1); a percentile is one cumulative sum over the
    ~11,000 buckets in numpy (tens of µs), whatever the number of samples."""

    __slots__ = ("_counts", "max", "n")

    def __init__(self, samples: Iterable[int] = ()) -> None:
        self._counts = np.zeros(_N_BUCKETS, dtype=np.int64)
        self.n = 0
        self.max: int | None = None
        for v in samples:
            self.add(v)

    def add(self, v: int) -> None:
        self._counts[_bucket(v)] += 1
        self.n += 1
        if self.max is None or v > self.max:
            self.max = v

    def __len__(self) -> int:
        return self.n

    def percentile(self, q: float) -> float:
        """Nearest-rank percentile, as :func:`~services.runtime.host.percentile` (0 when
        empty)."""
        if not self.n:
            return 0.0
        rank = min(self.n - 1, max(0, round(q / 100.0 * (self.n - 1))))
        i = int(np.searchsorted(np.cumsum(self._counts), rank, side="right"))
        return float(_bucket_value(i))
