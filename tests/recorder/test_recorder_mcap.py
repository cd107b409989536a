"""MCAP recording: round trip, Foxglove conventions, metadata, crash recovery."""

from __future__ import annotations

import dataclasses
import json
import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from mcap.exceptions import McapError
from mcap.reader import NonSeekingReader, make_reader
from recorder_samples import RIG, check_schema, google_class, sample_messages, validate

import protocol
from protocol import Topic, WrenchSample, key
from protocol.schema import (
    Bool,
    BoolVec,
    Enum,
    Float,
    FloatMap,
    Int,
    IntMap,
    Str,
    StrVec,
    Vec,
    WireType,
)
from services.recorder.mcap_writer import (
    SCENARIO_METADATA,
    McapRecorder,
    json_schema,
    read_recording,
    schema_name,
    wire_fields,
)

WRENCH_KEY = key(RIG, Topic.WRENCH)


def _write_samples(path: Path,
                   encoding: str = "protobuf") -> list[tuple[str, protocol.Message, int]]:
    written = []
    with McapRecorder(path, metadata={"scenario": "group2_flat", "seed": 42},
                      encoding=encoding) as rec:
        for i, (k, m) in enumerate(sample_messages()):
            log = m.stamp_ns + 1000 * i  # log time differs from publish time on purpose
            rec.record(k, m, log)
            written.append((k, m, log))
    return written


@pytest.mark.parametrize("encoding", ["protobuf", "json"])
def test_round_trip_every_message_type(tmp_path: Path, encoding: str) -> None:
    path = tmp_path / "run.mcap"
    written = _write_samples(path, encoding)
    got = read_recording(path)
    assert not got.truncated and got.tail_error is None
    assert got.recovered == len(written)
    for (k, m, log), r in zip(written, got, strict=True):
        assert r.topic == k
        assert type(r.message) is type(m)
        assert r.message == m
        assert r.log_time_ns == log
        assert r.publish_time_ns == m.stamp_ns
    # The validating reader agrees, and a type filter keeps only what is asked for.
    assert read_recording(path, validate=True) == got
    only = read_recording(path, types={WrenchSample, protocol.Event})
    assert [r.message for r in only] == [
        m for _, m, _ in written if isinstance(m, (WrenchSample, protocol.Event))]


