"""What real rigs do to keep their clock: ``SCHED_FIFO``, ``mlockall``, CPU affinity.

A realtime service process asks for them at start, each where the OS permits it,
and falls back to the default scheduler otherwise; :func:`apply_policy` returns one
line saying what it got, which the service prints to its log.

Priorities follow the data flow of a rig, the ones that stamp time highest: the
F/T sensor and the robot server sample and command on their grids, the
controller answers them, the plant steps between them, the recorder only
listens. They stay below the kernel's own threads (50 is the default of threaded
IRQs) and well under 99. The kernel's RT throttling
(``/proc/sys/kernel/sched_rt_runtime_us``, 95 % of each second by default) keeps
a spinning FIFO process from starving the rest of the machine.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
from dataclasses import dataclass

__all__ = [
    "DEFAULT_PRIORITIES",
    "MIN_CPUS_FOR_FIFO",
    "RealtimePolicy",
    "apply_policy",
    "apply_to_process",
    "policy_for",
]

#: SCHED_FIFO priority per service (1..99; higher runs first).
DEFAULT_PRIORITIES: dict[str, int] = {
    "ft_sensor": 45, "robot_server": 45, "emulator": 45, "controller": 40, "plant": 35,
    "recorder": 20, "clock": 20,
}
_MCL_CURRENT, _MCL_FUTURE = 1, 2
ENV_DISABLE = "FORCEHIL_NO_RT"
ENV_FORCE = "FORCEHIL_RT"
#: SCHED_FIFO by default only with more CPUs than this: on two cores, five FIFO
#: processes that spin before their deadlines starve everything else of the rig
#: (measured: a SCHED_OTHER publisher beside a realtime default rig fell 1 s behind,
#: and veth hops between namespaces went from < 20 ms to 30-40 ms at the median).
MIN_CPUS_FOR_FIFO = 2


@dataclass(frozen=True)
class RealtimePolicy:
    """What a realtime service asks of the OS.

    priority: SCHED_FIFO priority (1-99), None for the default scheduler.
    lock_memory: ``mlockall(MCL_CURRENT | MCL_FUTURE)``: no page fault on the loop.
    cpus: CPUs the process may run on, None for all.
    """

    priority: int | None = None
    lock_memory: bool = False
    cpus: tuple[int, ...] | None = None

    def __post_init__(self) -> None:
        if self.priority is not None and not 1 <= self.priority <= 99:
            raise ValueError(f"priority: {self.priority} must be in 1..99 or None")
        if self.cpus is not None and (not self.cpus or any(c < 0 for c in self.cpus)):
            raise ValueError(f"cpus: {self.cpus} must be CPU numbers >= 0, or None")


def policy_for(service: str, env: dict[str, str] | None = None,
               cpu_count: int | None = None) -> RealtimePolicy:
    """The policy of ``service``: on a machine with more than :data:`MIN_CPUS_FOR_FIFO`
    CPUs, FIFO at its priority, memory locked, and all CPUs but the first for the
    time-stamping services (the first keeps the launcher and the OS); none on two.
    ``FORCEHIL_RT=1`` asks for FIFO on any machine, ``FORCEHIL_NO_RT=1`` for nothing."""
    e = os.environ if env is None else env
    if e.get(ENV_DISABLE, "") not in ("", "0"):
        return RealtimePolicy()
    n = cpu_count if cpu_count is not None else (os.cpu_count() or 1)
    forced = e.get(ENV_FORCE, "") not in ("", "0")
    fifo = forced or n > MIN_CPUS_FOR_FIFO
    timestamping = service in ("ft_sensor", "robot_server", "emulator")
    cpus = tuple(range(1, n)) if n > 2 and timestamping else None
    # mlockall goes with FIFO: on two CPUs locking every page of five PyBullet and
    # pinocchio processes made a 4 s realtime run miss its command watchdog (flaky).
    return RealtimePolicy(priority=DEFAULT_PRIORITIES.get(service, 30) if fifo else None,
                          lock_memory=fifo, cpus=cpus)


def apply_policy(policy: RealtimePolicy) -> str:
    """Ask for ``policy`` for this process; one line saying what was granted and what fell
    back, and why. Never raises for a refusal: the run goes on with the default."""
    got: list[str] = []
    if policy == RealtimePolicy() and os.environ.get(ENV_DISABLE, "") in ("", "0"):
        return (f"realtime policy: default scheduler, memory not locked (SCHED_FIFO and "
                f"mlockall only with more than {MIN_CPUS_FOR_FIFO} CPUs, or {ENV_FORCE}=1)")
    if policy.priority is not None:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(policy.priority))
            got.append(f"SCHED_FIFO {policy.priority}")
        except (PermissionError, OSError, AttributeError) as exc:
            got.append(f"default scheduler (SCHED_FIFO refused: {exc})")
    if policy.lock_memory:
        libc_name = ctypes.util.find_library("c")
        try:
            libc = ctypes.CDLL(libc_name or "libc.so.6", use_errno=True)
            if libc.mlockall(_MCL_CURRENT | _MCL_FUTURE) != 0:
                raise OSError(ctypes.get_errno(), os.strerror(ctypes.get_errno()))
            got.append("memory locked")
        except OSError as exc:
            got.append(f"memory not locked (mlockall refused: {exc})")
    if policy.cpus is not None:
        try:
            os.sched_setaffinity(0, policy.cpus)
            got.append(f"CPUs {list(policy.cpus)}")
        except (PermissionError, OSError, AttributeError) as exc:
            got.append(f"all CPUs (affinity refused: {exc})")
    return "realtime policy: " + (", ".join(got) if got else "none asked (FORCEHIL_NO_RT)")


def apply_to_process(pid: int, policy: RealtimePolicy) -> str:
    """SCHED_FIFO at ``policy.priority`` for every thread of process ``pid`` that exists now
    (threads it creates later inherit it from their creator): for a swapped controller,
    which the launcher starts and cannot ask to call :func:`apply_policy` itself. One line
    saying what was granted; never raises for a refusal."""
    if policy.priority is None:
        return "default scheduler (no SCHED_FIFO asked for)"
    try:
        tids = [int(t) for t in os.listdir(f"/proc/{pid}/task")]
    except OSError as exc:
        return f"default scheduler (process {pid} not found: {exc})"
    try:
        for tid in tids:
            os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(policy.priority))
    except (PermissionError, OSError, AttributeError) as exc:
        return f"default scheduler (SCHED_FIFO refused: {exc})"
    return f"SCHED_FIFO {policy.priority}"
