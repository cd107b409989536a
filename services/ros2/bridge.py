"""The ROS 2 bridge: one rclpy node that is the rig's controller participant.

On its Zenoh side it is an ordinary PROTOCOL.md controller: one subscriber for the
wrench and the robot state, in publish order (:mod:`services.ros2.keys`), a publisher on
``robot/command``, and the ``alive/controller`` token declared after both, once a ROS 2
node has subscribed to the wrench topic. So the rig's lockstep needs no change: the
launcher's :class:`~services.runtime.external.ExternalController` waits for the
bridge's replies exactly as for a Zenoh controller's.

On its ROS 2 side (docs/ros2.md) it publishes ``/clock`` (before each instant's
messages), the wrench (``WrenchStamped``, ``stamp`` = ``sample_ns``), ``/joint_states``
and the TCP pose (from ``RobotState``), takes ``TwistStamped`` commands, and serves the
protective-stop unlock (``std_srvs/Trigger``).

Lockstep reply rule: a ROS message has no ``in_reply_to``, so the first twist after a
sample answers it (the bridge writes the sample's ``seq`` into ``in_reply_to``); a twist
with no sample waiting for its answer carries ``-1`` and goes with the next answer.
Until a sample is answered the bridge holds back what the rig sends after it, so the
node sees every instant's messages in the rig's order and nothing of the next instant
before it has answered (rclpy hands ready subscriptions over in their creation order,
not in arrival order). The states before a sample leave before it, from one thread
and one participant, so they reach the node's queues first. In realtime nothing is
held: every message is relayed as it arrives.

Bad input as on the Zenoh path: a twist that is NaN, infinite or too fast goes to the
robot server, which rejects and counts it (``rejected.robot/command``) and never acts on
it; a twist in a frame other than the base frame is rejected here, with a
``rejected_message`` event naming the frame, and reaches the robot server as a command
without a twist, so that it still answers its sample (a rejected reply is an answer)
and is counted there too.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import msgpack
import rclpy
import zenoh
from builtin_interfaces.msg import Time as RosTime
from geometry_msgs.msg import PoseStamped, TwistStamped, WrenchStamped
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

from protocol import (
    PROTOCOL_VERSION,
    DecodeError,
    Event,
    Message,
    RobotState,
    Topic,
    VelocityCommand,
    WrenchSample,
    decode,
    encode,
    key,
    liveliness_key,
    rig_prefix,
)
from services.config.ros2 import Ros2Config
from services.ros2.census import TopicCensus
from services.ros2.keys import rig_keys

__all__ = ["Bridge", "BridgeSettings", "ros_time"]

#: The name of the bridge's node in the ROS graph (and ``source`` of its events).
NODE_NAME = "forcehil_bridge"


def ros_time(ns: int) -> RosTime:
    """``builtin_interfaces/Time`` of ``ns`` on the rig's time base."""
    return RosTime(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def stamp_ns(t: Any) -> int:
    return int(t.sec) * 1_000_000_000 + int(t.nanosec)


@dataclass(frozen=True)
class BridgeSettings:
    """What the bridge needs of the scenario and the run.

    lockstep: hold and answer as in the module docstring (else realtime: relay).
    reply_timeout_s: lockstep: longest wait for the twist answering a sample before the
        bridge gives up, naming the topics the node did publish (below the rig's own
        lockstep timeout, so that this message, not a bare silence, ends the run).
    joint_names: the order of ``JointState.name``.
    accel_m_s2, watchdog_ns: what every command carries (a twist has neither).
    """

    rig: str
    ros2: Ros2Config
    lockstep: bool
    joint_names: tuple[str, ...]
    accel_m_s2: float
    watchdog_ns: int
    reply_timeout_s: float = 8.0


class Bridge:
    """The bridge node and its Zenoh side (see the module docstring). Use as a context
    manager; :meth:`ready` waits for the ROS 2 node, :meth:`announce` declares the token."""

    def __init__(self, session: zenoh.Session, settings: BridgeSettings,
                 unlock: Callable[[], tuple[bool, str]]) -> None:
        self.settings = settings
        self._session = session
        self._unlock = unlock
        self._cfg = cfg = settings.ros2
        self._lock = threading.RLock()
        self._held: deque[Message] = deque()
        self._waiting: WrenchSample | None = None  # published, not answered yet
        self._waiting_since = 0.0
        self._last_sample: WrenchSample | None = None
        self._clock_ns = -1
        self._seq = 0
        self._event_seq = 0
        self._last_event = 0.0
        self.counts = {"wrench": 0, "state": 0, "twist": 0, "rejected_frame": 0,
                       "rejected_zenoh": 0}
        self.failure: str | None = None
        self.failed = threading.Event()
        self._prefix = rig_prefix(settings.rig)
        self._token: Any = None
        qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=cfg.qos_depth,
                         reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.VOLATILE)
        self._context = rclpy.Context()
        rclpy.init(context=self._context)
        self.node = node = Node(NODE_NAME, context=self._context)
        self._pub_clock = node.create_publisher(Clock, cfg.clock_topic, qos)
        self._pub_wrench = node.create_publisher(WrenchStamped, cfg.wrench_topic, qos)
        self._pub_joints = node.create_publisher(JointState, cfg.joint_states_topic, qos)
        self._pub_pose = node.create_publisher(PoseStamped, cfg.pose_topic, qos)
        self._sub_twist = node.create_subscription(TwistStamped, cfg.twist_topic,
                                                   self._on_twist, qos)
        self._srv = node.create_service(Trigger, cfg.unlock_service, self._on_unlock)
        self.census = TopicCensus(node, NODE_NAME)
        self._timer = node.create_timer(0.25, self._tick)
        self._executor = SingleThreadedExecutor(context=self._context)
        self._executor.add_node(node)
        self._stopping = threading.Event()
        self._spin = threading.Thread(target=self._spin_loop, name="ros2-spin", daemon=True)
        self._command_pub = session.declare_publisher(
            key(settings.rig, Topic.COMMAND), congestion_control=zenoh.CongestionControl.BLOCK)
        self._event_pub = session.declare_publisher(key(settings.rig, Topic.EVENTS))
        self._zsub: Any = None

    # -- life cycle -----------------------------------------------------------------------
    def __enter__(self) -> Bridge:
        self._spin.start()
        return self

    def __exit__(self, *exc: object) -> None:
        if self._token is not None:
            self._token.undeclare()
        if self._zsub is not None:
            self._zsub.undeclare()
        # The spin thread first (its wait is bounded), then the node, then the context:
        # a C++ executor thread still waiting at exit aborts the process.
        self._stopping.set()
        self._spin.join(timeout=5.0)
        self._executor.shutdown(timeout_sec=2.0)
        self.node.destroy_node()
        if self._context.ok():
            rclpy.shutdown(context=self._context)

    def _spin_loop(self) -> None:
        while not self._stopping.is_set():  # bounded: __exit__ sets it, spin_once waits 0.1 s
            try:
                self._executor.spin_once(timeout_sec=0.1)
            except Exception as exc:  # anything here is the run's failure
                self._fail(f"ros2 executor: {type(exc).__name__}: {exc}")
                return

    def ready(self, stop: threading.Event) -> bool:
        """Wait (bounded by ``node_wait_s``) for a subscriber to the wrench topic, then
        (bounded by ``twist_wait_s``) for a publisher on the twist topic. False, with
        :attr:`failure` naming what the graph holds, when no node subscribed."""
        cfg = self._cfg
        deadline = time.monotonic() + cfg.node_wait_s
        while self._pub_wrench.get_subscription_count() < 1:
            if stop.wait(0.05) or time.monotonic() > deadline:
                self.failure = (f"no ROS 2 node subscribed to {cfg.wrench_topic} within "
                                f"{cfg.node_wait_s:g} s; {self.census.describe()}")
                return False
        deadline = time.monotonic() + cfg.twist_wait_s
        while self._sub_twist.get_publisher_count() < 1 and time.monotonic() < deadline:
            if stop.wait(0.05):
                return False
        return True

    def announce(self) -> None:
        """Subscribe on Zenoh, then declare ``alive/controller`` (PROTOCOL.md's order).

        Only once a ROS 2 node listens: until then the bridge does not subscribe, so
        whoever checks for a subscriber to the rig's wrench sees none.
        """
        # One subscriber for the wrench and the state: Zenoh keeps the publish order within
        # one subscriber only (PROTOCOL.md, "Lockstep"); not the plant's truth (keys.py).
        self._zsub = self._session.declare_subscriber(rig_keys(self.settings.rig),
                                                      self._on_zenoh)
        self._token = self._session.liveliness().declare_token(
            liveliness_key(self.settings.rig, "controller"))

    def _fail(self, text: str) -> None:
        if self.failure is None:
            self.failure = text
        self.failed.set()

    # -- rig -> ROS -----------------------------------------------------------------------
    def _on_zenoh(self, sample: zenoh.Sample) -> None:
        k = str(sample.key_expr)[len(self._prefix):]
        cls = {Topic.WRENCH.value: WrenchSample, Topic.ROBOT_STATE.value: RobotState}.get(k)
        if cls is None:
            return  # truth, commands, stats: not a controller's
        try:
            m: Message = decode(sample.payload.to_bytes(), cls)
        except DecodeError:
            self.counts["rejected_zenoh"] += 1
            return
        with self._lock:
            if self._waiting is not None and self.settings.lockstep:
                self._held.append(m)
            else:
                self._relay(m)

    def _relay(self, m: Message) -> None:
        """Publish ``m`` on ROS (the lock held): the clock first at a new instant. The
        clock and the states only to matched subscribers: a message no reader is matched
        to reaches no one anyway (volatile), and building it cost the bridge ~50-100 µs
        per state, 125 states a second on the default rig."""
        if m.stamp_ns > self._clock_ns:
            self._clock_ns = m.stamp_ns
            if self._pub_clock.get_subscription_count():
                self._pub_clock.publish(Clock(clock=ros_time(m.stamp_ns)))
        if isinstance(m, RobotState):
            self._publish_state(m)
            return
        assert isinstance(m, WrenchSample)
        w = WrenchStamped()
        w.header.stamp = ros_time(m.sample_ns)
        w.header.frame_id = self._cfg.sensor_frame
        w.wrench.force.x, w.wrench.force.y, w.wrench.force.z = m.force_N
        w.wrench.torque.x, w.wrench.torque.y, w.wrench.torque.z = m.torque_Nm
        self._waiting, self._last_sample = m, m
        self._waiting_since = time.monotonic()
        self.counts["wrench"] += 1
        self._pub_wrench.publish(w)

    def _publish_state(self, m: RobotState) -> None:
        self.counts["state"] += 1
        if self._pub_joints.get_subscription_count():
            js = JointState()
            js.header.stamp = ros_time(m.measured_ns)
            js.name = list(self.settings.joint_names[:len(m.q_rad)])
            js.position = [float(v) for v in m.q_rad]
            js.velocity = [float(v) for v in m.qdot_rad_s]
            self._pub_joints.publish(js)
        if self._pub_pose.get_subscription_count():
            ps = PoseStamped()
            ps.header.stamp = ros_time(m.measured_ns)
            ps.header.frame_id = self._cfg.base_frame
            p, q = ps.pose.position, ps.pose.orientation
            p.x, p.y, p.z = m.tool_position_m
            q.x, q.y, q.z, q.w = m.tool_orientation_xyzw
            self._pub_pose.publish(ps)

    # -- ROS -> rig -----------------------------------------------------------------------
    def _on_twist(self, msg: TwistStamped) -> None:
        frame = msg.header.frame_id
        t, a = msg.twist.linear, msg.twist.angular
        twist = [float(v) for v in (t.x, t.y, t.z, a.x, a.y, a.z)]
        with self._lock:
            self.counts["twist"] += 1
            answered = self._waiting
            ref = answered or self._last_sample
            data: dict[str, Any] = {
                "v": list(PROTOCOL_VERSION), "type": VelocityCommand.TYPE, "seq": self._seq,
                "stamp_ns": ref.stamp_ns if ref is not None else 0, "source": "controller",
                "twist": twist, "accel_m_s2": self.settings.accel_m_s2,
                "watchdog_ns": self.settings.watchdog_ns,
                "in_reply_to": answered.seq if answered is not None else -1}
            if frame not in ("", self._cfg.base_frame):
                # Rejected here; still the answer (without a twist the robot server
                # rejects and counts it too, and never acts on it).
                del data["twist"]
                self.counts["rejected_frame"] += 1
                self._event("rejected_message", f"{self._cfg.twist_topic}: a twist in frame "
                            f"{frame!r} rejected: twists must be in the base frame "
                            f"{self._cfg.base_frame!r} (or name no frame)",
                            {"count": float(self.counts["rejected_frame"])})
            self._seq += 1
            payload = self._pack(data)
            self._command_pub.put(payload)
            if answered is not None:
                self._waiting = None
                self._release()

    @staticmethod
    def _pack(data: dict[str, Any]) -> bytes:
        """The exact bytes of ``encode(VelocityCommand)`` for a valid command; a raw map
        for one the robot server must see and reject (NaN, no twist)."""
        fields: dict[str, Any] = {k: (tuple(v) if k == "twist" else v)
                                  for k, v in data.items() if k not in ("v", "type")}
        try:
            return encode(VelocityCommand(**fields))
        except (TypeError, ValueError):
            return msgpack.packb(data, use_bin_type=True)  # type: ignore[no-any-return]

    def _release(self) -> None:
        """Relay what was held, up to the next sample (which is then waited on)."""
        while self._held and self._waiting is None:
            self._relay(self._held.popleft())

    def _event(self, kind: str, detail: str, values: dict[str, float]) -> None:
        now = time.monotonic()
        if now - self._last_event < 1.0:  # at most one event a second, as every service
            return
        self._last_event = now
        ev = Event(seq=self._event_seq, stamp_ns=max(self._clock_ns, 0), source=NODE_NAME,
                   kind=kind, severity="warning", detail=detail[:4000], values=values)
        self._event_seq += 1
        self._event_pub.put(encode(ev))

    def _on_unlock(self, request: Any, response: Any) -> Any:
        ok, reason = self._unlock()
        response.success = bool(ok)
        response.message = reason
        return response

    # -- timers ---------------------------------------------------------------------------
    def _tick(self) -> None:
        self.census.update()
        if not self.settings.lockstep:
            return
        with self._lock:
            w = self._waiting
            late = w is not None and time.monotonic() - self._waiting_since > \
                self.settings.reply_timeout_s
        if late and w is not None:
            cfg = self._cfg
            self._fail(f"no {TwistStamped.__name__} on {cfg.twist_topic} within "
                       f"{self.settings.reply_timeout_s:g} s of the sample published on "
                       f"{cfg.wrench_topic} (seq {w.seq}, stamp {stamp_ns(ros_time(w.sample_ns))}"
                       f" ns); {self.census.describe()}")
