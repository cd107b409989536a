"""The recorder's fast paths write exactly what the reference paths write.

``message_to_json`` assembles the JSON per field (reusing float tuples it encoded
before) and ``MessageAppender`` (mcap_append.py) writes MCAP message records itself; both must be
byte-identical to the C ``json`` encoder and to ``mcap``'s ``Writer.add_message``.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
from recorder_samples import sample_messages

import protocol
from protocol import GroundTruth, RobotState
from services.recorder import json_codec as jc
from services.recorder import mcap_writer as mw
from services.recorder.mcap_append import MessageAppender


def _truth_and_state(i: int) -> tuple[GroundTruth, RobotState]:
    f = 0.1 * i
    q = (f, -1.2 * f, 1.5e-9, 3.0, -0.0, 2.5 + f, 1e-300)
    truth = GroundTruth(
        seq=i, stamp_ns=i * 1_000_000, source="plant", sim_ns=i * 1_000_000, q_rad=q,
        qdot_rad_s=tuple(-x for x in q), tool_position_m=(0.4, -0.1, f),
        tool_orientation_xyzw=(0.0, 1.0, 0.0, 0.0), tool_twist=(1e-3 * f,) * 6,
        wrench_sensor=(0.0, 0.0, -9.5, 0.0, 0.0, 0.0), wrench_base=(0.0, 0.0, 9.5, 0.0, 0.0, 0.0),
        contact=bool(i % 2), penetration_m=9.5e-4, at_position_limit=(False,) * 6 + (i == 3,),
        at_effort_limit=(False,) * 7, wrench_trace=(1.0, 2.0, 3.0, 4.0, 5.0, 6.0) * (i % 3))
    # The state shares the truth's tuple objects, as the robot server's does.
    state = RobotState(
        seq=i, stamp_ns=i * 1_000_000, source="robot_server", measured_ns=i * 1_000_000,
        mode="running", q_rad=truth.q_rad, qdot_rad_s=truth.qdot_rad_s,
        tool_position_m=truth.tool_position_m,
        tool_orientation_xyzw=truth.tool_orientation_xyzw, tool_twist=truth.tool_twist,
        commanded_twist=(0.0, -0.0, 0.01, 0.0, 0.0, 0.0), last_command_seq=i)
    return truth, state


def _messages() -> list[protocol.Message]:
    out = [m for _, m in sample_messages()]
    for i in range(400):  # more than the tuple cache holds: entries are evicted
        out.extend(_truth_and_state(i))
    truth = out[-2]
    assert isinstance(truth, GroundTruth)
    # Values a core should not send but the encoder must still spell as before.
    out.append(dataclasses.replace(truth, q_rad=tuple(np.arange(7, dtype=float))))
    out.append(dataclasses.replace(truth, q_rad=(1, 2, 3, 4, 5, 6, 7)))
    out.append(dataclasses.replace(truth, q_rad=(1e308, 1e308, 0.0, 0.0, 0.0, 0.0, 0.0)))
    out.append(dataclasses.replace(truth, penetration_m=np.float64(0.25)))
    out.append(dataclasses.replace(truth, source="pl\u00e4nt \"x\"\n"))
    return out


def test_json_is_byte_identical_to_the_c_encoder() -> None:
    for msg in _messages():
        assert jc.message_to_json(msg) == jc._json_reference(msg), msg


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_json_refuses_non_finite_floats(bad: float) -> None:
    truth, _ = _truth_and_state(1)
    for msg in (dataclasses.replace(truth, penetration_m=bad),
                dataclasses.replace(truth, q_rad=(0.0, bad, 0.0, 0.0, 0.0, 0.0, 0.0))):
        with pytest.raises(ValueError):
            jc._json_reference(msg)
        with pytest.raises(ValueError):
            jc.message_to_json(msg)


def _write(path: Path, fast: bool) -> bytes:
    rec = mw.McapRecorder(path, chunk_size=4096, metadata={"scenario": "x"})
    if not fast:
        slow = MessageAppender(rec._writer, 4096)
        slow.fast = False
        rec._append = slow.add
    for msg in _messages():
        rec.record(f"forcehil/default/{type(msg).__name__}", msg, max(msg.stamp_ns, 0))
    rec.close()
    return path.read_bytes()


def test_appender_writes_the_same_file_as_add_message(tmp_path: Path) -> None:
    # This mcap version's writer has the state the appender expects (else it would
    # only be calling add_message, and this test would compare nothing).
    probe = mw.McapRecorder(tmp_path / "probe.mcap")
    assert probe._append.__self__.fast  # type: ignore[attr-defined]
    probe.close()
    fast = _write(tmp_path / "fast.mcap", True)
    slow = _write(tmp_path / "slow.mcap", False)
    assert fast == slow
    assert len(mw.read_recording(tmp_path / "fast.mcap")) == len(_messages())
