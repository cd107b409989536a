"""A small discrete-event rig for the robot server tests.

The plant here is kinematic: joints integrate the latched joint velocity
targets exactly (q += qdot * step), and the tool pose comes from the same
kinematics the server uses, so what the tests see is the server's own output.
Force is an optional function of the tool position (a spring surface).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from protocol import (
    Event,
    GroundTruth,
    JointTargets,
    Message,
    RobotState,
    Topic,
    UnlockReply,
    VelocityCommand,
)
from services.core import Outbound
from services.robot_server import Kinematics, RobotServerConfig, RobotServerCore
from services.robot_server.config import OperatorConfig

__all__ = ["Rig", "command", "truth_for"]

STEP_NS = 1_000_000


def command(seq: int, stamp_ns: int, twist: tuple[float, ...], accel: float = 100.0,
            watchdog_ns: int = 100_000_000, in_reply_to: int = -1) -> VelocityCommand:
    return VelocityCommand(seq=seq, stamp_ns=stamp_ns, source="controller", twist=twist,
                           accel_m_s2=accel, watchdog_ns=watchdog_ns, in_reply_to=in_reply_to)


def truth_for(kin: Kinematics, q: np.ndarray, qdot: np.ndarray, sim_ns: int, seq: int,
              force: np.ndarray | None = None) -> GroundTruth:
    pos, quat, jac = kin.fk_jacobian(q)
    f = np.zeros(3) if force is None else force
    wrench = (*map(float, f), 0.0, 0.0, 0.0)
    return GroundTruth(
        seq=seq, stamp_ns=sim_ns, source="plant", sim_ns=sim_ns,
        q_rad=tuple(map(float, q)), qdot_rad_s=tuple(map(float, qdot)),
        tool_position_m=tuple(map(float, pos)), tool_orientation_xyzw=tuple(map(float, quat)),
        tool_twist=tuple(map(float, jac @ qdot)), wrench_sensor=wrench, wrench_base=wrench,
        contact=bool(np.any(f)), penetration_m=0.0)


@dataclass
class Rig:
    config: RobotServerConfig
    kin: Kinematics
    q0: np.ndarray
    seed: int = 7
    force_fn: Callable[[np.ndarray], np.ndarray] | None = None
    operator: OperatorConfig | None = None
    core: RobotServerCore = field(init=False)
    q: np.ndarray = field(init=False)
    qdot: np.ndarray = field(init=False)
    t_ns: int = 0
    inputs: list[tuple[int, Topic, Message]] = field(default_factory=list)
    outputs: list[tuple[int, Outbound]] = field(default_factory=list)
    #: (time, tool position) after each physics step.
    positions: list[tuple[int, np.ndarray]] = field(default_factory=list)
    #: Scheduled unlock requests (time), and the replies (time, reply).
    unlock_times: list[int] = field(default_factory=list)
    replies: list[tuple[int, UnlockReply]] = field(default_factory=list)

    def __post_init__(self) -> None:
        rng = np.random.default_rng(self.seed)
        self.core = RobotServerCore(self.config, self.kin, STEP_NS, rng, operator=self.operator)
        self.q = np.array(self.q0, dtype=float)
        self.qdot = np.zeros_like(self.q)
        self._truth_seq = 0
        self._deliver_truth()
        self.outputs += [(0, o) for o in self.core.start(0)]

    def at(self, t_ns: int, topic: Topic, message: Message) -> None:
        """Schedule an input delivery at ``t_ns`` (delivered before timers at that time)."""
        self.inputs.append((t_ns, topic, message))
        self.inputs.sort(key=lambda x: x[0])

    def unlock_at(self, t_ns: int) -> None:
        """Schedule an unlock request at ``t_ns`` (handled before the deliveries at that
        time, as the lockstep host applies one at its next instant)."""
        self.unlock_times.append(t_ns)
        self.unlock_times.sort()

    def _deliver_truth(self) -> None:
        pos, _ = self.kin.fk(self.q)
        force = self.force_fn(pos) if self.force_fn else None
        msg = truth_for(self.kin, self.q, self.qdot, self.t_ns, self._truth_seq, force)
        self._truth_seq += 1
        self.outputs += [(self.t_ns, o) for o in self.core.on_message(Topic.TRUTH, msg, self.t_ns)]
        self.positions.append((self.t_ns, pos))

    def run_until(self, t_end_ns: int) -> None:
        for _ in range(10_000_000):
            t = self.t_ns
            while self.unlock_times and self.unlock_times[0] <= t:
                self.unlock_times.pop(0)
                reply, outs = self.core.unlock(t)
                self.replies.append((t, reply))
                self.outputs += [(t, o) for o in outs]
            while self.inputs and self.inputs[0][0] <= t:
                _, topic, msg = self.inputs.pop(0)
                self.outputs += [(t, o) for o in self.core.on_message(topic, msg, t)]
            w = self.core.next_wakeup_ns()
            if w is not None and w <= t:
                for o in self.core.on_timer(t):
                    self.outputs.append((t, o))
                    if isinstance(o.message, JointTargets):
                        self.qdot = np.array(o.message.qdot_rad_s)
            nxt = [(t // STEP_NS + 1) * STEP_NS]
            w = self.core.next_wakeup_ns()
            if w is not None and w > t:
                nxt.append(w)
            if self.inputs:
                nxt.append(self.inputs[0][0])
            if self.unlock_times:
                nxt.append(self.unlock_times[0])
            t_next = min(nxt)
            if t_next > t_end_ns:
                return
            if t_next % STEP_NS == 0:
                self.q = self.q + self.qdot * (STEP_NS / 1e9)
                self.t_ns = t_next
                self._deliver_truth()
            self.t_ns = t_next
        raise AssertionError("rig loop bound exceeded")

    # -- views ---------------------------------------------------------------------
    def joint_targets(self) -> list[tuple[int, np.ndarray]]:
        return [(t, np.array(o.message.qdot_rad_s)) for t, o in self.outputs
                if isinstance(o.message, JointTargets)]

    def states(self) -> list[RobotState]:
        return [o.message for _, o in self.outputs if isinstance(o.message, RobotState)]

    def events(self, kind: str | None = None) -> list[tuple[int, str]]:
        return [(t, o.message.kind) for t, o in self.outputs
                if isinstance(o.message, Event) and (kind is None or o.message.kind == kind)]
