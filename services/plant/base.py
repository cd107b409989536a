"""The plant interface: a physics world fed joint velocity targets, stepped in fixed ticks.

Two implementations: the PyBullet world (``pybullet_plant``) and the paper's
1-D model (``spring1d``). Both are pure: no clock, no network; time advances
only by :meth:`Plant.step`, one physics step of ``step_ns`` at a time.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np

__all__ = ["Plant", "PlantTruth"]


@dataclass(frozen=True)
class PlantTruth:
    """True state after the last step. Arrays are float64; frames as named.

    sim_ns: physics time, ns.
    q, qdot: joint positions (rad or m) and velocities.
    tool_position_m: TCP position in the base frame.
    tool_orientation_xyzw: TCP orientation in the base frame (quaternion x, y, z, w).
    tool_twist: TCP (linear m/s, angular rad/s) in the base frame.
    wrench_sensor: contact (+ disturbance) wrench on the tool in the sensor
        frame (N, N·m), torques about the sensor origin.
    wrench_base: the same wrench in the base frame, torques about the TCP.
    contact: the tool touches the surface.
    penetration_m: tool tip depth below the undeformed surface (0 out of contact).
    at_position_limit, at_effort_limit: per joint, a limit was hit in the last step.
    """

    sim_ns: int
    q: np.ndarray
    qdot: np.ndarray
    tool_position_m: np.ndarray
    tool_orientation_xyzw: np.ndarray
    tool_twist: np.ndarray
    wrench_sensor: np.ndarray
    wrench_base: np.ndarray
    contact: bool
    penetration_m: float
    at_position_limit: tuple[bool, ...]
    at_effort_limit: tuple[bool, ...]


class Plant(ABC):
    """A physics world advanced one fixed step at a time."""

    #: Physics step, ns.
    step_ns: int
    #: Names of the joints, in the order of every joint vector.
    joint_names: tuple[str, ...]

    @abstractmethod
    def set_joint_velocity_targets(self, qdot: np.ndarray) -> None:
        """Latch joint velocity targets; they hold from the next :meth:`step` on."""

    @abstractmethod
    def step(self) -> None:
        """Advance physics by one step of ``step_ns``."""

    @abstractmethod
    def truth(self) -> PlantTruth:
        """The true state after the last step (or the initial state)."""

    def step_trace(self) -> tuple[tuple[float, ...], tuple[bool, ...], tuple[bool, ...]]:
        """What a step between two published truths leaves for the next one: the
        sensor wrench (6 floats, as ``truth().wrench_sensor``) and the two limit
        flags. A plant that can give them without building the whole truth should."""
        t = self.truth()
        return (tuple(float(x) for x in t.wrench_sensor), tuple(t.at_position_limit),
                tuple(t.at_effort_limit))

    @property
    @abstractmethod
    def sim_ns(self) -> int:
        """Physics time, ns."""

    def close(self) -> None:  # noqa: B027 - optional hook, most plants hold nothing
        """Release any resources (physics server connection)."""
