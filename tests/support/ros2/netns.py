"""Running forcehil with a ROS 2 controller inside a private network namespace.

DDS discovery must stay on this machine in tests: every ROS 2 run goes through
``unshare -n`` (a namespace holding only ``lo``, brought up), with
``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` and a random ``ROS_DOMAIN_ID``. The rig's
Zenoh is on loopback, so the whole run (launcher, rig, bridge, node) lives in the
namespace. Needs root, ``unshare`` and ``ip``, and rclpy (the ros2 extra): without
them the tests skip with one line, and fail under ``CI=true`` (tests/support/tools.py).
"""

from __future__ import annotations

import os
import random
import subprocess
import sys
from collections.abc import Sequence
from pathlib import Path

from tests.support.tools import require, require_root, require_tool

__all__ = ["NODES", "forcehil_in_netns", "node_cmd", "require_ros2"]

REPO = Path(__file__).resolve().parents[3]
NODES = Path(__file__).resolve().parent


def require_ros2() -> None:
    from services.ros2 import rclpy_missing

    require_root("the ROS 2 tests confine DDS discovery with unshare -n (CI runs as root)")
    require_tool("unshare", "util-linux")
    require_tool("ip", "iproute2")
    require(rclpy_missing())


def node_cmd(name: str, *params: str) -> str:
    """The command of test node ``name`` with ROS parameters ``k:=v``."""
    ros_args = (" --ros-args" + "".join(f" -p {p}" for p in params)) if params else ""
    return f"{sys.executable} {NODES / name}{ros_args}"


def forcehil_in_netns(args: Sequence[str], timeout_s: float = 240.0
                      ) -> subprocess.CompletedProcess[str]:
    """``forcehil ARGS`` in a fresh network namespace (see the module docstring)."""
    env = dict(os.environ)
    env.update({"ROS_DOMAIN_ID": str(random.SystemRandom().randint(1, 101)),
                "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", "PYTHONUNBUFFERED": "1"})
    argv = ["unshare", "-n", "sh", "-c", 'ip link set lo up && exec "$@"', "sh",
            sys.executable, "-m", "services.apps.cli", *args]
    return subprocess.run(argv, cwd=REPO, env=env, capture_output=True, text=True,
                          timeout=timeout_s)
