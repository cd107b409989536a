"""``forcehil suite`` and ``forcehil check-controller``: argument handling and exit codes.

Exit codes: 0 all requirements met (or none given); 1 a requirement failed
or a run could not be set up; 2 a bad ``--require`` spec or scenario (before
any run starts).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from services.apps.suite.require import RequireError, parse_requirement

if TYPE_CHECKING:
    from services.apps.progress import LinePrinter
    from services.apps.suite.suite import SuiteResult

__all__ = ["EXIT_BAD_SPEC", "EXIT_FAILED", "check_controller_command", "default_runtime",
           "suite_command"]

EXIT_FAILED = 1
EXIT_BAD_SPEC = 2
#: check-controller: longest wait for the rig's wrench to be subscribed (a Zenoh controller;
#: a ROS 2 node behind the bridge).
START_TIMEOUT_S = 20.0
ROS2_START_TIMEOUT_S = 60.0


def default_runtime(controller_cmd: str | None) -> str:
    """A swapped controller is a separate process: it needs the lockstep runtime.

    The built-in controller runs in-process (the reference runtime, and the fastest).
    """
    return "lockstep" if controller_cmd else "inprocess"


def suite_command(args: argparse.Namespace) -> int:
    from services.apps.cluster import cluster_address
    from services.apps.progress import LinePrinter
    from services.apps.suite.report import CRITICAL_NAME, CRITICAL_WHAT, write_report
    from services.apps.suite.suite import SuiteAborted, SuiteInterrupted, run_suite
    from services.apps.suite.sweeps import FULL_GRID, QUICK_GRID, Runner
    from services.config import ConfigError

    try:
        reqs = [parse_requirement(s) for s in (args.require or [])]
    except RequireError as exc:
        print(f"forcehil suite: error: {exc}", file=sys.stderr)
        return EXIT_BAD_SPEC
    controller = getattr(args, "controller", None)
    ros2 = getattr(args, "ros2_controller", None)
    if ros2 is not None:
        why = _ros2_problem(controller)
        if why:
            print(f"forcehil suite: {why}", file=sys.stderr)
            return EXIT_BAD_SPEC
        from services.ros2 import bridged_command

        controller = bridged_command(ros2)
    # Optional arguments the parser may grow (--runtime, --set, --duration, --jobs);
    # read defensively so this function works with today's parser.
    runtime = getattr(args, "runtime", None) or default_runtime(controller)
    overrides = list(getattr(args, "set", None) or [])
    duration = getattr(args, "duration", None)
    jobs = int(getattr(args, "jobs", None) or (2 if runtime == "inprocess" else 1))
    cluster = cluster_address(getattr(args, "cluster", None))
    out = Path(args.out)
    grid = QUICK_GRID if args.quick else FULL_GRID
    printer = LinePrinter(sys.stderr)
    try:
        runner = Runner(args.scenario, out, base_overrides=overrides, runtime=runtime,
                        controller_cmd=controller, duration_s=duration, jobs=jobs,
                        cluster=cluster,
                        keep_recordings=bool(getattr(args, "fetch_recordings", False)),
                        progress=printer, notify=printer.message)
    except ConfigError as exc:
        print(f"forcehil suite: error: {exc}", file=sys.stderr)
        return EXIT_BAD_SPEC
    print(f"forcehil suite: {args.scenario} ({runtime}, {'quick' if args.quick else 'full'} "
          f"grid, {f'on {cluster}' if cluster else f'{jobs} at a time'}) -> {out}", file=sys.stderr)
    try:
        # An abort or an interrupt leaves the with-block by the exception, so the
        # runs still in flight are stopped (their children too) rather than waited for.
        with runner:
            result = run_suite(runner, grid, reqs)
    except SuiteAborted as exc:
        printer.close()
        print(f"forcehil suite: error: {exc}", file=sys.stderr)
        return EXIT_FAILED
    except SuiteInterrupted as exc:
        _write_partial(exc.partial, out, printer)
        raise  # forcehil's main reports the interrupt (exit 130 / 143)
    except OSError as exc:  # e.g. no Dask scheduler at --cluster
        printer.close()
        print(f"forcehil suite: error: {exc}", file=sys.stderr)
        return EXIT_FAILED
    printer.close()
    paths = write_report(result, out)
    print("; ".join([*(f"{CRITICAL_NAME[a]}: {b.stated('ms', CRITICAL_WHAT[CRITICAL_NAME[a]])}"
                       for a, b in result.critical.items()), f"{result.runs} runs"]))
    for q in result.requirements:
        print(f"{'PASS' if q.passed else 'FAIL'} {q.requirement.text}")
        for f in q.failures:
            print(f"    {f}")
    for w in result.info.get("warnings", ()):
        print(f"forcehil suite: WARNING: {w}", file=sys.stderr)
    print(f"wrote {paths['md']}, {paths['json']}")
    return 0 if result.passed else EXIT_FAILED


def _write_partial(partial: SuiteResult, out: Path, printer: LinePrinter) -> None:
    """Write the report of what finished before an interrupt, uninterruptible."""
    from services.apps.suite.report import write_report
    from services.launch.children import no_interrupts

    printer.close()
    with no_interrupts():
        paths = write_report(partial, out)
    print(f"forcehil suite: interrupted after {partial.finished_runs} of {partial.runs} runs; "
          f"wrote the partial report {paths['md']}, {paths['json']}", file=sys.stderr)


def _ros2_problem(controller: str | None) -> str | None:
    """Why ``--ros2-controller`` cannot run here (None: it can)."""
    if controller is not None:
        return "--controller and --ros2-controller: one controller"
    from services.ros2 import rclpy_missing

    return rclpy_missing()


def check_controller_command(args: argparse.Namespace) -> int:
    from services.apps.suite.conformance import check_controller, format_report

    cmd = args.cmd
    ros2 = getattr(args, "ros2_controller", None)
    if (cmd is None) == (ros2 is None):
        print("forcehil check-controller: give CMD or --ros2-controller CMD (one)",
              file=sys.stderr)
        return EXIT_BAD_SPEC
    if ros2 is not None:
        why = _ros2_problem(None)
        if why:
            print(f"forcehil check-controller: {why}", file=sys.stderr)
            return EXIT_BAD_SPEC
        from services.ros2 import bridged_command

        cmd = bridged_command(ros2, args.scenario)
    # The bridge subscribes to the rig once the node has subscribed on ROS 2: its start-up
    # (rclpy, DDS discovery) and its own bounded wait for the node come first.
    report = check_controller(cmd, scenario=args.scenario,
                              budget_ms=getattr(args, "budget_ms", None),
                              start_timeout_s=ROS2_START_TIMEOUT_S if ros2 is not None
                              else START_TIMEOUT_S)
    print(format_report(report))
    return 0 if report.passed else EXIT_FAILED
