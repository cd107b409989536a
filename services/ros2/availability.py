"""Whether a ROS 2 ``rclpy`` is importable, and what to install when it is not."""

from __future__ import annotations

import importlib.util
import subprocess
import sys

__all__ = ["ROS2_INSTALL", "rclpy_missing"]

#: The command that makes ``--ros2-controller`` work (PyPI's ROS 2 Jazzy wheels, Fast DDS).
ROS2_INSTALL = ("pip install 'forcehil[ros2]' (ROS 2 Jazzy from PyPI: ros-jazzy-rclpy, "
                "ros-jazzy-rmw-fastrtps-cpp and the message packages), or source a system "
                "ROS 2 (. /opt/ros/jazzy/setup.sh) before running forcehil")


def rclpy_missing(python: str | None = None) -> str | None:
    """None when ``python`` (default: this interpreter) can import rclpy and the message
    packages the bridge uses; else why not, with :data:`ROS2_INSTALL`."""
    mods = ("rclpy", "geometry_msgs.msg", "sensor_msgs.msg", "rosgraph_msgs.msg",
            "std_srvs.srv")
    if python is None or python == sys.executable:
        try:
            missing = [m for m in mods if importlib.util.find_spec(m.split(".")[0]) is None]
        except (ImportError, ValueError):
            missing = list(mods)
        if not missing:
            return None
        why = f"{', '.join(missing)} not importable"
    else:
        r = subprocess.run([python, "-c", "import " + ", ".join(mods)], capture_output=True,
                           text=True, timeout=60)
        if r.returncode == 0:
            return None
        why = (r.stderr.strip().splitlines() or ["import failed"])[-1]
    return f"ROS 2 is not available ({why}); install it: {ROS2_INSTALL}"
