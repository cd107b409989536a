"""The child side of a networked run: one service core in this process.

``forcehil service NAME`` (and each container of the compose file) ends here:
build the core of the scenario, open a session, host it in the runtime asked
for, and stop cleanly on SIGTERM / SIGINT.
"""

from __future__ import annotations

import signal
import sys
from collections.abc import Callable
from typing import Literal

import zenoh

from services.config.scenario import Scenario
from services.core import EMULATOR_CORES, EMULATOR_PROCESS, ServiceCore
from services.runtime.host import DEFAULT_WAIT_TIMEOUT_S, HostOptions, ServiceHost
from services.runtime.lockstep_host import LockstepHost
from services.runtime.realtime import RealtimeHost
from services.runtime.realtime_group import RealtimeGroup
from services.runtime.rtpolicy import apply_policy, policy_for
from services.runtime.zenoh_session import ZenohOptions, open_session

__all__ = ["check_service", "make_host", "on_stop_signals", "run_core"]


def make_host(core: ServiceCore, session: zenoh.Session, options: HostOptions) -> ServiceHost:
    """The host of ``options.runtime`` for ``core``."""
    if options.runtime == "lockstep":
        return LockstepHost(core, session, options)
    return RealtimeHost(core, session, options)


def on_stop_signals(stop: Callable[[], None]) -> None:
    """Call ``stop`` on SIGTERM and SIGINT (the launcher stops children by SIGTERM)."""
    def handler(signum: int, frame: object) -> None:
        stop()

    signal.signal(signal.SIGTERM, handler)
    signal.signal(signal.SIGINT, handler)


def check_service(name: str, runtime: str) -> None:
    """Raise ``ValueError`` (one line) when service ``name`` cannot run in ``runtime``."""
    if name == EMULATOR_PROCESS and runtime != "realtime":
        raise ValueError(f"service {EMULATOR_PROCESS}: realtime only (lockstep hosts the "
                         "emulated hardware beside its clock master: forcehil run --runtime "
                         "lockstep)")


def run_core(name: str, s: Scenario, runtime: Literal["lockstep", "realtime"],
             zenoh_options: ZenohOptions, *, t0_ns: int | None = None,
             wait_timeout_s: float = DEFAULT_WAIT_TIMEOUT_S) -> int:
    """Host core ``name`` of ``s`` until the run ends; returns the exit status.

    Realtime without ``t0_ns`` waits for the supervisor's start tick, which
    carries the rig's time 0. ``name`` :data:`~services.core.EMULATOR_PROCESS`
    (realtime only) hosts the plant, sensor and robot server together in a
    :class:`~services.runtime.realtime_group.RealtimeGroup`.
    """
    # Imported here, not at the top: building a core loads pinocchio or PyBullet
    # (seconds on a cold machine), and the recorder process and the tests' toy hosts
    # use this module's light helpers without any core of a scenario.
    from services.assembly import build_core

    check_service(name, runtime)
    cores = [build_core(n, s, runtime)
             for n in (EMULATOR_CORES if name == EMULATOR_PROCESS else (name,))]
    opts = HostOptions(
        rig=s.rig,
        runtime=runtime,
        wait_timeout_s=wait_timeout_s,
        t0_ns=t0_ns,
        until_ns=s.duration_ns if runtime == "realtime" else None,
        wait_start=runtime == "realtime" and t0_ns is None,
    )
    if runtime == "realtime":
        # Before the session opens: its threads inherit the scheduling policy.
        print(apply_policy(policy_for(name)), file=sys.stderr, flush=True)
    with open_session(zenoh_options) as session:
        host: ServiceHost | RealtimeGroup
        if name == EMULATOR_PROCESS:
            host = RealtimeGroup(cores, session, opts)
        else:
            host = make_host(cores[0], session, opts)
        on_stop_signals(host.request_stop)
        return host.run()
