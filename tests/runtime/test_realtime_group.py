"""A realtime group (several cores, one process, one loop) visits instants as in-process.

Every core of a rig in one group has nothing arriving over Zenoh, so what it
publishes must be byte for byte what ``run_inprocess`` publishes, however late
its timers fire on a loaded machine: a late timer is still handled at its own
instant, and the hand-over between cores is in memory at the publish instant.
The session is a recording stand-in (the group only declares publishers and puts).
"""

from __future__ import annotations

import time
from collections import defaultdict
from typing import Any

import pytest

from protocol import TOPIC_TYPES, Topic, decode, key
from services.assembly import build_cores
from services.config.scenario import load_scenario
from services.runtime import HostOptions
from services.runtime.inprocess import run_inprocess
from services.runtime.realtime_group import RealtimeGroup
from tests.support.toycores import MS, ToyPlant, ToySensor


class _Publisher:
    def __init__(self, log: list[bytes]) -> None:
        self.log = log

    def put(self, payload: bytes) -> None:
        self.log.append(bytes(payload))


class _RecordingSession:
    """What the group's publishing needs of a ``zenoh.Session``: publishers that record."""

    def __init__(self) -> None:
        self.puts: dict[str, list[bytes]] = defaultdict(list)

    def declare_publisher(self, k: str, **_: Any) -> _Publisher:
        return _Publisher(self.puts[k])


def test_a_group_of_every_core_publishes_what_inprocess_does() -> None:
    s = load_scenario("smoke", ["rig=grp"], duration_s=1.5)
    ref: dict[str, list[bytes]] = defaultdict(list)
    # Realtime-built cores on both sides (the plant steps, and publishes, every 1 ms).
    run_inprocess(build_cores(s, runtime="realtime"), s.duration_ns,
                  lambda k, _m, b: ref[k].append(b), rig=s.rig)
    session = _RecordingSession()
    # Built before t0 is known, as in a service process (loading a plant and the hosts'
    # warm-up take a while), then time 0 a little ahead, as the launcher's start tick
    # sets it: the cores start at 0.
    group = RealtimeGroup(build_cores(s, runtime="realtime"), session,  # type: ignore[arg-type]
                          HostOptions(rig=s.rig, runtime="realtime", until_ns=s.duration_ns,
                                      stats=False))
    group.opt.t0_ns = time.monotonic_ns() + 20 * MS
    group._loop()
    assert group.tx.flush(10.0)  # puts leave through the session's sender thread
    got = {k: v for k, v in session.puts.items() if v}
    assert set(got) == set(ref)
    for k in ref:
        assert got[k] == ref[k], f"{k}: {len(got[k])} messages against {len(ref[k])}"
    # and it ran against the clock: every timed core's timers were counted as fired
    fired = {m.name for m in group.members if m._fire_dev_ns}
    assert fired == {"plant", "ft_sensor", "robot_server"}  # the controller only answers


def test_inputs_made_here_are_not_subscribed_and_the_rest_are() -> None:
    s = load_scenario("smoke", ["rig=grp"])
    cores = [c for c in build_cores(s) if c.name != "controller"]
    group = RealtimeGroup(cores, _RecordingSession(),  # type: ignore[arg-type]
                          HostOptions(rig=s.rig, runtime="realtime"))
    subscribed = {m.name: m.subscribe for m in group.members}
    # The controller is elsewhere: its command comes over Zenoh; the rest is local.
    assert subscribed == {"plant": [], "ft_sensor": [], "robot_server": [Topic.COMMAND]}


def test_a_late_group_still_handles_each_timer_at_its_instant() -> None:
    # A plant whose step costs several ms of arithmetic on a 1 ms grid: the group falls
    # ever further behind, yet visits every instant, at the instant itself.
    plant, sensor = ToyPlant(work=200_000), ToySensor(period_ns=4 * MS)
    session = _RecordingSession()
    opts = HostOptions(rig="grp", runtime="realtime", until_ns=20 * MS, stats=False)
    group = RealtimeGroup([sensor, plant], session, opts)  # type: ignore[arg-type]
    group._loop()
    assert group.tx.flush(10.0)  # puts leave through the session's sender thread
    truth = [decode(b, TOPIC_TYPES[Topic.TRUTH]).stamp_ns
             for b in session.puts[key("grp", Topic.TRUTH)]]
    wrench = [decode(b, TOPIC_TYPES[Topic.WRENCH]).stamp_ns
              for b in session.puts[key("grp", Topic.WRENCH)]]
    start = truth[0] - MS
    assert truth == [start + k * MS for k in range(1, len(truth) + 1)]
    assert truth[-1] > 20 * MS - MS  # up to the end, late as it is
    assert wrench == [start + k * 4 * MS for k in range(len(wrench))]
    plant_host = group.members[0]  # SERVICE_ORDER first
    assert plant_host.name == "plant" and (plant_host._fire_dev_ns.max or 0) > 2 * MS


def test_a_group_needs_distinct_realtime_cores() -> None:
    with pytest.raises(ValueError, match="distinct"):
        RealtimeGroup([ToyPlant(), ToyPlant()], _RecordingSession(),  # type: ignore[arg-type]
                      HostOptions(rig="grp", runtime="realtime"))
    with pytest.raises(ValueError, match="realtime only"):
        RealtimeGroup([ToyPlant()], _RecordingSession(),  # type: ignore[arg-type]
                      HostOptions(rig="grp", runtime="lockstep"))


def test_a_lagging_host_handles_what_arrived_before_the_end() -> None:
    # The fuzz test's failure under load: payloads that reached the robot server while
    # its loop lagged were dropped uncounted at until_ns. What arrived before the end
    # is handled; what came after it is not part of the run.
    from protocol import DecodeError
    from services.runtime.realtime import RealtimeHost

    sensor = ToySensor()
    host = RealtimeHost(sensor, _RecordingSession(),  # type: ignore[arg-type]
                        HostOptions(rig="grp", runtime="realtime"))
    t0, end = 1_000 * MS, 2_000 * MS
    err = DecodeError("payload", "not msgpack")
    host.inbox.stream = [(t0 + end - 1, Topic.TRUTH, err), (t0 + end + 1, Topic.TRUTH, err)]
    host._handle_arrivals(host._arrived_before(t0 + end), t0)
    assert host.invalid_count == 1 and host.inbox.stream == []
