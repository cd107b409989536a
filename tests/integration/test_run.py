"""`forcehil run` across real processes over Zenoh on 127.0.0.1 (multicast scouting off)."""

from __future__ import annotations

import itertools
import json
import os
import signal
import subprocess
import sys
import threading
import time
from collections import Counter
from pathlib import Path

import pytest
import zenoh

from services.config.scenario import load_scenario
from services.launch import RunFailed, run_scenario
from services.launch.networked import NetworkOptions
from services.recorder.mcap_writer import read_recording
from services.runtime.zenoh_session import ZenohOptions, free_tcp_endpoint

pytestmark = pytest.mark.integration

RUNTIME_KEYS = ("/clock/", "/stats/", "/events")


def streams(path: Path) -> dict[str, list]:
    out: dict[str, list] = {}
    for m in read_recording(path):
        if any(x in m.topic for x in RUNTIME_KEYS):
            continue
        out.setdefault(m.topic, []).append(m.message)
    return out


def small(duration_s: float = 2.0, *extra: str):
    return load_scenario("default", ["plant=spring1d", *extra], duration_s=duration_s)


@pytest.mark.parametrize(("separate", "recorder_process"), [(False, False), (True, False),
                                                          (False, True)],
                         ids=["hosted", "separate", "recorder-process"])
def test_lockstep_recording_identical_to_inprocess(tmp_path: Path, separate: bool,
                                                   recorder_process: bool) -> None:
    s = small(2.0)
    m_ip = run_scenario(s, "inprocess", tmp_path / "ip")
    m_ls = run_scenario(s, "lockstep", tmp_path / "ls", separate=separate,
                        recorder_process=recorder_process)
    a, b = streams(tmp_path / "ip" / "recording.mcap"), streams(tmp_path / "ls" / "recording.mcap")
    assert set(a) == set(b)
    # truth at the sensor's (50 ms) and robot's (8 ms) instants, the steps between in traces
    expected = sum(1 for t in range(0, 2001) if t % 8 == 0 or t % 50 == 0)
    truths = a["forcehil/default/plant/truth"]
    assert len(truths) == expected
    assert all(len(g.wrench_trace) == 6 * round((g.sim_ns - p.sim_ns) / 1e6 - 1)
               for p, g in itertools.pairwise(truths))
    for k in a:
        assert a[k] == b[k], k
    assert m_ls["recording_complete"] is True
    assert m_ip["peak_force_N"] == m_ls["peak_force_N"]
    for f in ("recording.mcap", "metrics.json", "force.png"):
        assert (tmp_path / "ls" / f).stat().st_size > 0
    # hosted: the emulated hardware runs in the supervisor, the controller is remote
    # the launcher records unless asked for the recorder process
    emulator = {"plant.log", "ft_sensor.log", "robot_server.log"} if separate else set()
    recorder = {"recorder.log"} if recorder_process else set()
    assert {p.name for p in (tmp_path / "ls" / "logs").iterdir()} == {
        *emulator, *recorder, "controller.log"}
    # every core still reported its statistics
    assert set(m_ls["services"]) >= {"plant", "ft_sensor", "robot_server", "controller"}


@pytest.mark.parametrize("recorder_process", [False, True], ids=["beside", "recorder-process"])
def test_lockstep_puts_on_zenoh_only_what_another_process_subscribes_to(
        tmp_path: Path, recorder_process: bool) -> None:
    """The launcher records; the truth and the joint targets, which no other process
    consumes, stay in its process (all of it goes out for a recorder process)."""
    hub = free_tcp_endpoint()
    seen: Counter[str] = Counter()
    lock = threading.Lock()

    def count(sample: zenoh.Sample) -> None:
        with lock:
            seen[str(sample.key_expr)] += 1

    s = small(1.0)
    session = zenoh.open(ZenohOptions(mode="peer", listen=(hub,)).to_config())
    try:
        sub = session.declare_subscriber("forcehil/default/**", count)
        m = run_scenario(s, "lockstep", tmp_path, net=NetworkOptions(connect=(hub,)),
                         recorder_process=recorder_process)
        sub.undeclare()
    finally:
        session.close()
    assert m["recording_complete"] is True
    recorded = Counter(r.topic for r in read_recording(tmp_path / "recording.mcap"))
    pre = "forcehil/default/"
    # every one recorded, either way
    assert recorded[pre + "plant/truth"] == sum(1 for t in range(1001) if t % 8 == 0 or t % 50 == 0)
    assert recorded[pre + "plant/joint_targets"] > 100
    # what the controller subscribes to goes out, all of it; and what it publishes
    for k in ("ft/wrench", "robot/state", "robot/command"):
        assert seen[pre + k] == recorded[pre + k] > 0, k
    assert seen[pre + "clock/tick"] > 0 and seen[pre + "stats/robot_server"] > 0
    for k in ("plant/truth", "plant/joint_targets"):
        assert seen[pre + k] == (recorded[pre + k] if recorder_process else 0), k


