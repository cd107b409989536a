"""The PyBullet world: an arm with the sphere-tipped tool, a work surface, vibration.

Contact model (measured facts in shared/notes/pybullet-pinocchio.md, our numbers in
docs/plant.md): ``contactSlop = 0`` and the surface's ``contactStiffness`` /
``contactDamping`` make the one sphere-surface contact point a spring, normal force
k_e * penetration. Flat and slope surfaces are static boxes, curved is a static
sphere (a dome whose top is the contact point): all exact primitive pairs.

The arm is driven as a position-controlled industrial robot is: joint velocity
targets are integrated into a position reference (q_ref += qdot * dt) that
POSITION_CONTROL tracks with targetVelocities = qdot and the URDF effort limits.

Truth is read after each step: joint states, the TCP and sensor link frames
(link frames, not centres of mass), and the wrench from the sum over contact
points (normal + both friction components), plus the vibration force
(``pybullet_truth``); the full truth is built from those reads when asked.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from services.kinematics import PinocchioKinematics
from services.models import RobotModel
from services.plant.base import Plant, PlantTruth
from services.plant.disturbance import Disturbance
from services.plant.environment import Environment
from services.plant.pybullet_config import PlantConfig, SurfaceFrame, rot_between
from services.plant.pybullet_truth import StepReads, contact_wrench, limit_flags
from services.plant.quiet import c_stdio_silenced

with c_stdio_silenced():  # the C side prints a build-time banner on import
    import pybullet as pb
    from pybullet_utils.bullet_client import BulletClient

__all__ = ["PlantConfig", "PyBulletPlant", "SurfaceFrame"]

#: A joint is reported at its position limit within this distance of it (rad or m).
POSITION_LIMIT_TOL = 1e-4
#: A joint is reported at its effort limit above this fraction of it.
EFFORT_LIMIT_FRACTION = 0.999


def _quat_to_matrix(q: Any) -> np.ndarray:
    return np.array(pb.getMatrixFromQuaternion(q)).reshape(3, 3)



class PyBulletPlant(Plant):
    """An arm with the tool against a surface, in its own DIRECT PyBullet server.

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
        with c_stdio_silenced():  # it prints "argv[0]=" on connect
            self._client: BulletClient | None = BulletClient(connection_mode=pb.DIRECT)
        self._cid: int = self._client._client
        try:
            self._build()
        except BaseException:
            self.close()
            raise

    # -- set-up -------------------------------------------------------------------
    def _build(self) -> None:
        # Long: the world is built in PyBullet's order (reset, gravity, arm, tool,
        # surface, contact parameters); each step depends on the bodies made before it.
        c = self._bullet
        cfg, robot, env = self.config, self.robot, self.environment
        c.resetSimulation()
        c.setPhysicsEngineParameter(
            fixedTimeStep=self._dt,
            numSubSteps=0,
            numSolverIterations=cfg.solver_iterations,
            contactSlop=0.0,
            deterministicOverlappingPairs=1,
        )
        c.setGravity(0.0, 0.0, -9.81 if cfg.gravity else 0.0)
        self._robot_id = c.loadURDF(
            robot.urdf_path,
            useFixedBase=True,
            flags=pb.URDF_USE_INERTIA_FROM_FILE,
        )
        link_index = {
            c.getJointInfo(self._robot_id, j)[12].decode(): j
            for j in range(c.getNumJoints(self._robot_id))
        }
        joint_index = {
            c.getJointInfo(self._robot_id, j)[1].decode(): j
            for j in range(c.getNumJoints(self._robot_id))
        }
        try:
            self._joints = [joint_index[n] for n in robot.joint_names]
            self._tool = link_index[robot.tool_link]
            self._tcp = link_index[robot.tcp_frame]
            self._sensor = link_index[robot.sensor_frame]
        except KeyError as e:
            raise ValueError(f"robot {robot.name}: URDF has no joint/link {e}") from None
        infos = [c.getJointInfo(self._robot_id, j) for j in self._joints]
        self.lower = np.array([i[8] for i in infos])
        self.upper = np.array([i[9] for i in infos])
        self.effort_limit = np.array([i[10] for i in infos])
        self.velocity_limit = np.array([i[11] for i in infos])
        # Plain lists for the per-step calls (numpy round trips cost more than the math).
        self._effort_list = self.effort_limit.tolist()
        self._effort_flag = (EFFORT_LIMIT_FRACTION * self.effort_limit).tolist()
        self._lower_tol = (self.lower + POSITION_LIMIT_TOL).tolist()
        self._upper_tol = (self.upper - POSITION_LIMIT_TOL).tolist()
        self._kp_list = [cfg.position_gain] * len(self._joints)
        self._kd_list = [cfg.velocity_gain] * len(self._joints)
        # The tip's sphere centre in the tool link frame.
        self._tip_centre_local = np.array([0.0, 0.0, robot.tool_length_m - robot.tip_radius_m])
        self._tip_centre_local_list = self._tip_centre_local.tolist()

        self.surface = self._surface_frame()
        self._surface_id = self._make_surface()
        # Only the tool tip touches the surface: the contact sum is then the tool's
        # wrench, and an arm link grazing the patch cannot add hidden forces.
        for link in range(-1, c.getNumJoints(self._robot_id)):
            if link != self._tool:
                c.setCollisionFilterPair(self._robot_id, self._surface_id, link, -1, 0)
        c.changeDynamics(
            self._robot_id, self._tool, lateralFriction=1.0, rollingFriction=0.0,
            spinningFriction=0.0,
        )
        mat = env.material
        c.changeDynamics(
            self._surface_id,
            -1,
            lateralFriction=mat.friction,
            rollingFriction=0.0,
            spinningFriction=0.0,
            contactStiffness=mat.k_e_N_per_m,
            contactDamping=mat.damping_N_s_per_m,
        )
        # Motors of the non-actuated (fixed) joints are irrelevant; the actuated ones
        # start at the IK configuration with the reference equal to it.
        q0 = self._initial_q()
        for j, qj in zip(self._joints, q0, strict=True):
            c.resetJointState(self._robot_id, j, float(qj), 0.0)
        # Per-step state as Python float lists (see step()).
        self._lower_list: list[float] = self.lower.tolist()
        self._upper_list: list[float] = self.upper.tolist()
        self._vlim_list: list[float] = self.velocity_limit.tolist()
        self._q_ref: list[float] = np.asarray(q0, dtype=float).tolist()
        self._qdot_cmd: list[float] = [0.0] * len(self._joints)
        self._limit_hit: list[bool] = [False] * len(self._joints)
        self._last_disturbance = np.zeros(3)
        c.performCollisionDetection()
        self._set_reads()

    @property
    def _bullet(self) -> BulletClient:
        if self._client is None:
            raise RuntimeError("the plant is closed")
        return self._client

    def _surface_frame(self) -> SurfaceFrame:
        g = self.environment.geometry
        if g.kind == "slope":
            a = math.radians(g.angle_deg)
            n = np.array([-math.sin(a), 0.0, math.cos(a)])
        else:
            n = np.array([0.0, 0.0, 1.0])
        if self.config.contact_point_m is not None:
            cp = np.array(self.config.contact_point_m, dtype=float)
        else:
            # Under the home TCP: with a vertical tool the sphere centre at home is
            # the TCP + r z; the contact point is then r + h below it along -n.
            p_home, r_home = self.kin.pose(np.array(self.robot.home_q))
            centre = p_home - self.robot.tip_radius_m * r_home[:, 2]
            cp = centre - (self.robot.tip_radius_m + self.config.start_height_m) * n
        if g.kind != "curved":
            return SurfaceFrame(g.kind, cp, n)
        d = np.array([*self.config.dome_top_offset_m, 0.0])
        d2 = float(d @ d)
        if d2 > (0.5 * g.radius_m) ** 2:
            raise ValueError(f"dome_top_offset_m: {math.sqrt(d2):.3f} m is more than half the "
                             f"dome's radius ({g.radius_m} m) from the contact point")
        # The top sits above the contact point by R - sqrt(R^2 - d^2), so the sphere
        # still passes through cp; the normal there points away from the top.
        top = cp + d + (g.radius_m - math.sqrt(g.radius_m**2 - d2)) * n
        centre = top - g.radius_m * n
        return SurfaceFrame(g.kind, cp, (cp - centre) / g.radius_m, g.radius_m, centre)

    def _make_surface(self) -> int:
        c, g, s = self._bullet, self.environment.geometry, self.surface
        if g.kind == "curved":
            shape = c.createCollisionShape(pb.GEOM_SPHERE, radius=g.radius_m)
            return int(c.createMultiBody(0.0, shape, -1, s.centre.tolist(), [0, 0, 0, 1]))
        half = [g.half_extent_m, g.half_extent_m, 0.5 * g.thickness_m]
        shape = c.createCollisionShape(pb.GEOM_BOX, halfExtents=half)
        angle = math.radians(g.angle_deg) if g.kind == "slope" else 0.0
        # A rotation by -angle about y tilts +z to the slope normal (-sin a, 0, cos a).
        orn = c.getQuaternionFromEuler([0.0, -angle, 0.0])
        pos = s.contact_point - 0.5 * g.thickness_m * s.normal
        return int(c.createMultiBody(0.0, shape, -1, pos.tolist(), orn))

    def _initial_q(self) -> np.ndarray:
        r = self.robot.tip_radius_m
        s = self.surface
        axis = -s.normal if self.config.tool_axis == "normal" else np.array([0.0, 0.0, -1.0])
        q_home = np.array(self.robot.home_q, dtype=float)
        _, r_home = self.kin.pose(q_home)
        rot = rot_between(r_home[:, 2], axis) @ r_home
        # Sphere centre on the normal line through the contact point, gap h.
        centre = s.contact_point + (r + self.config.start_height_m) * s.normal
        target = centre + r * axis
        return self.kin.ik(target, rot, self._seed_toward(target, q_home))

    def _seed_toward(self, target: np.ndarray, q_home: np.ndarray) -> np.ndarray:
        """``q_home`` with the base joint turned by the azimuth from the home TCP to
        ``target``: the arm keeps its home shape, faced toward the work.

        A contact point far to the side of the home pose (e.g. a scan path placed
        across the arm's reach rather than along it, docs/plant.md) is out of the
        local IK's reach from ``q_home`` itself. Only applied when the first joint
        turns the whole arm about the base z axis (checked on the model); for a
        6-DoF arm the result is the same solution branch as from ``q_home``.
        """
        p_home, _ = self.kin.pose(q_home)
        dphi = math.atan2(target[1], target[0]) - math.atan2(p_home[1], p_home[0])
        dphi = math.atan2(math.sin(dphi), math.cos(dphi))
        if abs(dphi) < 1e-9 or math.hypot(p_home[0], p_home[1]) < 1e-6:
            return q_home
        q = q_home.copy()
        q[0] += dphi
        if not (self.kin.lower[0] <= q[0] <= self.kin.upper[0]):
            return q_home
        p_turned, _ = self.kin.pose(q)
        c, sn = math.cos(dphi), math.sin(dphi)
        expected = np.array(
            [c * p_home[0] - sn * p_home[1], sn * p_home[0] + c * p_home[1], p_home[2]]
        )
        return q if float(np.linalg.norm(p_turned - expected)) < 1e-9 else q_home

    # -- Plant interface ---------------------------------------------------------
    @property
    def sim_ns(self) -> int:
        return self._k * self.step_ns

    @property
    def disturbance(self) -> Disturbance:
        return self._disturbance

    def set_joint_velocity_targets(self, qdot: np.ndarray) -> None:
        q = np.asarray(qdot, dtype=float)
        if q.shape != (len(self._joints),):
            raise ValueError(f"qdot: shape {q.shape}, expected ({len(self._joints)},)")
        values = q.tolist()
        # A NaN or inf makes the sum non-finite; an overflowing finite sum takes the
        # per-element check (same verdict as np.isfinite, without its array).
        if not (math.isfinite(sum(values)) or all(map(math.isfinite, values))):
            raise ValueError("qdot: non-finite value")
        # The drive cannot exceed its rated joint speed (URDF velocity limits).
        # np.clip(q, -v, v) element by element: numpy's maximum(a, b) is
        # ``a if a >= b else b`` and minimum ``a if a <= b else b`` for non-NaN
        # floats, so these comparisons give the same floats (signed zeros included).
        cmd = []
        for x, v in zip(values, self._vlim_list, strict=True):
            lo = -v
            x = x if x >= lo else lo
            cmd.append(x if x <= v else v)
        self._qdot_cmd = cmd

    def step(self) -> None:
        cid = self._cid
        # The motor reference integrates the command; per joint with Python floats,
        # the same IEEE operations (one multiply, one add, no fusing) as the numpy
        # expression ``clip(q_ref + qdot * dt, lower, upper)`` it replaces, without
        # six array temporaries a step.
        dt = self._dt
        clipped: list[float] = []
        hits: list[bool] = []
        qdot: list[float] = []
        for r0, v, lo, hi in zip(self._q_ref, self._qdot_cmd, self._lower_list,
                                 self._upper_list, strict=True):
            ref = r0 + v * dt
            c = ref if ref >= lo else lo
            c = c if c <= hi else hi
            hit = c != ref
            clipped.append(c)
            hits.append(hit)
            qdot.append(0.0 if hit else v)
        self._limit_hit = hits
        self._q_ref = clipped
        pb.setJointMotorControlArray(
            self._robot_id,
            self._joints,
            pb.POSITION_CONTROL,
            targetPositions=clipped,
            targetVelocities=qdot,
            forces=self._effort_list,
            positionGains=self._kp_list,
            velocityGains=self._kd_list,
            physicsClientId=cid,
        )
        f = self._disturbance.next_force()
        if self._disturbance.active:
            pb.applyExternalForce(
                self._robot_id,
                self._tool,
                f.tolist(),
                list(self._reads.tcp[4]),  # where the last step left the TCP
                pb.WORLD_FRAME,
                physicsClientId=cid,
            )
        self._last_disturbance = f
        pb.stepSimulation(physicsClientId=cid)
        self._k += 1
        self._set_reads()

    def _set_reads(self) -> None:
        # Read now, build the truth when asked: most steps publish none.
        self._reads = self._read()
        self._truth: PlantTruth | None = None

    def truth(self) -> PlantTruth:
        if self._truth is None:
            self._truth = self._truth_from(self._reads)
        return self._truth

    def reset_configuration(self, q: np.ndarray) -> None:
        """Put the arm at ``q`` at rest, reference and targets with it (set-up and
        tests; physics time does not change)."""
        qa = np.asarray(q, dtype=float)
        if qa.shape != (len(self._joints),) or not np.all(np.isfinite(qa)):
            raise ValueError(f"q: expected {len(self._joints)} finite joint positions")
        for j, qj in zip(self._joints, qa, strict=True):
            pb.resetJointState(self._robot_id, j, float(qj), 0.0, physicsClientId=self._cid)
        self._q_ref = qa.tolist()
        self._qdot_cmd = [0.0] * len(self._joints)
        self._limit_hit = [False] * len(self._joints)
        pb.performCollisionDetection(physicsClientId=self._cid)
        self._set_reads()

    @property
    def disturbance_force(self) -> np.ndarray:
        """Vibration force (N, base frame) applied during the last step."""
        return self._last_disturbance.copy()

    @property
    def q_ref(self) -> np.ndarray:
        """The integrated joint position reference the motors track."""
        return np.array(self._q_ref)

    def close(self) -> None:
        if self._client is not None:
            try:
                self._client.disconnect()
            finally:
                self._client = None

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:  # the interpreter may be shutting down; nothing to release then
            pass

    # -- truth ---------------------------------------------------------------------
    def contact_points(self) -> list[tuple[Any, ...]]:
        """PyBullet's contact points between the tool and the surface (tool is body A)."""
        return list(
            self._bullet.getContactPoints(
                bodyA=self._robot_id, bodyB=self._surface_id, linkIndexA=self._tool
            )
        )

    def tip_centre(self) -> np.ndarray:
        """Sphere-tip centre in the base frame (from the tool link frame)."""
        ls = self._bullet.getLinkState(self._robot_id, self._tool, computeForwardKinematics=1)
        return np.array(ls[4]) + _quat_to_matrix(ls[5]) @ self._tip_centre_local

    def _read(self) -> StepReads:
        cid = self._cid
        js = pb.getJointStates(self._robot_id, self._joints, physicsClientId=cid)
        sensor, tcp, tool = pb.getLinkStates(
            self._robot_id,
            [self._sensor, self._tcp, self._tool],
            computeLinkVelocity=1,
            computeForwardKinematics=1,
            physicsClientId=cid,
        )
        contacts = pb.getContactPoints(
            bodyA=self._robot_id,
            bodyB=self._surface_id,
            linkIndexA=self._tool,
            physicsClientId=cid,
        )
        fd = self._last_disturbance
        return StepReads(
            self.sim_ns, js, sensor, tcp, tool, contacts,
            (float(fd[0]), float(fd[1]), float(fd[2])),
            pb.getMatrixFromQuaternion(sensor[5]), self._limit_hit,
        )

    def step_trace(self) -> tuple[tuple[float, ...], tuple[bool, ...], tuple[bool, ...]]:
        r = self._reads
        at_pos, at_eff = limit_flags(r, self._lower_tol, self._upper_tol, self._effort_flag)
        return contact_wrench(r)[0], at_pos, at_eff

    def _truth_from(self, r: StepReads) -> PlantTruth:
        w_sensor, w_base, touching = contact_wrench(r)
        tool = r.tool
        mt = pb.getMatrixFromQuaternion(tool[5])
        c0, c1, c2 = self._tip_centre_local_list
        o = tool[4]
        centre = np.array(
            (
                o[0] + mt[0] * c0 + mt[1] * c1 + mt[2] * c2,
                o[1] + mt[3] * c0 + mt[4] * c1 + mt[5] * c2,
                o[2] + mt[6] * c0 + mt[7] * c1 + mt[8] * c2,
            )
        )
        dist, _ = self.surface.distance_and_normal(centre)
        penetration = max(0.0, self.robot.tip_radius_m - dist)
        at_pos, at_eff = limit_flags(r, self._lower_tol, self._upper_tol, self._effort_flag)
        js, tcp = r.joints, r.tcp
        return PlantTruth(
            sim_ns=r.sim_ns,
            q=np.array([s[0] for s in js]),
            qdot=np.array([s[1] for s in js]),
            tool_position_m=np.array(tcp[4]),
            tool_orientation_xyzw=np.array(tcp[5]),
            # The TCP link's inertial origin is its link frame, so the COM velocity
            # PyBullet reports is the TCP's.
            tool_twist=np.array(tcp[6] + tcp[7]),
            wrench_sensor=np.array(w_sensor),
            wrench_base=np.array(w_base),
            contact=touching,
            penetration_m=penetration,
            at_position_limit=at_pos,
            at_effort_limit=at_eff,
        )
