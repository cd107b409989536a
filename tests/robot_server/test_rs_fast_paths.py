"""The robot server's speed shortcuts give exactly (bit for bit) what they replace."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from protocol import JointTargets, RobotState
from services.kinematics import DampedInverse
from services.models import robot_model
from services.robot_server import IkConfig, PinocchioKinematics, dls_inverse
from services.robot_server.core import _joint_targets, _restamped, _robot_state
from services.robot_server.server import clamp_twist, quat_integrate, rotation_error


def _same(a: np.ndarray, b: np.ndarray) -> bool:
    """Equal values, shapes and signs of zero."""
    return a.shape == b.shape and bool(np.array_equal(a, b)) \
        and bool(np.array_equal(np.signbit(a), np.signbit(b)))


@pytest.mark.parametrize("name", ["ur5", "xmate7pro"])
def test_damped_inverse_matches_dls_inverse_along_a_path_through_a_singularity(
        name: str) -> None:
    model = robot_model(name)
    kin = PinocchioKinematics.from_model(model)
    ik = IkConfig()
    inv = DampedInverse(ik)
    rng = np.random.default_rng(3)
    q0 = np.array(model.home_q)
    # Drive the elbow straight (a singularity: the joint whose zero position is singular)
    # and back.

    def sigma_min(q: np.ndarray) -> float:
        jac = kin.jacobian(q)
        return math.sqrt(max(float(np.linalg.eigvalsh(jac @ jac.T)[0]), 0.0))

    q_straight = next(q for q in (np.where(np.arange(len(q0)) == j, 0.0, q0)
                                  for j in range(len(q0))) if sigma_min(q) < ik.sigma_threshold)
    path = [q0 + (q_straight - q0) * s for s in np.linspace(0.0, 1.0, 400)]
    path += path[::-1]
    damped = 0
    for q in path:
        jac = kin.jacobian(q)
        twist = rng.standard_normal(6) * 0.05
        got, want = inv(jac, twist), dls_inverse(jac, twist, ik)
        assert _same(got, want)
        gram = jac @ jac.T if jac.shape[1] >= 6 else jac.T @ jac
        damped += math.sqrt(max(float(np.linalg.eigvalsh(gram)[0]), 0.0)) < ik.sigma_threshold
    assert damped > 0, "the path must reach the damped region"
    assert inv.eig_calls < len(path)
    # At a control tick's motion (1e-5 rad per joint per tick) away from the
    # singularity the bound spares almost every eigenvalue computation.
    slow = DampedInverse(ik)
    for k in range(1000):
        jac = kin.jacobian(q0 + 1e-5 * k)
        twist = rng.standard_normal(6) * 0.05
        assert _same(slow(jac, twist), dls_inverse(jac, twist, ik))
    assert slow.eig_calls <= 20


def test_damped_inverse_matches_for_narrow_and_undamped_jacobians() -> None:
    rng = np.random.default_rng(4)
    for n in (3, 6, 7):
        for ik in (IkConfig(), IkConfig(max_damping=0.0), IkConfig(sigma_threshold=5.0)):
            inv = DampedInverse(ik)
            jac = rng.standard_normal((6, n))
            for _ in range(50):
                jac = jac + rng.standard_normal((6, n)) * 1e-3
                twist = rng.standard_normal(6)
                assert _same(inv(jac, twist), dls_inverse(jac, twist, ik))
    # A rank-deficient square Jacobian with no damping: dls_inverse's pinv fallback.
    jac = np.zeros((6, 6))
    jac[0, 0] = 1.0
    ik = IkConfig(max_damping=0.0)
    twist = np.ones(6)
    assert _same(DampedInverse(ik)(jac, twist), dls_inverse(jac, twist, ik))
    with pytest.raises(ValueError):
        DampedInverse(ik)(np.zeros((5, 6)), twist)


def test_restamped_and_direct_robot_state_equal_the_dataclass() -> None:
    assert not hasattr(RobotState, "__post_init__")
    fields = dict(seq=-1, stamp_ns=5, source="robot_server", measured_ns=4, mode="running",
                  q_rad=(0.1, 0.2), qdot_rad_s=(0.0, -0.0), tool_position_m=(1.0, 2.0, 3.0),
                  tool_orientation_xyzw=(0.0, 0.0, 0.0, 1.0), tool_twist=(0.0,) * 6,
                  commanded_twist=(0.5,) * 6, last_command_seq=7)
    assert [f.name for f in dataclasses.fields(RobotState)] == list(fields)
    direct = _robot_state(**fields)
    ref = RobotState(**fields)  # type: ignore[arg-type]
    assert direct == ref and direct.__dict__ == ref.__dict__
    assert list(direct.__dict__) == list(ref.__dict__)
    moved = _restamped(direct, 3, 9)
    want = dataclasses.replace(ref, seq=3, stamp_ns=9)
    assert moved == want and list(moved.__dict__.items()) == list(want.__dict__.items())
    assert direct.seq == -1 and direct.stamp_ns == 5  # the original is untouched
    with pytest.raises(dataclasses.FrozenInstanceError):
        moved.seq = 4  # type: ignore[misc]


def test_direct_joint_targets_equal_the_dataclass() -> None:
    assert not hasattr(JointTargets, "__post_init__")
    fields = dict(seq=2, stamp_ns=5, source="robot_server", apply_ns=5, qdot_rad_s=(0.1, -0.0))
    assert [f.name for f in dataclasses.fields(JointTargets)] == list(fields)
    direct = _joint_targets(**fields)
    ref = JointTargets(**fields)  # type: ignore[arg-type]
    assert direct == ref and list(direct.__dict__.items()) == list(ref.__dict__.items())
    with pytest.raises(dataclasses.FrozenInstanceError):
        direct.seq = 4  # type: ignore[misc]


def _quat_mul_numpy(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return np.array([
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
        aw * bw - ax * bx - ay * by - az * bz,
    ])


def _sumsq(v: np.ndarray) -> float:
    """The ordered sum of squares the robot server computes on every CPU."""
    total = 0.0
    for x in v.tolist():
        total = total + x * x
    return total


def _rotation_error_numpy(ref: np.ndarray, cur: np.ndarray) -> np.ndarray:
    """The formulation on numpy float64 scalars that rotation_error replaced."""
    inv = np.array([-cur[0], -cur[1], -cur[2], cur[3]])
    q = _quat_mul_numpy(ref, inv)
    if q[3] < 0.0:
        q = -q
    s = math.sqrt(_sumsq(q[:3]))
    if s < 1e-12:
        return 2.0 * q[:3]
    return (2.0 * math.atan2(s, q[3]) / s) * q[:3]


def _quat_integrate_numpy(q: np.ndarray, omega: np.ndarray, dt_s: float) -> np.ndarray:
    n = math.sqrt(_sumsq(omega))
    theta = n * dt_s
    if theta == 0.0:
        return q.copy()
    axis = omega / n
    dq = np.concatenate([axis * math.sin(theta / 2.0), [math.cos(theta / 2.0)]])
    out = _quat_mul_numpy(dq, q)
    return out / math.sqrt(_sumsq(out))


def test_float_quaternion_helpers_match_the_numpy_formulation() -> None:
    rng = np.random.default_rng(5)
    for i in range(3000):
        a = rng.standard_normal(4)
        a /= np.linalg.norm(a)
        b = a + rng.standard_normal(4) * 10.0 ** rng.uniform(-9, 0)
        b /= np.linalg.norm(b)
        if i % 7 == 0:
            b = a.copy()
        if i % 11 == 0:
            b = -a
        assert _same(rotation_error(a, b), _rotation_error_numpy(a, b))
        w = rng.standard_normal(3) * 0.1
        assert _same(quat_integrate(a, w, 1e-3), _quat_integrate_numpy(a, w, 1e-3))


def test_clamp_twist_unclamped_is_an_exact_copy() -> None:
    rng = np.random.default_rng(6)
    for i in range(2000):
        t = rng.standard_normal(6) * rng.uniform(0.0, 2.0)
        t[i % 6] = -0.0
        got, clamped = clamp_twist(t, 0.5, 1.0)
        lin, ang = t[:3], t[3:]
        n_lin, n_ang = math.sqrt(_sumsq(lin)), math.sqrt(_sumsq(ang))
        want = np.concatenate([lin if n_lin <= 0.5 else lin * (0.5 / n_lin),
                               ang if n_ang <= 1.0 else ang * (1.0 / n_ang)])
        assert _same(got, want) and clamped == (n_lin > 0.5 or n_ang > 1.0)
        assert got is not t


@pytest.mark.parametrize("name", ["ur5", "xmate7pro"])
def test_pinocchio_pose_and_jacobian_equal_the_frame_vector_path(name: str) -> None:
    """SE3ToXYZQUAT of updateFramePlacement == oMf[frame] with Quaternion(R).coeffs()."""
    import pinocchio as pin

    kin = PinocchioKinematics.from_model(robot_model(name))
    rng = np.random.default_rng(3)
    for _ in range(2000):  # about half of random poses take the trace <= 0 branch
        q = rng.uniform(-math.pi, math.pi, kin.n_joints)
        jac = np.array(pin.computeFrameJacobian(kin.model, kin._data, q, kin._fid,
                                                pin.LOCAL_WORLD_ALIGNED))
        placement = kin._data.oMf[kin._fid]
        pos = np.array(placement.translation)
        quat = np.array(pin.Quaternion(placement.rotation).coeffs())
        p, qu, j = kin.fk_jacobian(q)
        qu2, j2 = kin.orientation_jacobian(q)
        for a, b in ((pos, p), (quat, qu), (jac, j), (quat, qu2), (jac, j2)):
            assert a.tobytes() == b.tobytes() and a.shape == b.shape
