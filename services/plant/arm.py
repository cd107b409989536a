"""What every arm plant shares: its set-up, where the surface is and where the arm starts.

The PyBullet and the MuJoCo plants build the same world from the same numbers:
the surface through the contact point (below the home TCP unless given), the arm
at the inverse-kinematics configuration that puts the sphere tip on the normal
line through that point at the start gap. Kept here so both compute it with the
same arithmetic (the same bits).
"""

from __future__ import annotations

import math

import numpy as np

from services.kinematics import PinocchioKinematics
from services.models import RobotModel
from services.plant.base import Plant
from services.plant.disturbance import Disturbance
from services.plant.environment import Environment
from services.plant.pybullet_config import PlantConfig, SurfaceFrame, rot_between

__all__ = ["ArmPlant", "initial_q", "surface_frame"]


class ArmPlant(Plant):
    """An arm with the tool against a surface: what the PyBullet and MuJoCo plants
    set up alike (the physics engine is the subclass's).

    rng: the only randomness (the vibration noise); unused when that is off.
    """

    def __init__(
        self,
        robot: RobotModel,
        environment: Environment,
        config: PlantConfig | None = None,
        rng: np.random.Generator | None = None,
    ):
        self.robot = robot
        self.environment = environment
        self.config = config = config if config is not None else PlantConfig()
        self.step_ns = config.step_ns
        self._dt = config.step_ns * 1e-9
        self.joint_names = robot.joint_names
        self._k = 0
        self.kin = PinocchioKinematics.from_model(robot)
        self._disturbance = Disturbance(
            config.disturbance, self._dt, rng if rng is not None else np.random.default_rng(0)
        )

    @property
    def sim_ns(self) -> int:
        return self._k * self.step_ns

    @property
    def disturbance(self) -> Disturbance:
        return self._disturbance


def surface_frame(robot: RobotModel, kin: PinocchioKinematics, env: Environment,
                  config: PlantConfig) -> SurfaceFrame:
    """The undeformed surface of ``env`` placed for ``robot`` as ``config`` says."""
    g = env.geometry
    if g.kind == "slope":
        a = math.radians(g.angle_deg)
        n = np.array([-math.sin(a), 0.0, math.cos(a)])
    else:
        n = np.array([0.0, 0.0, 1.0])
    if config.contact_point_m is not None:
        cp = np.array(config.contact_point_m, dtype=float)
    else:
        # Under the home TCP: with a vertical tool the sphere centre at home is
        # the TCP + r z; the contact point is then r + h below it along -n.
        p_home, r_home = kin.pose(np.array(robot.home_q))
        centre = p_home - robot.tip_radius_m * r_home[:, 2]
        cp = centre - (robot.tip_radius_m + config.start_height_m) * n
    if g.kind != "curved":
        return SurfaceFrame(g.kind, cp, n)
    d = np.array([*config.dome_top_offset_m, 0.0])
    d2 = float(d @ d)
    if d2 > (0.5 * g.radius_m) ** 2:
        raise ValueError(f"dome_top_offset_m: {math.sqrt(d2):.3f} m is more than half the "
                         f"dome's radius ({g.radius_m} m) from the contact point")
    # The top sits above the contact point by R - sqrt(R^2 - d^2), so the sphere
    # still passes through cp; the normal there points away from the top.
    top = cp + d + (g.radius_m - math.sqrt(g.radius_m**2 - d2)) * n
    centre = top - g.radius_m * n
    return SurfaceFrame(g.kind, cp, (cp - centre) / g.radius_m, g.radius_m, centre)


def initial_q(robot: RobotModel, kin: PinocchioKinematics, surface: SurfaceFrame,
              config: PlantConfig) -> np.ndarray:
    """The joint configuration the run starts at: tip on the surface normal through
    the contact point, ``start_height_m`` off it, tool axis as ``config.tool_axis``."""
    r = robot.tip_radius_m
    axis = -surface.normal if config.tool_axis == "normal" else np.array([0.0, 0.0, -1.0])
    q_home = np.array(robot.home_q, dtype=float)
    _, r_home = kin.pose(q_home)
    rot = rot_between(r_home[:, 2], axis) @ r_home
    # Sphere centre on the normal line through the contact point, gap h.
    centre = surface.contact_point + (r + config.start_height_m) * surface.normal
    target = centre + r * axis
    return kin.ik(target, rot, _seed_toward(kin, target, q_home))


def _seed_toward(kin: PinocchioKinematics, target: np.ndarray, q_home: np.ndarray) -> np.ndarray:
    """``q_home`` with the base joint turned by the azimuth from the home TCP to
    ``target``: the arm keeps its home shape, faced toward the work.

    A contact point far to the side of the home pose (e.g. a scan path placed
    across the arm's reach rather than along it, docs/plant.md) is out of the
    local IK's reach from ``q_home`` itself. Only applied when the first joint
    turns the whole arm about the base z axis (checked on the model); for a
    6-DoF arm the result is the same solution branch as from ``q_home``.
    """
    p_home, _ = kin.pose(q_home)
    dphi = math.atan2(target[1], target[0]) - math.atan2(p_home[1], p_home[0])
    dphi = math.atan2(math.sin(dphi), math.cos(dphi))
    if abs(dphi) < 1e-9 or math.hypot(p_home[0], p_home[1]) < 1e-6:
        return q_home
    q = q_home.copy()
    q[0] += dphi
    if not (kin.lower[0] <= q[0] <= kin.upper[0]):
        return q_home
    p_turned, _ = kin.pose(q)
    c, sn = math.cos(dphi), math.sin(dphi)
    expected = np.array(
        [c * p_home[0] - sn * p_home[1], sn * p_home[0] + c * p_home[1], p_home[2]]
    )
    return q if float(np.linalg.norm(p_turned - expected)) < 1e-9 else q_home
