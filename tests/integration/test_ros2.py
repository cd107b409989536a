"""A ROS 2 controller, unmodified, through the bridge (docs/ros2.md).

Real rclpy nodes (tests/support/ros2/) over Fast DDS, the rig over Zenoh on loopback,
all in a private network namespace (tests/support/ros2/netns.py). Short runs: the
default scenario's contact settles in about a second.
"""

from __future__ import annotations

import json
import subprocess
import time
from pathlib import Path

import pytest

from services.config.scenario import load_scenario
from services.launch import run_scenario
from services.launch.run import realtime_timing_warnings
from services.recorder.mcap_writer import read_recording
from tests.integration.test_external_lockstep import recording
from tests.support.ros2.netns import forcehil_in_netns, node_cmd, require_ros2

pytestmark = [pytest.mark.integration, pytest.mark.slow]

DURATION = "6"
PI = "pi_force_node.py"


@pytest.fixture(autouse=True)
def _ros2() -> None:
    require_ros2()


def _run(out: Path, node: str, *extra: str,
         runtime: str = "lockstep") -> subprocess.CompletedProcess[str]:
    return forcehil_in_netns(["run", "default", "--runtime", runtime, "--duration", DURATION,
                              "--quiet", "--out", str(out), "--ros2-controller", node, *extra])


def _metrics(out: Path) -> dict:
    return json.loads((out / "metrics.json").read_text())


def _events(out: Path) -> list:
    return [m.message for m in read_recording(out / "recording.mcap")
            if m.topic.endswith("/events")]


def test_pi_node_holds_force_in_lockstep_and_three_runs_are_identical(tmp_path: Path) -> None:
    runs = []
    for i in range(3):
        r = _run(tmp_path / f"r{i}", node_cmd(PI))
        assert r.returncode == 0, r.stderr[-3000:]
        runs.append(recording(tmp_path / f"r{i}" / "recording.mcap"))
    m = _metrics(tmp_path / "r0")
    assert m["recording_complete"] is True
    assert abs(m["mean_force_N"] - m["F_d_N"]) <= 0.2, m
    # lockstep: the launcher records (no recorder process)
    assert m["service_exit_codes"] == {"controller": 0, "ros2_node": 0}
    k = "forcehil/default"
    assert len(runs[0][f"{k}/robot/command"]) == len(runs[0][f"{k}/ft/wrench"]) > 100
    for other in runs[1:]:
        assert set(other) == set(runs[0])
        for topic in runs[0]:
            assert other[topic] == runs[0][topic], topic


def test_builtin_law_as_a_ros2_node_gives_the_builtin_recording(tmp_path: Path) -> None:
    s = load_scenario("default", [], duration_s=float(DURATION))
    run_scenario(s, "inprocess", tmp_path / "builtin")
    r = _run(tmp_path / "ros2", node_cmd("builtin_law_node.py"))
    assert r.returncode == 0, r.stderr[-3000:]
    a = recording(tmp_path / "builtin" / "recording.mcap")
    b = recording(tmp_path / "ros2" / "recording.mcap")
    assert set(a) == set(b)
    assert len(a["forcehil/default/robot/command"]) > 100
    for topic in a:
        assert a[topic] == b[topic], topic


def _timing_kept(m: dict) -> None:
    """Skip the force checks of a realtime run whose timers ran late (the rig says so:
    a machine with more busy processes than cores keeps no realtime timing)."""
    late = realtime_timing_warnings(m)
    if late:
        pytest.skip("realtime timing was not kept on this machine, so the force band "
                    f"says nothing about the controller: {late[0]}")


def test_pi_node_holds_force_in_realtime(tmp_path: Path) -> None:
    # The node also calls the dashboard's unlock once: with no protective stop to
    # release, the rig refuses, and says why.
    unlock = tmp_path / "unlock.txt"
    r = _run(tmp_path / "rt", node_cmd(PI, "unlock_after:=3", f"unlock_result:={unlock}"),
             "--shared-emulator", runtime="realtime")
    assert r.returncode == 0, r.stderr[-3000:]
    ok, _, reason = unlock.read_text().partition(" ")
    assert ok == "False" and reason, reason
    m = _metrics(tmp_path / "rt")
    rs = m["services"]["robot_server"]["values"]
    assert rs["link.command.delivered"] > 0, rs  # the node's twists reached the robot
    _timing_kept(m)
    assert rs["link.command.delivered"] >= 0.9 * m["n_samples"], rs
    assert rs["rejected.robot/command"] == 0, rs
    assert abs(m["mean_force_N"] - m["F_d_N"]) <= 0.2, m


def test_hostile_twists_are_rejected_counted_and_the_rig_keeps_regulating(
        tmp_path: Path) -> None:
    # Every 4th answer is NaN, inf, 50 m/s or in frame tool0, in turn.
    out = tmp_path / "hostile"
    r = _run(out, node_cmd(PI, "hostile_every:=4"), "--shared-emulator", runtime="realtime")
    assert r.returncode == 0, r.stderr[-3000:]
    m = _metrics(out)
    rejected = m["services"]["robot_server"]["values"]["rejected.robot/command"]
    n_samples = m["n_samples"]
    assert rejected >= 0.9 * n_samples / 4 - 2, (rejected, n_samples)
    frame = [e for e in _events(out) if e.source == "forcehil_bridge"]
    assert frame and "'tool0'" in frame[0].detail and frame[0].values["count"] >= 1
    assert not [e for e in _events(out) if e.kind == "protective_stop"]
    _timing_kept(m)
    assert abs(m["mean_force_N"] - m["F_d_N"]) <= 0.5, m  # one answer in four is lost
    assert m["max_force_N"] < 2 * m["F_d_N"], m


def test_a_node_on_a_wrong_topic_fails_the_run_naming_both(tmp_path: Path) -> None:
    t0 = time.monotonic()
    r = _run(tmp_path / "wrong", node_cmd(PI, "twist_topic:=/wrong/twist"))
    took = time.monotonic() - t0
    assert r.returncode == 1
    assert "/servo_node/delta_twist_cmds" in r.stderr, r.stderr[-3000:]
    assert "/wrong/twist (geometry_msgs/msg/TwistStamped): " in r.stderr, r.stderr[-3000:]
    # Bounded: start-up, then at most 5 s for a twist publisher and 8 s for the answer
    # (not the 30 s token wait, nor a hang); the timing itself is the benchmarks' business.
    assert took < 120.0, took
    assert "within 8 s of the sample" in r.stderr, r.stderr[-3000:]


def test_a_dead_node_is_a_dead_controller(tmp_path: Path) -> None:
    out = tmp_path / "dead"
    r = _run(out, node_cmd(PI, "die_after:=5"), "--shared-emulator", runtime="realtime")
    assert r.returncode == 1
    assert "the ROS 2 node" in r.stderr and "status -9" in r.stderr, r.stderr[-3000:]
    assert [e for e in _events(out) if e.kind == "watchdog_stop"]


def test_check_controller_with_a_ros2_node(tmp_path: Path) -> None:
    # A budget no busy machine misses: the checks here are the protocol's, not timing.
    r = forcehil_in_netns(["check-controller", "--budget-ms", "1000",
                           "--ros2-controller", node_cmd(PI)])
    assert r.returncode == 0, r.stdout + r.stderr[-2000:]
    assert "PASS uses sample_ns for time" in r.stdout
    assert "PASS answers every sample (restart)" in r.stdout
