"""The ``forcehil`` command line.

Each subcommand is a thin layer: it parses arguments, loads and validates the
scenario (exiting with status 2 and one message on a bad file, before any
process starts), and calls a typed ``main``-style function elsewhere.
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
from collections.abc import Callable, Sequence

from services.config import ConfigError

__all__ = ["build_parser", "main"]

EXIT_CONFIG = 2


def _add_scenario_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--seed", type=int, help="override the scenario's seed")
    p.add_argument("--duration", type=float, metavar="S",
                   help="override duration_s; when the statistics window (steady_from_s) "
                   "would start after the new end it keeps its fraction of the run "
                   "(100 s with t >= 40 s becomes, at 30 s, t >= 12 s)")
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="PATH=VALUE",
        help="override one scenario value by dotted path, e.g. links.sensor.delay_ms=20 "
        "(VALUE is YAML: 0.5, true, [1, 2, 3]); repeatable",
    )


def _add_cluster_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--cluster", metavar="ADDRESS",
                   help="run the cases on this Dask scheduler (tcp://host:8786; default "
                   "$FORCEHIL_CLUSTER), one per worker, instead of --jobs here")
    p.add_argument("--fetch-recordings", action="store_true",
                   help="keep every case's recording.mcap and, with --cluster, copy it back "
                   "from the worker")


def _add_ros2_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument("--ros2-controller", metavar="CMD", default=None,
                   help="a ROS 2 controller: run CMD beside the ROS 2 bridge, which is the "
                   "rig's controller (wrench, joint states, pose, clock out; TwistStamped "
                   "in; docs/ros2.md); needs the ros2 extra")


def build_parser() -> argparse.ArgumentParser:
    # Long: one declaration per subcommand, in --help order; read top to bottom.
    from services.apps.zenoh_flags import add_zenoh_args
    from services.core import EMULATOR_PROCESS, SERVICE_ORDER

    parser = argparse.ArgumentParser(
        prog="forcehil",
        description="Hardware-in-the-loop emulator for compliant force control on "
        "position/velocity-controlled robots.",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser(
        "run",
        help="run one scenario",
        description="Run one scenario and write "
        "recording.mcap, metrics.json, force.png and per-service logs to --out.",
    )
    p.add_argument("scenario", help="scenario file, or a name in configs/scenarios/")
    p.add_argument("--runtime", choices=["realtime", "lockstep", "inprocess"], default="lockstep",
                   help="lockstep (default): simulated time, exact and deterministic; realtime: "
                   "wall-clock deadlines; inprocess: all cores in one process, fastest")
    p.add_argument(
        "--controller",
        metavar="CMD",
        help="replace the built-in controller with this command (speaks PROTOCOL.md)",
    )
    _add_ros2_arg(p)
    p.add_argument("--out", metavar="DIR", help="output directory (default out/<scenario>)")
    p.add_argument("--rig", default=None, help="rig name (key prefix forcehil/<rig>/)")
    p.add_argument("--quiet", action="store_true", help="no progress line")
    p.add_argument(
        "--separate-processes",
        action="store_true",
        help="lockstep: plant, ft_sensor and robot_server each in its own process too "
        "(default: they share the launcher's process, only the controller is remote; "
        "same recording, faster)",
    )
    p.add_argument(
        "--recorder-process",
        action="store_true",
        help="lockstep: the recorder as a process of its own, with every message on Zenoh "
        "for it (default: the launcher records, and only what another process subscribes "
        "to goes on Zenoh; same recording, faster)",
    )
    p.add_argument(
        "--shared-emulator",
        action="store_true",
        help="realtime: plant, ft_sensor and robot_server in one process (one clock, one "
        "spin, in-memory hand-over; for small machines; default: one process each)",
    )
    p.add_argument(
        "--require", action="append", default=[], metavar="PROPERTY",
        help="exit 1 unless the run has this property of the suite's verdict "
        "(docs/suite.md): stable, bounded, settled, no_limit_cycle, no_stops, or "
        "METRIC<op>VALUE with METRIC peak, max, std, error, settle (e.g. peak<=20N); "
        "repeatable")
    _add_scenario_args(p)
    add_zenoh_args(p)

    p = sub.add_parser(
        "show",
        help="what a scenario sets: the values a controller designer needs",
        description="Print the resolved scenario's task, robot, sensor, surface and link "
        "values (--yaml: the whole resolved file, as a swapped controller gets it in "
        "$FORCEHIL_SCENARIO_FILE).",
    )
    p.add_argument("scenario", help="scenario file, or a name in configs/scenarios/")
    p.add_argument("--yaml", action="store_true", help="print the resolved scenario as YAML")
    _add_scenario_args(p)

    p = sub.add_parser(
        "validate",
        help="check a config file",
        description="Load and validate a "
        "scenario (or robot / environment / controller) file; exit 2 on error.",
    )
    p.add_argument("file")
    p.add_argument("--set", action="append", default=[], metavar="PATH=VALUE")

    p = sub.add_parser(
        "paper",
        help="run the paper's four experiment groups",
        description="Run every Group 1-4 scenario and write paper.md, paper.json "
        "and one figure per group.",
    )
    p.add_argument(
        "--runtime", choices=["lockstep", "inprocess"], default="inprocess",
        help="inprocess (default): every core in one process, the fastest; lockstep: the "
        "services as processes over Zenoh. Same scenario and seed, same recording, same "
        "numbers (docs/runtimes.md)")
    p.add_argument("--jobs", type=int, default=2)
    p.add_argument("--out", default="out/paper")
    _add_cluster_args(p)
    p.add_argument("--duration", type=float, metavar="S",
                   help="shorten every case to S simulated seconds (a smoke run: the windows "
                   "keep their fraction of the run, so the numbers are not the paper's)")
    p.add_argument(
        "--only",
        action="append",
        default=[],
        metavar="NAME",
        help="run only these scenarios (repeatable)",
    )

    p = sub.add_parser(
        "suite",
        help="latency-injection suite for a controller",
        description="Sweep sensor period, link latency, jitter, loss and robot "
        "period in lockstep; find critical latency and period.",
    )
    p.add_argument("--controller", metavar="CMD",
                   help="the controller to test: a command speaking PROTOCOL.md (run in "
                   "lockstep); default: the scenario's built-in law")
    _add_ros2_arg(p)
    p.add_argument("--scenario", default="default",
                   help="scenario file, or a name in configs/scenarios/ (default: default)")
    p.add_argument("--out", default="out/suite", metavar="DIR",
                   help="where suite.md, suite.json, latency.png, stability_map.png and "
                   "runs/ go (default: out/suite)")
    p.add_argument(
        "--require",
        action="append",
        default=[],
        metavar="SPEC",
        help='bound that must hold, e.g. "latency.sensor<=50ms:stable"',
    )
    p.add_argument("--quick", action="store_true", help="a coarse grid")
    p.add_argument(
        "--runtime",
        choices=["lockstep", "inprocess"],
        default=None,
        help="default: inprocess for the built-in controller, lockstep with --controller",
    )
    p.add_argument("--jobs", type=int, default=2, help="runs at once")
    _add_cluster_args(p)
    _add_scenario_args(p)

    p = sub.add_parser(
        "check-controller",
        help="conformance check of a controller process",
        description="Start CMD against an emulated rig and check it follows PROTOCOL.md.",
    )
    p.add_argument("cmd", metavar="CMD", nargs="?",
                   help="the controller (speaks PROTOCOL.md); or give --ros2-controller")
    _add_ros2_arg(p)
    p.add_argument("--scenario", default="default")
    p.add_argument(
        "--budget-ms",
        type=float,
        default=None,
        help="longest time the controller may take to answer a sample",
    )

    p = sub.add_parser(
        "bench",
        help="benchmarks: timing fidelity, speed, transport overhead",
        description="Print benchmark figures measured side by side in one run.",
    )
    p.add_argument(
        "--what",
        action="append",
        default=[],
        choices=["plant", "speed", "transport", "realtime", "scale", "machine", "targets"],
    )
    p.add_argument("--out", default="out/bench")

    from services.apps.ros2_cmd import add_ros2_bridge_parser

    add_ros2_bridge_parser(sub)

    p = sub.add_parser(
        "unlock",
        help="release a rig's protective stop, as an operator would",
        description="Ask the rig's robot server to unlock its protective stop (the Zenoh "
        "query forcehil/<rig>/robot/unlock). Prints the reply; exits 0 accepted, 1 refused "
        "(e.g. within the profile's unlock_min_delay_s of the stop), 2 no answer.",
    )
    p.add_argument("--rig", default="default", help="rig name (key prefix forcehil/<rig>/)")
    p.add_argument("--timeout", type=float, default=5.0, metavar="S",
                   help="longest wait for the answer (s)")
    add_zenoh_args(p)

    p = sub.add_parser(
        "service",
        help="run one service process (used by the launcher)",
        description="Run one service core in this process over Zenoh.",
    )
    p.add_argument("name", choices=[*SERVICE_ORDER, EMULATOR_PROCESS, "clock"],
                   help=f"a service; {EMULATOR_PROCESS}: plant, ft_sensor and robot_server in "
                   "this one process (realtime)")
    p.add_argument(
        "--scenario", default=None, help="scenario name or file (default: $FORCEHIL_SCENARIO)"
    )
    p.add_argument("--runtime", choices=["realtime", "lockstep"], default="realtime")
    p.add_argument("--rig", default=None)
    p.add_argument("--out", default=None)
    p.add_argument(
        "--t0-ns",
        type=int,
        default=None,
        help="realtime: CLOCK_MONOTONIC ns of time 0 (default: wait for the start tick)",
    )
    p.add_argument(
        "--write-outputs",
        action="store_true",
        help="recorder: also write metrics.json and force.png when the run ends",
    )
    p.add_argument(
        "--wait-timeout-s",
        type=float,
        default=10.0,
        help="lockstep: longest wait for a round's inputs before failing the run",
    )
    p.add_argument(
        "--start-timeout-s",
        type=float,
        default=120.0,
        help="longest wait for the other services at start",
    )
    _add_scenario_args(p)
    add_zenoh_args(p)
    return parser


def _validate_command(args: argparse.Namespace) -> int:
    from services.config.validate import validate_file

    print(validate_file(args.file, list(args.set)))
    return 0


def _command(name: str) -> Callable[[argparse.Namespace], int]:
    # Imported lazily so `forcehil --help` and `validate` stay fast and never
    # load pybullet or zenoh.
    if name == "validate":
        return _validate_command
    if name == "run":
        from services.apps.run_cmd import run_command

        return run_command
    if name == "show":
        from services.apps.run_cmd import show_command

        return show_command
    if name == "service":
        from services.apps.run_cmd import service_command

        return service_command
    if name == "paper":
        from services.apps.paper import paper_command

        return paper_command
    if name == "suite":
        from services.apps.suite import suite_command

        return suite_command
    if name == "check-controller":
        from services.apps.suite import check_controller_command

        return check_controller_command
    if name == "unlock":
        from services.apps.unlock_cmd import unlock_command

        return unlock_command
    if name == "bench":
        from services.apps.bench import bench_command

        return bench_command
    if name == "ros2-bridge":
        from services.apps.ros2_cmd import ros2_bridge_command

        return ros2_bridge_command
    raise AssertionError(name)


#: Commands that start child processes (and stop them on KeyboardInterrupt).
_SUPERVISING = ("run", "paper", "suite", "check-controller", "bench")


_signalled: list[int] = []


def _interrupt(signum: int, frame: object) -> None:
    # Once: a second SIGTERM must not cut the clean-up the first one started
    # (stopping the children); SIGKILL still ends the launcher at once.
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    _signalled.append(signum)
    raise KeyboardInterrupt(f"signal {signum}")


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        command = _command(args.command)
    except ImportError as exc:
        print(f"forcehil {args.command}: not available in this build ({exc})", file=sys.stderr)
        return 1
    if args.command in _SUPERVISING and threading.current_thread() is threading.main_thread():
        # `kill PID` / `timeout` must clean up like Ctrl-C does: the children live in
        # sessions of their own and would otherwise outlive the launcher.
        signal.signal(signal.SIGTERM, _interrupt)
    try:
        return command(args)
    except ConfigError as exc:
        print(f"forcehil: error: {exc}", file=sys.stderr)
        return EXIT_CONFIG
    except KeyboardInterrupt:
        print("forcehil: interrupted", file=sys.stderr)
        # 128 + the signal, as a shell reports it: 130 for Ctrl-C, 143 for SIGTERM.
        return 128 + (_signalled[0] if _signalled else signal.SIGINT)


if __name__ == "__main__":
    raise SystemExit(main())
