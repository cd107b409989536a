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

from services.plant.mujoco_model import compile_model, drive_bounds, urdf_limits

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
# frame sensors in the order mujoco_model.compile_model adds them.
_TIP, _TIP_V, _TIP_W = 0, 3, 6
_TCP, _TCP_QUAT, _TCP_V, _TCP_W = 9, 12, 16, 19
_SENSOR, _SENSOR_X, _SENSOR_Y, _SENSOR_Z = 22, 25, 28, 31
_TOOL_COM = 34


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
        self.lower, self.upper, self.effort_limit, self.velocity_limit = urdf_limits(
            robot.urdf_path, robot.joint_names)
        self.surface = surface_frame(robot, self.kin, environment, config)
        self.model = compile_model(robot, config, self._dt, self.lower, self.upper)
        self._tool_body = self.model.body(robot.tool_link).id
        self.data = mujoco.MjData(self.model)
        self._set_up_state(initial_q(robot, self.kin, self.surface, config))

    # -- set-up -------------------------------------------------------------------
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
        self._qpos, self._qacc = d.qpos, d.qacc
        self._effort_list: list[float] = self.effort_limit.tolist()
        self.bounds = drive_bounds(self.model, d, self.robot, self._effort_flag, self._tool_body)
        self._reach_m = list(self.bounds.reach)
        self._kinematic = self.bounds.kinematic
        self._c_scale, self._m_scale, self._f_scale = self.bounds.scales
        self._no_flags: tuple[bool, ...] = (False,) * self._n
        m = self.model
        # Passive joint forces (URDF damping): the drive's torque must cancel them
        # too; the project's arms have none, which saves a step's work.
        self._passive = bool(np.any(m.dof_damping) or np.any(m.jnt_stiffness))
        self.reset_configuration(q)

    # -- Plant interface ---------------------------------------------------------
    @property
    def disturbance_force(self) -> np.ndarray:
        """Vibration force (N, base frame) applied during the last step."""
        return np.array(self._fd)

    @property
    def applied_torque(self) -> np.ndarray | None:
        """The drive's joint torques during the last step (N·m or N); None when the
        step only bounded them below the effort flags (the kinematic step, or in
        contact far from the limits)."""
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
        self._cmd_dt = [c * self._dt for c in self._qdot_cmd]  # the reference's increment
        self._inside_steps = 0  # the next step checks the limits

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
        self._cmd_dt = [0.0] * self._n
        self._inside_steps = 0
        self._limit_hit: list[bool] | tuple[bool, ...] = [False] * self._n
        self._fd: tuple[float, float, float] = (0.0, 0.0, 0.0)
        mujoco.mj_forward(self.model, d)
        self._after_step()

    def step(self) -> None:
        # The per-step Python, written for its cost (the arithmetic is the same, in the
        # same order, as the readable form in the comments): cached array views, the
        # contact and the force bounds inline, and no torque at all on the usual step.
        n, s = self._n, self._s
        kp, kd = self._kp_dv, self._kd_dv  # over dt: dv
        # The reference integrates the command and stops at the joint limits, as in
        # the PyBullet plant; v* is its motor's velocity target (module docstring),
        # and dv = (v* - v) / dt. (Every list here has n entries: zip's strict check is skipped.)
        q, v = s[:n], s[n: 2 * n]
        cmd = self._qdot_cmd
        refs = list(map(add, self._q_ref, self._cmd_dt))  # r0 + c * dt
        inside = self._inside_steps  # steps the reference is known to stay inside its limits
        if inside or (all(map(operator.ge, refs, self._lower_list))
                      and all(map(operator.le, refs, self._upper_list))):
            self._inside_steps = inside - 1 if inside else self._steps_inside(refs)
            hits: list[bool] | tuple[bool, ...] = self._no_flags
            dv = [kp * (r - qi) + kd * (c - vi)
                  for r, qi, c, vi in zip(refs, q, cmd, v, strict=False)]
        else:
            clipped = [min(max(r, lo), hi) for r, lo, hi in zip(
                refs, self._lower_list, self._upper_list, strict=True)]
            hits = [c != r for c, r in zip(clipped, refs, strict=True)]
            refs = clipped
            dv = [kp * (r - qi) + kd * ((0.0 if h else c) - vi)
                  for r, qi, c, vi, h in zip(refs, q, cmd, v, hits, strict=True)]
        self._q_ref, self._limit_hit = refs, hits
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
        m, d = self.model, self.data
        # The kinematic step: the drive's torque M dv + bias - J^T F_ext is below every
        # effort flag whenever c S^2 + m max|dv| + f |F_ext| < 1 (S = sum |v|; the
        # configuration-independent bounds of mujoco_model.DriveBounds). Then the drive
        # is unsaturated, the joints reach v* exactly, and with no joint limit active
        # the dynamics need not be solved: qacc = dv, semi-implicit Euler as mj_step2
        # integrates (the same q and qdot as solving M qacc = M dv, to its rounding).
        if self._kinematic and not d.nefc and (
                self._c_scale * sum(map(abs, v)) ** 2 + self._m_scale * max(map(abs, dv))
                + self._f_scale * f_ext) < 1.0:
            self._tau = None
            self._qacc[:] = dv
            mujoco.mj_Euler(m, d)
        else:
            self._solved_step(dv, f_ext)
        mujoco.mj_step1(m, d)  # positions, velocities and their sensors at t + dt
        self._k += 1
        self._s = self._sensordata.tolist()
        self._contact_of_state()
        self._truth = None

    def _solved_step(self, dv: list[float], f_ext: float) -> None:
        """The step that solves the dynamics: the drive's torque for dv, clipped to the
        effort limits where it exceeds them, and MuJoCo's integration (mj_step2)."""
        m, d = self.model, self.data
        dva = self._dv_arr
        dva[:] = dv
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

    def _steps_inside(self, refs: list[float]) -> int:
        """How many more steps of the current command the reference surely stays inside
        its limits (each adds ``c dt``; 1e-9 rad spares the additions' rounding)."""
        steps = 1_000_000
        for r, c, lo, hi in zip(refs, self._cmd_dt, self._lower_list, self._upper_list,
                                strict=True):
            if c:
                room = (hi - r) if c > 0.0 else (r - lo)
                steps = min(steps, int((room - 1e-9) / abs(c)) - 1)
        return max(0, steps)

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
