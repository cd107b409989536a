"""The PyBullet plant's configuration and the geometry helpers it builds with.

Kept apart from ``pybullet_plant`` so that configs and scenario validation load
without PyBullet.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from services.plant.disturbance import DisturbanceConfig

__all__ = ["PlantConfig", "SurfaceFrame", "cross3", "rot_between"]


@dataclass(frozen=True)
class PlantConfig:
    """How the PyBullet world is set up.

    step_ms: physics step (ms); a whole number of microseconds.
    start_height_m: initial gap between the tool tip sphere and the surface along
        the surface normal (m). Negative starts pressed in by that much (tests,
        "already in contact" scenarios); must be above -tip radius / 2.
    contact_point_m: where the tool meets the surface (base frame, m): the surface
        passes through it with the geometry's normal there. ``None``: under the
        robot's home TCP, so the arm starts at (or next to) its home pose.
    dome_top_offset_m: ``curved`` only: where the dome's top is, relative to the
        contact point, in the base x-y plane (m). (0, 0): the contact point is the
        top. Otherwise the dome is raised so that it still passes through the
        contact point, whose normal then tilts away from the top.
    tool_axis: ``vertical`` (tool along -z of the base, as in the paper, which
        controls the vertical force also on the slope) or ``normal`` (along -normal).
    gravity: gravity on the arm and tool (9.81 m/s^2 along -z).
    position_gain, velocity_gain: PyBullet POSITION_CONTROL gains (its defaults).
    solver_iterations: constraint solver iterations per step.
    disturbance: polishing vibration at the TCP; off by default.
    """

    step_ms: float = 1.0
    start_height_m: float = 0.002
    contact_point_m: tuple[float, ...] | None = None
    dome_top_offset_m: tuple[float, float] = (0.0, 0.0)
    tool_axis: Literal["vertical", "normal"] = "vertical"
    gravity: bool = True
    position_gain: float = 0.1
    velocity_gain: float = 1.0
    solver_iterations: int = 50
    disturbance: DisturbanceConfig = field(default_factory=DisturbanceConfig)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.step_ms) and 0.1 <= self.step_ms <= 10.0):
            raise ValueError(f"step_ms: {self.step_ms} is outside 0.1 .. 10 ms")
        if abs(self.step_ms * 1000.0 - round(self.step_ms * 1000.0)) > 1e-9:
            raise ValueError(f"step_ms: {self.step_ms} is not a whole number of microseconds")
        if not (math.isfinite(self.start_height_m) and -0.01 <= self.start_height_m <= 0.3):
            raise ValueError(f"start_height_m: {self.start_height_m} is outside -0.01 .. 0.3 m")
        if self.contact_point_m is not None and (
            len(self.contact_point_m) != 3
            or not all(math.isfinite(x) for x in self.contact_point_m)
        ):
            raise ValueError("contact_point_m: must be 3 finite values (x, y, z in m) or null")
        if len(self.dome_top_offset_m) != 2 or not all(
            math.isfinite(x) for x in self.dome_top_offset_m
        ):
            raise ValueError("dome_top_offset_m: must be 2 finite values (x, y in m)")
        if self.tool_axis not in ("vertical", "normal"):
            raise ValueError(f"tool_axis: {self.tool_axis!r}; allowed: vertical, normal")
        if not (0.0 < self.position_gain <= 1.0):
            raise ValueError(f"position_gain: {self.position_gain} is outside (0, 1]")
        if not (0.0 <= self.velocity_gain <= 10.0):
            raise ValueError(f"velocity_gain: {self.velocity_gain} is outside 0 .. 10")
        if not (1 <= self.solver_iterations <= 1000):
            raise ValueError(f"solver_iterations: {self.solver_iterations} is outside 1 .. 1000")

    @property
    def step_ns(self) -> int:
        return round(self.step_ms * 1_000_000)


@dataclass(frozen=True)
class SurfaceFrame:
    """Where the surface is: contact point, its normal there, and the signed distance
    of a point from the undeformed surface (positive outside)."""

    kind: str
    contact_point: np.ndarray
    normal: np.ndarray
    radius_m: float = 0.0
    centre: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def distance_and_normal(self, p: np.ndarray) -> tuple[float, np.ndarray]:
        """Signed distance of ``p`` from the surface and the outward normal nearest to it."""
        if self.kind == "curved":
            r = p - self.centre
            n = float(np.linalg.norm(r))
            return n - self.radius_m, r / n
        return float(self.normal @ (p - self.contact_point)), self.normal


def rot_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Smallest rotation taking unit vector ``a`` to unit vector ``b``."""
    v = np.cross(a, b)
    c = float(a @ b)
    if np.linalg.norm(v) < 1e-12:
        if c > 0:
            return np.eye(3)
        raise ValueError("antiparallel axes have no unique smallest rotation")
    vx = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + vx + vx @ vx / (1.0 + c)


def cross3(a: Any, b: Any) -> tuple[float, float, float]:
    # numpy.cross costs ~30 µs a call on 3-vectors; this runs several times a step.
    return (
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    )
