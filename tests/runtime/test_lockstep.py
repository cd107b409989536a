"""Lockstep over Zenoh with real subprocess hosts reproduces run_inprocess exactly."""

from __future__ import annotations

import contextlib
import os
import threading
import time
from typing import Any

import pytest

from protocol import TOPIC_TYPES, Topic, decode, encode
from services.runtime import ClockMaster, HostOptions, LockstepError, local_hosts, spec_of
from services.runtime.external import ExternalController
from services.runtime.zenoh_session import (
    ZenohOptions,
    any_port_endpoint,
    free_tcp_endpoint,
    open_session,
)
from tests.support.harness import Recorder, host_command, start_hosts
from tests.support.toy_rig import ENV, inprocess_streams, run_lockstep_rig, toy_kwargs
from tests.support.toycores import MS, toy_set

pytestmark = pytest.mark.integration


@pytest.mark.parametrize(("robot_ms", "sensor_ms", "until_ms", "passive"),
                         [(8, 50, 1000, False), (1, 4, 250, False),
                          (8, 50, 1000, True), (1, 4, 250, True)])
def test_lockstep_identical_to_inprocess(robot_ms: int, sensor_ms: int, until_ms: int,
                                         passive: bool) -> None:
    rig = f"ls{robot_ms}_{int(passive)}_{os.getpid()}"
    ref = inprocess_streams(rig, robot_ms, sensor_ms, until_ms * MS, passive)
    run = run_lockstep_rig(rig, robot_ms, sensor_ms, until_ms * MS,
                           expect={k: len(v) for k, v in ref.items()}, passive=passive)
    assert run.exit_codes == {n: 0 for n in run.exit_codes}
    assert set(run.streams) == set(ref)
    for k, msgs in ref.items():
        assert run.streams[k] == msgs, k  # same messages, same stamps, same order per key
    assert run.summary.final_ns == until_ms * MS
    # every participant reported its lockstep statistics at the end
    assert set(run.stats) == {"plant", "ft_sensor", "robot_server", "controller"}
    assert run.stats["robot_server"]["rounds"] > 0
    if passive:  # only the robot's timer and the sensor's samples activate anyone
        per_instant = run.summary.ticked / run.summary.instants
        assert per_instant < 3.0, per_instant  # ~4 without passive inputs
        assert run.stats["ft_sensor"]["rounds"] < run.stats["robot_server"]["rounds"]


@pytest.mark.parametrize(("robot_ms", "sensor_ms", "until_ms", "hosted"),
                         [(8, 50, 1000, ("plant", "ft_sensor", "robot_server")),
                          (1, 4, 250, ("plant", "ft_sensor", "robot_server")),
                          (8, 50, 600, ("plant",))])
def test_hosted_lockstep_identical_to_inprocess(robot_ms: int, sensor_ms: int, until_ms: int,
                                               hosted: tuple[str, ...]) -> None:
    """Cores beside the master (no hop for their rounds) give the same run, with far
    fewer ticks: only passes with a remote participant send one."""
    rig = f"host{robot_ms}_{len(hosted)}_{os.getpid()}"
    ref = inprocess_streams(rig, robot_ms, sensor_ms, until_ms * MS, passive=True)
    run = run_lockstep_rig(rig, robot_ms, sensor_ms, until_ms * MS,
                           expect={k: len(v) for k, v in ref.items()}, passive=True,
                           hosted=hosted)
    assert run.exit_codes == {n: 0 for n in run.exit_codes}
    assert set(run.exit_codes) == {"plant", "ft_sensor", "robot_server",
                                   "controller"} - set(hosted)
    assert set(run.streams) == set(ref)
    for k, msgs in ref.items():
        assert run.streams[k] == msgs, k
    assert run.summary.final_ns == until_ms * MS
    # local hosts report statistics too
    assert set(run.stats) == {"plant", "ft_sensor", "robot_server", "controller"}
    if len(hosted) == 3:
        # only instants where the controller has work cost a tick (+ round 0, stop)
        assert run.summary.ticks_sent <= run.stats["controller"]["rounds"] + 2
        assert run.summary.ticks_sent < run.summary.instants / 2


def test_local_participants_must_precede_remote_ones() -> None:
    cores = {c.name: c for c in toy_set()}
    with open_session(ZenohOptions(listen=(free_tcp_endpoint(),))) as s:
        local = local_hosts([cores["controller"]], s, lambda c: HostOptions(rig="order"))
        with pytest.raises(ValueError, match="must all come before"):
            ClockMaster(s, "order", [spec_of(cores["plant"])], 10 * MS, local=local)


def _start_rig(rig: str, ep: str, extra: dict[str, list[str]] | None = None,
               runtime: dict[str, str] | None = None) -> dict[str, list[str]]:
    return {c.name: host_command("tests.support.toycores:make",
                                 {"service": c.name, **toy_kwargs(c.name, 8, 50)}, rig,
                                 (runtime or {}).get(c.name, "lockstep"),
                                 ZenohOptions(connect=(ep,), listen=(any_port_endpoint(),)),
                                 (extra or {}).get(c.name, []))
            for c in toy_set()}


