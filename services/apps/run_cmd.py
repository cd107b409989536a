"""``forcehil run``, ``forcehil service`` and ``forcehil show``: argparse to typed calls."""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

from services.config.scenario import Scenario, dump_scenario, load_scenario
from services.launch.errors import RunFailed
from services.launch.networked import NetworkOptions
from services.launch.run import (
    default_out_dir,
    machine_line,
    realtime_cause_lines,
    realtime_timing_warnings,
    run_scenario,
)

if TYPE_CHECKING:
    from services.recorder.mcap_writer import Recording

__all__ = ["network_options", "run_command", "service_command", "show_command"]


def network_options(args: argparse.Namespace) -> NetworkOptions:
    """The user's ``--mode --connect --listen --cfg`` (unset ones stay unset)."""
    return NetworkOptions(
        mode=getattr(args, "mode", None),
        connect=tuple(getattr(args, "connect", None) or ()),
        listen=tuple(getattr(args, "listen", None) or ()),
        cfg_file=getattr(args, "cfg", None),
    )


def _scenario(args: argparse.Namespace, scenario: str, rig: str | None) -> Scenario:
    overrides = list(args.set)
    if rig:
        overrides.append(f"rig={rig}")
    return load_scenario(scenario, overrides, seed=args.seed, duration_s=args.duration)


def run_command(args: argparse.Namespace) -> int:
    from services.apps.suite.require import (
        RequireError,
        check_run_requirement,
        parse_run_requirement,
    )

    try:
        reqs = [parse_run_requirement(r) for r in getattr(args, "require", None) or []]
    except RequireError as exc:
        print(f"forcehil run: {exc}", file=sys.stderr)
        return 2
    s = _scenario(args, args.scenario, args.rig)
    ros2 = getattr(args, "ros2_controller", None)
    if ros2 is not None:
        from services.ros2 import rclpy_missing

        why = rclpy_missing()
        if why is not None:
            print(f"forcehil run: --ros2-controller: {why}", file=sys.stderr)
            return 2
    kept: list[Recording] = []  # in-process: the recording as the recorder kept it
    try:
        m = run_scenario(s, args.runtime, args.out, controller_cmd=args.controller,
                         quiet=args.quiet, net=network_options(args),
                         separate=args.separate_processes, shared=args.shared_emulator,
                         ros2_controller_cmd=ros2,
                         recorder_process=getattr(args, "recorder_process", False),
                         on_recording=kept.append)
    except RunFailed as exc:
        print(f"forcehil run: failed: {exc}", file=sys.stderr)
        return 1
    out = Path(args.out) if args.out else default_out_dir(s)
    verdict, warnings = _judge(s, out, m, kept[0] if kept else None)

    def num(name: str) -> str:
        v = m.get(name)
        return f"{v:.2f}" if isinstance(v, (int, float)) else "n/a"

    print(f"{s.name}: mean {num('mean_force_N')} N, std {num('std_force_N')} N, "
          f"max {num('max_force_N')} N (t >= {s.steady_from_s:g} s), "
          f"peak {num('peak_force_N')} N, rtf {num('rtf')}, "
          + ("stable" if verdict["stable"] else
             "UNSTABLE: " + "; ".join(verdict["reasons"])))
    print(f"wrote {out}/recording.mcap, metrics.json, force.png")
    for w in warnings:
        print(f"forcehil run: WARNING: {w}", file=sys.stderr)
    if args.runtime == "realtime":
        late = realtime_timing_warnings(m)
        machine = machine_line(m)
        if late:
            hint = "" if args.shared_emulator else \
                " (--shared-emulator runs the emulated hardware in one process: fewer on few cores)"
            print("forcehil run: warning: realtime timing was not kept (more processes than "
                  "free cores, or a slow core), so the run's periods and latencies are not "
                  f"the configured ones; --runtime lockstep gives them exactly{hint}; "
                  "see lateness.png and docs/runtimes.md:", file=sys.stderr)
            for line in late:
                print(f"    {line}", file=sys.stderr)
            if machine:
                print(f"    {machine}", file=sys.stderr)
        else:
            if machine:
                print(f"forcehil run: realtime timers kept within 1 ms at p99; {machine}",
                      file=sys.stderr)
            for line in realtime_cause_lines(m):
                print(f"forcehil run: warning: {line}", file=sys.stderr)
    failed = [r for r in (check_run_requirement(q, verdict) for q in reqs) if not r.passed]
    for r in failed:
        print(f"forcehil run: FAIL --require {r.requirement.text}: {'; '.join(r.failures)}",
              file=sys.stderr)
    return 1 if failed else 0


