"""A plain rclpy PI force controller, written against ur_robot_driver / MoveIt Servo.

It knows nothing of forcehil: it subscribes to the F/T broadcaster's WrenchStamped
and answers each one with a TwistStamped for MoveIt Servo, from the wrench callback,
with dt from the header stamps. F_d and the scan velocity come from the environment
(``FORCEHIL_DESIRED_FORCE_N``, ``FORCEHIL_TANGENTIAL_VELOCITY_M_S``, the conventional
variables; defaults otherwise). Test behaviours, as ROS parameters (``--ros-args -p``):

* ``twist_topic``: where to publish (a wrong name for the wrong-topic test);
* ``hostile_every``: every Nth answer is hostile instead (NaN, inf, 50 m/s, frame tool0,
  in turn), to check that the rig rejects them and keeps regulating;
* ``die_after``: SIGKILL itself after that many samples (a node that dies);
* ``unlock_after``: after that many samples, call the dashboard's
  ``unlock_protective_stop`` (std_srvs/Trigger) once and write ``success message`` to
  the file ``unlock_result``.
"""

from __future__ import annotations

import os
import signal
import sys

import rclpy
from geometry_msgs.msg import TwistStamped, WrenchStamped
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_srvs.srv import Trigger

#: v_z = (KP e + KI integral(e)) / B_P, e = F_p - F_d: an admittance of B_P (N s/m), its
#: loop crossover k_e / B_P = 3.3 rad/s on the default 5000 N/m surface; the integral only
#: in contact (no wind-up on the approach).
KP, KI, B_P, CONTACT_N = 1.0, 0.5, 1500.0, 1.0
HOSTILE = ("nan", "inf", "fast", "frame")


class PiForce(Node):
    def __init__(self) -> None:
        super().__init__("pi_force")
        self.f_d = float(os.environ.get("FORCEHIL_DESIRED_FORCE_N", "10"))
        self.scan = [float(v) for v in os.environ.get(
            "FORCEHIL_TANGENTIAL_VELOCITY_M_S", "0,0,0").split(",")]
        twist_topic = self.declare_parameter("twist_topic", "/servo_node/delta_twist_cmds").value
        self.hostile_every = int(self.declare_parameter("hostile_every", 0).value)
        self.die_after = int(self.declare_parameter("die_after", 0).value)
        self.unlock_after = int(self.declare_parameter("unlock_after", 0).value)
        self.unlock_result = str(self.declare_parameter("unlock_result", "").value)
        self.unlock = self.create_client(Trigger, "/dashboard_client/unlock_protective_stop")
        qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        # Publisher first: it is matched by the time the first wrench comes.
        self.pub = self.create_publisher(TwistStamped, twist_topic, qos)
        self.create_subscription(WrenchStamped, "/force_torque_sensor_broadcaster/wrench",
                                 self.on_wrench, qos)
        self.last_ns: int | None = None
        self.integral = 0.0
        self.n = 0

    def on_wrench(self, msg: WrenchStamped) -> None:
        t = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        e = -msg.wrench.force.z - self.f_d  # the tool points down: pressing reads -z
        if self.last_ns is not None and t > self.last_ns and e + self.f_d > CONTACT_N:
            self.integral += e * (t - self.last_ns) / 1e9
        self.last_ns = t
        vz = max(-0.05, min(0.05, (KP * e + KI * self.integral) / B_P))
        out = TwistStamped()
        out.header.stamp = msg.header.stamp
        out.header.frame_id = "base"
        out.twist.linear.x, out.twist.linear.y = self.scan[0], self.scan[1]
        out.twist.linear.z = vz
        self.n += 1
        if self.hostile_every and self.n % self.hostile_every == 0:
            kind = HOSTILE[(self.n // self.hostile_every) % len(HOSTILE)]
            if kind == "nan":
                out.twist.linear.z = float("nan")
            elif kind == "inf":
                out.twist.angular.x = float("inf")
            elif kind == "fast":
                out.twist.linear.z = -50.0
            else:
                out.header.frame_id = "tool0"
        self.pub.publish(out)
        if self.unlock_after and self.n == self.unlock_after:
            self.unlock.call_async(Trigger.Request()).add_done_callback(self.on_unlocked)
        if self.die_after and self.n >= self.die_after:
            os.kill(os.getpid(), signal.SIGKILL)


    def on_unlocked(self, future: object) -> None:
        r = future.result()  # type: ignore[attr-defined]
        with open(self.unlock_result, "w") as f:
            f.write(f"{r.success} {r.message}")


def main() -> int:
    rclpy.init()
    node = PiForce()
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    return 0


if __name__ == "__main__":
    sys.exit(main())