def test_the_mcap_library_reads_it_with_summary(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    written = _write_samples(path)
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None
        assert summary.statistics is not None
        assert summary.statistics.message_count == len(written)
        msgs = list(reader.iter_messages(log_time_order=False))
    assert [c.topic for _, c, _ in msgs] == [k for k, _, _ in written]
    for (schema, channel, msg), (_, m, log) in zip(msgs, written, strict=True):
        assert schema is not None and schema.name == schema_name(type(m))
        assert msg.log_time == log and msg.publish_time == m.stamp_ns
        assert msg.sequence == m.seq
        assert google_class(schema.data, schema.name).FromString(msg.data).seq == m.seq
        assert channel.metadata["message_type"] == m.TYPE


def _check_encodings(reader: Any, schema_encoding: str, message_encoding: str) -> Any:
    summary = reader.get_summary()
    assert summary is not None
    for schema in summary.schemas.values():
        assert schema.encoding == schema_encoding
    for channel in summary.channels.values():
        assert channel.message_encoding == message_encoding
        assert channel.topic.startswith(f"forcehil/{RIG}/")
    return summary


def test_foxglove_conventions_protobuf(tmp_path: Path) -> None:
    """Protobuf channels, each schema a FileDescriptorSet naming the message in full."""
    path = tmp_path / "run.mcap"
    written = _write_samples(path)
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = _check_encodings(reader, "protobuf", "protobuf")
        msgs = list(reader.iter_messages(log_time_order=False))
    for (sch, _, msg), (_, m, _) in zip(msgs, written, strict=True):
        assert sch is not None
        g = google_class(sch.data, sch.name).FromString(msg.data)
        for name, _, _ in wire_fields(type(m)):
            v, ours = getattr(g, name), getattr(m, name)
            assert (dict(v) if isinstance(ours, dict) else
                    tuple(v) if isinstance(ours, tuple) else v) == ours, (sch.name, name)
    assert {s.name for s in summary.schemas.values()} == {
        schema_name(c) for c in protocol.MESSAGE_TYPES.values()}


def test_foxglove_conventions_json(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    _write_samples(path, "json")
    with open(path, "rb") as f:
        reader = make_reader(f)
        _check_encodings(reader, "jsonschema", "json")
        seen = set()
        for sch, _, msg in reader.iter_messages():
            assert sch is not None
            s = json.loads(sch.data)
            check_schema(s)
            assert s["type"] == "object"
            validate(json.loads(msg.data.decode("utf-8")), s)
            seen.add(sch.name)
    assert seen == {schema_name(c) for c in protocol.MESSAGE_TYPES.values()}


@pytest.mark.parametrize("cls", list(protocol.MESSAGE_TYPES.values()), ids=lambda c: c.TYPE)
def test_schema_lists_exactly_the_dataclass_fields(cls: type[protocol.Message]) -> None:
    s = json_schema(cls)
    check_schema(s)
    assert list(s["properties"]) == [n for n, _, _ in wire_fields(cls)]
    assert s["required"] == list(s["properties"])
    # Vectors with a fixed length say so, so Foxglove shows force_N[0..2].
    for name, wt, _ in wire_fields(cls):
        if isinstance(wt, Vec) and wt.n is not None:
            assert s["properties"][name]["minItems"] == s["properties"][name]["maxItems"] == wt.n


def test_schema_rejects_what_the_codec_rejects() -> None:
    # The schema is a real constraint, not decoration: a wrong-length vector
    # and an unknown enum value fail validation.
    s = json_schema(WrenchSample)
    good = {"seq": 0, "stamp_ns": 0, "source": "x", "sample_ns": 0, "force_N": [0.0] * 3,
            "torque_Nm": [0.0] * 3, "saturated": False, "frame": "sensor"}
    validate(good, s)
    with pytest.raises(AssertionError):
        validate({**good, "force_N": [0.0, 0.0]}, s)
    with pytest.raises(AssertionError):
        validate({**good, "seq": -1}, s)
    rs = json_schema(protocol.RobotState)
    assert rs["properties"]["mode"]["enum"] == list(protocol.ROBOT_MODES)


def test_scenario_metadata_record(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    config = {"robot": {"name": "ur5", "period_ms": 8}, "seed": 42, "env": ["flat", 2.5e4]}
    with McapRecorder(path, metadata={"scenario": "group2_flat", "seed": 42,
                                      "runtime": "inprocess", "config": config}) as rec:
        rec.add_metadata("extra", {"note": "hello"})
    with open(path, "rb") as f:
        metas = {m.name: m.metadata for m in make_reader(f).iter_metadata()}
    assert metas[SCENARIO_METADATA]["scenario"] == "group2_flat"
    assert metas[SCENARIO_METADATA]["runtime"] == "inprocess"
    assert json.loads(metas[SCENARIO_METADATA]["seed"]) == 42
    assert json.loads(metas[SCENARIO_METADATA]["config"]) == config
    assert metas["extra"] == {"note": "hello"}
    assert read_recording(path).metadata == metas


def test_counts_and_max_seq(tmp_path: Path) -> None:
    with McapRecorder(tmp_path / "c.mcap") as rec:
        for seq in (0, 1, 2, 4):
            rec.record(WRENCH_KEY, _wrench(seq), seq)
        rec.record("forcehil/default/events", sample_messages()[7][1], 10)
        assert rec.counts() == {WRENCH_KEY: 4, "forcehil/default/events": 1}
        assert rec.max_seq()[WRENCH_KEY] == 4
        assert rec.message_count == 5
    assert rec.closed
    with pytest.raises(ValueError, match="closed"):
        rec.record(WRENCH_KEY, _wrench(5), 5)


def test_negative_log_time_and_foreign_types_are_refused(tmp_path: Path) -> None:
    @dataclasses.dataclass(frozen=True)
    class NotOurs(WrenchSample):
        pass

    m = _wrench(0)
    with McapRecorder(tmp_path / "n.mcap") as rec:
        with pytest.raises(ValueError, match="log_time"):
            rec.record(WRENCH_KEY, m, -1)
        with pytest.raises(TypeError, match="NotOurs"):
            rec.record(WRENCH_KEY, NotOurs(**{f.name: getattr(m, f.name)
                                              for f in dataclasses.fields(m)}), 0)
        assert rec.message_count == 0


# -- property: any valid message survives the round trip --------------------------
def _strategy(wt: WireType) -> st.SearchStrategy[Any]:
    finite = st.floats(allow_nan=False, allow_infinity=False)
    if isinstance(wt, Int):
        return st.integers(max(wt.lo, -(2**63)), min(wt.hi, 2**63 - 1))
    if isinstance(wt, Float):
        return st.floats(min_value=wt.lo if wt.lo != float("-inf") else None,
                         max_value=wt.hi if wt.hi != float("inf") else None,
                         allow_nan=False, allow_infinity=False)
    if isinstance(wt, Bool):
        return st.booleans()
    if isinstance(wt, Enum):
        return st.sampled_from(wt.values)
    if isinstance(wt, Str):
        return st.text(max_size=min(wt.max_len, 20))
    if isinstance(wt, Vec):
        n = wt.n
        return st.tuples(*[finite] * n) if n else st.lists(finite, min_size=1, max_size=8).map(
            tuple)
    if isinstance(wt, BoolVec):
        return st.lists(st.booleans(), max_size=8).map(tuple)
    if isinstance(wt, StrVec):
        return st.lists(st.text(max_size=10), max_size=4).map(tuple)
    if isinstance(wt, IntMap):
        return st.dictionaries(st.text(max_size=10), st.integers(-(2**63), 2**63 - 1),
                               max_size=4)
    if isinstance(wt, FloatMap):
        return st.dictionaries(st.text(max_size=10), finite, max_size=4)
    raise TypeError(wt)


def _message_strategy() -> st.SearchStrategy[protocol.Message]:
    per_type = []
    for cls in protocol.MESSAGE_TYPES.values():
        fields = {name: _strategy(wt) for name, wt, _ in wire_fields(cls)}
        per_type.append(st.builds(cls, **fields))
    return st.one_of(per_type)


@settings(max_examples=60, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(msgs=st.lists(_message_strategy(), min_size=1, max_size=5))
def test_round_trip_property(tmp_path: Path, msgs: list[protocol.Message]) -> None:
    path = tmp_path / "p.mcap"
    with McapRecorder(path) as rec:
        for i, m in enumerate(msgs):
            rec.record(f"forcehil/default/t{i % 2}", m, i)
    got = read_recording(path)
    assert [r.message for r in got] == msgs
    # Bit-exact floats, including -0.0 and subnormals.
    for r, m in zip(got, msgs, strict=True):
        assert repr(r.message) == repr(m)


# -- crash recovery -----------------------------------------------------------------
def _wrench(seq: int, t_ns: int | None = None) -> WrenchSample:
    t = seq * 1_000_000 if t_ns is None else t_ns
    return WrenchSample(seq=seq, stamp_ns=t, source="ft_sensor", sample_ns=t,
                        force_N=(0.0, 0.0, -float(seq % 17)), torque_Nm=(0.0, 0.0, 0.0))


def _write_unfinished(path: Path, n: int, flush_ns: int = 250_000_000) -> list[tuple[int, int]]:
    """Record n wrenches 1 ms apart without closing; return (file size, messages
    durable) at every point the file grew."""
    rec = McapRecorder(path, flush_interval_ns=flush_ns)
    growth = [(os.path.getsize(path), 0)]
    for i in range(n):
        rec.record(WRENCH_KEY, _wrench(i), i * 1_000_000)
        size = os.path.getsize(path)
        if size != growth[-1][0]:
            growth.append((size, i + 1))
    # Deliberately not closed: the file has no summary and no footer.
    return growth


def test_truncated_file_is_read_up_to_the_last_complete_chunk(tmp_path: Path) -> None:
    src = tmp_path / "live.mcap"
    growth = _write_unfinished(src, 800, flush_ns=100_000_000)
    data = src.read_bytes()
    # A flush every 0.1 s of log time: 7 complete chunks for 0.8 s, the 8th open.
    assert len(growth) - 1 == 7
    assert [d for _, d in growth[1:]] == [101 + 100 * k for k in range(7)]
    cut = tmp_path / "cut.mcap"
    bounds = list(zip(growth, [*growth[1:], (len(data), growth[-1][1])], strict=True))
    for (size, durable), (next_size, next_durable) in bounds:
        for cut_at in sorted({size, size + 1, size + 9, (size + next_size) // 2,
                              max(next_size - 1, size)}):
            cut.write_bytes(data[:cut_at])
            got = read_recording(cut)
            assert got.truncated
            # Between two flush points the chunk record comes first and its
            # message indexes after it: once the chunk is whole it is readable.
            if cut_at <= size + 9:
                assert got.recovered == durable, (cut_at, size)
            else:
                assert durable <= got.recovered <= next_durable, (cut_at, size)
            assert [r.message.seq for r in got] == list(range(got.recovered))


def test_cut_inside_the_magic_recovers_nothing(tmp_path: Path) -> None:
    src = tmp_path / "live.mcap"
    _write_unfinished(src, 10)
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(src.read_bytes()[:5])
    got = read_recording(cut)
    assert got.truncated and got.recovered == 0 and got.tail_error


def test_corrupt_tail_bytes_are_not_taken_for_messages(tmp_path: Path) -> None:
    src = tmp_path / "live.mcap"
    growth = _write_unfinished(src, 600)
    data = bytearray(src.read_bytes())
    # Flip bytes inside the last complete chunk: its CRC fails, so the reader
    # stops before it rather than returning damaged values.
    prev_size, prev_durable = growth[-2]
    last_size, _ = growth[-1]
    mid = (prev_size + last_size) // 2
    data[mid] ^= 0xFF
    cut = tmp_path / "bad.mcap"
    cut.write_bytes(bytes(data))
    got = read_recording(cut)
    assert got.recovered <= prev_durable
    assert [r.message.seq for r in got] == list(range(got.recovered))


def test_mcap_library_reads_a_truncated_file_sequentially(tmp_path: Path) -> None:
    src = tmp_path / "live.mcap"
    growth = _write_unfinished(src, 1000)
    size, durable = growth[-1]
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(src.read_bytes()[:size])
    seqs: list[int] = []
    with open(cut, "rb") as f:
        try:
            for sch, _, msg in NonSeekingReader(f).iter_messages(log_time_order=False):
                assert sch is not None
                seqs.append(google_class(sch.data, sch.name).FromString(msg.data).seq)
        except McapError:
            pass  # the missing footer ends the stream
    assert seqs == list(range(durable))


_CHILD = textwrap.dedent("""
    import sys
    from protocol import WrenchSample
    from services.recorder.mcap_writer import McapRecorder

    rec = McapRecorder(sys.argv[1], metadata={"scenario": "kill"})
    n = int(sys.argv[2])
    for i in range(n):
        t = i * 1_000_000
        rec.record("forcehil/default/ft/wrench",
                   WrenchSample(seq=i, stamp_ns=t, source="ft_sensor", sample_ns=t,
                                force_N=(0.0, 0.0, -1.0), torque_Nm=(0.0, 0.0, 0.0)), t)
    print("ready", (n - 1) * 1_000_000, flush=True)
    sys.stdin.read()  # wait to be killed
""")


def test_sigkill_loses_at_most_one_flush_interval(tmp_path: Path) -> None:
    path = tmp_path / "killed.mcap"
    n = 2345  # log time 0 .. 2.344 s, not on a flush boundary
    child = subprocess.Popen([sys.executable, "-c", _CHILD, str(path), str(n)],
                             stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        assert child.stdout is not None
        line = child.stdout.readline().split()
        assert line[0] == "ready"
        last_ns = int(line[1])
        child.send_signal(signal.SIGKILL)
    finally:
        child.wait(timeout=10)
    assert child.returncode == -signal.SIGKILL
    got = read_recording(path)
    assert got.truncated
    assert got.metadata[SCENARIO_METADATA]["scenario"] == "kill"
    recovered_last = got[-1].log_time_ns
    assert last_ns - recovered_last <= 250_000_000  # well inside the 1 s promise
    assert [r.message.seq for r in got] == list(range(got.recovered))
