"""Service host: invalid payloads never reach a core; realtime smoke with period stats."""

from __future__ import annotations

import os
import threading
import time

import pytest

from protocol import ClockTick, Topic, VelocityCommand, encode, key
from services.runtime import HostOptions
from services.runtime.realtime import START_T0_KEY, START_UNTIL_KEY
from services.runtime.service import make_host
from services.runtime.zenoh_session import (
    LivelinessWatcher,
    ZenohOptions,
    any_port_endpoint,
    free_tcp_endpoint,
    open_session,
)
from tests.support.harness import Recorder, host_command, start_hosts
from tests.support.toy_rig import ENV, toy_kwargs
from tests.support.toycores import MS, ToyRobot, toy_set


def test_invalid_payload_counted_core_untouched() -> None:
    rig = f"inv{os.getpid()}"
    ep = free_tcp_endpoint()
    core = ToyRobot(period_ns=10**12)  # its timer stays out of the way
    with open_session(ZenohOptions(listen=(ep,))) as hs, \
            open_session(ZenohOptions(connect=(ep,), listen=(any_port_endpoint(),))) as ps:
        rec = Recorder(ps, rig)
        host = make_host(core, hs, HostOptions(rig=rig, runtime="realtime"))
        th = threading.Thread(target=host.run)
        th.start()
        try:
            pub = ps.declare_publisher(key(rig, Topic.COMMAND))
            # the host announces itself once subscribed (matching would be true at
            # once here: the recorder in this session matches too)
            with LivelinessWatcher(ps, rig) as w:
                assert w.wait_for(["robot_server"], 10.0)
            bad = [b"\x00garbage", encode(VelocityCommand(
                seq=0, stamp_ns=0, source="controller", twist=(0.0,) * 6, accel_m_s2=1.0,
                watchdog_ns=1))[:-3], b""]
            for b in bad:
                pub.put(b)
            good = VelocityCommand(seq=1, stamp_ns=0, source="controller",
                                   twist=(0, 0, 0.25, 0, 0, 0), accel_m_s2=1.0,
                                   watchdog_ns=1000)
            pub.put(encode(good))
            evk = key(rig, Topic.EVENTS)
            ok = rec.wait_counts({evk: 1}, 10.0)
            assert ok, (host.invalid_count, core.rejected, list(rec.by_key))
            t_end = time.monotonic() + 10
            while core.last_cmd_seq != 1 and time.monotonic() < t_end:
                time.sleep(0.005)
        finally:
            host.request_stop()
            th.join(10)
        assert host.invalid_count == 3
        assert core.rejected["robot/command"] == 3
        assert core.cmd == 0.25 and core.last_cmd_seq == 1  # only the valid one arrived
        ev = rec.data()[key(rig, Topic.EVENTS)][0]
        assert ev.kind == "rejected_message"  # type: ignore[attr-defined]
        rec.close()


@pytest.mark.integration
def test_realtime_smoke_reports_period_stats() -> None:
    rig = f"rt{os.getpid()}"
    ep = free_tcp_endpoint()
    until = 2_000 * MS
    # No fixed start instant (a t0 1 s ahead was passed before the hosts had started,
    # and on a loaded machine they came up after t0 + until and ran nothing): the
    # hosts wait for a start tick, sent once all four are alive, as the launcher does.
    cmds = {c.name: host_command("tests.support.toycores:make",
                                 {"service": c.name, **toy_kwargs(c.name, 8, 50)}, rig,
                                 "realtime",
                                 ZenohOptions(connect=(ep,), listen=(any_port_endpoint(),)))
            for c in toy_set()}
    with open_session(ZenohOptions(listen=(ep,))) as s, LivelinessWatcher(s, rig) as w:
        rec = Recorder(s, rig)
        with start_hosts(cmds, env=ENV) as procs:
            assert w.wait_for(list(cmds), 60.0), w.alive()
            t0 = time.monotonic_ns() + 200 * MS
            s.put(key(rig, Topic.CLOCK_TICK), encode(ClockTick(
                seq=0, stamp_ns=0, source="test", round=0, time_ns=0,
                manifest={START_T0_KEY: t0, START_UNTIL_KEY: until})))
            codes = {n: p.proc.wait(30) for n, p in procs.items()}
        assert codes == {n: 0 for n in codes}
        data = rec.data()
        stats = {k.rsplit("/", 1)[1]: v[-1].values  # type: ignore[attr-defined]
                 for k, v in rec.by_key.items() if "/stats/" in k}
        rec.close()
    assert len(data.get(key(rig, Topic.TRUTH), [])) > 100, {k: len(v) for k, v in data.items()}
    assert data.get(key(rig, Topic.COMMAND))  # the controller answered samples
    for name in ("plant", "robot_server"):
        st = stats[name]
        print(name, {k: v for k, v in st.items() if k.startswith(("period", "lateness"))})
        assert st["period_p50_ns"] > 0
