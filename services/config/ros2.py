"""The ``ros2:`` section of a scenario: what the ROS 2 bridge calls its topics and frames.

The defaults are those of ``ur_robot_driver`` and MoveIt Servo (docs/ros2.md), so a
controller written against a real UR needs no remapping. Only names live here (no
rclpy): a scenario validates the same with or without ROS 2 installed.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

__all__ = ["Ros2Config", "validate_ros_name"]

#: A fully qualified ROS 2 name: ``/``-separated tokens of letters, digits and ``_``,
#: no token starting with a digit, no empty token (the rules of ``rcl_validate_topic_name``
#: for an absolute name).
_ROS_NAME = re.compile(r"^(/[A-Za-z_][A-Za-z0-9_]*)+$")
_FRAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_/]*$")


def validate_ros_name(field_name: str, name: str) -> str:
    """``name`` if it is an absolute ROS 2 topic or service name, else ``ValueError``."""
    if not isinstance(name, str) or len(name) > 255 or _ROS_NAME.match(name) is None:
        raise ValueError(f"{field_name}: {name!r} is not an absolute ROS 2 name (/a/b: "
                         "letters, digits and _, no token starting with a digit)")
    return name


@dataclass(frozen=True)
class Ros2Config:
    """Topic, service and frame names of the bridge, and its start-up waits.

    wrench_topic: geometry_msgs/WrenchStamped out, one per sensor sample.
    joint_states_topic: sensor_msgs/JointState out, one per robot state.
    pose_topic: geometry_msgs/PoseStamped out (TCP in ``base_frame``), one per robot state.
    clock_topic: rosgraph_msgs/Clock out, the rig's time, before each instant's messages.
    twist_topic: geometry_msgs/TwistStamped in, the velocity commands.
    unlock_service: std_srvs/Trigger, the protective-stop unlock.
    base_frame: the robot base frame's name (a twist must be in it, or name no frame).
    sensor_frame: ``frame_id`` of the wrench (the F/T sensor frame).
    qos_depth: KEEP_LAST depth of every topic (reliable, volatile).
    node_wait_s: longest wait for a node to subscribe to ``wrench_topic`` at start.
    twist_wait_s: then, longest wait for a publisher on ``twist_topic`` (the run goes on
        without one, and lockstep fails naming what the node did publish).
    """

    wrench_topic: str = "/force_torque_sensor_broadcaster/wrench"
    joint_states_topic: str = "/joint_states"
    pose_topic: str = "/tcp_pose_broadcaster/pose"
    clock_topic: str = "/clock"
    twist_topic: str = "/servo_node/delta_twist_cmds"
    unlock_service: str = "/dashboard_client/unlock_protective_stop"
    base_frame: str = "base"
    sensor_frame: str = "tool0"
    qos_depth: int = 10
    node_wait_s: float = 28.0
    twist_wait_s: float = 5.0

    def __post_init__(self) -> None:
        topics = {n: getattr(self, n) for n in (
            "wrench_topic", "joint_states_topic", "pose_topic", "clock_topic", "twist_topic",
            "unlock_service")}
        for n, v in topics.items():
            validate_ros_name(n, v)
        seen: dict[str, str] = {}
        for n, v in topics.items():
            if v in seen:
                raise ValueError(f"{n}: {v!r} is also {seen[v]}: every name must differ")
            seen[v] = n
        for n in ("base_frame", "sensor_frame"):
            v = getattr(self, n)
            if not isinstance(v, str) or len(v) > 128 or _FRAME.match(v) is None:
                raise ValueError(f"{n}: {v!r} must be a tf frame name (letters, digits, _ /)")
        if not 1 <= self.qos_depth <= 1000:
            raise ValueError(f"qos_depth: {self.qos_depth} must be in [1, 1000]")
        for n in ("node_wait_s", "twist_wait_s"):
            v = getattr(self, n)
            if not (math.isfinite(v) and 0.0 <= v <= 600.0):
                raise ValueError(f"{n}: {v} must be in [0, 600] s")
