"""A protective stop stays a stop until someone unlocks it (issue 24), end to end.

The held-out run (default scenario, 150 ms sensor latency) stops once and stays
stopped; the scenario's operator unlocks at the same simulated instant in-process,
in lockstep and in realtime; ``forcehil unlock`` (a real process, a Zenoh get on
``robot/unlock``) is refused within UR's 5 s and accepted after, in realtime and in
lockstep. Loopback only, multicast scouting off (the hub of tests/support/robust_rig).
"""

from __future__ import annotations

import json
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
import zenoh

from protocol import DecodeError, Event, RobotState, UnlockReply, decode
from services.config.scenario import load_scenario
from services.launch import run_scenario
from services.launch.control import request_unlock
from services.recorder.mcap_writer import read_recording
from tests.support.robust_rig import REPO, Run

pytestmark = pytest.mark.integration

#: spring1d, tool on the surface, F_d far above the 50 N limit: the NVTS law presses
#: until the robot protective-stops, at 2.0 s (in-process figure).
PRESS = ("plant=spring1d", "motion.start_height_m=0.0", "desired_force_N=200")


def _robot_events(path: Path) -> list[Event]:
    return [m.message for m in read_recording(path) if isinstance(m.message, Event)
            and m.message.source == "robot_server"]


def test_delayed_sensor_run_stops_once_and_stays_stopped(tmp_path: Path) -> None:
    """The held-out run of issue 24: before, 162 stops and 161 re-enables in 100 s."""
    s = load_scenario("default", ["links.sensor.delay_ms=150"], duration_s=16.0)
    m = run_scenario(s, "inprocess", tmp_path)
    assert json.loads((tmp_path / "metrics.json").read_text())["safety"] == m["safety"]
    assert m["event_counts"].get("protective_stop") == 1
    assert "unlocked" not in m["event_counts"] and "reenabled" not in m["event_counts"]
    safety = m["safety"]
    (stop,) = safety["stops"]
    print(f"stop at {stop['t_s']:.3f} s, stopped {safety['time_stopped_s']:.3f} s "
          f"of {m['sim_s']:.3f} s")
    assert stop["kind"] == "protective_stop" and stop["until_s"] is None
    assert 5.0 < stop["t_s"] < 15.0  # diverging, past the critical latency
    assert safety["stopped_at_end"] is True
    assert safety["time_in_protective_stop_s"] == pytest.approx(m["sim_s"] - stop["t_s"],
                                                                abs=2e-3)
    assert safety["unlock"]["accepted"] == safety["unlock"]["refused"] == 0
    states = [it.message for it in read_recording(tmp_path / "recording.mcap")
              if isinstance(it.message, RobotState)]
    after = {st.mode for st in states if st.measured_ns * 1e-9 > stop["t_s"]}
    assert after == {"protective_stop"}


def test_operator_unlocks_at_the_same_instant_inprocess_and_in_lockstep(tmp_path: Path) -> None:
    s = load_scenario("default", [*PRESS, "operator.unlock_after_s=5"], duration_s=8.0)
    m_ip = run_scenario(s, "inprocess", tmp_path / "ip")
    m_ls = run_scenario(s, "lockstep", tmp_path / "ls")
    ev_ip = _robot_events(tmp_path / "ip" / "recording.mcap")
    ev_ls = _robot_events(tmp_path / "ls" / "recording.mcap")
    assert ev_ip == ev_ls
    kinds = [e.kind for e in ev_ip if e.kind != "rejected_message"]
    assert kinds[:3] == ["protective_stop", "unlocked", "protective_stop"]
    stop, unlocked = ev_ip[0], next(e for e in ev_ip if e.kind == "unlocked")
    assert unlocked.stamp_ns - stop.stamp_ns == 5_000_000_000
    assert unlocked.detail == "operator: unlocked 5.000 s after the stop"
    assert m_ip["safety"] == m_ls["safety"]
    assert m_ip["safety"]["unlock"]["accepted"] == 1
    assert [(st["t_s"], st["until_s"]) for st in m_ip["safety"]["stops"]][:1] == [
        (pytest.approx(stop.stamp_ns * 1e-9), pytest.approx(unlocked.stamp_ns * 1e-9))]


@pytest.mark.realtime
def test_operator_unlocks_after_5_s_of_rig_time_in_realtime(tmp_path: Path) -> None:
    s = load_scenario("default", [*PRESS, "operator.unlock_after_s=5"], duration_s=8.0)
    m = run_scenario(s, "realtime", tmp_path, shared=True)
    ev = _robot_events(tmp_path / "recording.mcap")
    stop = next(e for e in ev if e.kind == "protective_stop")
    (unlocked,) = [e for e in ev if e.kind == "unlocked"]
    # Simulated time in every runtime: realtime's rig time, on the robot's own timer.
    assert unlocked.stamp_ns - stop.stamp_ns == 5_000_000_000
    assert m["safety"]["unlock"]["accepted"] == 1