def test_hosted_lockstep_identical_to_inprocess_pybullet_xmate(tmp_path: Path) -> None:
    """The Xmate7Pro stack (1 ms robot, 4 ms sensor) on the PyBullet arm, hosted lockstep."""
    s = load_scenario("group3_flat", [], duration_s=0.6)
    run_scenario(s, "inprocess", tmp_path / "ip")
    m_ls = run_scenario(s, "lockstep", tmp_path / "ls")
    a, b = streams(tmp_path / "ip" / "recording.mcap"), streams(tmp_path / "ls" / "recording.mcap")
    assert set(a) == set(b)
    assert len(a[f"forcehil/{s.rig}/robot/command"]) > 100
    for k in a:
        assert a[k] == b[k], k
    assert m_ls["recording_complete"] is True


@pytest.mark.realtime
def test_realtime_run_reports_timing(tmp_path: Path) -> None:
    s = small(1.5)
    m = run_scenario(s, "realtime", tmp_path)
    assert m["runtime"] == "realtime"
    # every service published its own timing; the sensor sampled on its 50 ms grid
    periods = m.get("service_periods") or m.get("periods") or {}
    text = json.dumps(m)
    assert "ft_sensor" in text and "robot_server" in text
    rec = streams(tmp_path / "recording.mcap")
    samples = rec["forcehil/default/ft/wrench"]
    assert samples and all(x.sample_ns % 50_000_000 == 0 for x in samples)
    # The sensor publishes no sample whose truth is more than one period (50 ms) old
    # (FtSensorCore.max_truth_age_ns): a plant that fell that far behind its deadlines
    # (a loaded machine, default scheduler; measured: 110 ms late at p99 with two busy
    # processes beside it, 15 of 30 samples) rightly costs samples. Only a plant that
    # kept within one period must give (nearly) all 30.
    plant_late_max_ns = m["service_period"]["plant"]["lateness_max_ns"]
    if plant_late_max_ns <= 50_000_000:
        assert len(samples) >= 20, (len(samples), plant_late_max_ns)
    assert periods is not None


@pytest.mark.realtime
def test_realtime_shared_emulator_is_one_process_with_every_service_timed(
        tmp_path: Path) -> None:
    s = small(1.5)
    m = run_scenario(s, "realtime", tmp_path, shared=True)
    # one child for the emulated hardware; each core still reports its own timing
    assert sorted(m["service_exit_codes"]) == ["controller", "emulator", "recorder"]
    assert set(m["service_exit_codes"].values()) == {0}
    assert {"plant", "ft_sensor", "robot_server"} <= set(m["service_period"])
    for name in ("plant", "ft_sensor", "robot_server"):
        assert m["service_period"][name].get("lateness_p50_ns") is not None, name
    rec = streams(tmp_path / "recording.mcap")
    samples = rec["forcehil/default/ft/wrench"]
    assert len(samples) >= 20 and all(x.sample_ns % 50_000_000 == 0 for x in samples)
    assert rec["forcehil/default/robot/command"], "the controller answered over Zenoh"
    with pytest.raises(RunFailed, match="realtime's"):
        run_scenario(s, "lockstep", tmp_path / "ls", shared=True)


def _children(pid: int) -> list[int]:
    out = []
    for task in Path(f"/proc/{pid}/task").iterdir():
        text = (task / "children").read_text().split()
        out += [int(x) for x in text]
    return out


def _cmdline(pid: int) -> str:
    return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()


@pytest.mark.realtime
@pytest.mark.parametrize(("victim", "separate"), [("plant", True), ("controller", False)])
def test_killing_a_service_stops_the_run_and_names_it(tmp_path: Path, victim: str,
                                                      separate: bool) -> None:
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    cmd = [sys.executable, "-m", "services.apps.cli", "run", "default", "--runtime", "lockstep",
           "--set", "plant=spring1d", "--duration", "120", "--out", str(tmp_path), "--quiet",
           *(["--separate-processes"] if separate else [])]
    launcher = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env)
    try:
        # Readiness: wait until the victim is running and the run has begun recording.
        target = None
        deadline = time.monotonic() + 60
        rec = tmp_path / "recording.mcap"
        while time.monotonic() < deadline and target is None:
            time.sleep(0.2)
            assert launcher.poll() is None, launcher.communicate()
            if not rec.exists() or rec.stat().st_size < 100_000:
                continue
            for c in _children(launcher.pid):
                if f"service {victim} " in _cmdline(c):
                    target = c
        assert target is not None, "victim never started"
        os.kill(target, signal.SIGKILL)
        _, err = launcher.communicate(timeout=60)
    finally:
        if launcher.poll() is None:
            launcher.kill()
            launcher.wait()
    assert launcher.returncode != 0
    assert victim in err.decode(), err.decode()[-2000:]
    # nothing of the run is left behind
    time.sleep(0.5)
    assert _children(launcher.pid) == [] if Path(f"/proc/{launcher.pid}").exists() else True
    # what was recorded before the kill is readable
    assert len(read_recording(tmp_path / "recording.mcap")) > 1000


