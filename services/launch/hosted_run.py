"""Hosted lockstep: what the launcher builds for it.

The emulated hardware runs on the in-process loop in this process
(:class:`~services.runtime.hosted.HostedMaster`); the controller in its own process
behind a stand-in: the built-in one's lockstep host behind a
:class:`~services.runtime.hosted.RemoteController`, a swapped one behind a
:class:`~services.runtime.hosted_swapped.SwappedController`; the recording is made
here (:mod:`services.recorder.beside`). ``--recorder-process`` keeps the clock master
with its local participants (:mod:`services.runtime.local_host`).
"""

from __future__ import annotations

from typing import Any, Protocol

import zenoh

from protocol import Topic
from services.assembly import build_core
from services.config.scenario import Scenario
from services.controller.core import ControllerCore
from services.core import EMULATOR_CORES, SERVICE_ORDER
from services.launch.progress import Progress
from services.recorder.beside import BesideRecording, fan_out
from services.recorder.decided import DecidedRule, DecidedWatch
from services.runtime.host import DEFAULT_WAIT_TIMEOUT_S
from services.runtime.hosted import ControllerStandIn, HostedMaster, RemoteController
from services.runtime.hosted_swapped import SwappedController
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
    external: bool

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
    ctl: ControllerStandIn
    if rig.external:
        robot = next(c for c in cores if Topic.COMMAND in c.inputs)
        ctl = SwappedController(rig.session, s.rig, spec_of(ControllerCore), robot.name,
                                timeout_s=DEFAULT_WAIT_TIMEOUT_S, alive=rig.controller_alive,
                                tap=bes.tap)
    else:
        ctl = RemoteController(rig.session, s.rig, spec_of(ControllerCore),
                               [n for n in SERVICE_ORDER if n in (*EMULATOR_CORES, "controller")],
                               start_timeout_s=120.0, record=record, tap=bes.tap,
                               alive=rig.controller_alive)
    master = HostedMaster(rig.session, s.rig, cores, ctl, s.duration_ns, record=record,
                          stop=rig.watch.decided if rig.watch is not None else None,
                          start_timeout_s=120.0)
    return master, [ctl]
