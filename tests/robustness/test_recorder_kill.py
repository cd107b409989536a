"""Recorder SIGKILLed in a realtime run: what it wrote up to ~1 s before stays readable."""

from __future__ import annotations

from pathlib import Path

import pytest

from services.recorder.mcap_writer import read_recording
from tests.support.robust_rig import Run

pytestmark = pytest.mark.integration


@pytest.mark.realtime
def test_recorder_killed_recording_readable_up_to_1s_before(tmp_path: Path) -> None:
    run = Run(tmp_path, "realtime", 6.0)
    try:
        run.wait_contact(min_sample_s=2.0)
        _, kill_ns = run.kill("recorder")
        t0 = run.watch.t0_ns
        rc = run.communicate()
    finally:
        run.close()
    assert t0 is not None
    assert rc != 0 and "recorder" in run.stderr, run.stderr[-2000:]
    rec = read_recording(tmp_path / "recording.mcap")
    assert rec.truncated  # killed: no footer, but the prefix reads
    kill_rig_ns = kill_ns - t0
    last_ns = max(m.log_time_ns for m in rec)
    lost_ms = (kill_rig_ns - last_ns) / 1e6
    print({"recovered": len(rec), "kill_at_s": kill_rig_ns / 1e9, "lost_tail_ms": lost_ms,
           "tail_error": rec.tail_error})
    assert lost_ms <= 1000.0
    # every key's prefix is contiguous (no hole in what was kept)
    by_key: dict[str, list[int]] = {}
    for m in rec:
        if "/stats/" not in m.topic and not m.topic.endswith("/events"):
            by_key.setdefault(m.topic, []).append(m.message.seq)
    for k, seqs in by_key.items():
        if k.endswith("clock/tick"):
            continue
        assert sorted(seqs) == list(range(min(seqs), min(seqs) + len(seqs))), k
