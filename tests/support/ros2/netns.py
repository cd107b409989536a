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
import time
from collections.abc import Sequence
from pathlib import Path

from tests.support.tools import require, require_root, require_tool

__all__ = ["NODES", "forcehil_in_netns", "forcehil_in_netns_together", "node_cmd",
           "require_ros2"]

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


def _netns_popen(args: Sequence[str], module: str = "services.apps.cli"
                 ) -> subprocess.Popen[str]:
    env = dict(os.environ)
    env.update({"ROS_DOMAIN_ID": str(random.SystemRandom().randint(1, 101)),
                "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", "PYTHONUNBUFFERED": "1"})
    argv = ["unshare", "-n", "sh", "-c", 'ip link set lo up && exec "$@"', "sh",
            sys.executable, "-m", module, *args]
    return subprocess.Popen(argv, cwd=REPO, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


def forcehil_in_netns(args: Sequence[str], timeout_s: float = 240.0
                      ) -> subprocess.CompletedProcess[str]:
    """``forcehil ARGS`` in a fresh network namespace (see the module docstring)."""
    (done,) = forcehil_in_netns_together([args], timeout_s)
    return done


def pytest_in_netns(args: Sequence[str], timeout_s: float = 240.0
                    ) -> subprocess.CompletedProcess[str]:
    """``python -m pytest ARGS`` in a fresh network namespace (a user's own test file
    with the forcehil plugin), bounded as :func:`forcehil_in_netns_together`."""
    return _wait_all([_netns_popen(args, "pytest")], timeout_s)[0]


def forcehil_in_netns_together(runs: Sequence[Sequence[str]], timeout_s: float = 240.0
                               ) -> list[subprocess.CompletedProcess[str]]:
    """Several ``forcehil ARGS`` at once, each in a namespace of its own (its own ``lo``,
    so their Zenoh ports cannot meet, and its own random ``ROS_DOMAIN_ID``); the results
    in the order given. Every one is waited for within ``timeout_s`` in all; on a timeout
    (or any error) the ones still running get SIGTERM (the launcher then stops its
    children), SIGKILL 15 s later, by their PIDs, and it raises."""
    return _wait_all([_netns_popen(a) for a in runs], timeout_s)


def _wait_all(procs: list[subprocess.Popen[str]], timeout_s: float
              ) -> list[subprocess.CompletedProcess[str]]:
    deadline = time.monotonic() + timeout_s
    out: list[subprocess.CompletedProcess[str]] = []
    try:
        for p in procs:
            so, se = p.communicate(timeout=max(0.0, deadline - time.monotonic()))
            out.append(subprocess.CompletedProcess(p.args, p.returncode, so, se))
    finally:
        for p in procs:
            if p.poll() is None:  # unshare exec'd sh, sh the launcher: this PID is it
                p.terminate()
                try:
                    p.communicate(timeout=15.0)
                except subprocess.TimeoutExpired:
                    p.kill()
                    p.communicate()
    return out