def _judge(s: Scenario, out: Path, m: dict[str, Any], recording: Recording | None = None
           ) -> tuple[dict[str, Any], list[str]]:
    """The suite's verdict and the run's warnings, also written into metrics.json."""
    from services.apps.verdict import judge_run
    from services.recorder.metrics import write_metrics

    v, warnings = judge_run(s, out, m, recording=recording)
    m["verdict"] = v.to_dict()
    m["warnings"] = warnings
    write_metrics(m, out / "metrics.json")
    return m["verdict"], warnings


def service_command(args: argparse.Namespace) -> int:
    """``forcehil service NAME``: one service of the scenario in this process."""
    from services.apps.zenoh_flags import zenoh_options

    scenario = args.scenario or os.environ.get("FORCEHIL_SCENARIO")
    if not scenario:
        print("forcehil service: no scenario: pass --scenario or set FORCEHIL_SCENARIO",
              file=sys.stderr)
        return 2
    s = _scenario(args, scenario, args.rig or os.environ.get("FORCEHIL_RIG"))
    zopts = zenoh_options(args)
    if args.name == "recorder":
        from services.recorder.process import run_recorder

        out = Path(args.out or os.environ.get("FORCEHIL_OUT") or f"out/{s.name}")
        return run_recorder(s, args.runtime, out, zopts, write_outputs=args.write_outputs)
    if args.name == "clock":
        from services.launch.supervise import run_start_supervisor

        return run_start_supervisor(s, zopts, args.start_timeout_s)
    from services.runtime.service import check_service, run_core

    try:
        check_service(args.name, args.runtime)
    except ValueError as exc:
        print(f"forcehil {exc}", file=sys.stderr)
        return 2

    return run_core(args.name, s, args.runtime, zopts, t0_ns=args.t0_ns,
                    wait_timeout_s=args.wait_timeout_s)


def show_command(args: argparse.Namespace) -> int:
    """``forcehil show SCENARIO``: the resolved scenario, and what a controller needs of it."""
    s = _scenario(args, args.scenario, None)
    if args.yaml:
        sys.stdout.write(dump_scenario(s))
        return 0
    r, env = s.robot, s.environment
    rows = [
        ("scenario", s.name),
        ("robot", f"{r.name} (control period {r.server.period_ms:g} ms, T_R {r.server.T_R_s:g} s,"
                  f" force limit {r.server.force_limit_N:g} N)"),
        ("sensor", f"period {r.sensor.period_ms:g} ms"),
        ("surface", f"{env.geometry.kind}, k_e {env.material.k_e_N_per_m:g} N/m"),
        ("desired force F_d", f"{s.desired_force_N:g} N along {list(s.motion.normal)}"),
        ("scan velocity", f"{list(s.motion.tangential_velocity_m_s)} m/s"),
        ("start gap", f"{s.motion.start_height_m:g} m above the surface"),
        ("duration", f"{s.duration_s:g} s, statistics from t >= {s.steady_from_s:g} s"),
        ("links (delay)", f"sensor {s.links.sensor.delay_ms:g} ms, command "
                          f"{s.links.command.delay_ms:g} ms, state {s.links.state.delay_ms:g} ms"),
        ("seed", str(s.seed)),
    ]
    width = max(len(k) for k, _ in rows)
    for k, v in rows:
        print(f"{k:<{width}}  {v}")
    print("(--yaml prints every value; a swapped controller gets that file as "
          "$FORCEHIL_SCENARIO_FILE)")
    return 0