def test_killed_participant_fails_the_master_loudly() -> None:
    rig = f"kill{os.getpid()}"
    ep = free_tcp_endpoint()
    cores = toy_set()
    with open_session(ZenohOptions(listen=(ep,))) as s, \
            start_hosts(_start_rig(rig, ep), env=ENV) as procs:
        rec = Recorder(s, rig)
        master = ClockMaster(s, rig, [spec_of(c) for c in cores], 3600 * 10**9,
                             round_timeout_s=30.0)
        # kill the sensor once the run is under way (after its first samples)
        import threading

        def killer() -> None:
            rec.wait_counts({f"forcehil/{rig}/ft/wrench": 3}, 30.0)
            procs["ft_sensor"].proc.kill()

        th = threading.Thread(target=killer)
        th.start()
        t0 = time.monotonic()
        with pytest.raises(LockstepError, match="ft_sensor disappeared"):
            master.run()
        th.join(30)
        # liveliness loss, not the 30 s round timeout, ended it
        assert time.monotonic() - t0 < 25.0
        # the event may reach the recorder's callback after run() returned: bounded wait
        rec.wait_counts({f"forcehil/{rig}/events": 1}, 10.0)
        failed = [m for m in rec.data().get(f"forcehil/{rig}/events", [])
                  if getattr(m, "kind", "") == "run_failed"]
        assert failed and "ft_sensor" in failed[0].detail  # type: ignore[attr-defined]
        rec.close()


def test_external_controller_gets_the_builtin_instants() -> None:
    # The emulated toy hardware beside the master, the controller outside it: a plain
    # Zenoh session answering each sample (one subscriber, in arrival order, with
    # now = the message's stamp) behind an ExternalController stand-in gives the
    # in-process recording of the built-in toy controller.
    rig = f"ext{os.getpid()}"
    ep = free_tcp_endpoint()
    until = 500 * MS
    ref = inprocess_streams(rig, 8, 50, until)
    hw = [c for c in toy_set() if c.name != "controller"]
    law = next(c for c in toy_set() if c.name == "controller")
    with open_session(ZenohOptions(listen=(ep,))) as s, \
            open_session(ZenohOptions(connect=(ep,))) as ctl:
        rec = Recorder(s, rig)
        pub = ctl.declare_publisher(f"forcehil/{rig}/robot/command")

        pinged = threading.Event()

        def answer(sample: Any) -> None:
            k = str(sample.key_expr).split("/", 2)[2]
            if k == "probe/ping":
                pinged.set()
            if k in (Topic.WRENCH.value, Topic.ROBOT_STATE.value):
                m = decode(sample.payload.to_bytes(), TOPIC_TYPES[Topic(k)])
                for ob in law.on_message(Topic(k), m, m.stamp_ns):
                    pub.put(encode(ob.message))

        sub = ctl.declare_subscriber(f"forcehil/{rig}/*/*", answer)
        local = local_hosts(hw, s, lambda c: HostOptions(rig=rig, wait_timeout_s=20.0))
        robot = next(h for h in local if h.spec.name == "robot_server")
        ext = ExternalController(s, rig, spec_of(law),
                                 robot.proxied_by("controller", Topic.COMMAND), timeout_s=20.0)
        with contextlib.ExitStack() as stack:
            for lp in (*local, ext):
                stack.enter_context(lp)  # type: ignore[arg-type]
            # Two sessions learn each other's subscribers asynchronously: until they
            # have, the t=0 sample (or its reply) is dropped and the master waits 20 s
            # for a reply (failed 3 of 8 loops at load ~9). Wait for both directions.
            # (Matching status cannot tell: each session matches its own subscribers.)
            # A ping each way, declared after the subscribers that matter: declarations
            # travel in order, so a delivered ping means those are known too.
            pong = threading.Event()
            pong_sub = s.declare_subscriber(f"forcehil/{rig}/probe/pong", lambda _s: pong.set())
            deadline = time.monotonic() + 20.0
            while not (pinged.is_set() and pong.is_set()):
                assert time.monotonic() < deadline, "the two sessions never met"
                s.put(f"forcehil/{rig}/probe/ping", b"")
                ctl.put(f"forcehil/{rig}/probe/pong", b"")
                time.sleep(0.01)
            pong_sub.undeclare()
            ClockMaster(s, rig, [], until, local=[*local, ext]).run()
        n_cmd = len(ref[f"forcehil/{rig}/robot/command"])
        assert rec.wait_counts({f"forcehil/{rig}/robot/command": n_cmd}, 20.0)
        got = rec.data()
        sub.undeclare()
        rec.close()
    for k in ref:
        if "/clock/" in k or "/stats/" in k:
            continue
        assert got[k] == ref[k], k
