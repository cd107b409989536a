"""The built-in controller's law as a ROS 2 node behind the bridge.

It builds ``ControllerCore`` from ``$FORCEHIL_SCENARIO_FILE`` exactly as the launcher
does and feeds it what a ur_robot_driver client gets: the TCP pose (for the tool's
orientation) and the wrench, both from their ROS topics, with time from the header
stamps. Through the bridge's lockstep (docs/ros2.md) its recording must be the
built-in controller's.

The pose subscription is created before the wrench's and keeps only the latest pose:
rclpy hands ready subscriptions over in creation order, so at each wrench the node
holds the latest pose the bridge sent before it, which is the state the built-in
controller holds at that sample.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[3]))

import rclpy
from geometry_msgs.msg import PoseStamped, TwistStamped, WrenchStamped
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy

from protocol import RobotState, Topic, VelocityCommand, WrenchSample
from services.assembly import build_core
from services.config.scenario import load_scenario


def ns(stamp: object) -> int:
    return stamp.sec * 1_000_000_000 + stamp.nanosec  # type: ignore[attr-defined]


class BuiltinLaw(Node):
    def __init__(self) -> None:
        super().__init__("builtin_law")
        s = load_scenario(os.environ["FORCEHIL_SCENARIO_FILE"])
        self.core = build_core("controller", s, "lockstep")
        self.dofs = 6
        qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        self.pub = self.create_publisher(TwistStamped, s.ros2.twist_topic, qos)
        self.create_subscription(PoseStamped, s.ros2.pose_topic, self.on_pose,
                                 QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE))
        self.create_subscription(WrenchStamped, s.ros2.wrench_topic, self.on_wrench, qos)
        self.seq = 0

    def on_pose(self, msg: PoseStamped) -> None:
        p, q = msg.pose.position, msg.pose.orientation
        state = RobotState(seq=self.seq, stamp_ns=ns(msg.header.stamp), source="ros2",
                           measured_ns=ns(msg.header.stamp), mode="running",
                           q_rad=(0.0,) * self.dofs, qdot_rad_s=(0.0,) * self.dofs,
                           tool_position_m=(p.x, p.y, p.z),
                           tool_orientation_xyzw=(q.x, q.y, q.z, q.w),
                           tool_twist=(0.0,) * 6, commanded_twist=(0.0,) * 6)
        self.core.on_message(Topic.ROBOT_STATE, state, state.stamp_ns)

    def on_wrench(self, msg: WrenchStamped) -> None:
        t = ns(msg.header.stamp)
        f, m = msg.wrench.force, msg.wrench.torque
        sample = WrenchSample(seq=self.seq, stamp_ns=t, source="ros2", sample_ns=t,
                              force_N=(f.x, f.y, f.z), torque_Nm=(m.x, m.y, m.z))
        self.seq += 1
        for ob in self.core.on_message(Topic.WRENCH, sample, t):
            if isinstance(ob.message, VelocityCommand):
                out = TwistStamped()
                out.header.stamp = msg.header.stamp
                out.header.frame_id = "base"
                v = out.twist
                (v.linear.x, v.linear.y, v.linear.z,
                 v.angular.x, v.angular.y, v.angular.z) = ob.message.twist
                self.pub.publish(out)


def main() -> int:
    rclpy.init()
    node = BuiltinLaw()
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    return 0


if __name__ == "__main__":
    sys.exit(main())
