"""The rig's clock is the rig's: a swapped controller's stamps move no rig figure.

Two recordings of the same rig stream, one with commands stamped as PROTOCOL.md
says (the answered sample's ``stamp_ns``), one with absurd stamps (the
controller's own clock, zero, far future): every log time, ``sim_s`` and every
time axis of the metrics are the same; the absurd stamps are kept as data.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from protocol import Event, GroundTruth, Topic, VelocityCommand, WrenchSample, key
from services.recorder.mcap_writer import read_recording
from services.recorder.metrics import compute_metrics
from services.recorder.outputs import RecorderSink
from services.recorder.rig_clock import RigClock, is_rig_message

RIG = "clk"
PERIOD = 8_000_000


def _rig_stream(n: int) -> list[tuple[str, object]]:
    """Samples every 8 ms, a truth per sample, one robot event: the rig's own messages."""
    out: list[tuple[str, object]] = []
    for i in range(n):
        t = (i + 1) * PERIOD
        f = 0.0 if i < n // 4 else 10.0 + 0.1 * (i % 3)
        out.append((key(RIG, Topic.TRUTH), GroundTruth(
            seq=i, stamp_ns=t - 1_000_000, source="plant", sim_ns=t - 1_000_000,
            q_rad=(0.0,) * 6, qdot_rad_s=(0.0,) * 6, tool_position_m=(0.0, 0.0, 0.1),
            tool_orientation_xyzw=(0.0, 0.0, 0.0, 1.0), tool_twist=(0.0,) * 6,
            wrench_base=(0.0, 0.0, f, 0.0, 0.0, 0.0), wrench_sensor=(0.0, 0.0, -f, 0.0, 0.0, 0.0),
            penetration_m=0.0, contact=f > 0)))
        out.append((key(RIG, Topic.WRENCH), WrenchSample(
            seq=i, stamp_ns=t, source="ft_sensor", sample_ns=t - 1_000_000,
            force_N=(0.0, 0.0, -f), torque_Nm=(0.0, 0.0, 0.0))))
        if i == n // 2:
            out.append((key(RIG, Topic.EVENTS), Event(
                seq=0, stamp_ns=t, source="robot_server", kind="watchdog_stop",
                severity="warning", detail="test")))
    return out


def _stamp(kind: str, i: int, sample_stamp: int) -> int:
    return {"protocol": sample_stamp, "own_clock": 10**15 + 7 * i, "zero": 0,
            "future": 2**62}[kind]


def _record(path: Path, kind: str, n: int = 60) -> None:
    sink = RecorderSink.open(path, rig=RIG)
    cmd_seq = 0
    for k, msg in _rig_stream(n):
        sink(k, msg, b"")  # type: ignore[arg-type]
        if isinstance(msg, WrenchSample):
            sink(key(RIG, Topic.COMMAND), VelocityCommand(
                seq=cmd_seq, stamp_ns=_stamp(kind, cmd_seq, msg.stamp_ns), source="mine",
                twist=(0.0, 0.0, -0.001, 0.0, 0.0, 0.0), accel_m_s2=0.5,
                watchdog_ns=100_000_000, in_reply_to=msg.seq), b"")
            # An event of the controller's own, stamped on its own clock.
            if kind != "protocol" and cmd_seq == 3:
                sink(key(RIG, Topic.EVENTS), Event(
                    seq=0, stamp_ns=2**61, source="mine", kind="hello", severity="info"), b"")
            cmd_seq += 1
    sink.stop(n * PERIOD)


def _rig_figures(m: dict[str, object]) -> dict[str, object]:
    # The extra controller event is counted (messages, events, recovered), as it should be.
    drop = {"messages", "event_counts", "recording"}
    return {k: v for k, v in m.items() if k not in drop}


