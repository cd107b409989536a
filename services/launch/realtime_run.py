"""The realtime part of a networked run: the rig's Zenoh ids, the run itself, and what
the launcher does after a service died (:mod:`services.launch.networked` drives it)."""

from __future__ import annotations

import contextlib
import subprocess
import time
from collections.abc import Sequence
from dataclasses import asdict
from typing import Any, Protocol

import zenoh

from services.config.scenario import Scenario
from services.core import EMULATOR_CORES, EMULATOR_PROCESS
from services.launch.children import ServiceProcess, group_schedstat
from services.launch.control import publish_start, publish_stop, wait_recorder_quiet
from services.launch.errors import RunFailed
from services.launch.progress import Progress
from services.launch.topology import NetworkOptions
from services.runtime import machine_probe
from services.runtime.zenoh_session import LivelinessWatcher, new_zid


class _Rig(Protocol):
    """What of the networked run (``networked._Rig``) the realtime part uses."""

    s: Scenario
    names: list[str]
    external: bool
    procs: list[ServiceProcess]
    session: zenoh.Session
    watcher: LivelinessWatcher
    progress: Progress
    machine: dict[str, Any] | None
    controller_sched: dict[str, float] | None

    def wait_alive(self, names: Sequence[str], timeout_s: float) -> bool: ...
    def check_children(self) -> None: ...
    def recorder_sees(self, want: Sequence[str]) -> None: ...
    def recorder(self) -> ServiceProcess | None: ...

__all__ = ["rig_zids", "run"]


def rig_zids(runtime: str, net: NetworkOptions, shared: bool) -> dict[str, str]:
    """Realtime, default topology: a Zenoh id per rig process (the recorder and the
    emulated hardware); puts toward them block, toward others (a controller) drop
    (zenoh_session.rig_qos). None with the user's own topology: through a router the
    egress face is the router's, not the recorder's."""
    if runtime != "realtime" or net.connect or net.mode in ("client", "router"):
        return {}
    rig_procs = ["recorder", *([EMULATOR_PROCESS] if shared else EMULATOR_CORES)]
    return {n: new_zid() for n in rig_procs}


def run(rig: _Rig) -> None:
    """Realtime: wait until every service is live and seen, start, watch for deaths
    until the run's end, then let the hosts flush; :class:`RunFailed` on a death."""
    names = [*rig.names, "recorder"] + (["controller"] if rig.external else [])
    if not rig.wait_alive(names, 120.0):
        rig.check_children()
        missing = sorted(set(names) - rig.watcher.alive())
        raise RunFailed(f"services {missing} not alive within 120 s")
    rig.recorder_sees([n for n in names if n != "recorder"])
    # What the machine allows meanwhile, measured beside the rig (the run's warnings).
    probe = machine_probe.start_beside(rig.s.duration_s)
    ctl = next((p for p in rig.procs if p.name == "controller"), None) \
        if rig.external else None
    ctl0 = group_schedstat(ctl.popen.pid) if ctl is not None else None
    t0 = publish_start(rig.session, rig.s)
    end = t0 + rig.s.duration_ns
    death: str | None = None
    while time.monotonic_ns() < end and death is None:  # bounded by the run's end
        time.sleep(0.05)
        rig.progress.show()
        try:
            rig.check_children()
        except RunFailed as exc:
            death = str(exc)
        # Hosts end themselves at until_ns; only an earlier loss is a death.
        lost = [n for n in names if n not in rig.watcher.alive()]
        if death is None and lost and time.monotonic_ns() < end - 200_000_000:
            death = f"service {', '.join(lost)} died during the run"
    if ctl is not None and ctl0 is not None:
        ctl1 = group_schedstat(ctl.popen.pid)
        if ctl1 is not None:  # what the swapped controller got from the OS meanwhile
            rig.controller_sched = {
                "cpu_s": (ctl1[0] - ctl0[0]) / 1e9, "runqueue_s": (ctl1[1] - ctl0[1]) / 1e9,
                "span_s": rig.s.duration_s}
    result = machine_probe.collect(probe)
    rig.machine = asdict(result) if result is not None else None
    if death is not None:
        _hold_after_death(rig, end)
        raise RunFailed(death)
    # Hosts stop themselves at until_ns; give them a moment to flush stats.
    for p in rig.procs:
        if p.name not in ("recorder", "controller"):
            with contextlib.suppress(subprocess.TimeoutExpired):
                p.popen.wait(timeout=5.0)


def _hold_after_death(rig: _Rig, end_ns: int) -> None:
    """Realtime, after a service died: keep the rest of the rig running (bounded).

    Tearing everything down at once would hide what the robot does about the
    loss: the robot server's watchdog (at most ``max_watchdog_ms``) and stop
    ramp need real time to act, and the recorder to capture it. So the
    survivors run on for the longest watchdog plus a margin (never past the
    run's end), then the recorder is asked to close the file cleanly (footer)
    before the run fails.
    """
    grace_ns = round(rig.s.robot.server.max_watchdog_ms * 1e6) + 500_000_000
    until = min(time.monotonic_ns() + grace_ns, end_ns)
    while time.monotonic_ns() < until:  # bounded by `until`
        time.sleep(0.05)
    rec = rig.recorder()
    if rec is None or not rec.alive():
        return
    wait_recorder_quiet(rig.session, rig.s, timeout_s=3.0)
    publish_stop(rig.session, rig.s)
    with contextlib.suppress(subprocess.TimeoutExpired):
        rec.popen.wait(timeout=10.0)
