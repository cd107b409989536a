"""Zenoh key expressions of one rig.

Every key lives under ``forcehil/<rig>/`` so several rigs share one Zenoh
network. A :class:`Topic` is the rig-relative part; :func:`key` joins them.
"""

from __future__ import annotations

import enum
import re

from protocol.messages import (
    ClockTick,
    Event,
    GroundTruth,
    JointTargets,
    Message,
    RobotState,
    ServiceStats,
    StepDone,
    VelocityCommand,
    WrenchSample,
)

__all__ = [
    "PREFIX",
    "RECORDER_COUNTS",
    "ROBOT_UNLOCK",
    "TOPIC_TYPES",
    "Topic",
    "key",
    "liveliness_key",
    "liveliness_prefix",
    "rig_key",
    "rig_prefix",
    "validate_rig",
]

PREFIX = "forcehil"
_RIG = re.compile(r"^[A-Za-z0-9_\-]{1,64}$")


class Topic(enum.StrEnum):
    """Rig-relative key of each data stream."""

    WRENCH = "ft/wrench"  # WrenchSample, ft_sensor -> controller
    ROBOT_STATE = "robot/state"  # RobotState, robot_server -> controller
    COMMAND = "robot/command"  # VelocityCommand, controller -> robot_server
    TRUTH = "plant/truth"  # GroundTruth, plant -> ft_sensor, robot_server
    JOINT_TARGETS = "plant/joint_targets"  # JointTargets, robot_server -> plant
    CLOCK_TICK = "clock/tick"  # ClockTick, lockstep master -> participants
    CLOCK_DONE = "clock/done"  # StepDone, participants -> master (suffix /<service>)
    EVENTS = "events"  # Event, any service
    STATS = "stats"  # ServiceStats (suffix /<service>)


TOPIC_TYPES: dict[Topic, type[Message]] = {
    Topic.WRENCH: WrenchSample,
    Topic.ROBOT_STATE: RobotState,
    Topic.COMMAND: VelocityCommand,
    Topic.TRUTH: GroundTruth,
    Topic.JOINT_TARGETS: JointTargets,
    Topic.CLOCK_TICK: ClockTick,
    Topic.CLOCK_DONE: StepDone,
    Topic.EVENTS: Event,
    Topic.STATS: ServiceStats,
}


def validate_rig(rig: str) -> str:
    """Return ``rig`` if it is a valid rig name (1-64 of ``A-Za-z0-9_-``)."""
    if not _RIG.match(rig):
        raise ValueError(f"rig name {rig!r} must be 1-64 characters of A-Z a-z 0-9 _ -")
    return rig


def key(rig: str, topic: Topic, *suffix: str) -> str:
    """``forcehil/<rig>/<topic>[/<suffix>...]``."""
    validate_rig(rig)
    parts = [PREFIX, rig, topic.value, *suffix]
    return "/".join(parts)


def rig_prefix(rig: str) -> str:
    """``forcehil/<rig>/``: what every key of the rig starts with."""
    return f"{PREFIX}/{validate_rig(rig)}/"


def rig_key(rig: str, relative: str) -> str:
    """``forcehil/<rig>/<relative>`` for a rig-relative key that is not a :class:`Topic`
    (``"**"`` for everything, :data:`RECORDER_COUNTS`)."""
    return rig_prefix(rig) + relative


#: The recorder's queryable (rig-relative): replies a MessagePack map
#: ``{"counts": {key: n}, "invalid": {key: n}, "alive": [service, ...]}``.
RECORDER_COUNTS = "recorder/counts"

#: The robot server's queryable (rig-relative): a get (no payload needed) asks it to
#: release a protective stop; the reply is the MessagePack of an ``UnlockReply``.
ROBOT_UNLOCK = "robot/unlock"


def liveliness_prefix(rig: str) -> str:
    """``forcehil/<rig>/alive/``: the liveliness tokens of the rig's services."""
    return rig_key(rig, "alive/")


def liveliness_key(rig: str, service: str) -> str:
    """Liveliness token of one service: ``forcehil/<rig>/alive/<service>``."""
    return liveliness_prefix(rig) + service
