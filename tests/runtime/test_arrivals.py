"""Realised link latency where the rig consumes a message (services/runtime/arrivals.py)."""

from __future__ import annotations

from protocol import ServiceStats, Topic, WrenchSample
from services.recorder.metrics import _service_stats
from services.runtime import HostOptions
from services.runtime.arrivals import Arrivals
from services.runtime.realtime import RealtimeHost
from tests.support.toycores import MS, ToySensor


def _wrench(stamp_ns: int) -> WrenchSample:
    return WrenchSample(seq=0, stamp_ns=stamp_ns, source="ft_sensor", sample_ns=stamp_ns - 5 * MS,
                        force_N=(0.0, 0.0, 0.0), torque_Nm=(0.0, 0.0, 0.0))


def test_figures_per_kind_and_topic() -> None:
    a = Arrivals()
    for i in range(100):  # transport 0.1 ms, handled 0.1 ms later, one at 3 ms
        late = 3 * MS if i == 99 else 200_000
        a.handled(Topic.WRENCH, 10 * MS * i, 10 * MS * i + 100_000, 10 * MS * i + late)
    a.applied(Topic.COMMAND, 50 * MS, 51 * MS)
    v = a.figures()
    assert v["transport.wrench.n"] == 100 and v["transport.wrench.p99_ns"] == 100_000
    assert v["arrival.wrench.p50_ns"] == 200_000 and v["arrival.wrench.max_ns"] == 3 * MS
    assert v["applied.command.p99_ns"] == MS and v["applied.command.n"] == 1
    assert not any(k.startswith("arrival.command") for k in v)  # only what was measured


def test_host_publishes_handled_and_applied_figures() -> None:
    host = RealtimeHost(ToySensor(period_ns=4 * MS), session=None,  # type: ignore[arg-type]
                        options=HostOptions(rig="arrivals", runtime="realtime"))
    assert host.core.link_deliveries == []  # a realtime host asks its core for the log
    host.note_handled(Topic.WRENCH, _wrench(20 * MS), 20 * MS + 300_000, 20 * MS + 700_000)
    host.core.link_deliveries.append((Topic.COMMAND, 30 * MS))
    host.note_applied(32 * MS)
    assert host.core.link_deliveries == []  # drained: each application counted once
    v = host._stats_values()
    assert v["transport.wrench.p99_ns"] == 300_000
    assert v["arrival.wrench.p99_ns"] == 700_000
    assert v["applied.command.max_ns"] == 2 * MS


def test_metrics_group_the_consumer_figures_and_only_when_present() -> None:
    st = ServiceStats(seq=0, stamp_ns=0, source="controller", notes=("realtime",),
                      values={"arrival.wrench.p99_ns": 7e5, "arrival.wrench.n": 3.0,
                              "lateness_p99_ns": 1e4})
    m = _service_stats({"controller": st})
    assert m["link_at_consumer"] == {"controller": {"arrival.wrench": {"p99_ns": 7e5,
                                                                       "n": 3.0}}}
    lock = ServiceStats(seq=0, stamp_ns=0, source="controller", notes=("lockstep",),
                        values={"invalid": 0.0})
    assert "link_at_consumer" not in _service_stats({"controller": lock})