class _Events:
    """The robot server's events as the hub sees them (zenoh threads write)."""

    def __init__(self, session: zenoh.Session) -> None:
        self.lock = threading.Lock()
        self.events: list[Event] = []
        self.sub = session.declare_subscriber("forcehil/default/events", self._on)

    def _on(self, sample: zenoh.Sample) -> None:
        try:
            ev = decode(sample.payload.to_bytes(), Event)
        except DecodeError:
            return
        if ev.source == "robot_server":
            with self.lock:
                self.events.append(ev)

    def first(self, kind: str) -> Event | None:
        with self.lock:
            return next((e for e in self.events if e.kind == kind), None)


def _unlock_cli(hub: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "services.apps.cli", "unlock", "--rig", "default",
         "--mode", "client", "--connect", hub, "--timeout", "10"],
        capture_output=True, text=True, cwd=REPO, timeout=60)


def _wait(pred, timeout_s: float, run: Run) -> None:  # type: ignore[no-untyped-def]
    deadline = time.monotonic() + timeout_s
    while not pred():
        assert time.monotonic() < deadline, "condition not reached"
        assert run.popen.poll() is None, "run ended early"
        time.sleep(0.01)


@pytest.mark.realtime
@pytest.mark.parametrize("runtime", ["realtime", "lockstep"])
def test_forcehil_unlock_is_refused_within_5_s_and_accepted_after(
        tmp_path: Path, runtime: str) -> None:
    """Realtime: a request at once after the stop is refused, one (``forcehil unlock``)
    5.3 s later accepted. Lockstep runs faster than real time, so only the late request
    is timed (by the samples' simulated time); it lands at the robot server's next
    round."""
    duration = 20.0
    # Realtime with the emulated hardware in one process: fewer processes on a small
    # machine. The hub is a router (the rig's processes its clients): it routes the
    # CLI's query to the robot server's host, as a rig's router would.
    run = Run(tmp_path, runtime, duration, "desired_force_N=200", router=True,
              flags=("--shared-emulator",) if runtime == "realtime" else ())
    events = _Events(run.session)
    clis: list[subprocess.CompletedProcess[str]] = []
    early: UnlockReply | None = None
    try:
        _wait(lambda: events.first("protective_stop") is not None, 90.0, run)
        stop = events.first("protective_stop")
        assert stop is not None
        if runtime == "realtime":
            # From this process's session: a new process takes seconds to start on a
            # loaded machine, and this request must come within UR's 5 s.
            early = request_unlock(run.session, "default")
            t0 = run.watch.t0_ns
            assert t0 is not None
            # Rig time is CLOCK_MONOTONIC - t0.
            _wait(lambda: time.monotonic_ns() - t0 > stop.stamp_ns + 5_300_000_000, 30.0, run)
        else:
            _wait(lambda: run.watch.last_sample is not None
                  and run.watch.last_sample.sample_ns > stop.stamp_ns + 5_300_000_000,
                  120.0, run)
        clis.append(_unlock_cli(run.hub))
        _wait(lambda: events.first("unlocked") is not None, 30.0, run)
        assert run.communicate() == 0, run.stderr[-3000:]
    finally:
        events.sub.undeclare()
        run.close()
    (late,) = clis
    print(f"{runtime}: early {early}, late {late.stdout.strip()!r}")
    assert late.returncode == 0 and late.stdout.startswith("accepted at "), late
    recorded = [e for e in _robot_events(tmp_path / "recording.mcap")
                if e.kind in ("unlocked", "unlock_refused")]
    if early is not None:
        assert not early.accepted
        assert early.reason.endswith("s since the stop, the minimum is 5.0 s"), early
        assert early.reason.startswith("refused: ")
        refused, unlocked = recorded
        assert (refused.kind, refused.detail) == ("unlock_refused", f"request: {early.reason}")
        assert refused.stamp_ns == early.stamp_ns
        assert refused.values["since_stop_s"] < 5.0
    else:
        (unlocked,) = recorded
    assert unlocked.kind == "unlocked" and unlocked.values["since_stop_s"] >= 5.0
    assert unlocked.detail.startswith("request: unlocked ")
    assert late.stdout.strip() == (f"accepted at {unlocked.stamp_ns / 1e9:.3f} s: "
                                   f"{unlocked.detail.removeprefix('request: ')}")
    if runtime == "lockstep":
        assert unlocked.stamp_ns % 1_000_000 == 0  # a round's instant
    m = json.loads((tmp_path / "metrics.json").read_text())
    assert m["safety"]["unlock"]["accepted"] == 1
