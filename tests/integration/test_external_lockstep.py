"""A swapped controller gets the built-in controller's lockstep (PROTOCOL.md, "Lockstep").

Real processes over Zenoh on 127.0.0.1: the launcher, the recorder, and a
controller that speaks only the wire (tests/support/controllers/).
"""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

from services.config.scenario import load_scenario
from services.launch import RunFailed, run_scenario
from services.recorder.mcap_writer import read_recording

pytestmark = pytest.mark.integration

CONTROLLERS = Path(__file__).resolve().parents[1] / "support" / "controllers"
#: Runtime machinery (wall-time waits, rounds), not the rig's behaviour.
RUNTIME_KEYS = ("/clock/", "/stats/")


def _cmd(name: str) -> str:
    return f"{sys.executable} {CONTROLLERS / name}"


def recording(path: Path) -> dict[str, list]:
    """Every message of every topic but the runtime's, per key, in log order."""
    out: dict[str, list] = {}
    for m in read_recording(path):
        if not any(x in m.topic for x in RUNTIME_KEYS):
            out.setdefault(m.topic, []).append((m.log_time_ns, m.message))
    return out


def test_external_controller_reading_wrench_and_state_is_deterministic(tmp_path: Path) -> None:
    s = load_scenario("default", [], duration_s=20.0)
    runs = []
    for i in range(5):
        m = run_scenario(s, "lockstep", tmp_path / f"r{i}", controller_cmd=_cmd("pi_state.py"))
        assert m["recording_complete"] is True
        runs.append(recording(tmp_path / f"r{i}" / "recording.mcap"))
    first = runs[0]
    k = f"forcehil/{s.rig}"
    assert len(first[f"{k}/robot/command"]) >= 0.9 * 20.0 / 0.05  # it answered every sample
    assert len(first[f"{k}/robot/state"]) >= 20.0 / 0.008
    for i, other in enumerate(runs[1:], start=1):
        assert set(other) == set(first), i
        for topic in first:
            assert other[topic] == first[topic], (i, topic)


def test_builtin_law_in_an_external_process_gives_the_builtin_recording(tmp_path: Path) -> None:
    s = load_scenario("default", [], duration_s=8.0)
    run_scenario(s, "lockstep", tmp_path / "builtin")
    m = run_scenario(s, "lockstep", tmp_path / "external", controller_cmd=_cmd("builtin_law.py"))
    assert m["recording_complete"] is True
    a = recording(tmp_path / "builtin" / "recording.mcap")
    b = recording(tmp_path / "external" / "recording.mcap")
    assert set(a) == set(b)
    assert len(a[f"forcehil/{s.rig}/robot/command"]) > 100
    for topic in a:
        assert a[topic] == b[topic], topic


def test_rejected_replies_are_answers_and_counted(tmp_path: Path,
                                                  monkeypatch: pytest.MonkeyPatch) -> None:
    count = tmp_path / "sent_invalid.txt"
    monkeypatch.setenv("ALT_COUNT_FILE", str(count))
    s = load_scenario("default", [], duration_s=6.0)
    m = run_scenario(s, "lockstep", tmp_path / "run", controller_cmd=_cmd("alternating.py"))
    assert m["recording_complete"] is True
    sent_bad = int(count.read_text())
    assert sent_bad >= 0.45 * 6.0 / 0.05
    rs = m["services"]["robot_server"]["values"]
    assert rs["rejected.robot/command"] == sent_bad, rs
    rec = recording(tmp_path / "run" / "recording.mcap")
    # the valid half was applied: the robot server's last applied command moved on
    states = [msg for _, msg in rec[f"forcehil/{s.rig}/robot/state"]]
    assert states[-1].last_command_seq >= 0.9 * (6.0 / 0.05) - 2


def test_silence_fails_the_run_naming_the_sample(tmp_path: Path) -> None:
    # Answers nothing: the run must fail (not hang), naming what it waited for.
    script = tmp_path / "mute.py"
    script.write_text(
        "import sys\n"
        f"sys.path.insert(0, {str(CONTROLLERS)!r})\n"
        "from wire import open_session, serve\n"
        "serve(open_session(), {'ft/wrench': lambda m: None})\n")
    s = load_scenario("default", ["plant=spring1d"], duration_s=2.0)
    with pytest.raises(RunFailed, match=r"in_reply_to >= 0 .*t=\d+ ns"):
        run_scenario(s, "lockstep", tmp_path / "run", controller_cmd=f"{sys.executable} {script}")


def test_inprocess_with_a_controller_fails_before_writing(tmp_path: Path) -> None:
    s = load_scenario("default", ["plant=spring1d"], duration_s=1.0)
    out = tmp_path / "never"
    with pytest.raises(RunFailed, match="networked runtime"):
        run_scenario(s, "inprocess", out, controller_cmd="true")
    assert not out.exists()
