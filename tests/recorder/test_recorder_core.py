"""RecorderSink: in-process and Zenoh entry points, invalid payloads, clean end of run."""

from __future__ import annotations

import json
import threading
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import pytest
from recorder_samples import RIG, sample_messages

import protocol
from protocol import Topic, WrenchSample, key
from services.recorder.mcap_writer import read_recording
from services.recorder.outputs import RecorderSink, subscription_key, write_outputs

WK = key(RIG, Topic.WRENCH)


def _wrench(seq: int, force_z: float = -10.0) -> WrenchSample:
    t = seq * 4_000_000
    return WrenchSample(seq=seq, stamp_ns=t, source="ft_sensor", sample_ns=t,
                        force_N=(0.0, 0.0, force_z), torque_Nm=(0.0, 0.0, 0.0))


def test_subscription_key() -> None:
    assert subscription_key("rig_1") == "forcehil/rig_1/**"
    with pytest.raises(ValueError):
        subscription_key("bad/rig")


def test_in_process_sink_logs_at_the_stamp(tmp_path: Path) -> None:
    sink = RecorderSink.open(tmp_path / "r.mcap", rig=RIG, metadata={"scenario": "s"})
    msgs = sample_messages()
    for k, m in msgs:
        sink(k, m, protocol.encode(m))
    assert sum(sink.counts().values()) == len(msgs)
    sink.stop(now_ns=5_000_000_000)
    got = read_recording(tmp_path / "r.mcap")
    assert not got.truncated
    assert [(r.topic, r.message) for r in got] == msgs
    # The rig's own messages log at their stamps; a command at the rig's receive
    # time, the instant of the sample it answers (services/recorder/rig_clock.py).
    sample_at = {r.message.seq: r.message.stamp_ns for r in got
                 if isinstance(r.message, protocol.WrenchSample)}
    for r in got:
        if isinstance(r.message, protocol.VelocityCommand):
            assert r.log_time_ns == sample_at[r.message.in_reply_to] != r.message.stamp_ns
        else:
            assert r.log_time_ns == r.message.stamp_ns, r.topic
    end = got.metadata["forcehil.run_end"]
    assert json.loads(end["stop_ns"]) == 5_000_000_000
    assert sum(json.loads(end["counts"]).values()) == len(msgs)


def test_zenoh_entry_decodes_and_counts_invalid(tmp_path: Path) -> None:
    sink = RecorderSink.open(tmp_path / "z.mcap", rig=RIG)
    good = _wrench(0)
    assert sink.record(WK, protocol.encode(good), 123_456)
    bad_payloads = [b"", b"\xc1", protocol.encode(good)[:-3],
                    protocol.encode(good).replace(b"ft_sensor", b"ft_sensoR")[:10]]
    for p in bad_payloads:
        assert not sink.record(WK, p, 200_000)
    # A well-formed message of an unknown type is invalid too.
    import msgpack

    assert not sink.record(WK, msgpack.packb({"v": [1, 0], "type": "nope"}), 300_000)
    # Another rig's traffic on a shared network is not ours.
    assert not sink.record(key("other", Topic.WRENCH), protocol.encode(good), 400_000)
    assert sink.invalid[WK] == len(bad_payloads) + 1
    assert "type" in sink.last_error[WK] or "payload" in sink.last_error[WK]
    assert sink.foreign[key("other", Topic.WRENCH)] == 1
    sink.stop()
    sink.stop()  # idempotent
    assert not sink.record(WK, protocol.encode(_wrench(1)), 500_000)
    assert sink.late[WK] == 1
    got = read_recording(tmp_path / "z.mcap")
    assert [(r.message, r.log_time_ns, r.publish_time_ns) for r in got] == [
        (good, 123_456, good.stamp_ns)]


def test_unstorable_in_process_message_is_counted_not_fatal(tmp_path: Path) -> None:
    sink = RecorderSink.open(tmp_path / "nan.mcap")
    # Built in-process, never decoded: nothing stopped the NaN before the sink.
    bad = WrenchSample(seq=0, stamp_ns=0, source="ft_sensor", sample_ns=0,
                       force_N=(0.0, 0.0, float("nan")), torque_Nm=(0.0, 0.0, 0.0))
    sink(WK, bad, b"")
    sink(WK, _wrench(1), b"")
    assert sink.invalid[WK] == 1 and "NaN" in sink.last_error[WK]
    sink.stop()
    assert [r.message for r in read_recording(tmp_path / "nan.mcap")] == [_wrench(1)]


def test_missing_reports_what_has_not_arrived(tmp_path: Path) -> None:
    sink = RecorderSink.open(tmp_path / "m.mcap")
    for i in range(3):
        sink(WK, _wrench(i), b"")
    ek = key(RIG, Topic.EVENTS)
    assert sink.missing({WK: 3}) == {}
    assert sink.missing({WK: 5, ek: 1}) == {WK: 2, ek: 1}
    assert sink.max_seq() == {WK: 2}
    sink.close()


def test_concurrent_deliveries_are_all_recorded(tmp_path: Path) -> None:
    sink = RecorderSink.open(tmp_path / "t.mcap", rig=RIG)
    n_threads, per = 4, 300

    def feed(k: int) -> None:
        for i in range(per):
            m = _wrench(i)
            sink.record(f"{WK}/{k}", protocol.encode(m), i * 1_000_000)

    threads = [threading.Thread(target=feed, args=(k,)) for k in range(n_threads)]
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    sink.stop()
    got = read_recording(tmp_path / "t.mcap")
    assert got.counts() == {f"{WK}/{k}": per for k in range(n_threads)}


def test_tick_flushes_a_quiet_rig(tmp_path: Path) -> None:
    path = tmp_path / "q.mcap"
    sink = RecorderSink.open(path, flush_interval_ns=250_000_000)
    sink(WK, _wrench(0), b"")
    sink(WK, _wrench(1), b"")
    assert read_recording(path).recovered == 0  # still in the open chunk
    sink.tick(100_000_000)
    assert read_recording(path).recovered == 0
    sink.tick(300_000_000)
    assert read_recording(path).recovered == 2  # durable without any new message
    sink.close()


def test_write_outputs(tmp_path: Path) -> None:
    sink = RecorderSink.open(tmp_path / "run.mcap", rig=RIG,
                             metadata={"scenario": "unit", "seed": 3, "runtime": "inprocess"})
    for i in range(500):  # 2 s at 4 ms: 0 N for 0.4 s, then 10 N
        sink(WK, _wrench(i, 0.0 if i < 100 else -10.0), b"")
    sink.stop()
    out = write_outputs(tmp_path / "run.mcap", tmp_path / "out", F_d=10.0, steady_from_s=1.0,
                        wall_s=0.5)
    m = json.loads(out.metrics_json.read_text())
    assert m["scenario"] == "unit" and m["seed"] == 3
    assert m["mean_force_N"] == pytest.approx(10.0)
    assert m["settle_time_raw_s"] == pytest.approx(0.4)
    # The 1 s trailing mean is within 0.5 N of 10 N once <= 12 of its 250 samples
    # are zeros: the window must start after the zero at 0.348 s.
    assert m["settle_time_s"] == pytest.approx(1.348)
    assert m["rtf"] == pytest.approx(m["sim_s"] / 0.5)
    assert out.force_png.stat().st_size > 5_000
