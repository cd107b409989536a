"""A recording as its writer kept it is the recording read back (in-process runs make
their metrics, force.png and verdict from the kept one, not from the file)."""

from __future__ import annotations

from pathlib import Path

import pytest

from protocol import Event, GroundTruth, WrenchSample
from services.apps.verdict import judge_run
from services.config.scenario import load_scenario
from services.launch import run_scenario
from services.recorder.mcap_writer import Recording, read_recording
from services.recorder.outputs import write_outputs

TYPES = (WrenchSample, GroundTruth, Event)


def _same(a: Recording, b: Recording) -> None:
    assert len(a) == len(b) > 0
    for x, y in zip(a, b, strict=True):
        assert (x.topic, x.log_time_ns, x.publish_time_ns) == \
            (y.topic, y.log_time_ns, y.publish_time_ns)
        assert x.message == y.message, x.topic
    assert a.metadata == b.metadata
    assert a.skipped == b.skipped
    assert (a.skipped_last_stamp_ns, a.skipped_rig_last_stamp_ns) == \
        (b.skipped_last_stamp_ns, b.skipped_rig_last_stamp_ns)
    assert (a.truncated, a.tail_error) == (b.truncated, b.tail_error)


@pytest.mark.parametrize(("name", "seconds", "runtime"), [
    ("default", 3.0, "inprocess"), ("group3_flat", 1.5, "inprocess"),
    pytest.param("default", 2.0, "lockstep", marks=pytest.mark.integration)])
def test_kept_recording_is_the_file_read_back(tmp_path: Path, name: str, seconds: float,
                                              runtime: str) -> None:
    s = load_scenario(name, [], duration_s=seconds)
    kept: list[Recording] = []
    m = run_scenario(s, runtime, tmp_path / "run", on_recording=kept.append)
    (rec,) = kept
    path = tmp_path / "run" / "recording.mcap"
    _same(rec, read_recording(path))
    _same(rec.only(TYPES), read_recording(path, types=TYPES))
    # The run's metrics (made from the kept recording) are those the file gives.
    again = write_outputs(path, tmp_path / "again", F_d=s.desired_force_N,
                          steady_from_s=s.steady_from_s, normal_base=s.motion.normal,
                          wall_s=m["wall_s"], recorder_invalid={}, scenario=s.name,
                          runtime=runtime, seed=s.seed, duration_s=s.duration_s)
    assert {k: v for k, v in again.metrics.items() if k in m} == \
        {k: m[k] for k in again.metrics if k in m}
    v_file, w_file = judge_run(s, tmp_path / "run", m)
    v_kept, w_kept = judge_run(s, tmp_path / "run", m, recording=rec)
    assert v_file == v_kept and w_file == w_kept
