"""Hosted lockstep with the built-in controller: what the launcher builds for it.

The emulated hardware runs on the in-process loop in this process
(:class:`~services.runtime.hosted.HostedMaster`), the built-in controller in its
own process behind a :class:`~services.runtime.hosted.RemoteController`, and the
recording is made here (:mod:`services.recorder.beside`). A swapped controller and
``--recorder-process`` keep the clock master with its local participants
(:mod:`services.runtime.local_host`).
"""

from __future__ import annotations

from typing import Any, Protocol

import zenoh

from services.assembly import build_core
from services.config.scenario import Scenario
from services.controller.core import ControllerCore
from services.core import EMULATOR_CORES, SERVICE_ORDER
from services.launch.progress import Progress
from services.recorder.beside import BesideRecording, fan_out
from services.recorder.decided import DecidedRule, DecidedWatch
from services.runtime.hosted import HostedMaster, RemoteController
from services.runtime.participants import spec_of

__all__ = ["hosted_master"]


class _Rig(Protocol):
    """What of the networked run (``networked._Rig``) a hosted run uses."""

    s: Scenario
    session: zenoh.Session
    beside: BesideRecording | None
    decided: DecidedRule | None
    watch: DecidedWatch | None
    progress: Progress

    def controller_alive(self) -> bool: ...


def hosted_master(rig: _Rig) -> tuple[HostedMaster, list[Any]]:
    """The driver, and what to enter around its run (the controller's stand-in)."""
    s = rig.s
    bes = rig.beside
    assert bes is not None, "a hosted run records beside the master"
    cores = [build_core(n, s, "lockstep") for n in EMULATOR_CORES]
    if rig.decided is not None:
        rig.watch = DecidedWatch(rig.decided, bes.sink)
    record = fan_out(rig.watch or bes.sink, rig.progress.see if rig.progress.enabled else None)
    ctl = RemoteController(rig.session, s.rig, spec_of(ControllerCore),
                           [n for n in SERVICE_ORDER if n in (*EMULATOR_CORES, "controller")],
                           start_timeout_s=120.0, record=record, tap=bes.tap,
                           alive=rig.controller_alive)
    master = HostedMaster(rig.session, s.rig, cores, ctl, s.duration_ns, record=record,
                          stop=rig.watch.decided if rig.watch is not None else None,
                          start_timeout_s=120.0)
    return master, [ctl]
