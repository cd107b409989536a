"""``forcehil ros2-bridge``: the ROS 2 bridge alone, for a ROS 2 stack started by hand."""

from __future__ import annotations

import argparse
import os
import sys

__all__ = ["add_ros2_bridge_parser", "ros2_bridge_command"]


def add_ros2_bridge_parser(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    from services.apps.zenoh_flags import add_zenoh_args

    p = sub.add_parser(
        "ros2-bridge",
        help="the ROS 2 bridge: the rig's controller, as ROS 2 topics (docs/ros2.md)",
        description="Run the bridge node: publish the rig's wrench, joint states, TCP pose "
        "and clock on ROS 2 and take TwistStamped commands, as the rig's controller "
        "participant. Topic names: the scenario's ros2: section (--set ros2.twist_topic=/x).")
    p.add_argument("--scenario", default=None,
                   help="scenario name or file (default $FORCEHIL_SCENARIO_FILE, "
                   "$FORCEHIL_SCENARIO, else default)")
    p.add_argument("--runtime", choices=["lockstep", "realtime"], default=None,
                   help="default $FORCEHIL_RUNTIME, else realtime")
    p.add_argument("--rig", default=None, help="rig name (default $FORCEHIL_RIG)")
    p.add_argument("--seed", type=int, help="override the scenario's seed")
    p.add_argument("--duration", type=float, metavar="S", help="override duration_s")
    p.add_argument("--set", action="append", default=[], metavar="PATH=VALUE",
                   help="override one scenario value, e.g. ros2.wrench_topic=/ft/wrench")
    add_zenoh_args(p)


def ros2_bridge_command(args: argparse.Namespace) -> int:
    from services.apps.zenoh_flags import zenoh_options
    from services.config.scenario import load_scenario
    from services.ros2 import rclpy_missing

    why = rclpy_missing()
    if why is not None:
        print(f"forcehil ros2-bridge: {why}", file=sys.stderr)
        return 2
    env = os.environ
    scenario = (args.scenario or env.get("FORCEHIL_SCENARIO_FILE")
                or env.get("FORCEHIL_SCENARIO") or "default")
    rig = args.rig or env.get("FORCEHIL_RIG")
    overrides = [*args.set, *([f"rig={rig}"] if rig else [])]
    s = load_scenario(scenario, overrides, seed=args.seed, duration_s=args.duration)
    runtime = args.runtime or env.get("FORCEHIL_RUNTIME") or "realtime"
    if runtime not in ("lockstep", "realtime"):
        print(f"forcehil ros2-bridge: runtime {runtime!r}: lockstep or realtime",
              file=sys.stderr)
        return 2
    from services.ros2.run import run_bridge

    return run_bridge(s, runtime, zenoh_options(args))
