"""The ROS 2 front door (docs/ros2.md): a bridge node that is the rig's controller.

Only :mod:`services.ros2.bridge` and :mod:`services.ros2.census` import rclpy, and only
the ``ros2-bridge`` command imports them: the rest of forcehil never needs ROS 2. This
package's top level (what the launcher uses) imports no ROS.
"""

from __future__ import annotations

from services.ros2.availability import ROS2_INSTALL, rclpy_missing
from services.ros2.launch import BRIDGE_TOKEN, NODE_PROCESS, bridge_command, bridged_command

__all__ = ["BRIDGE_TOKEN", "NODE_PROCESS", "ROS2_INSTALL", "bridge_command", "bridged_command",
           "rclpy_missing"]
