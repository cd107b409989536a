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
from tests.support.ros2.netns import (
    forcehil_in_netns,
    forcehil_in_netns_together,
    node_cmd,
    pytest_in_netns,
    require_ros2,
)
from tests.support.tools import require_realtime_kept

pytestmark = [pytest.mark.integration, pytest.mark.slow]

DURATION = "6"
PI = "pi_force_node.py"


@pytest.fixture(autouse=True)
def _ros2() -> None:
    require_ros2()


def _args(out: Path, node: str, *extra: str, runtime: str = "lockstep") -> list[str]:
    return ["run", "default", "--runtime", runtime, "--duration", DURATION,
            "--quiet", "--out", str(out), "--ros2-controller", node, *extra]


def _run(out: Path, node: str, *extra: str,
         runtime: str = "lockstep") -> subprocess.CompletedProcess[str]:
    return forcehil_in_netns(_args(out, node, *extra, runtime=runtime))


def _metrics(out: Path) -> dict:
    return json.loads((out / "metrics.json").read_text())


def _events(out: Path) -> list:
    return [m.message for m in read_recording(out / "recording.mcap")
            if m.topic.endswith("/events")]


def test_pi_node_holds_force_in_lockstep_and_three_runs_are_identical(tmp_path: Path) -> None:
    # The three at once, each in a namespace of its own: lockstep owes the same recording
    # whatever the timing, and three rigs sharing the CPUs time each other differently.
    done = forcehil_in_netns_together([_args(tmp_path / f"r{i}", node_cmd(PI))
                                       for i in range(3)])
    runs = []
    for i, r in enumerate(done):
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


#: The emulated hardware's cores, whose timers are the rig's clock.
RIG_CORES = ("plant", "ft_sensor", "robot_server")


def _rig_lateness_p99_ns(m: dict) -> float:
    """The worst p99 timer lateness of the rig's cores (0 when none reported)."""
    sp = m.get("service_period") or {}
    return max((float(sp.get(n, {}).get("lateness_p99_ns") or 0.0) for n in RIG_CORES),
               default=0.0)


def _within(x: float | None, target: float, band: float) -> bool:
    return x is not None and abs(x - target) <= band


def _n(x: float | None) -> str:
    """A figure of the metrics (None: no sample in the statistics window)."""
    return "none" if x is None else f"{x:.3f}"


def _realtime_checks(m: dict, checks: list[tuple[bool, str]]) -> None:
    """Assert a realtime run's controller checks (the force band and what it rests on).

    They are judged whatever the timing, and a failure says how late the rig's timers
    were (``realtime_timing_warnings``): a timer a few ms late does not void a force band
    held by a 50 ms sensor. Only a run whose rig fell behind by more than one sensor
    period at p99 (the sensor no longer delivered each sample within its period: not a
    realtime run at all) is not taken as the controller's failure: skipped, with the
    reason, and under ``CI=true`` failed, so CI never loses the check. A run that passes
    passes, however late; a slow machine cannot turn a broken controller's run into a
    skip unless the rig itself was a sensor period behind.
    """
    failed = [what for ok, what in checks if not ok]
    if not failed:
        return
    period_ns = load_scenario("default").robot.sensor.period_ms * 1e6
    late = realtime_timing_warnings(m)
    why = "; ".join(failed) + ". Rig timing: " + ("; ".join(late) or "kept (p99 <= 1 ms)")
    if _rig_lateness_p99_ns(m) > period_ns:
        require_realtime_kept(
            f"realtime not kept: the rig's timers were more than one sensor period "
            f"({period_ns / 1e6:g} ms) late at p99, so the checks say nothing about the "
            f"controller: {why}")
    pytest.fail(why)


@pytest.mark.realtime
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
    mean, f_d, n = m["mean_force_N"], m["F_d_N"], m["n_samples"]
    _realtime_checks(m, [
        (rs["link.command.delivered"] >= 0.9 * n,
         f"{rs['link.command.delivered']:.0f} twists delivered for {n} samples"),
        (rs.get("rejected.robot/command", 0) == 0,
         f"{rs.get('rejected.robot/command', 0):.0f} twists rejected"),
        (_within(mean, f_d, 0.2), f"mean force {_n(mean)} N, F_d {f_d:g} +- 0.2 N")])


