"""What the bridge takes from the rig over Zenoh (no ROS imported here).

One subscriber for the wrench and the robot state, because Zenoh keeps the publish order
within one subscriber only (PROTOCOL.md, "Lockstep"). Zenoh has no "a or b" key
expression, so the bridge used ``forcehil/<rig>/*/*``, which also brought the plant's
ground truth (1000 messages a second on the default rig), the joint targets and the
services' stats: the emulator sent them to the bridge and the bridge dropped them.
:data:`RIG_KEYS` matches ``ft/wrench`` and ``robot/state`` and, of the rig's other
keys, only ``plant/joint_targets`` (125 a second, dropped): first chunk ending in ``t``,
second holding an ``e``. What it matches is checked against every :class:`Topic`
(tests/ros2/test_ros2_units.py), so a renamed topic fails a test, not a run.
"""

from __future__ import annotations

from protocol import Topic, rig_prefix

__all__ = ["RIG_KEYS", "rig_keys"]

#: Below ``forcehil/<rig>/``: the wrench and the robot state in one key expression.
RIG_KEYS = "$*t/$*e$*"
#: The topics the bridge needs; :data:`RIG_KEYS` must match them.
NEEDED = (Topic.WRENCH, Topic.ROBOT_STATE)


def rig_keys(rig: str) -> str:
    """The bridge's one key expression on rig ``rig``."""
    return rig_prefix(rig) + RIG_KEYS
