"""Small deterministic cores with the same traffic patterns as the real ones.

A lazy 1 kHz plant publishing GroundTruth every step and latching JointTargets,
a periodic sensor sampling the latest truth, a periodic robot publishing
RobotState and JointTargets, and a controller answering each sample with
``in_reply_to``. Imported by the tests and, by module path, by service hosts
started as subprocesses.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from protocol import (
    GroundTruth,
    JointTargets,
    Message,
    RobotState,
    Topic,
    VelocityCommand,
    WrenchSample,
)
from services.core import Outbound, ServiceCore

__all__ = [
    "ToyController",
    "ToyPlant",
    "ToyRobot",
    "ToySensor",
    "make",
    "toy_set",
]

MS = 1_000_000


class ToyPlant(ServiceCore):
    name = "plant"
    inputs = (Topic.JOINT_TARGETS,)
    outputs = (Topic.TRUTH,)
    lazy = True

    def __init__(self, seed: int = 1, step_ns: int = MS, work: int = 0) -> None:
        super().__init__()
        self.rng = np.random.default_rng(seed)
        self.step_ns = step_ns
        self.work = work  # extra arithmetic per step, to mimic physics cost in benchmarks
        self.x = 0.0
        self.v = 0.0
        self.latched: list[tuple[int, float]] = []
        self.t: int | None = None

    def start(self, now_ns: int) -> list[Outbound]:
        self.t = now_ns + self.step_ns
        return []

    def on_message(self, topic: Topic, message: Message, now_ns: int) -> list[Outbound]:
        assert isinstance(message, JointTargets)
        self.latched.append((message.apply_ns, message.qdot_rad_s[0]))
        return []

    def on_timer(self, now_ns: int) -> list[Outbound]:
        keep = []
        for apply_ns, v in self.latched:
            if apply_ns <= now_ns:
                self.v = v
            else:
                keep.append((apply_ns, v))
        self.latched = keep
        acc = 0.0
        for k in range(self.work):
            acc += (k * 1e-9) ** 2
        self.x += self.v * self.step_ns * 1e-9 + float(self.rng.normal(0.0, 1e-6)) + acc * 0.0
        self.t = now_ns + self.step_ns
        f = -1000.0 * min(self.x, 0.0)
        msg = GroundTruth(
            seq=self.next_seq(Topic.TRUTH), stamp_ns=now_ns, source=self.name, sim_ns=now_ns,
            q_rad=(self.x,), qdot_rad_s=(self.v,), tool_position_m=(0.0, 0.0, self.x),
            tool_orientation_xyzw=(0.0, 0.0, 0.0, 1.0), tool_twist=(0.0, 0.0, self.v, 0, 0, 0),
            wrench_sensor=(0.0, 0.0, f, 0.0, 0.0, 0.0), wrench_base=(0.0, 0.0, f, 0.0, 0.0, 0.0),
            contact=f > 0.0, penetration_m=max(-self.x, 0.0),
        )
        return [Outbound(Topic.TRUTH, msg)]

    def next_wakeup_ns(self) -> int | None:
        return self.t


class ToySensor(ServiceCore):
    name = "ft_sensor"
    inputs = (Topic.TRUTH,)
    outputs = (Topic.WRENCH,)

    def __init__(self, seed: int = 2, period_ns: int = 50 * MS) -> None:
        super().__init__()
        self.rng = np.random.default_rng(seed)
        self.period_ns = period_ns
        self.filtered = 0.0
        self.t: int | None = None

    def start(self, now_ns: int) -> list[Outbound]:
        self.t = now_ns
        return []

    def on_message(self, topic: Topic, message: Message, now_ns: int) -> list[Outbound]:
        assert isinstance(message, GroundTruth)
        # every step feeds the filter, so missing or reordered truth changes the output
        self.filtered = (0.9 * self.filtered + 0.1 * message.wrench_sensor[2]
                         + 1e-12 * message.sim_ns)
        return []

    def on_timer(self, now_ns: int) -> list[Outbound]:
        self.t = now_ns + self.period_ns
        fz = self.filtered + float(self.rng.normal(0.0, 0.01))
        msg = WrenchSample(
            seq=self.next_seq(Topic.WRENCH), stamp_ns=now_ns, source=self.name,
            sample_ns=now_ns, force_N=(0.0, 0.0, fz), torque_Nm=(0.0, 0.0, 0.0),
        )
        return [Outbound(Topic.WRENCH, msg)]

    def next_wakeup_ns(self) -> int | None:
        return self.t


class ToyRobot(ServiceCore):
    name = "robot_server"
    inputs = (Topic.TRUTH, Topic.COMMAND, Topic.WRENCH)
    outputs = (Topic.ROBOT_STATE, Topic.JOINT_TARGETS)

    def __init__(self, period_ns: int = 8 * MS) -> None:
        super().__init__()
        self.period_ns = period_ns
        self.x = 0.0
        self.cmd = 0.0
        self.last_cmd_seq = -1
        self.last_reply_to = -1
        self.last_sample = -1
        self.truth_count = 0
        self.t: int | None = None

    def start(self, now_ns: int) -> list[Outbound]:
        self.t = now_ns
        return []

    def on_message(self, topic: Topic, message: Message, now_ns: int) -> list[Outbound]:
        if isinstance(message, GroundTruth):
            self.x = message.q_rad[0]
            self.truth_count += 1
        elif isinstance(message, VelocityCommand):
            self.cmd = message.twist[2]
            self.last_cmd_seq = message.seq
            self.last_reply_to = max(self.last_reply_to, message.in_reply_to)
        elif isinstance(message, WrenchSample):
            self.last_sample = message.seq
        return []

    def awaiting_reply_to(self) -> int | None:
        """Seq of the latest sample this robot saw that no handled command answers yet."""
        return self.last_sample if self.last_sample > self.last_reply_to else None

    def on_timer(self, now_ns: int) -> list[Outbound]:
        self.t = now_ns + self.period_ns
        z6 = (0.0, 0.0, self.cmd, 0.0, 0.0, 0.0)
        state = RobotState(
            seq=self.next_seq(Topic.ROBOT_STATE), stamp_ns=now_ns, source=self.name,
            measured_ns=now_ns, mode="running", q_rad=(self.x,), qdot_rad_s=(self.cmd,),
            tool_position_m=(0.0, 0.0, self.x), tool_orientation_xyzw=(0.0, 0.0, 0.0, 1.0),
            tool_twist=z6, commanded_twist=z6, last_command_seq=self.last_cmd_seq,
        )
        targets = JointTargets(
            seq=self.next_seq(Topic.JOINT_TARGETS), stamp_ns=now_ns, source=self.name,
            apply_ns=now_ns + MS, qdot_rad_s=(self.cmd + 1e-3 * self.truth_count,),
        )
        return [Outbound(Topic.ROBOT_STATE, state), Outbound(Topic.JOINT_TARGETS, targets)]

    def next_wakeup_ns(self) -> int | None:
        return self.t


class ToyController(ServiceCore):
    name = "controller"
    inputs = (Topic.WRENCH, Topic.ROBOT_STATE)
    outputs = (Topic.COMMAND,)

    def __init__(self, gain: float = 1e-3, target_N: float = 5.0) -> None:
        super().__init__()
        self.gain = gain
        self.target_N = target_N
        self.z = 0.0

    def start(self, now_ns: int) -> list[Outbound]:
        return []

    def on_message(self, topic: Topic, message: Message, now_ns: int) -> list[Outbound]:
        if isinstance(message, RobotState):
            self.z = message.q_rad[0]
            return []
        assert isinstance(message, WrenchSample)
        v = -self.gain * (self.target_N - message.force_N[2]) + 1e-3 * self.z
        cmd = VelocityCommand(
            seq=self.next_seq(Topic.COMMAND), stamp_ns=now_ns, source=self.name,
            twist=(0.0, 0.0, v, 0.0, 0.0, 0.0), accel_m_s2=1.0, watchdog_ns=100 * MS,
            in_reply_to=message.seq,
        )
        return [Outbound(Topic.COMMAND, cmd)]

    def on_timer(self, now_ns: int) -> list[Outbound]:
        return []

    def next_wakeup_ns(self) -> int | None:
        return None


_FACTORIES: dict[str, Any] = {
    "plant": ToyPlant,
    "ft_sensor": ToySensor,
    "robot_server": ToyRobot,
    "controller": ToyController,
}


#: ``passive_inputs`` of each toy core when made with ``passive=True`` (what the
#: real cores declare: only the robot's commands, which go through a link in the
#: real robot, and the controller's samples activate a core).
PASSIVE: dict[str, tuple[Topic, ...]] = {
    "plant": (Topic.JOINT_TARGETS,),
    "ft_sensor": (Topic.TRUTH,),
    "robot_server": (Topic.TRUTH, Topic.WRENCH),
    "controller": (Topic.ROBOT_STATE,),
}


def make(service: str, passive: bool = False, **kwargs: Any) -> ServiceCore:
    """Factory used by service hosts: ``toycores:make`` with ``{"service": ...}``."""
    core: ServiceCore = _FACTORIES[service](**kwargs)
    if passive:
        core.passive_inputs = PASSIVE[service]
    return core


def toy_set(robot_ms: int = 8, sensor_ms: int = 50, work: int = 0,
            passive: bool = False) -> list[ServiceCore]:
    """A UR5-like (8 / 50 ms) or Xmate-like (1 / 4 ms) set of fresh cores."""
    cores: list[ServiceCore] = [
        ToyPlant(work=work),
        ToySensor(period_ns=sensor_ms * MS),
        ToyRobot(period_ns=robot_ms * MS),
        ToyController(),
    ]
    if passive:
        for c in cores:
            c.passive_inputs = PASSIVE[c.name]
    return cores
