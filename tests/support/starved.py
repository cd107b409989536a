"""How much of the machine the hypervisor took: the one cause of a failed realtime test
that is outside the rig and outside the test.

A realtime test's evidence rests on wall-clock timing. On a shared host the hypervisor
can take a third of the CPUs for other guests (CI has seen 21-34 %), and then a rig that
keeps its deadlines on this machine's own cores falls seconds behind. ``tests/conftest.py``
reruns a ``realtime``-marked test whose failed attempt ran on such a machine; this module
measures it, from ``/proc/stat``'s steal column (Linux).
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass
from pathlib import Path

__all__ = ["STARVED_STEAL", "CpuTimes", "cpu_times", "steal_between", "wait_for_quiet"]

#: A test attempt that ran with more of the CPUs stolen than this is not evidence
#: against the rig: a quiet machine shows about 1 %.
STARVED_STEAL = 0.10
#: Before a rerun the machine is given this long to go quiet (below half the threshold);
#: FORCEHIL_QUIET_WAIT_S overrides it (0: one window).
QUIET_WAIT_S = float(os.environ.get("FORCEHIL_QUIET_WAIT_S", "30"))


@dataclass(frozen=True)
class CpuTimes:
    """The machine's summed CPU time counters (USER_HZ ticks) at one instant."""

    total: int
    steal: int


def cpu_times(stat: Path = Path("/proc/stat")) -> CpuTimes | None:
    """The first ``cpu`` line of ``/proc/stat``; None where there is none (not Linux)."""
    try:
        line = stat.read_text().splitlines()[0]
    except (OSError, IndexError):
        return None
    fields = line.split()
    if not fields or fields[0] != "cpu" or len(fields) < 9:
        return None
    # user nice system idle iowait irq softirq steal [guest guest_nice]: guest time is
    # already counted in user, so the first eight are the whole.
    ticks = [int(x) for x in fields[1:9]]
    return CpuTimes(total=sum(ticks), steal=ticks[7])


#: Fewer CPU ticks than this between two readings (one second of one CPU at USER_HZ
#: 100) and the fraction is a handful of ticks' noise: a short attempt is not judged by it.
MIN_TICKS = 100


def steal_between(a: CpuTimes | None, b: CpuTimes | None) -> float:
    """The fraction of CPU time the hypervisor took between two readings (0 if unknown
    or too short to tell)."""
    if a is None or b is None or b.total - a.total < MIN_TICKS:
        return 0.0
    return (b.steal - a.steal) / (b.total - a.total)


def wait_for_quiet(max_s: float = QUIET_WAIT_S, window_s: float = 1.0) -> float:
    """Wait until one ``window_s`` window shows steal below half of ``STARVED_STEAL``,
    or ``max_s`` has passed; the last window's steal fraction."""
    deadline = time.monotonic() + max_s
    steal = 0.0
    while True:
        a = cpu_times()
        time.sleep(window_s)
        steal = steal_between(a, cpu_times())
        if steal < STARVED_STEAL / 2 or time.monotonic() >= deadline:
            return steal
