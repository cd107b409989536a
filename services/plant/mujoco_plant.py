"""The MuJoCo world: the same arm, tool, surface and vibration as the PyBullet plant.

Built from the same combined URDF (``services.models``) through ``mujoco.MjSpec``;
fixed joints are kept as bodies (``fusestatic`` off) so the sensor, tool and TCP
frames exist, and sites mark the sensor origin, the TCP and the tip sphere's centre.

Contact (shared/notes/mujoco.md): MuJoCo's own soft contact is not a spring of
stiffness k_e (its F/δ depends on the configuration and the tool's mass), so all
MuJoCo contacts are off and the surface is a penalty contact computed here after
every step: ``F_n = max(0, k_e·δ + c·δ̇)`` along the surface normal, plus Coulomb
friction ``μ F_n`` against the slip velocity, regularised below ``SLIP_EPS_M_S``.
That force is applied on the tool during the next step and reported in the truth
of the state it was computed from, as PyBullet reports the contact force of its
end-of-step state.

The drive: PyBullet's POSITION_CONTROL motor is a velocity constraint: it makes each
joint's velocity after the step ``v* = kp (q_ref - q) / dt + kd v_d + (1 - kd) v``,
with a torque within the effort limit. Here the same torque is solved for directly:
with semi-implicit Euler, ``τ = M (v* - v) / dt + bias - passive - J^T F_ext``, clipped
to the URDF effort limits, so an unsaturated joint reaches v* in one step exactly and
holds its pose against any load, as PyBullet's does. (A PD servo gives way under the
contact load, 44 µm or 9.78 N for 10 N, shared/notes/mujoco.md; a MuJoCo velocity
actuator stiff enough saturates on its explicit estimate and chatters.) The clip is
per joint where PyBullet's solver couples the saturated rows: they differ only while
a joint is at its effort limit.

Every per-step read comes from one ``sensordata`` array, taken as a list once a step;
the per-step arithmetic is plain floats (numpy's per-call overhead on 3-vectors
exceeds the arithmetic).
"""

from __future__ import annotations

import math
import operator
import xml.etree.ElementTree as ET
from itertools import repeat
from operator import add, mul

import numpy as np

from services.models import RobotModel
from services.plant.arm import ArmPlant, initial_q, surface_frame
from services.plant.base import PlantTruth
from services.plant.environment import Environment
from services.plant.pybullet_config import PlantConfig, cross3

try:
    import mujoco
except ImportError as _exc:  # the extra is optional; the scenario check says so first
    raise ImportError(
        "plant: mujoco needs the mujoco package: `uv sync --extra mujoco` "
        "(scripts/setup.sh installs it)"
    ) from _exc

__all__ = ["SLIP_EPS_M_S", "MuJoCoPlant"]

#: Slip speed below which Coulomb friction is proportional to it (m/s): keeps the
#: friction force continuous at rest; the paper's scans slide at 2-6.5 mm/s.
SLIP_EPS_M_S = 1e-4
#: As in the PyBullet plant: at a position limit within this (rad or m), at the
#: effort limit above this fraction of it.
POSITION_LIMIT_TOL = 1e-4
EFFORT_LIMIT_FRACTION = 0.999

Wrench = tuple[float, float, float, float, float, float]
_ZERO3 = (0.0, 0.0, 0.0)

# Offsets in sensordata after the 2 n joint values (q, qdot): the
# frame sensors in the order _compile adds them.
_TIP, _TIP_V, _TIP_W = 0, 3, 6
_TCP, _TCP_QUAT, _TCP_V, _TCP_W = 9, 12, 16, 19
_SENSOR, _SENSOR_X, _SENSOR_Y, _SENSOR_Z = 22, 25, 28, 31
_TOOL_COM = 34


def _urdf_limits(path: str, names: tuple[str, ...]) -> np.ndarray:
    """(lower, upper, effort, velocity) per joint from the URDF's <limit> tags
    (MuJoCo does not import the velocity limits)."""
    # Direct children only: a <transmission> names its joint in a <joint> of its own.
    joints = {j.get("name"): j for j in ET.parse(path).getroot().findall("joint")}
    rows = []
    for n in names:
        lim = joints[n].find("limit") if n in joints else None
        if lim is None:
            raise ValueError(f"URDF {path}: joint {n!r} has no <limit>")
        rows.append([float(lim.get(k, "0")) for k in ("lower", "upper", "effort", "velocity")])
    return np.array(rows).T