@pytest.mark.parametrize("kind", ["own_clock", "zero", "future"])
def test_absurd_command_stamps_change_no_rig_figure(tmp_path: Path, kind: str) -> None:
    good, bad = tmp_path / "good.mcap", tmp_path / f"{kind}.mcap"
    _record(good, "protocol")
    _record(bad, kind)
    rg, rb = read_recording(good), read_recording(bad)
    # Every message's log time is the rig's: the commands' too (the sample they answer).
    logs_g = [(m.topic, m.log_time_ns) for m in rg]
    logs_b = [(m.topic, m.log_time_ns) for m in rb if m.message.source != "mine"
              or m.topic.endswith("robot/command")]
    assert logs_b == logs_g
    # ... while the controller's own stamps stay in the data.
    cmds = [m for m in rb if isinstance(m.message, VelocityCommand)]
    assert [m.message.stamp_ns for m in cmds][:2] == [_stamp(kind, 0, 0), _stamp(kind, 1, 0)] \
        or kind == "zero"
    assert all(m.publish_time_ns == max(m.message.stamp_ns, 0) for m in cmds)
    wr = [m for m in rb if isinstance(m.message, WrenchSample)]
    assert [m.log_time_ns for m in cmds] == [m.message.stamp_ns for m in wr]
    kw = {"F_d": 10.0, "steady_from_s": 0.2, "wall_s": 0.1}
    mg = compute_metrics(rg, **kw)  # type: ignore[arg-type]
    mb = compute_metrics(rb, **kw)  # type: ignore[arg-type]
    assert mg["sim_s"] == pytest.approx(60 * PERIOD * 1e-9)
    assert _rig_figures(mb) == _rig_figures(mg)
    # The same with the commands read but not decoded (what write_outputs reads).
    from services.recorder.metrics import METRICS_TYPES

    mb2 = compute_metrics(read_recording(bad, types=METRICS_TYPES), **kw)  # type: ignore[arg-type]
    assert mb2["sim_s"] == mg["sim_s"] and mb2["rtf"] == mg["rtf"]


def test_a_command_for_an_unseen_sample_gets_the_latest_rig_time() -> None:
    c = RigClock()
    w = WrenchSample(seq=4, stamp_ns=50, source="ft_sensor", sample_ns=40,
                     force_N=(0.0, 0.0, 0.0), torque_Nm=(0.0, 0.0, 0.0))
    assert c.log_time(key(RIG, Topic.WRENCH), w) == 50
    cmd = VelocityCommand(seq=0, stamp_ns=10**18, source="x", twist=(0.0,) * 6,
                          accel_m_s2=0.0, watchdog_ns=1, in_reply_to=9)
    assert c.log_time(key(RIG, Topic.COMMAND), cmd) == 50
    ev = Event(seq=0, stamp_ns=10**18, source="robot_server", kind="k", severity="info")
    assert is_rig_message("events", ev)
    assert not is_rig_message("robot/command", cmd)


def test_a_command_before_its_sample_waits_for_it() -> None:
    """Over Zenoh a command may overtake the sample it answers: its log time is still
    the sample's instant, whatever the arrival order."""
    c = RigClock()
    ws = [WrenchSample(seq=i, stamp_ns=50 * (i + 1), source="ft_sensor", sample_ns=50 * i,
                       force_N=(0.0, 0.0, 0.0), torque_Nm=(0.0, 0.0, 0.0)) for i in range(3)]
    cmds = [VelocityCommand(seq=i, stamp_ns=7, source="x", twist=(0.0,) * 6, accel_m_s2=0.0,
                            watchdog_ns=1, in_reply_to=i) for i in range(3)]
    kc, kw = key(RIG, Topic.COMMAND), key(RIG, Topic.WRENCH)
    assert c.admit(kw, ws[0])[0][2] == 50
    assert c.admit(kc, cmds[1]) == []  # sample 1 not seen yet: held
    assert c.pending_counts() == {kc: 1}
    got = c.admit(kw, ws[1])
    assert [(m, t) for _, m, t in got] == [(ws[1], 100), (cmds[1], 100)]
    assert c.admit(kc, cmds[0])[0][2] == 50
    assert c.admit(kc, cmds[2]) == []
    assert [t for _, _, t in c.drain()] == [100] and c.pending_counts() == {}
