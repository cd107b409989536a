"""The MuJoCo plant's model: built from the combined URDF, and the drive's bounds.

``compile_model`` builds the MjModel the plant steps (``services/plant/mujoco_plant.py``
says why each option); ``DriveBounds`` holds configuration-independent bounds of the
drive's torque terms, which let a step show the drive unsaturated without computing
its torque (``MuJoCoPlant.step``'s kinematic step).
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass

import mujoco
import numpy as np

from services.models import RobotModel
from services.plant.pybullet_config import PlantConfig

__all__ = ["DriveBounds", "compile_model", "drive_bounds", "urdf_limits"]


def urdf_limits(path: str, names: tuple[str, ...]) -> np.ndarray:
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


def compile_model(robot: RobotModel, cfg: PlantConfig, dt: float, lower: np.ndarray,
                  upper: np.ndarray) -> mujoco.MjModel:
    """The arm and tool of ``robot`` with sites and the per-step sensors (the order of
    ``sensordata``: the joints' q, then qdot, then the frames of ``mujoco_plant``'s
    offsets), every contact off, 1 step = ``dt``."""
    spec = mujoco.MjSpec.from_file(robot.urdf_path)
    spec.compiler.fusestatic = False  # keep ft_sensor, tool, tool_tcp as bodies
    spec.compiler.discardvisual = False
    spec.option.timestep = dt
    # Semi-implicit Euler: v' = v + dt a, q' = q + dt v', the step the drive's
    # torque is solved for (see step()); URDF damping, if any, stays explicit.
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_EULER
    spec.option.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_EULERDAMP)
    spec.option.gravity = [0.0, 0.0, -9.81 if cfg.gravity else 0.0]
    # The surface is the plant's penalty contact; no MuJoCo contact at all (and no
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
        joints[name].range = [lower[i], upper[i]]
        joints[name].solref_limit = [2.0 * dt, 1.0]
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
    return model


@dataclass(frozen=True)
class DriveBounds:
    """Per joint i, bounds that hold in every configuration (N·m per unit):

    - ``reach``: distance from the joint's axis to any point of the tool (m), so
      |(J^T F)_i| <= |F| reach_i for a force anywhere on the tool;
    - ``mass_row``: sum_j |M_ij|, so |(M a)_i| <= mass_row_i max_j |a_j|;
    - ``gravity``: |g_i(q)|;
    - ``coriolis``: |c_i(q, v)| / (sum_j |v_j|)^2 (the velocity-product forces).

    ``kinematic``: whether they are valid for this model (a serial chain of hinges
    with no passive forces); ``scales``: (c, m, f) such that
    ``c S^2 + m a + f |F| < 1`` implies |tau_i| < ``effort_flag_i`` for every joint,
    with S = sum |v|, a = max |dv|, tau = M dv + bias - J^T F.
    """

    reach: tuple[float, ...]
    mass_row: tuple[float, ...]
    gravity: tuple[float, ...]
    coriolis: tuple[float, ...]
    kinematic: bool
    scales: tuple[float, float, float]


def drive_bounds(model: mujoco.MjModel, data: mujoco.MjData, robot: RobotModel,
                 effort_flag: list[float], tool_body: int) -> DriveBounds:
    """The bounds of :class:`DriveBounds` from rigid distances of the model.

    A hinge's column of a body's centre-of-mass Jacobian is a x (x_b - p_i): at most
    the distance from the joint's anchor p_i to the centre, which is at most the chain
    of anchors from joint i to the body's own joint, then the centre (each hop is
    between two points of one rigid body: the same in every configuration). Its
    angular column is the unit axis. So, summing over the bodies each joint moves:
    |M_ij| <= sum_b m_b l_ib l_jb + max(I_b); |g_i| <= |a_i x g| sum_b m_b l_ib (|g|
    for every joint but the first, whose axis is fixed in the base); and, with
    S = sum |v|, the body's angular velocity is at most S, its velocity-product
    angular acceleration S^2 and its centre's linear one 3 S^2 l_0b (the derivative of
    each Jacobian column: the axis turns at <= S, the two points' relative velocity
    is <= 2 S l_0b), so |c_i| <= S^2 sum_b (3 m_b l_ib l_0b + 2 max(I_b)).
    """
    m, d, n = model, data, len(robot.joint_names)
    mujoco.mj_kinematics(m, d)
    anchors = d.xanchor[:n]
    body_of = [int(b) for b in m.jnt_bodyid[:n]]

    def last_joint(b: int) -> int:  # the nearest joint at or above body b (-1: none)
        while b > 0:
            if b in body_of:
                return body_of.index(b)
            b = int(m.body_parentid[b])
        return -1

    hops = np.linalg.norm(np.diff(anchors, axis=0), axis=1).tolist()
    tail = (float(np.linalg.norm(d.xpos[tool_body] - anchors[-1]))
            + robot.tool_length_m + robot.tip_radius_m)
    slide = m.jnt_type[:n] == mujoco.mjtJoint.mjJNT_SLIDE
    from_joint = np.concatenate([np.cumsum(np.array(hops)[::-1])[::-1], [0.0]]) + tail
    # A prismatic joint's share of a force is at most |F|: 1 m at least for one.
    reach = tuple(max(1.0, float(x)) if sl else float(x)
                  for x, sl in zip(from_joint, slide, strict=True))
    hinges = all(int(t) == mujoco.mjtJoint.mjJNT_HINGE for t in m.jnt_type[:n])
    serial = all(last_joint(int(m.body_parentid[body_of[k]])) == k - 1 for k in range(1, n))
    passive = bool(np.any(m.dof_damping) or np.any(m.jnt_stiffness) or np.any(m.body_gravcomp))
    mass_row, grav, cor = [0.0] * n, [0.0] * n, [0.0] * n
    # The gravity torque on joint i is (a_i x g) . sum_b m_b (x_b - p_i): |a_i x g| is |g|
    # for a joint whose axis moves, and known for the first, fixed in the base (zero for
    # a vertical axis).
    g = [float(np.linalg.norm(m.opt.gravity))] * n
    g[0] = float(np.linalg.norm(np.cross(d.xaxis[0], m.opt.gravity)))
    for b in range(1, m.nbody):
        j = last_joint(b)
        if j < 0:
            continue
        tail_b = float(np.linalg.norm(d.xipos[b] - anchors[j]))
        lin = [sum(hops[i:j]) + tail_b for i in range(j + 1)]
        mass, inertia = float(m.body_mass[b]), float(np.max(m.body_inertia[b]))
        for i in range(j + 1):
            mass_row[i] += sum(mass * lin[i] * lk + inertia for lk in lin)
            grav[i] += g[i] * mass * lin[i]
            cor[i] += 3.0 * mass * lin[i] * lin[0] + 2.0 * inertia
    arm = m.dof_armature[:n].tolist()
    # 1e-6 relative, and 1e-6 N·m on gravity: the rounding of MuJoCo's own sums (its
    # gravity torque on a vertical first axis is 0 to ~1e-15, not 0), and of these.
    pad = 1.0 + 1e-6
    mass_row = [(x + a) * pad for x, a in zip(mass_row, arm, strict=True)]
    grav, cor = [x * pad + 1e-6 for x in grav], [x * pad for x in cor]
    slack = [e - gi for e, gi in zip(effort_flag, grav, strict=True)]
    kinematic = hinges and serial and not passive and min(slack) > 0.0
    if kinematic:
        scales = (max(c / s for c, s in zip(cor, slack, strict=True)),
                  max(x / s for x, s in zip(mass_row, slack, strict=True)),
                  max(r / s for r, s in zip(reach, slack, strict=True)))
    else:
        scales = (np.inf, np.inf, np.inf)
    return DriveBounds(reach=reach, mass_row=tuple(mass_row), gravity=tuple(grav),
                       coriolis=tuple(cor), kinematic=kinematic, scales=scales)