@pytest.mark.realtime
def test_hostile_twists_are_rejected_counted_and_the_rig_keeps_regulating(
        tmp_path: Path) -> None:
    # Every 4th answer is NaN, inf, 50 m/s or in frame tool0, in turn.
    out = tmp_path / "hostile"
    r = _run(out, node_cmd(PI, "hostile_every:=4"), "--shared-emulator", runtime="realtime")
    assert r.returncode == 0, r.stderr[-3000:]
    m = _metrics(out)
    rejected = m["services"]["robot_server"]["values"].get("rejected.robot/command", 0)
    n_samples = m["n_samples"]
    frame = [e for e in _events(out) if e.source == "forcehil_bridge"]
    assert frame and "'tool0'" in frame[0].detail and frame[0].values["count"] >= 1
    assert not [e for e in _events(out) if e.kind == "protective_stop"]
    mean, mx, f_d = m["mean_force_N"], m["max_force_N"], m["F_d_N"]
    _realtime_checks(m, [  # one answer in four is lost
        # Counted as the robot server handles them: a rig seconds behind has not yet.
        (rejected >= 0.9 * n_samples / 4 - 2,
         f"{rejected:.0f} twists rejected for {n_samples} samples, one in four hostile"),
        (_within(mean, f_d, 0.5), f"mean force {_n(mean)} N, F_d {f_d:g} +- 0.5 N"),
        (mx is not None and mx < 2 * f_d, f"max force {_n(mx)} N, not below 2 F_d")])


def test_a_node_on_a_wrong_topic_fails_the_run_naming_both(tmp_path: Path) -> None:
    t0 = time.monotonic()
    # No publisher on the twist topic ever comes: 1 s of the bridge's wait for one (5 s by
    # default) is enough to see that it goes on without.
    r = _run(tmp_path / "wrong", node_cmd(PI, "twist_topic:=/wrong/twist"),
             "--set", "ros2.twist_wait_s=1")
    took = time.monotonic() - t0
    assert r.returncode == 1
    assert "/servo_node/delta_twist_cmds" in r.stderr, r.stderr[-3000:]
    assert "/wrong/twist (geometry_msgs/msg/TwistStamped): " in r.stderr, r.stderr[-3000:]
    # Bounded: start-up, then at most 1 s for a twist publisher and 8 s for the answer
    # (not the 30 s token wait, nor a hang); the timing itself is the benchmarks' business.
    assert took < 120.0, took
    assert "within 8 s of the sample" in r.stderr, r.stderr[-3000:]


@pytest.mark.realtime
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


PLUGIN_USER_TESTS = """
import json

def test_holds_force(forcehil_rig):
    r = forcehil_rig.run(latency_sensor_ms=20)
    assert r.stable, r.verdict
    m = json.loads((r.out_dir / "metrics.json").read_text())
    assert abs(m["mean_force_N"] - m["F_d_N"]) <= 0.2, m
    # the bridge with the user's node beside it was the controller (the launcher ends
    # both when the run is over: they are one process group)
    assert "pi_force_node.py" in m["controller_cmd"], m["controller_cmd"]
    assert m["recording_complete"] is True

def test_a_false_claim_fails(forcehil_rig):
    assert not forcehil_rig.run(latency_sensor_ms=20).stable
"""


def test_the_pytest_plugin_runs_a_ros2_node(tmp_path: Path) -> None:
    # A user's test file, run by pytest with the plugin (its entry point) and the node
    # behind the bridge: the suite's run_point in lockstep, as `suite --ros2-controller`.
    user = tmp_path / "test_user_rig.py"
    user.write_text(PLUGIN_USER_TESTS)
    r = pytest_in_netns(["-q", "-p", "no:cacheprovider", "--rootdir", str(tmp_path),
                         "--forcehil-ros2-controller", node_cmd(PI),
                         "--forcehil-duration", DURATION, str(user)])
    out = r.stdout + r.stderr[-2000:]
    assert "1 failed, 1 passed" in r.stdout, out
    assert "test_a_false_claim_fails" in r.stdout, out