class MuJoCoPlant(ArmPlant):
    """An arm with the tool against a surface, in a MuJoCo model of its own.

    Same constructor and truth as :class:`~services.plant.pybullet_plant.PyBulletPlant`;
    of ``config`` it uses the step, the start placement, the tool axis, gravity, the
    drive gains and the vibration (``solver_iterations`` is PyBullet's).
    """

    #: The last state's sensordata, as a list (one read a step).
    _s: list[float]
    _truth: PlantTruth | None
    #: The penalty contact of that state: force on the tool, and its point.
    _f_contact: tuple[float, float, float]
    _p_contact: tuple[float, float, float]

    def __init__(
        self,
        robot: RobotModel,
        environment: Environment,
        config: PlantConfig | None = None,
        rng: np.random.Generator | None = None,
    ):
        super().__init__(robot, environment, config, rng)
        config = self.config
        self.lower, self.upper, self.effort_limit, self.velocity_limit = _urdf_limits(
            robot.urdf_path, robot.joint_names)
        self.surface = surface_frame(robot, self.kin, environment, config)
        self.model = self._compile()
        self.data = mujoco.MjData(self.model)
        self._set_up_state(initial_q(robot, self.kin, self.surface, config))

    # -- set-up -------------------------------------------------------------------
    def _compile(self) -> mujoco.MjModel:
        robot, cfg = self.robot, self.config
        spec = mujoco.MjSpec.from_file(robot.urdf_path)
        spec.compiler.fusestatic = False  # keep ft_sensor, tool, tool_tcp as bodies
        spec.compiler.discardvisual = False
        spec.option.timestep = self._dt
        # Semi-implicit Euler: v' = v + dt a, q' = q + dt v', the step the drive's
        # torque is solved for (see step()); URDF damping, if any, stays explicit.
        spec.option.integrator = mujoco.mjtIntegrator.mjINT_EULER
        spec.option.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_EULERDAMP)
        spec.option.gravity = [0.0, 0.0, -9.81 if cfg.gravity else 0.0]
        # The surface is the penalty contact below; no MuJoCo contact at all (and no
        # collision meshes to load: every inertial comes from the URDF).
        spec.option.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
        for g in list(spec.geoms):
            spec.delete(g)
        for mesh in list(spec.meshes):
            spec.delete(mesh)
        # Joint limits as stiff as the step allows (MuJoCo's default is a 20 ms
        # spring-damper; PyBullet's limit is a hard constraint), at the URDF's range.
        joints = {j.name: j for j in spec.joints}
        for i, name in enumerate(robot.joint_names):
            if name not in joints:
                raise ValueError(f"robot {robot.name}: URDF has no joint {name!r}")
            joints[name].limited = mujoco.mjtLimited.mjLIMITED_TRUE
            joints[name].range = [self.lower[i], self.upper[i]]
            joints[name].solref_limit = [2.0 * self._dt, 1.0]
        bodies = {b.name: b for b in spec.bodies}
        for name in (robot.sensor_frame, robot.tool_link, robot.tcp_frame):
            if name not in bodies:
                raise ValueError(f"robot {robot.name}: URDF has no link {name!r}")
        bodies[robot.sensor_frame].add_site(name="sensor")
        bodies[robot.tcp_frame].add_site(name="tcp")
        tip = [0.0, 0.0, robot.tool_length_m - robot.tip_radius_m]
        bodies[robot.tool_link].add_site(name="tip", pos=tip)
        sens = mujoco.mjtSensor
        site, joint = mujoco.mjtObj.mjOBJ_SITE, mujoco.mjtObj.mjOBJ_JOINT
        # The order of sensordata, read as one list a step (see _unpack).
        n = len(robot.joint_names)
        for kind in (sens.mjSENS_JOINTPOS, sens.mjSENS_JOINTVEL):
            for name in robot.joint_names:
                spec.add_sensor(type=kind, objtype=joint, objname=name)
        for kind, where in (
            (sens.mjSENS_FRAMEPOS, "tip"), (sens.mjSENS_FRAMELINVEL, "tip"),
            (sens.mjSENS_FRAMEANGVEL, "tip"), (sens.mjSENS_FRAMEPOS, "tcp"),
            (sens.mjSENS_FRAMEQUAT, "tcp"), (sens.mjSENS_FRAMELINVEL, "tcp"),
            (sens.mjSENS_FRAMEANGVEL, "tcp"), (sens.mjSENS_FRAMEPOS, "sensor"),
            (sens.mjSENS_FRAMEXAXIS, "sensor"), (sens.mjSENS_FRAMEYAXIS, "sensor"),
            (sens.mjSENS_FRAMEZAXIS, "sensor"),
        ):
            spec.add_sensor(type=kind, objtype=site, objname=where)
        # The tool body's centre of mass: the tool's forces are applied there.
        spec.add_sensor(type=sens.mjSENS_FRAMEPOS, objtype=mujoco.mjtObj.mjOBJ_BODY,
                        objname=robot.tool_link)
        model = spec.compile()
        names = tuple(model.joint(i).name for i in range(model.njnt))
        if names != robot.joint_names or model.nq != n or model.nv != n:
            raise ValueError(f"robot {robot.name}: MuJoCo model has joints {names}, expected "
                             f"{robot.joint_names} in that order (a fixed base)")
        self._tool_body = model.body(robot.tool_link).id
        return model

    def _set_up_state(self, q: np.ndarray) -> None:
        n = len(self.joint_names)
        self._n = n
        self._lower_list: list[float] = self.lower.tolist()
        self._upper_list: list[float] = self.upper.tolist()
        self._vlim_list: list[float] = self.velocity_limit.tolist()
        self._effort_flag = (EFFORT_LIMIT_FRACTION * self.effort_limit).tolist()
        self._lower_tol = (self.lower + POSITION_LIMIT_TOL).tolist()
        self._upper_tol = (self.upper - POSITION_LIMIT_TOL).tolist()
        mat = self.environment.material
        self._k_e, self._c_e, self._mu = (mat.k_e_N_per_m, mat.damping_N_s_per_m, mat.friction)
        s = self.surface
        self._curved = s.kind == "curved"
        self._n_list: list[float] = s.normal.tolist()
        self._cp_list: list[float] = s.contact_point.tolist()
        self._centre_list: list[float] = s.centre.tolist()
        self._radius = float(s.radius_m)
        self._r_tip = float(self.robot.tip_radius_m)
        self._kp = self.config.position_gain / self._dt
        self._kd = self.config.velocity_gain
        self._kp_dv, self._kd_dv = self._kp * (1.0 / self._dt), self._kd * (1.0 / self._dt)
        self._ext = np.zeros(self.model.nv)
        self._mdv = np.zeros(self.model.nv)
        self._dv_arr = np.zeros(self.model.nv)
        d = self.data
        # MjData's arrays live as long as it does: views taken once, not per step.
        self._qfrc_applied, self._qfrc_bias = d.qfrc_applied, d.qfrc_bias
        self._qfrc_passive, self._sensordata = d.qfrc_passive, d.sensordata
        self._o_tip, self._o_tcp, self._o_sensor = 2 * n + _TIP, 2 * n + _TCP, 2 * n + _SENSOR
        self._effort_list: list[float] = self.effort_limit.tolist()
        self._reach_m = self._reach()
        self._no_flags: tuple[bool, ...] = (False,) * self._n
        m = self.model
        # Passive joint forces (URDF damping): the drive's torque must cancel them
        # too; the project's arms have none, which saves a step's work.
        self._passive = bool(np.any(m.dof_damping) or np.any(m.jnt_stiffness))
        self.reset_configuration(q)

    def _reach(self) -> list[float]:
        """Per joint, an upper bound (m) of the distance from its axis to any point
        of the tool: the chain of joint anchors from it on, then the tool's farthest
        point (rigid links: the same in every configuration). A prismatic joint's
        share of a force is at most |F|: 1 m at least for one."""
        d = self.data
        mujoco.mj_kinematics(self.model, d)
        anchors = d.xanchor[: self._n]
        hops = np.linalg.norm(np.diff(anchors, axis=0), axis=1)
        tool = self.model.body(self.robot.tool_link).id
        tail = (float(np.linalg.norm(d.xpos[tool] - anchors[-1]))
                + self.robot.tool_length_m + self.robot.tip_radius_m)
        from_joint = np.concatenate([np.cumsum(hops[::-1])[::-1], [0.0]]) + tail
        slide = self.model.jnt_type[: self._n] == mujoco.mjtJoint.mjJNT_SLIDE
        return [max(1.0, float(x)) if sl else float(x)
                for x, sl in zip(from_joint, slide, strict=True)]

    # -- Plant interface ---------------------------------------------------------
    @property
    def disturbance_force(self) -> np.ndarray:
        """Vibration force (N, base frame) applied during the last step."""
        return np.array(self._fd)

    @property
    def applied_torque(self) -> np.ndarray | None:
        """The drive's joint torques during the last step (N·m or N); None when the
        step only bounded them below the effort flags (in contact, far from limits)."""
        return None if self._tau is None else np.array(self._tau)

    @property
    def q_ref(self) -> np.ndarray:
        """The integrated joint position reference the servos track."""
        return np.array(self._q_ref)

    def set_joint_velocity_targets(self, qdot: np.ndarray) -> None:
        q = np.asarray(qdot, dtype=float)
        if q.shape != (self._n,):
            raise ValueError(f"qdot: shape {q.shape}, expected ({self._n},)")
        values = q.tolist()
        if not (math.isfinite(sum(values)) or all(map(math.isfinite, values))):
            raise ValueError("qdot: non-finite value")
        # The drive's rated joint speed (URDF velocity limits), as PyBullet's plant.
        self._qdot_cmd = [min(max(x, -v), v) for x, v in zip(values, self._vlim_list,
                                                              strict=True)]

    def reset_configuration(self, q: np.ndarray) -> None:
        """Put the arm at ``q`` at rest, reference and targets with it (set-up and
        tests; physics time does not change)."""
        qa = np.asarray(q, dtype=float)
        if qa.shape != (self._n,) or not np.all(np.isfinite(qa)):
            raise ValueError(f"q: expected {self._n} finite joint positions")
        d = self.data
        d.qpos[:] = qa
        d.qvel[:] = 0.0
        d.qfrc_applied[:] = 0.0
        self._tau: list[float] | None = [0.0] * self._n
        self._q_ref: list[float] = qa.tolist()
        self._qdot_cmd = [0.0] * self._n
        self._limit_hit: list[bool] | tuple[bool, ...] = [False] * self._n
        self._fd: tuple[float, float, float] = (0.0, 0.0, 0.0)
        mujoco.mj_forward(self.model, d)
        self._after_step()

    def step(self) -> None:
        # The per-step Python, written for its cost (the arithmetic is the same, in the
        # same order, as the readable form in the comments): cached array views, a
        # preallocated v* array, the contact and the external-force bound inline.
        n, s, dt = self._n, self._s, self._dt
        kp, kd = self._kp_dv, self._kd_dv  # over dt once more: dv
        # The reference integrates the command and stops at the joint limits, as in
        # the PyBullet plant; v* is its motor's velocity target (module docstring),
        # and dv = (v* - v) / dt. (Every list here has n entries: zip's strict check is skipped.)
        q, v = s[:n], s[n: 2 * n]
        cmd = self._qdot_cmd
        refs = list(map(add, self._q_ref, map(mul, cmd, repeat(dt))))  # r0 + c * dt
        if (all(map(operator.ge, refs, self._lower_list))
                and all(map(operator.le, refs, self._upper_list))):
            hits: list[bool] | tuple[bool, ...] = self._no_flags
            dva = self._dv_arr
            dva[:] = [kp * (r - qi) + kd * (c - vi)
                      for r, qi, c, vi in zip(refs, q, cmd, v, strict=False)]
        else:
            clipped = [min(max(r, lo), hi) for r, lo, hi in zip(
                refs, self._lower_list, self._upper_list, strict=True)]
            hits = [c != r for c, r in zip(clipped, refs, strict=True)]
            refs = clipped
            dva = self._dv_arr
            dva[:] = [kp * (r - qi) + kd * ((0.0 if h else c) - vi)
                      for r, qi, c, vi, h in zip(refs, q, cmd, v, hits, strict=True)]
        self._q_ref, self._limit_hit = refs, hits
        m, d = self.model, self.data
        # Unsaturated, the drive's torque plus the tool's external forces is
        # M (v* - v) / dt + bias - passive whatever those forces are: it goes straight
        # into qfrc_applied; the forces matter for the drive's own share (the effort
        # limit) only.
        total = self._qfrc_applied
        mujoco.mj_mulM(m, d, self._mdv, dva)
        np.add(self._mdv, self._qfrc_bias, out=total)
        if self._passive:
            np.subtract(total, self._qfrc_passive, out=total)
        tot = total.tolist()
        # This step's vibration, and |contact force| + |vibration| (N).
        fx, fy, fz = self._f_contact
        f_ext = math.sqrt(fx * fx + fy * fy + fz * fz)
        dist = self._disturbance
        if dist.active:
            fd = dist.next_force()
            fdx, fdy, fdz = float(fd[0]), float(fd[1]), float(fd[2])
            self._fd = (fdx, fdy, fdz)
            f_ext = f_ext + math.sqrt(fdx * fdx + fdy * fdy + fdz * fdz)
        else:
            self._fd = _ZERO3  # |0| adds 0.0: the same sum
        tau: list[float] | None = tot
        ext = None
        if f_ext:
            # |J^T F|_i <= |F| * (distance of joint i from the point of application)
            # <= |F| * reach_i: far from the limits the drive's share need not be
            # computed (its flags are False, nothing is clipped).
            if all(map(operator.lt, map(add, map(abs, tot), map(mul, repeat(f_ext), self._reach_m)),
                       self._effort_flag)):  # abs(x) + f_ext * r < e, joint by joint
                tau = None
            else:
                ext = self._external_forces()
                tau = [a - b for a, b in zip(tot, ext, strict=True)]
        if tau is not None:
            lim = self._effort_list
            if any(x > e or x < -e for x, e in zip(tau, lim, strict=True)):
                tau = [min(max(x, -e), e) for x, e in zip(tau, lim, strict=True)]
                total[:] = tau if ext is None else [a + b for a, b in zip(tau, ext, strict=True)]
        self._tau = tau
        mujoco.mj_step2(m, d)
        mujoco.mj_step1(m, d)  # positions, velocities and their sensors at t + dt
        self._k += 1
        self._s = self._sensordata.tolist()
        self._contact_of_state()
        self._truth = None

    def _external_forces(self) -> list[float]:
        """J^T of the contact force (at its point) and the vibration (at the TCP) in
        joint space for this step."""
        fx, fy, fz = self._f_contact
        fdx, fdy, fdz = self._fd
        s, o = self._s, 2 * self._n
        b = s[o + _TOOL_COM: o + _TOOL_COM + 3]
        p, t = self._p_contact, s[o + _TCP: o + _TCP + 3]
        tc = cross3((p[0] - b[0], p[1] - b[1], p[2] - b[2]), (fx, fy, fz))
        td = cross3((t[0] - b[0], t[1] - b[1], t[2] - b[2]), (fdx, fdy, fdz))
        ext = self._ext
        ext[:] = 0.0
        mujoco.mj_applyFT(self.model, self.data, np.array((fx + fdx, fy + fdy, fz + fdz)),
                          np.array((tc[0] + td[0], tc[1] + td[1], tc[2] + td[2])),
                          np.array(b), self._tool_body, ext)
        result: list[float] = ext.tolist()
        return result

    def _after_step(self) -> None:
        self._s = self._sensordata.tolist()
        self._contact_of_state()
        self._truth = None

    def _contact_of_state(self) -> None:
        """The penalty contact force on the tool for the state in ``_s``."""
        s, r, o = self._s, self._r_tip, self._o_tip
        cx, cy, cz = s[o: o + 3]
        if self._curved:
            k = self._centre_list
            rx, ry, rz = cx - k[0], cy - k[1], cz - k[2]
            rho = math.sqrt(rx * rx + ry * ry + rz * rz)
            nx, ny, nz = rx / rho, ry / rho, rz / rho
            depth = self._radius + r - rho
        else:
            nx, ny, nz = self._n_list
            p0 = self._cp_list
            depth = r - (nx * (cx - p0[0]) + ny * (cy - p0[1]) + nz * (cz - p0[2]))
        self.penetration = depth if depth > 0.0 else 0.0
        self._touching = depth >= 0.0
        # The point of the sphere deepest in the surface, and its velocity.
        self._p_contact = (cx - r * nx, cy - r * ny, cz - r * nz)
        if depth <= 0.0:
            self._f_contact = _ZERO3
            return
        vx, vy, vz, wx, wy, wz = s[o + 3: o + 9]  # _TIP_V, _TIP_W follow _TIP
        # w x (-r n), as cross3 computes it
        bx, by, bz = -r * nx, -r * ny, -r * nz
        px = vx + (wy * bz - wz * by)
        py = vy + (wz * bx - wx * bz)
        pz = vz + (wx * by - wy * bx)
        vn = px * nx + py * ny + pz * nz
        fn = self._k_e * depth - self._c_e * vn
        if fn <= 0.0:
            self._f_contact = _ZERO3
            return
        tx, ty, tz = px - vn * nx, py - vn * ny, pz - vn * nz
        slip = math.sqrt(tx * tx + ty * ty + tz * tz)
        g = -self._mu * fn / (slip if slip > SLIP_EPS_M_S else SLIP_EPS_M_S)
        self._f_contact = (fn * nx + g * tx, fn * ny + g * ty, fn * nz + g * tz)

    def _sensor_wrench(self) -> Wrench:
        """The sensor-frame wrench about the sensor origin of the contact plus the
        vibration (every step's trace: the base-frame one only for the truth)."""
        o = self._o_sensor
        psx, psy, psz, xx, xy, xz, yx, yy, yz, zx, zy, zz = self._s[o: o + 12]
        fcx, fcy, fcz = self._f_contact
        fdx, fdy, fdz = self._fd
        f0, f1, f2 = fcx + fdx, fcy + fdy, fcz + fdz
        ptx, pty, ptz = self._s[self._o_tcp: self._o_tcp + 3]
        px, py, pz = self._p_contact
        # a = (p - ps) x F_c, b = (pt - ps) x F_d, as cross3 computes them
        ax, ay, az = px - psx, py - psy, pz - psz
        bx, by, bz = ptx - psx, pty - psy, ptz - psz
        t0 = (ay * fcz - az * fcy) + (by * fdz - bz * fdy)
        t1 = (az * fcx - ax * fcz) + (bz * fdx - bx * fdz)
        t2 = (ax * fcy - ay * fcx) + (bx * fdy - by * fdx)
        return (
            xx * f0 + xy * f1 + xz * f2,
            yx * f0 + yy * f1 + yz * f2,
            zx * f0 + zy * f1 + zz * f2,
            xx * t0 + xy * t1 + xz * t2,
            yx * t0 + yy * t1 + yz * t2,
            zx * t0 + zy * t1 + zz * t2,
        )

    def _wrenches(self) -> tuple[Wrench, Wrench]:
        """(sensor-frame wrench about the sensor origin, base-frame wrench about the
        TCP) of the contact plus the vibration, as the PyBullet plant reports them."""
        s, o = self._s, self._n * 2
        fcx, fcy, fcz = self._f_contact
        fdx, fdy, fdz = self._fd
        pt, p = s[o + _TCP: o + _TCP + 3], self._p_contact
        tt = cross3((p[0] - pt[0], p[1] - pt[1], p[2] - pt[2]), (fcx, fcy, fcz))
        return self._sensor_wrench(), (fcx + fdx, fcy + fdy, fcz + fdz, tt[0], tt[1], tt[2])

    def _limit_flags(self) -> tuple[tuple[bool, ...], tuple[bool, ...]]:
        s, n = self._s, self._n
        q, tau = s[:n], self._tau
        if (tau is None and not any(self._limit_hit)
                and all(map(operator.gt, q, self._lower_tol))
                and all(map(operator.lt, q, self._upper_tol))):
            return self._no_flags, self._no_flags  # the usual step: nothing near a limit
        at_pos = tuple(h or x <= lo or x >= hi for h, x, lo, hi in zip(
            self._limit_hit, q, self._lower_tol, self._upper_tol, strict=True))
        at_eff = ((False,) * n if tau is None else
                  tuple(abs(x) >= e for x, e in zip(tau, self._effort_flag, strict=True)))
        return at_pos, at_eff

    def step_trace(self) -> tuple[tuple[float, ...], tuple[bool, ...], tuple[bool, ...]]:
        at_pos, at_eff = self._limit_flags()
        return self._sensor_wrench(), at_pos, at_eff

    def tip_centre(self) -> np.ndarray:
        """Sphere-tip centre in the base frame."""
        o = self._n * 2
        return np.array(self._s[o + _TIP: o + _TIP + 3])

    def truth(self) -> PlantTruth:
        if self._truth is None:
            s, n, o = self._s, self._n, self._n * 2
            w_sensor, w_base = self._wrenches()
            at_pos, at_eff = self._limit_flags()
            qw, qx, qy, qz = s[o + _TCP_QUAT: o + _TCP_QUAT + 4]
            self._truth = PlantTruth(
                sim_ns=self.sim_ns,
                q=np.array(s[:n]),
                qdot=np.array(s[n: 2 * n]),
                tool_position_m=np.array(s[o + _TCP: o + _TCP + 3]),
                tool_orientation_xyzw=np.array((qx, qy, qz, qw)),
                tool_twist=np.array(s[o + _TCP_V: o + _TCP_W + 3]),
                wrench_sensor=np.array(w_sensor),
                wrench_base=np.array(w_base),
                contact=self._touching,
                penetration_m=self.penetration,
                at_position_limit=at_pos,
                at_effort_limit=at_eff,
            )
        return self._truth
