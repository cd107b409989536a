"""Message types of the forcehil wire protocol.

Every message is a frozen dataclass. The header fields (``seq``, ``stamp_ns``,
``source``) come first in every type; the codec adds the protocol version
``v`` and the type discriminator ``type`` on the wire. Times are integer
nanoseconds of the rig's time base (simulated time in ``lockstep`` and
``inprocess``, the launcher's monotonic clock in ``realtime``); all other
quantities are SI: m, m/s, rad, rad/s, N, N·m.

Vectors are tuples of floats; 6-vectors are ``(linear x, y, z, angular x, y, z)``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar

from protocol.schema import (
    Bool,
    BoolVec,
    Enum,
    Float,
    FloatMap,
    Int,
    IntMap,
    Str,
    StrVec,
    Vec,
    wire,
)

__all__ = [
    "MESSAGE_TYPES",
    "PROTOCOL_VERSION",
    "ROBOT_MODES",
    "ClockTick",
    "Event",
    "GroundTruth",
    "JointTargets",
    "Message",
    "RobotState",
    "ServiceStats",
    "StepDone",
    "UnlockReply",
    "VelocityCommand",
    "WrenchSample",
]

#: (major, minor). A decoder accepts any minor of its own major and ignores
#: fields it does not know; a new major may change or remove fields.
PROTOCOL_VERSION: tuple[int, int] = (1, 0)

#: Modes a robot server reports. ``running``: commands are applied;
#: ``watchdog_stop``: no valid command within the watchdog time, decelerating
#: or stopped; ``protective_stop``: a safety limit tripped (force or workspace),
#: stopped until an explicit unlock (``robot/unlock``).
ROBOT_MODES: tuple[str, ...] = ("running", "watchdog_stop", "protective_stop")

#: Longest wrench trace one GroundTruth may carry (physics steps).
MAX_TRACE_STEPS = 1000

_SEQ = Int(0)
_TIME = Int(0)
_OPT_SEQ = Int(-1)


@dataclass(frozen=True)
class Message:
    """Header shared by every message.

    seq: per-publisher sequence number, starting at 0, +1 per message on that key.
    stamp_ns: publish time, ns.
    source: name of the publishing service (``plant``, ``ft_sensor``, ...).
    """

    TYPE: ClassVar[str] = ""

    seq: int = field(metadata=wire(_SEQ))
    stamp_ns: int = field(metadata=wire(_TIME))
    source: str = field(metadata=wire(Str(64)))


@dataclass(frozen=True)
class WrenchSample(Message):
    """One F/T sensor sample, in the sensor frame.

    sample_ns: when the sample was taken (the sensor's sample instant); a
    controller uses differences of ``sample_ns`` for its dt. ``stamp_ns`` is
    when it was published (later by the sensor's output latency).
    force_N: force on the tool, sensor frame (N). The sensor z axis points
        from the flange towards the tool tip, so pressing on a surface below
        the tool reads negative z.
    torque_Nm: torque about the sensor origin, sensor frame (N·m).
    saturated: at least one axis hit the sensor's range and was clamped.
    frame: frame of the vectors, always ``sensor`` in protocol 1.0.
    """

    TYPE: ClassVar[str] = "wrench"

    sample_ns: int = field(metadata=wire(_TIME))
    force_N: tuple[float, ...] = field(metadata=wire(Vec(3)))
    torque_Nm: tuple[float, ...] = field(metadata=wire(Vec(3)))
    saturated: bool = field(default=False, metadata=wire(Bool()))
    frame: str = field(default="sensor", metadata=wire(Str(64)))


@dataclass(frozen=True)
class VelocityCommand(Message):
    """A speedl-like Cartesian velocity command (Universal Robots semantics).

    twist: target tool velocity in the base frame (m/s, rad/s).
    accel_m_s2: tool acceleration limit used to reach it (m/s^2; the angular
        part is limited to the same number in rad/s^2).
    watchdog_ns: the command stays valid this long after it is applied; with
        no newer valid command by then the robot watchdog-stops (decelerates).
    in_reply_to: ``seq`` of the WrenchSample this command answers, -1 for none.
    """

    TYPE: ClassVar[str] = "command"

    twist: tuple[float, ...] = field(metadata=wire(Vec(6)))
    accel_m_s2: float = field(metadata=wire(Float(0.0, 1e3)))
    watchdog_ns: int = field(metadata=wire(Int(1, 10**11)))
    in_reply_to: int = field(default=-1, metadata=wire(_OPT_SEQ))


@dataclass(frozen=True)
class RobotState(Message):
    """State a robot server publishes at its control period.

    measured_ns: the instant the state refers to.
    mode: one of ROBOT_MODES.
    q_rad, qdot_rad_s: joint positions and velocities.
    tool_position_m, tool_orientation_xyzw: TCP pose in the base frame.
    tool_twist: measured TCP velocity in the base frame (m/s, rad/s).
    commanded_twist: the twist the server is currently tracking (after latency,
        acceleration limit and clamping, before the lag T_R).
    last_command_seq: ``seq`` of the last command applied, -1 for none.
    """

    TYPE: ClassVar[str] = "robot_state"

    measured_ns: int = field(metadata=wire(_TIME))
    mode: str = field(metadata=wire(Enum(ROBOT_MODES)))
    q_rad: tuple[float, ...] = field(metadata=wire(Vec()))
    qdot_rad_s: tuple[float, ...] = field(metadata=wire(Vec()))
    tool_position_m: tuple[float, ...] = field(metadata=wire(Vec(3)))
    tool_orientation_xyzw: tuple[float, ...] = field(metadata=wire(Vec(4)))
    tool_twist: tuple[float, ...] = field(metadata=wire(Vec(6)))
    commanded_twist: tuple[float, ...] = field(metadata=wire(Vec(6)))
    last_command_seq: int = field(default=-1, metadata=wire(_OPT_SEQ))


@dataclass(frozen=True)
class GroundTruth(Message):
    """The plant's true state after a physics step (never seen by a controller).

    sim_ns: the physics time this state is at.
    q_rad, qdot_rad_s: joint positions and velocities (rad, rad/s; m, m/s for
        prismatic joints).
    tool_position_m, tool_orientation_xyzw: TCP pose in the base frame.
    tool_twist: TCP velocity in the base frame (m/s, rad/s).
    wrench_sensor: true contact wrench (plus disturbance) acting on the tool,
        expressed in the sensor frame at the flange (N, N·m).
    wrench_base: the same wrench in the base frame, about the TCP.
    contact: the tool touches the surface.
    penetration_m: depth of the tool tip below the undeformed surface (>= 0).
    at_position_limit, at_effort_limit: per joint, a limit was hit in a step
        since the previous GroundTruth.
    wrench_trace: the sensor-frame wrench (6 floats, as ``wrench_sensor``) of
        every physics step since the previous GroundTruth, oldest first, the
        step of this message excluded; empty when the plant publishes every
        step. The plant publishes truth only at the instants its consumers act
        on (the sensor and robot periods); a consumer that must see every step
        (the sensor's anti-alias filter) reads them here.
    """

    TYPE: ClassVar[str] = "ground_truth"

    sim_ns: int = field(metadata=wire(_TIME))
    q_rad: tuple[float, ...] = field(metadata=wire(Vec()))
    qdot_rad_s: tuple[float, ...] = field(metadata=wire(Vec()))
    tool_position_m: tuple[float, ...] = field(metadata=wire(Vec(3)))
    tool_orientation_xyzw: tuple[float, ...] = field(metadata=wire(Vec(4)))
    tool_twist: tuple[float, ...] = field(metadata=wire(Vec(6)))
    wrench_sensor: tuple[float, ...] = field(metadata=wire(Vec(6)))
    wrench_base: tuple[float, ...] = field(metadata=wire(Vec(6)))
    contact: bool = field(metadata=wire(Bool()))
    penetration_m: float = field(metadata=wire(Float(0.0)))
    at_position_limit: tuple[bool, ...] = field(default=(), metadata=wire(BoolVec()))
    at_effort_limit: tuple[bool, ...] = field(default=(), metadata=wire(BoolVec()))
    wrench_trace: tuple[float, ...] = field(
        default=(),
        metadata=wire(Vec(min_n=0, max_n=6 * MAX_TRACE_STEPS, multiple=6,
                          what="6 per physics step")),
    )


@dataclass(frozen=True)
class JointTargets(Message):
    """Joint velocity targets from the robot server to the plant.

    apply_ns: physics time from which the targets hold (a tick boundary);
        the plant latches them at the first tick >= apply_ns.
    qdot_rad_s: joint velocity targets (rad/s); the plant integrates them into
        a position reference.
    """

    TYPE: ClassVar[str] = "joint_targets"

    apply_ns: int = field(metadata=wire(_TIME))
    qdot_rad_s: tuple[float, ...] = field(metadata=wire(Vec()))


@dataclass(frozen=True)
class ClockTick(Message):
    """Lockstep: the clock master announces that time may advance to ``time_ns``.

    Also the realtime start and stop signal: a round-0 tick whose manifest holds
    ``t0_monotonic_ns`` starts a realtime run (time 0 of the rig on
    CLOCK_MONOTONIC; ``until_ns`` its end), and a tick with ``stop`` ends any run.

    round: round number, +1 per tick.
    time_ns: simulated time the round runs to.
    manifest: for each ``<service>/<topic>``, the last ``seq`` published
        before this round; a participant waits until it holds those before it
        handles the round (so cross-session delivery order cannot change a run).
    active: participants that handle this round, each with a bitmask of the
        SERVICE_ORDER indices whose StepDone of this round it must see first.
    stop: the run is over: participants finish and exit.
    """

    TYPE: ClassVar[str] = "clock_tick"

    round: int = field(metadata=wire(_SEQ))
    time_ns: int = field(metadata=wire(_TIME))
    manifest: dict[str, int] = field(default_factory=dict, metadata=wire(IntMap()))
    active: dict[str, int] = field(default_factory=dict, metadata=wire(IntMap()))
    stop: bool = field(default=False, metadata=wire(Bool()))


@dataclass(frozen=True)
class StepDone(Message):
    """Lockstep: a participant has handled round ``round``.

    round: the round it finished.
    next_wakeup_ns: when it next needs a round, -1 for none pending.
    published: for each topic it publishes, the last ``seq`` sent so far.
    """

    TYPE: ClassVar[str] = "step_done"

    round: int = field(metadata=wire(_SEQ))
    next_wakeup_ns: int = field(metadata=wire(_OPT_SEQ))
    published: dict[str, int] = field(default_factory=dict, metadata=wire(IntMap()))


@dataclass(frozen=True)
class Event(Message):
    """Something a service wants the rig (and the recording) to know.

    kind: e.g. ``watchdog_stop``, ``protective_stop``, ``rejected_message``,
        ``unlocked``, ``unlock_refused``, ``service_error``, ``run_failed``.
    severity: ``info``, ``warning`` or ``error``.
    detail: human-readable explanation.
    values: numbers that go with it (e.g. ``force_N``, ``count``).
    """

    TYPE: ClassVar[str] = "event"

    kind: str = field(metadata=wire(Str(64)))
    severity: str = field(metadata=wire(Enum(("info", "warning", "error"))))
    detail: str = field(default="", metadata=wire(Str(4096)))
    values: dict[str, float] = field(default_factory=dict, metadata=wire(FloatMap()))


@dataclass(frozen=True)
class ServiceStats(Message):
    """A service's own timing and counters, published about once a second.

    values: e.g. ``period_p50_ns``, ``period_p99_ns``, ``overruns``,
        ``link.<name>.latency_p99_ns``, ``rejected.<topic>``.
    notes: free-form tags (e.g. the runtime name).
    """

    TYPE: ClassVar[str] = "service_stats"

    values: dict[str, float] = field(default_factory=dict, metadata=wire(FloatMap()))
    notes: tuple[str, ...] = field(default=(), metadata=wire(StrVec()))


@dataclass(frozen=True)
class UnlockReply(Message):
    """The robot server's answer to an unlock request (a Zenoh get on ``robot/unlock``).

    accepted: the protective stop is released; the robot runs again from rest.
    reason: why, e.g. ``not in protective stop``, ``refused: 2.0 s since the stop,
        the minimum is 5.0 s``, ``unlocked 6.0 s after the stop``.
    """

    TYPE: ClassVar[str] = "unlock_reply"

    accepted: bool = field(metadata=wire(Bool()))
    reason: str = field(default="", metadata=wire(Str(512)))


MESSAGE_TYPES: dict[str, type[Message]] = {
    cls.TYPE: cls
    for cls in (
        WrenchSample,
        VelocityCommand,
        RobotState,
        GroundTruth,
        JointTargets,
        ClockTick,
        StepDone,
        Event,
        ServiceStats,
        UnlockReply,
    )
}
