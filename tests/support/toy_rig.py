"""Helpers to run the toy rig over Zenoh (tests and benchmark)."""

from __future__ import annotations

import contextlib
import os
from collections.abc import Sequence
from dataclasses import dataclass

from protocol import Message
from services.runtime import ClockMaster, HostOptions, LockstepSummary, local_hosts, spec_of
from services.runtime.inprocess import run_inprocess
from services.runtime.zenoh_session import (
    ZenohOptions,
    any_port_endpoint,
    free_tcp_endpoint,
    open_session,
)
from tests.support.harness import Recorder, host_command, start_hosts
from tests.support.toycores import MS, toy_set

__all__ = ["LockstepRun", "inprocess_streams", "run_lockstep_rig", "toy_kwargs"]

#: The repository root: the hosts import ``tests.support.toycores`` from it.
ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
ENV = {"PYTHONPATH": ROOT + os.pathsep + os.environ.get("PYTHONPATH", "")}


def toy_kwargs(name: str, robot_ms: int, sensor_ms: int,
               passive: bool = False) -> dict[str, object]:
    table: dict[str, dict[str, object]] = {"plant": {}, "ft_sensor": {"period_ns": sensor_ms * MS},
            "robot_server": {"period_ns": robot_ms * MS}, "controller": {}}
    return {**table[name], **({"passive": True} if passive else {})}


def inprocess_streams(rig: str, robot_ms: int, sensor_ms: int,
                      until_ns: int, passive: bool = False) -> dict[str, list[Message]]:
    out: dict[str, list[Message]] = {}
    run_inprocess(toy_set(robot_ms, sensor_ms, passive=passive), until_ns,
                  lambda k, m, b: out.setdefault(k, []).append(m), rig=rig)
    return out


@dataclass
class LockstepRun:
    summary: LockstepSummary
    streams: dict[str, list[Message]]
    stats: dict[str, dict[str, float]]
    exit_codes: dict[str, int]


def run_lockstep_rig(rig: str, robot_ms: int, sensor_ms: int, until_ns: int,
                     expect: dict[str, int] | None = None,
                     participants: Sequence[str] = ("plant", "ft_sensor", "robot_server",
                                                    "controller"),
                     passive: bool = False, hosted: Sequence[str] = ()) -> LockstepRun:
    """Start one host subprocess per toy core, run a master here, record everything.

    passive: the cores declare ``toycores.PASSIVE`` (the master learns it from the
    hosts in round 0: the specs given here leave it empty).
    hosted: these cores run beside the master as ``LocalHost`` s, not as processes.
    """
    ep = free_tcp_endpoint()
    cores = [c for c in toy_set(robot_ms, sensor_ms) if c.name in participants]
    remote = [c for c in cores if c.name not in hosted]
    local_cores = [c for c in toy_set(robot_ms, sensor_ms, passive=passive)
                   if c.name in participants and c.name in hosted]
    cmds = {c.name: host_command("tests.support.toycores:make",
                                 {"service": c.name,
                                  **toy_kwargs(c.name, robot_ms, sensor_ms, passive)},
                                 rig, "lockstep",
                                 ZenohOptions(connect=(ep,), listen=(any_port_endpoint(),)))
            for c in remote}
    with open_session(ZenohOptions(listen=(ep,))) as s:
        rec = Recorder(s, rig)
        local = local_hosts(local_cores, s,
                            lambda c: HostOptions(rig=rig, wait_timeout_s=20.0))
        try:
            with start_hosts(cmds, env=ENV) as procs, contextlib.ExitStack() as stack:
                for lh in local:
                    stack.enter_context(lh)
                summ = ClockMaster(s, rig, [spec_of(c) for c in remote], until_ns,
                                   round_timeout_s=20.0, local=local).run()
                if expect is not None:
                    rec.wait_counts(expect, 20.0)
                codes = {n: p.proc.wait(20) for n, p in procs.items()}
            stats = {k.rsplit("/", 1)[1]: v[-1].values  # type: ignore[attr-defined]
                     for k, v in rec.by_key.items() if "/stats/" in k}
            return LockstepRun(summ, rec.data(), stats, codes)
        finally:
            rec.close()
