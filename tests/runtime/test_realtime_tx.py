"""A realtime loop's puts go through the session's sender thread (issue 27).

Unit: the sender keeps order, never waits in :meth:`PutSender.put`, counts what a
full queue drops and always queues stats and events. Integration: a subscriber
that stops reading (its receive path asleep for seconds) holds a Zenoh ``BLOCK``
put; the realtime loop's timers go on meanwhile, and a second subscriber (the
recorder's place) still gets every message.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
import zenoh

from protocol import Event, GroundTruth, Message, ServiceStats, Topic, decode
from services.core import Outbound, ServiceCore
from services.runtime import HostOptions
from services.runtime.realtime import RealtimeHost
from services.runtime.realtime_tx import PutSender, QueuedPublisher
from services.runtime.zenoh_session import (
    ENV_BLOCK_ZIDS,
    LivelinessWatcher,
    ZenohOptions,
    any_port_endpoint,
    free_tcp_endpoint,
    new_zid,
    open_session,
    rig_block_zids,
    rig_qos,
)

ROOT = Path(__file__).resolve().parents[2]
MS = 1_000_000


class _Gate:
    """A fake publisher whose puts wait until the gate opens; records what it got."""

    def __init__(self) -> None:
        self.open = threading.Event()
        self.got: list[bytes] = []
        self.entered = threading.Event()

    def put(self, data: bytes) -> None:
        self.entered.set()
        assert self.open.wait(30.0), "the gate never opened"
        self.got.append(data)


def test_sender_keeps_order_across_publishers() -> None:
    a, b = _Gate(), _Gate()
    a.open.set()
    b.open.set()
    tx = PutSender(capacity=1000)
    order: list[tuple[str, int]] = []

    class Rec:
        def __init__(self, name: str) -> None:
            self.name = name

        def put(self, data: bytes) -> None:
            order.append((self.name, int(data)))

    pa, pb = Rec("a"), Rec("b")
    for i in range(500):
        assert tx.put(pa if i % 3 else pb, str(i).encode())
    assert tx.close(10.0)
    assert [i for _, i in order] == list(range(500))
    assert [n for n, _ in order] == ["a" if i % 3 else "b" for i in range(500)]
    assert tx.figures()["tx.overflow"] == 0.0


def test_a_blocked_put_never_blocks_the_caller_and_overflow_is_counted() -> None:
    gate = _Gate()
    tx = PutSender(capacity=10)
    data = QueuedPublisher(tx, gate)
    stats = QueuedPublisher(tx, gate, always=True)
    data.put(b"first")
    assert gate.entered.wait(10.0)  # the thread now waits inside the first put
    t = time.monotonic()
    for i in range(25):  # 10 fit, 15 are dropped and counted
        data.put(b"d%d" % i)
    stats.put(b"stats")  # beyond capacity: queued anyway
    assert time.monotonic() - t < 5.0  # wide: the point is that it returned at all
    assert tx.overflow == 15
    assert tx.pending() == 12  # the first (in progress), 10 data, the stats
    assert not tx.flush(0.2)  # still held: flush says so instead of hanging
    gate.open.set()
    assert tx.close(10.0)
    assert gate.got == [b"first", *(b"d%d" % i for i in range(10)), b"stats"]
    f = tx.figures()
    assert f["tx.overflow"] == 15.0 and f["tx.queued"] == 12.0
    assert f["tx.put_max_ns"] >= 0.2e9 and f["tx.blocked"] >= 1.0


def test_hand_over_lets_the_thread_put_now_and_never_waits_on_a_held_put() -> None:
    tx = PutSender(capacity=100)
    got: list[bytes] = []

    class Rec:
        def put(self, data: bytes) -> None:
            got.append(data)

    for i in range(20):
        tx.put(Rec(), b"%d" % i)
    tx.hand_over(bound_ns=10 * 10**9)  # wide: the thread had all the time it needed
    assert tx.pending() == 0 and len(got) == 20
    gate = _Gate()
    tx.put(gate, b"held")
    assert gate.entered.wait(10.0)
    tx.put(Rec(), b"behind")
    t = time.monotonic()
    tx.hand_over(bound_ns=1_000_000)  # the put in progress is held: back at once
    assert time.monotonic() - t < 5.0 and tx.pending() == 2
    gate.open.set()
    assert tx.close(10.0) and got[-1] == b"behind"


class _Flood(ServiceCore):
    """A 1 ms timer that publishes one GroundTruth and ``events`` 4 KB events per tick,
    noting the wall time of every timer."""

    name = "plant"
    inputs = ()
    outputs = (Topic.TRUTH, Topic.EVENTS)

    def __init__(self, events: int) -> None:
        super().__init__()
        self.events = events
        self.t: int | None = None
        self.fired: list[int] = []

    def start(self, now_ns: int) -> list[Outbound]:
        self.t = now_ns + MS
        return []

    def on_message(self, topic: Topic, message: Message, now_ns: int) -> list[Outbound]:
        return []

    def on_timer(self, now_ns: int) -> list[Outbound]:
        self.fired.append(time.monotonic_ns())
        self.t = now_ns + MS
        z = (0.0,) * 6
        outs = [Outbound(Topic.TRUTH, GroundTruth(
            seq=self.next_seq(Topic.TRUTH), stamp_ns=now_ns, source=self.name, sim_ns=now_ns,
            q_rad=(0.0,), qdot_rad_s=(0.0,), tool_position_m=(0.0, 0.0, 0.0),
            tool_orientation_xyzw=(0.0, 0.0, 0.0, 1.0), tool_twist=z, wrench_sensor=z,
            wrench_base=z, contact=False, penetration_m=0.0))]
        for _ in range(self.events):
            outs.append(Outbound(Topic.EVENTS, Event(
                seq=self.next_seq(Topic.EVENTS), stamp_ns=now_ns, source=self.name,
                kind="load", severity="info", detail="x" * 4000), suffix="load"))
        return outs

    def next_wakeup_ns(self) -> int | None:
        return self.t


class _Counter:
    """Counts samples per key; keeps the last ServiceStats."""

    def __init__(self, session: zenoh.Session, rig: str) -> None:
        self.cond = threading.Condition()
        self.n: dict[str, int] = {}
        self.stats: ServiceStats | None = None
        self._prefix = f"forcehil/{rig}/"
        self._sub = session.declare_subscriber(self._prefix + "**", self._on)

    def _on(self, sample: zenoh.Sample) -> None:
        k = str(sample.key_expr)[len(self._prefix):]
        st = decode(sample.payload.to_bytes(), ServiceStats) if k.startswith("stats/") \
            else None
        with self.cond:
            self.n[k] = self.n.get(k, 0) + 1
            if st is not None:
                self.stats = st
            self.cond.notify_all()

    def wait(self, counts: dict[str, int], timeout_s: float) -> bool:
        with self.cond:
            return self.cond.wait_for(lambda: all(self.n.get(k, 0) >= v
                                                  for k, v in counts.items()), timeout_s)

    def close(self) -> None:
        self._sub.undeclare()


def test_rig_qos_blocks_toward_the_rig_only() -> None:
    z = new_zid()
    assert len(z) == 16 and z[0] != "0" and int(z, 16) > 0
    assert rig_qos(None, ()) == {}
    entries = rig_qos(z, ("1a", "2b"))
    assert entries["id"] == f'"{z}"'
    rule = json.loads(entries["qos/network"])[0]
    assert rule["zids"] == ["1a", "2b"] and rule["flows"] == ["egress"]
    assert rule["overwrite"] == {"congestion_control": "block"}
    assert rig_block_zids({ENV_BLOCK_ZIDS: "1a, 2b,"}) == ("1a", "2b")
    ZenohOptions(extra=entries).to_config()  # Zenoh takes every entry


@pytest.mark.integration
@pytest.mark.parametrize("policy", ["block", "rig_qos"])
def test_a_stalled_subscriber_holds_neither_the_timers_nor_the_recording(
        policy: str, monkeypatch: pytest.MonkeyPatch) -> None:
    """``block``: BLOCK toward everyone (no rig ids known): the stalled subscriber holds
    the sender thread for seconds, the timers go on, the recorder's place gets all.
    ``rig_qos``: as the launcher sets up a realtime run, BLOCK only toward the rig's own
    processes (here the recorder's place), DROP toward the stalled one: no put is held
    long at all, the stalled subscriber loses messages, the recorder's place none."""
    rig = f"tx{os.getpid()}{policy[0]}"
    stall_s = 3.0
    ep = free_tcp_endpoint()
    core = _Flood(events=4)  # ~16 MB/s: the stalled transport's buffers fill in ~1 s
    rec_zid = new_zid()
    host_extra: dict[str, str] = {}
    if policy == "rig_qos":
        monkeypatch.setenv(ENV_BLOCK_ZIDS, rec_zid)
        host_extra = rig_qos(None, (rec_zid,))
    else:
        monkeypatch.delenv(ENV_BLOCK_ZIDS, raising=False)
    with open_session(ZenohOptions(listen=(ep,), extra=host_extra)) as hs, \
            open_session(ZenohOptions(connect=(ep,), listen=(any_port_endpoint(),),
                                      extra=rig_qos(rec_zid, ()))) as rs, \
            LivelinessWatcher(rs, rig) as watch:
        counter = _Counter(rs, rig)
        stalled = subprocess.Popen(
            [sys.executable, "-m", "tests.support.stalling_subscriber", "--connect", ep,
             "--rig", rig, "--key", "**", "--stall-s", str(stall_s), "--max-s", "60"],
            cwd=ROOT, stdout=subprocess.PIPE, text=True,
            env={**os.environ, "PYTHONPATH": str(ROOT)})
        try:
            assert watch.wait_for(["stall"], 60.0), watch.alive()
            until = round((stall_s + 3.0) * 1e9)
            host = RealtimeHost(core, hs, HostOptions(rig=rig, runtime="realtime",
                                                      t0_ns=time.monotonic_ns(),
                                                      until_ns=until))
            result: list[int] = []
            th = threading.Thread(target=lambda: result.append(host.run()))
            th.start()
            th.join(60.0)
            assert not th.is_alive() and result == [0]
            n_truth = core.published_counts().get(Topic.TRUTH.value, 0)
            n_events = core.published_counts().get(Topic.EVENTS.value, 0)
            # The recorder's place: every message, however long the stalled one held a put.
            assert counter.wait({"plant/truth": n_truth, "events/load": n_events,
                                 "stats/plant": 1}, 30.0), (counter.n, n_truth, n_events)
            with counter.cond:
                assert counter.n["plant/truth"] == n_truth
                assert counter.n["events/load"] == n_events
                st = counter.stats
        finally:
            stalled.terminate()
            out, _ = stalled.communicate(timeout=30)
            counter.close()
    assert st is not None
    v = st.values
    # The loop's timers went on while the subscriber stalled: no gap near the stall's length
    # (a loop that made the put itself waited in it until the subscriber read again).
    gaps = [b - a for a, b in zip(core.fired, core.fired[1:], strict=False)]
    assert core.fired and max(gaps) < 0.3 * stall_s * 1e9, (max(gaps) / 1e6, v)
    assert v["tx.overflow"] == 0.0
    received = int(out.split()[-1])
    if policy == "block":
        # The stall really held a put (else the above proves nothing): the sender waited.
        assert v["tx.blocked"] >= 1.0 and v["tx.put_max_ns"] > 0.5e9, v
    else:
        # DROP toward the stalled subscriber: it lost messages, no put waited for it
        # (wide: Zenoh's wait before a drop is 0.1 ms here), the recorder's place lost none.
        assert received < n_truth + n_events, (received, n_truth, n_events)
        assert v["tx.put_max_ns"] < 0.5e9, v
    print(f"timers {len(core.fired)}, largest gap {max(gaps) / 1e6:.1f} ms, longest put "
          f"{v['tx.put_max_ns'] / 1e6:.0f} ms, queue max {v['tx.depth_max']:.0f}; "
          f"stalled subscriber: {out.strip()}")