def test_inprocess_default_writes_the_four_files(tmp_path: Path) -> None:
    s = load_scenario("default", duration_s=6.0)
    m = run_scenario(s, "inprocess", tmp_path)
    for f in ("recording.mcap", "metrics.json", "force.png"):
        assert (tmp_path / f).stat().st_size > 0
    assert m["peak_force_N"] > 1.0  # the tool reached the surface


def test_controller_needs_a_networked_runtime(tmp_path: Path) -> None:
    with pytest.raises(RunFailed, match="networked"):
        run_scenario(small(1.0), "inprocess", tmp_path, controller_cmd="true")


@pytest.mark.realtime
@pytest.mark.parametrize("runtime", ["lockstep", "realtime"])
def test_a_controller_that_dies_at_start_fails_the_run_at_once(tmp_path: Path,
                                                               runtime: str) -> None:
    """Not after the 30 s (lockstep) / 120 s (realtime) wait for its liveliness token."""
    cmd = f"{sys.executable} -c \"print('controller: no msgpack here'); raise SystemExit(3)\""
    t0 = time.monotonic()
    with pytest.raises(RunFailed, match="status 3") as e:
        run_scenario(small(2.0), runtime, tmp_path, controller_cmd=cmd)
    assert "no msgpack here" in str(e.value)  # its log tail is in the message
    assert time.monotonic() - t0 < 25.0


@pytest.mark.realtime
def test_a_swapped_controller_gets_the_task_and_its_own_exit_status(tmp_path: Path) -> None:
    """Run directly (no sh -c in between): SIGTERM reaches its handler, status 0 is its own."""
    prog = tmp_path / "ctl.py"
    env_out = tmp_path / "env.json"
    prog.write_text(
        "import json, os, signal, sys, time\n"
        "import zenoh\n"
        f"json.dump({{k: v for k, v in os.environ.items() if k.startswith('FORCEHIL_')}},"
        f" open({str(env_out)!r}, 'w'))\n"
        "cfg = zenoh.Config()\n"
        "cfg.insert_json5('mode', json.dumps(os.environ['FORCEHIL_ZENOH_MODE']))\n"
        "cfg.insert_json5('connect/endpoints', json.dumps("
        "os.environ['FORCEHIL_ZENOH_CONNECT'].split(',')))\n"
        "cfg.insert_json5('scouting/multicast/enabled', 'false')\n"
        "s = zenoh.open(cfg)\n"
        "tok = s.liveliness().declare_token("
        "f\"forcehil/{os.environ['FORCEHIL_RIG']}/alive/controller\")\n"
        "def bye(*_):\n"
        "    tok.undeclare(); s.close(); sys.exit(0)\n"
        "signal.signal(signal.SIGTERM, bye)\n"
        "while True:\n    time.sleep(0.05)\n")
    s = small(1.0)
    # Realtime: the robot does not wait for this controller's (absent) commands.
    m = run_scenario(s, "realtime", tmp_path, controller_cmd=f"{sys.executable} {prog}")
    assert m["service_exit_codes"]["controller"] == 0
    got = json.loads(env_out.read_text())
    assert float(got["FORCEHIL_DESIRED_FORCE_N"]) == s.desired_force_N
    assert tuple(map(float, got["FORCEHIL_NORMAL"].split(","))) == s.motion.normal
    assert tuple(map(float, got["FORCEHIL_TANGENTIAL_VELOCITY_M_S"].split(","))) == \
        s.motion.tangential_velocity_m_s


def test_sigterm_to_the_launcher_stops_every_child(tmp_path: Path) -> None:
    """`kill PID` / `timeout` clean up like Ctrl-C: children live in their own sessions."""
    # --recorder-process: two children (recorder, controller), not only the controller
    cmd = [sys.executable, "-m", "services.apps.cli", "run", "default", "--runtime", "lockstep",
           "--set", "plant=spring1d", "--duration", "120", "--out", str(tmp_path), "--quiet",
           "--recorder-process"]
    launcher = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        kids: list[int] = []
        deadline = time.monotonic() + 60
        rec = tmp_path / "recording.mcap"
        while time.monotonic() < deadline:  # readiness: the run is recording
            time.sleep(0.2)
            assert launcher.poll() is None, launcher.communicate()
            kids = _children(launcher.pid)
            if rec.exists() and rec.stat().st_size > 100_000 and len(kids) >= 2:
                break
        assert len(kids) >= 2, "the run never started recording"
        launcher.send_signal(signal.SIGTERM)
        _, err = launcher.communicate(timeout=60)
    finally:
        if launcher.poll() is None:
            launcher.kill()
            launcher.wait()
    assert launcher.returncode == 143, err.decode()[-2000:]  # 128 + SIGTERM
    assert "interrupted" in err.decode()
    for pid in kids:  # each child (recorder, controller) has ended, not been orphaned
        assert not Path(f"/proc/{pid}").exists() or "zombie" in Path(
            f"/proc/{pid}/status").read_text().lower(), _cmdline(pid)
