"""Services SIGKILLed mid-contact in real runs: the robot stops, the run fails loudly,
the recording keeps what happened. Numbers: docs/robustness.md."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import pytest

from protocol import Event, GroundTruth, RobotState, VelocityCommand
from services.recorder.mcap_writer import read_recording
from tests.support.robust_rig import (
    FORCE_LIMIT_N,
    LINK_DELAY_NS,
    ROBOT_PERIOD_NS,
    SENSOR_PERIOD_NS,
    WATCHDOG_NS,
    Run,
    stream,
)

pytestmark = pytest.mark.integration
P_CONTROLLER = f"{sys.executable} {Path(__file__).with_name('p_controller.py')}"
REPORT: dict[str, object] = {}


def _peak_force(rec: list) -> float:
    return max(math.hypot(*m.message.wrench_base[:3]) for m in stream(rec, "plant/truth"))


def _contiguous(msgs: list) -> bool:
    seqs = [m.message.seq for m in msgs]
    return seqs == list(range(seqs[0], seqs[0] + len(seqs)))


def _watchdog_checks(rec: list, controller_source: str) -> dict[str, float]:
    """Watchdog stop after the last command, in the robot server's own time base (ns).

    "Applied" is read from the robot states: the first state whose
    ``last_command_seq`` shows the last command comes from tick ``t_k``, the one
    before from ``t_{k-1}``, so the command was applied in ``(t_{k-1}, t_k]`` and
    the stop delay lies in ``[stop - t_k, stop - t_{k-1})``. (A state is stamped
    when the state link delivers it, STATE_LINK_DELAY after its tick.) The robot's
    own stamps are used, not arrival times: a starved host (2 shared cores) handles
    a command late, and the watchdog rightly counts from when it took effect.
    """
    cmds = [m for m in stream(rec, "robot/command") if m.message.source == controller_source]
    last = max(cmds, key=lambda m: m.message.seq).message
    assert isinstance(last, VelocityCommand)
    states = sorted((m for m in stream(rec, "robot/state")), key=lambda m: m.message.stamp_ns)
    k = next(i for i, m in enumerate(states) if m.message.last_command_seq >= last.seq)
    assert k > 0
    t_k = states[k].message.stamp_ns - LINK_DELAY_NS
    t_prev = states[k - 1].message.stamp_ns - LINK_DELAY_NS
    stops = [m.message for m in stream(rec, "events") if isinstance(m.message, Event)
             and m.message.kind == "watchdog_stop" and m.message.stamp_ns > t_prev]
    assert stops, "no watchdog_stop event after the last command"
    stop = stops[0].stamp_ns
    lower, upper = stop - t_k, stop - t_prev
    assert WATCHDOG_NS - ROBOT_PERIOD_NS <= lower <= WATCHDOG_NS + ROBOT_PERIOD_NS, lower
    assert upper >= WATCHDOG_NS, upper  # never before the command's validity ran out
    msgs = [m.message for m in states]
    first_stopped = next(s for s in msgs if isinstance(s, RobotState)
                         and s.mode == "watchdog_stop" and s.stamp_ns >= stop)
    assert first_stopped.stamp_ns - stop <= LINK_DELAY_NS
    tail = [s for s in msgs if s.stamp_ns > stop]
    assert tail, "no robot state after the stop"
    # The robot comes to rest: the tracked twist is zero at the end and stays stopped.
    assert {s.mode for s in tail} == {"watchdog_stop"}
    assert max(abs(x) for x in tail[-1].commanded_twist) == 0.0
    lag = max(m.log_time_ns - m.message.stamp_ns for m in states)
    return {"stop_after_applied_ms_lo": lower / 1e6, "stop_after_applied_ms_hi": upper / 1e6,
            "state_mode_change_after_stop_ms": (first_stopped.stamp_ns - stop) / 1e6,
            "robot_host_max_lag_ms": lag / 1e6, "commands": len(cmds)}


@pytest.mark.realtime
@pytest.mark.parametrize("victim", ["controller", "ft_sensor"])
def test_realtime_kill_mid_contact_watchdog_stops(tmp_path: Path, victim: str) -> None:
    run = Run(tmp_path, "realtime", 6.0)
    try:
        run.wait_contact(min_sample_s=1.5)
        run.kill(victim)
        rc = run.communicate()
    finally:
        run.close()
    assert rc != 0
    assert f"service {victim}" in run.stderr, run.stderr[-2000:]
    rec = read_recording(tmp_path / "recording.mcap")
    # the supervisor kept the rig up for the watchdog, then closed the file cleanly
    assert not rec.truncated, rec.tail_error
    nums = _watchdog_checks(rec, "controller")
    assert _peak_force(rec) < FORCE_LIMIT_N
    for k in ("robot/command", "ft/wrench", "plant/truth", "robot/state"):
        assert _contiguous(stream(rec, k)), k
    samples = stream(rec, "ft/wrench")
    cmds = stream(rec, "robot/command")
    if victim == "ft_sensor":
        # no sample, no command: the controller never acts on a stale error
        assert max(c.message.in_reply_to for c in cmds) == samples[-1].message.seq
        assert len(cmds) == len(samples)
    nums["peak_force_N"] = _peak_force(rec)
    REPORT[f"realtime_kill_{victim}"] = nums
    print(victim, nums)


def _frozen_checks(rec: list) -> dict[str, float]:
    """Lockstep: after the kill, simulated time does not run on unattended."""
    cmds = stream(rec, "robot/command")
    # The recording holds every command the robot server applied (the launcher records
    # what it hands to the robot): ran_on below counts from the last one really sent.
    states = [m.message for m in stream(rec, "robot/state")]
    assert all(isinstance(s, RobotState) for s in states)
    applied = {s.last_command_seq for s in states} - {-1}
    recorded = {m.message.seq for m in cmds}
    assert applied and applied <= recorded, sorted(applied - recorded)
    last_cmd = max(m.message.stamp_ns for m in cmds)
    truths = stream(rec, "plant/truth")
    assert all(isinstance(m.message, GroundTruth) for m in truths)
    last_truth = max(m.message.sim_ns for m in truths)
    ran_on = last_truth - last_cmd
    # At most to the next sample the dead controller should have answered (plus the
    # robot tick that waits for it): far less than the watchdog, so the robot never
    # ran on a command older than its validity.
    assert ran_on <= SENSOR_PERIOD_NS + ROBOT_PERIOD_NS, ran_on
    assert ran_on < WATCHDOG_NS
    modes = {m.message.mode for m in stream(rec, "robot/state")}
    assert modes == {"running"}, modes
    return {"sim_time_after_last_cmd_ms": ran_on / 1e6, "commands": len(cmds)}


@pytest.mark.parametrize("external", [False, True], ids=["builtin", "external"])
def test_lockstep_kill_controller_freezes_time_and_fails(tmp_path: Path, external: bool) -> None:
    run = Run(tmp_path, "lockstep", 60.0, controller=P_CONTROLLER if external else None)
    try:
        run.wait_contact(min_sample_s=1.5)
        run.kill("controller")
        rc = run.communicate()
    finally:
        run.close()
    assert rc != 0
    assert "controller" in run.stderr, run.stderr[-2000:]
    rec = read_recording(tmp_path / "recording.mcap")
    # the recording reaches the sample the kill came after (1.5 s of contact)
    assert max(m.message.sim_ns for m in stream(rec, "plant/truth")) >= 1_500_000_000
    nums = _frozen_checks(rec)
    nums["peak_force_N"] = _peak_force(rec)
    assert nums["peak_force_N"] < FORCE_LIMIT_N
    for k in ("robot/command", "ft/wrench", "plant/truth", "robot/state"):
        assert _contiguous(stream(rec, k)), k
    # everything up to the kill: the last sample the hub saw before the kill is there
    nums["recording_truncated"] = float(rec.truncated)
    REPORT[f"lockstep_kill_{'external' if external else 'builtin'}"] = nums
    print(nums)
