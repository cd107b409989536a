"""The `forcehil` command line: help for every subcommand, validate's exit codes."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from services.apps.cli import build_parser, main

SUBCOMMANDS = ["run", "validate", "paper", "suite", "check-controller", "bench", "service"]


def forcehil(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "services.apps.cli", *args], capture_output=True,
                          text=True, timeout=120, check=False)


def test_help_lists_every_subcommand() -> None:
    res = forcehil("--help")
    assert res.returncode == 0
    for name in SUBCOMMANDS:
        assert name in res.stdout


@pytest.mark.parametrize("name", SUBCOMMANDS)
def test_every_subcommand_has_help(name: str, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as e:
        build_parser().parse_args([name, "--help"])
    assert e.value.code == 0
    assert "usage: forcehil " + name in capsys.readouterr().out


def test_validate_ok_and_broken(tmp_path: Path) -> None:
    ok = forcehil("validate", "configs/scenarios/default.yaml")
    assert ok.returncode == 0 and "ok" in ok.stdout
    bad = tmp_path / "bad.yaml"
    bad.write_text("robot: ur5\nenvironment: flat_iron_box_shell\ncontroller: nvts_ur5\n"
                   "desired_force_N: ten\nduration_s: 10\nsteady_from_s: 5\nseed: 1\n")
    res = forcehil("validate", str(bad))
    assert res.returncode == 2
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and "desired_force_N" in lines[0] and str(bad) in lines[0]
    assert "Traceback" not in res.stderr


def test_run_with_a_broken_scenario_exits_2_before_starting_anything(tmp_path: Path) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text("robot: ur5\nenvironment: flat_iron_box_shell\ncontroller: nvts_ur5\n"
                   "desired_force_N: 10\nduration_s: 10\nsteady_from_s: 5\nseed: 1\n"
                   "links: {sensor: {delay_ms: -3}}\n")
    out = tmp_path / "out"
    assert main(["run", str(bad), "--out", str(out)]) == 2
    assert not out.exists()


def test_set_override_errors_name_the_path() -> None:
    res = forcehil("validate", "configs/scenarios/default.yaml",
                   "--set", "robot.server.period_ms=0")
    assert res.returncode == 2 and "robot.server.period_ms" in res.stderr


def test_packages_import() -> None:
    res = subprocess.run([sys.executable, "-c", "import protocol, services"], timeout=60,
                         check=False)
    assert res.returncode == 0


def test_the_shared_emulator_is_realtime_only() -> None:
    res = forcehil("service", "emulator", "--scenario", "smoke", "--runtime", "lockstep")
    assert res.returncode == 2 and "realtime only" in res.stderr
    res = forcehil("run", "smoke", "--runtime", "inprocess", "--shared-emulator")
    assert res.returncode == 1 and "--shared-emulator is realtime's" in res.stderr


def test_realtime_timing_warnings_name_each_late_service() -> None:
    from services.launch.run import realtime_timing_warnings

    m = {"service_period": {
        "plant": {"lateness_p99_ns": 4.8e6, "lateness_max_ns": 11.9e6, "overruns": 1278.0},
        "ft_sensor": {"lateness_p99_ns": 0.2e6, "lateness_max_ns": 0.9e6, "overruns": 0.0},
        "controller": {"overruns": 0.0}}}
    assert realtime_timing_warnings(m) == [
        "plant: timers late by 4.8 ms at p99 (max 11.9 ms), 1278 overruns"]
    assert realtime_timing_warnings(m, lateness_warn_ns=0.1e6)[0].startswith("ft_sensor: ")
    assert realtime_timing_warnings({}) == []


def test_realtime_warnings_name_the_cause_and_the_machine() -> None:
    from services.launch.run import machine_line, realtime_timing_warnings

    m = {"service_period": {"plant": {"lateness_p99_ns": 30e6, "lateness_max_ns": 50e6,
                                      "overruns": 9.0}},
         "realtime_timing": {"plant": {"phase": "put", "offcpu_share": 0.9,
                                       "runqueue_share_of_offcpu": 0.95}},
         "machine_probe": {"period_ns": 10e6, "n": 3000, "p50_ns": 1e3, "p99_ns": 4.2e6,
                           "max_ns": 9e6, "load_avg_1min": 7.5}}
    (line,) = realtime_timing_warnings(m)
    assert "mostly in put (90 % of it off CPU, on the OS run queue" in line
    m["realtime_timing"]["plant"]["runqueue_share_of_offcpu"] = 0.1
    assert "blocked (the GIL, a held Zenoh put)" in realtime_timing_warnings(m)[0]
    m["realtime_timing"]["plant"]["steal_share"] = 0.25
    assert "the hypervisor took 25 % of the CPUs" in realtime_timing_warnings(m)[0]
    assert machine_line(m) == ("machine: a bare sleep-then-spin loop (every 10 ms, 3000 "
                               "deadlines) was late by 4.200 ms at p99, max 9.0 ms (load avg 7.50)")
    assert machine_line({}) is None


def test_realtime_cause_lines_name_a_held_put_lost_messages_and_a_starved_controller() -> None:
    from services.launch.run import realtime_cause_lines, realtime_timing_warnings

    tx = {"tx.queued": 9000.0, "tx.overflow": 0.0, "tx.put_max_ns": 5.0e9}
    m: dict[str, object] = {
        "services": {n: {"values": dict(tx)} for n in ("plant", "ft_sensor")},  # one sender
        "controller_scheduling": {"cpu_s": 1.2, "runqueue_s": 24.7, "span_s": 30.0}}
    lines = realtime_cause_lines(m)
    assert len(lines) == 2, lines  # the shared sender named once
    assert "put waited 5000 ms in the sender thread" in lines[0]
    assert "waited 24.7 s of the 30 s run for a CPU" in lines[1] and "chrt -f 40" in lines[1]
    assert "(not set)" in lines[1]
    m["services"] = {"plant": {"values": {**tx, "tx.overflow": 12.0, "tx.put_max_ns": 0.0}}}
    m["controller_scheduling"] = {"cpu_s": 1.0, "runqueue_s": 0.5, "span_s": 30.0}
    assert realtime_cause_lines(m) == [
        "plant: 12 messages dropped, the session's send queue full (a rig process it blocks "
        "for, the recorder or the emulated hardware, stopped reading)"]
    # beside late timers they follow the timers' lines
    m["service_period"] = {"plant": {"lateness_p99_ns": 4e6, "lateness_max_ns": 9e6,
                                     "overruns": 3.0}}
    assert realtime_timing_warnings(m)[1:] == realtime_cause_lines(m)
    assert realtime_cause_lines({}) == []


def test_paper_takes_a_smoke_duration() -> None:
    args = build_parser().parse_args(["paper", "--only", "group2_flat", "--duration", "2"])
    assert args.duration == 2.0 and args.only == ["group2_flat"]
    assert build_parser().parse_args(["paper"]).duration is None


def test_realtime_warnings_count_the_samples_a_late_plant_cost() -> None:
    """The sensor's own counters reach its ServiceStats (``count.*``), and a sample it
    dropped for a stale truth is a warning line, not only a lower count; a sample
    before the first truth (a run's start) is not."""
    from protocol import Topic
    from services.assembly import build_core
    from services.config.scenario import load_scenario
    from services.launch.run import realtime_cause_lines
    from services.runtime.host import core_stats_values
    from tests.ft_sensor.helpers import truth

    s = load_scenario("default", ["plant=spring1d"], duration_s=1.0)
    sensor = build_core("ft_sensor", s, "realtime")
    sensor.start(0)
    period = s.robot.sensor.period_ns
    sensor.on_timer(0)  # the first instant, no truth yet
    sensor.on_message(Topic.TRUTH, truth(1_000_000), 1_000_000)
    # the truth of 1 ms serves the instant of one period; at the next two it is stale
    sensor.on_timer(3 * period)
    v = core_stats_values(sensor, 0)
    assert v["count.samples_stale_truth"] == 2.0, v
    assert v["count.samples_missing_truth"] == 3.0 and v["count.samples_taken"] == 1.0
    assert realtime_cause_lines({"services": {"ft_sensor": {"values": v}}}) == [
        "ft_sensor: 2 of 4 samples not published: the plant's truth was more than one "
        "sensor period old at the sample instant (the plant ran late)"]
    v["count.samples_stale_truth"] = 0.0
    assert realtime_cause_lines({"services": {"ft_sensor": {"values": v}}}) == []
