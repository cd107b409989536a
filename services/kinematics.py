"""Kinematics of the emulated robot: the one module both the plant and the robot server use.

The plant places the arm at its start with :meth:`PinocchioKinematics.ik`; the
robot server turns twists into joint velocities with the same class (one URDF,
one pinocchio model, one set of frames), so the two cannot disagree on where the
tool is. A lower layer than both (``services/kinematics.py``, layer 2 beside the
cores, importing none of them).

A :class:`Kinematics` gives the tool (TCP) pose and its Jacobian in the
``LOCAL_WORLD_ALIGNED`` convention: the rows are the TCP's linear velocity
(m/s) and angular velocity (rad/s), both expressed in the base frame, i.e.
the same convention as ``VelocityCommand.twist``.

The inverse (:func:`dls_inverse`) is a damped least-squares solve whose
damping is zero away from singularities (so it is the exact inverse of a 6-DoF
arm and the minimum-norm inverse of a redundant one) and grows smoothly as the
smallest singular value falls below a threshold, so joint velocities stay
bounded at a singularity. It solves a small symmetric system instead of calling
``np.linalg.pinv`` every tick (an SVD; about 5x slower, see the project notes).
:func:`scale_to_joint_limits` then scales the whole joint velocity vector down
by one factor, so the tool keeps its direction of motion and only slows down.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from services.models import RobotModel

__all__ = [
    "CartesianPointKinematics",
    "DampedInverse",
    "IkConfig",
    "IkError",
    "Kinematics",
    "PinocchioKinematics",
    "dls_inverse",
    "scale_to_joint_limits",
]


class IkError(RuntimeError):
    """Inverse kinematics (:meth:`PinocchioKinematics.ik`) did not converge."""


@dataclass(frozen=True)
class IkConfig:
    """Damped least squares parameters of the velocity inverse.

    sigma_threshold: smallest singular value of J (mixed units: m/rad for the
        linear rows, 1 for the angular rows) below which damping starts, > 0.
    max_damping: damping factor lambda reached when the smallest singular
        value is zero, >= 0. The joint speed for a unit twist is then bounded
        by about 1 / (2 * max_damping).
    """

    sigma_threshold: float = 0.04
    max_damping: float = 0.04

    def __post_init__(self) -> None:
        if not (math.isfinite(self.sigma_threshold) and self.sigma_threshold > 0.0):
            raise ValueError("sigma_threshold: must be a finite number > 0")
        if not (math.isfinite(self.max_damping) and self.max_damping >= 0.0):
            raise ValueError("max_damping: must be a finite number >= 0")


def _damping2(sigma_min: float, ik: IkConfig) -> float:
    """lambda^2 of the damped least squares for the smallest singular value ``sigma_min``."""
    if sigma_min < ik.sigma_threshold:
        ratio = sigma_min / ik.sigma_threshold
        return ik.max_damping**2 * (1.0 - ratio * ratio)
    return 0.0


def dls_inverse(jacobian: np.ndarray, twist: np.ndarray, ik: IkConfig) -> np.ndarray:
    """Joint velocity that realises ``twist`` (6,) through ``jacobian`` (6, n).

    For n >= 6: qdot = J^T (J J^T + lambda^2 I)^-1 v (minimum norm); for n < 6,
    where J J^T is rank-deficient by construction: qdot = (J^T J + lambda^2 I)^-1
    J^T v (least squares). lambda^2 = max_damping^2 * (1 - (sigma_min /
    sigma_threshold)^2) when sigma_min < sigma_threshold, else 0
    (Chiaverini's scheme: continuous, zero away from singularities).
    """
    m, n = jacobian.shape
    if m != 6 or twist.shape != (6,):
        raise ValueError("jacobian must be (6, n) and twist (6,)")
    wide = n >= m
    gram = jacobian @ jacobian.T if wide else jacobian.T @ jacobian
    eig_min = float(np.linalg.eigvalsh(gram)[0])
    damping2 = _damping2(math.sqrt(max(eig_min, 0.0)), ik)
    size = gram.shape[0]
    if damping2 > 0.0:
        gram = gram + damping2 * np.eye(size)
    if wide:
        return jacobian.T @ _solve_spd(gram, twist)
    return _solve_spd(gram, jacobian.T @ twist)


def _solve_spd(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    try:
        return np.linalg.solve(a, b)
    except np.linalg.LinAlgError:
        # Only reachable with max_damping == 0 exactly at a singularity: fall
        # back to the (slow but always defined) pseudo-inverse.
        return np.linalg.pinv(a) @ b


_SOLVE1: Any = None
try:  # the gufunc np.linalg.solve calls for a 1-D right-hand side, without its wrapper
    from numpy.linalg import _umath_linalg as _ul

    _SOLVE1 = _ul.solve1
except (ImportError, AttributeError):  # pragma: no cover - another numpy layout
    pass

#: Relative slack (of ||G||_F) covering the rounding of two ``eigvalsh`` calls and of
#: the Frobenius norm in :class:`DampedInverse`'s bound: a backward-stable symmetric
#: eigensolver is off by a small multiple of eps ||G|| (~1e-16 ||G||); this is 1e6 times that.
_EIG_SLACK = 1e-10


class DampedInverse:
    """:func:`dls_inverse` for one :class:`IkConfig`, called once per control tick.

    Bit-identical to ``dls_inverse(jacobian, twist, ik)``; two shortcuts keep the
    result but skip work:

    * ``eigvalsh`` only decides whether ``sigma_min < sigma_threshold`` (then its
      value sets the damping). Weyl's inequality bounds how far the smallest
      eigenvalue of the Gram matrix can have moved since the last one computed:
      ``|lambda_min(G) - lambda_min(G0)| <= ||G - G0||_2 <= ||G - G0||_F``. While
      ``lambda(G0) - 1.5 ||G - G0||_F - slack > sigma_threshold ** 2`` (1.5 > sqrt(2):
      eigvalsh reads one triangle; slack: ``_EIG_SLACK``), eigvalsh of G
      would certainly return more than the threshold, so the damping is 0 as in
      :func:`dls_inverse` and eigvalsh is not called; otherwise it is (and G
      becomes the new G0).
    * the solve calls the gufunc that ``np.linalg.solve`` calls, with the same
      arguments, when the matrix is positive definite (damped, or above the
      threshold); the singular case (``max_damping == 0`` at a singularity) takes
      :func:`dls_inverse`'s own path.
    """

    def __init__(self, ik: IkConfig) -> None:
        self.ik = ik
        self._thr2 = ik.sigma_threshold * ik.sigma_threshold
        self._ref: np.ndarray | None = None
        self._ref_eig = 0.0
        #: How often eigvalsh ran (the rest were decided by the bound).
        self.eig_calls = 0

    def _eig_min(self, gram: np.ndarray) -> float | None:
        """lambda_min of ``gram`` as eigvalsh gives it, or None if surely above the threshold."""
        ref = self._ref
        if ref is not None and ref.shape == gram.shape:
            d = (gram - ref).ravel()
            bound = self._ref_eig - 1.5 * math.sqrt(d.dot(d))
            flat = gram.ravel()
            if bound - _EIG_SLACK * math.sqrt(flat.dot(flat)) > self._thr2:
                return None
        eig_min = float(np.linalg.eigvalsh(gram)[0])
        self.eig_calls += 1
        self._ref = gram
        self._ref_eig = eig_min
        return eig_min

    def __call__(self, jacobian: np.ndarray, twist: np.ndarray) -> np.ndarray:
        m, n = jacobian.shape
        if m != 6 or twist.shape != (6,):
            raise ValueError("jacobian must be (6, n) and twist (6,)")
        ik = self.ik
        wide = n >= m
        # ndarray.dot is the same BLAS product as ``@`` (syrk for J J^T, gemv for
        # J^T x: numpy picks them by the operands, not by the entry point) without the
        # matmul ufunc's dispatch: ~1 µs less each, three times a tick.
        jt = jacobian.T
        gram = jacobian.dot(jt) if wide else jt.dot(jacobian)
        eig_min = self._eig_min(gram)
        if eig_min is None:
            damping2 = 0.0
        else:
            sigma_min = math.sqrt(max(eig_min, 0.0))
            damping2 = _damping2(sigma_min, ik)
            if damping2 <= 0.0 and sigma_min < ik.sigma_threshold:
                # Undamped at a (near-)singularity: dls_inverse's guarded solve.
                if wide:
                    return jacobian.T @ _solve_spd(gram, twist)
                return _solve_spd(gram, jacobian.T @ twist)
        if damping2 > 0.0:
            gram = gram + damping2 * np.eye(gram.shape[0])
        solve = _SOLVE1 if _SOLVE1 is not None and gram.dtype == np.float64 \
            and twist.dtype == np.float64 else None
        rhs = twist if wide else jt.dot(twist)
        if solve is None:
            x = _solve_spd(gram, rhs)
        else:
            x = solve(gram, rhs, signature="dd->d")
        return jt.dot(x) if wide else x


def scale_to_joint_limits(qdot: np.ndarray, limits: np.ndarray) -> tuple[np.ndarray, float]:
    """Scale ``qdot`` uniformly so that every |qdot_i| <= limits_i.

    Returns (scaled qdot, scale in (0, 1]). One common factor keeps the
    direction of the joint motion, hence of the tool motion.
    """
    # The ndarray method skips np.max's Python-level dispatch; same reduction.
    ratio = float((np.abs(qdot) / limits).max()) if qdot.size else 0.0
    if ratio <= 1.0:
        return qdot, 1.0
    scale = 1.0 / ratio
    return qdot * scale, scale


class Kinematics(ABC):
    """Forward kinematics and Jacobian of the TCP of one robot."""

    #: Joint names in the order of every joint vector.
    joint_names: tuple[str, ...]
    #: Joint speed limits (rad/s or m/s), shape (n,), all > 0.
    velocity_limits: np.ndarray

    @property
    def n_joints(self) -> int:
        return len(self.joint_names)

    @abstractmethod
    def fk(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """TCP (position (3,) m, orientation quaternion xyzw (4,)) in the base frame."""

    @abstractmethod
    def jacobian(self, q: np.ndarray) -> np.ndarray:
        """(6, n) TCP Jacobian, LOCAL_WORLD_ALIGNED (base-frame linear and angular rows)."""

    def fk_jacobian(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(position, orientation_xyzw, jacobian) in one pass where the backend allows."""
        pos, quat = self.fk(q)
        return pos, quat, self.jacobian(q)

    def orientation_jacobian(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(orientation_xyzw, jacobian): :meth:`fk_jacobian` without the position."""
        _, quat, jac = self.fk_jacobian(q)
        return quat, jac

    def joint_velocity(self, q: np.ndarray, twist: np.ndarray,
                       ik: IkConfig) -> tuple[np.ndarray, float]:
        """Joint velocity for the TCP ``twist`` at ``q``, within the joint speed limits.

        Returns (qdot, scale): scale < 1 when the limits slowed the motion down.
        """
        qdot = dls_inverse(self.jacobian(q), twist, ik)
        return scale_to_joint_limits(qdot, self.velocity_limits)


class CartesianPointKinematics(Kinematics):
    """Three prismatic joints x, y, z: q is the tool position (the spring1d plant).

    The orientation is constant (``orientation_xyzw``; the default is the
    spring1d tool pointing down, pi about base x), and J = [I3; 0].
    """

    def __init__(self, orientation_xyzw: Sequence[float] = (1.0, 0.0, 0.0, 0.0),
                 max_speed_m_s: float = 2.0) -> None:
        quat = np.asarray(orientation_xyzw, dtype=float)
        if quat.shape != (4,) or not np.all(np.isfinite(quat)) or np.linalg.norm(quat) == 0.0:
            raise ValueError("orientation_xyzw: must be 4 finite numbers, not all zero")
        if not (math.isfinite(max_speed_m_s) and max_speed_m_s > 0.0):
            raise ValueError("max_speed_m_s: must be a finite number > 0")
        self.joint_names = ("x", "y", "z")
        self.velocity_limits = np.full(3, float(max_speed_m_s))
        self._quat = quat / np.linalg.norm(quat)
        self._jac = np.vstack([np.eye(3), np.zeros((3, 3))])

    def fk(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return np.asarray(q, dtype=float).copy(), self._quat.copy()

    def jacobian(self, q: np.ndarray) -> np.ndarray:
        return self._jac.copy()


class PinocchioKinematics(Kinematics):
    """Kinematics of a URDF arm through pinocchio.

    urdf_path: the robot's URDF; package_dirs: folders that resolve
    ``package://`` URIs (kept for geometry users; the kinematic tree needs
    none). tcp_frame: the frame whose pose and Jacobian are used.
    joint_names: the expected joint order (checked against the model; every
    joint must be one-DoF with nq == nv). velocity_limits: per-joint speed
    limits overriding the URDF's (rad/s).
    """

    def __init__(self, urdf_path: str | Path, package_dirs: Sequence[str | Path] = (),
                 tcp_frame: str = "tool0", joint_names: Sequence[str] | None = None,
                 velocity_limits: Sequence[float] | None = None) -> None:
        import pinocchio as pin  # deferred: the point kinematics must not need it

        self._pin = pin
        # The kinematic tree needs no meshes, so package_dirs are only kept for
        # callers that also build geometry from the same description.
        self.package_dirs = tuple(str(p) for p in package_dirs)
        if not Path(urdf_path).is_file():
            raise ValueError(f"urdf_path: {urdf_path} is not a file")
        self.model = pin.buildModelFromUrdf(str(urdf_path))
        model = self.model
        if model.nq != model.nv:
            raise ValueError(f"urdf_path: {urdf_path} has joints with nq != nv "
                             "(continuous or free joints); only one-DoF joints are supported")
        names = tuple(str(n) for n in list(model.names)[1:])
        if joint_names is not None and tuple(joint_names) != names:
            raise ValueError(f"joint_names: {tuple(joint_names)} do not match the model's "
                             f"joints {names} (same names, same order)")
        if not model.existFrame(tcp_frame):
            raise ValueError(f"tcp_frame: {tcp_frame!r} is not a frame of {urdf_path}")
        self.joint_names = names
        self.tcp_frame = tcp_frame
        self._fid = model.getFrameId(tcp_frame)
        self._data = model.createData()
        limits = np.asarray(model.velocityLimit, dtype=float) if velocity_limits is None \
            else np.asarray(velocity_limits, dtype=float)
        if limits.shape != (model.nv,) or not np.all(np.isfinite(limits)) or np.any(limits <= 0):
            raise ValueError(f"velocity_limits: need {model.nv} finite values > 0, got {limits}")
        self.velocity_limits = limits

    @classmethod
    def from_model(cls, model: RobotModel,
                   velocity_limits: Sequence[float] | None = None) -> PinocchioKinematics:
        """Kinematics of a :class:`services.models.RobotModel` (arm + tool, TCP frame)."""
        kin = cls(model.urdf_path, model.package_dirs, model.tcp_frame, model.joint_names,
                  velocity_limits)
        if not kin.model.existFrame(model.sensor_frame):
            raise ValueError(f"sensor_frame: {model.sensor_frame!r} is not a frame of "
                             f"{model.urdf_path}")
        return kin

    @property
    def lower(self) -> np.ndarray:
        """Joint position lower limits of the URDF (rad or m)."""
        return np.array(self.model.lowerPositionLimit)

    @property
    def upper(self) -> np.ndarray:
        """Joint position upper limits of the URDF (rad or m)."""
        return np.array(self.model.upperPositionLimit)

    def _q(self, q: np.ndarray) -> np.ndarray:
        arr = np.asarray(q, dtype=float)
        if arr.shape != (self.model.nq,):
            raise ValueError(f"q: expected shape ({self.model.nq},), got {arr.shape}")
        return arr

    def _pose(self) -> tuple[np.ndarray, np.ndarray]:
        placement = self._data.oMf[self._fid]
        quat = self._pin.Quaternion(placement.rotation).coeffs()  # x, y, z, w
        return np.array(placement.translation, dtype=float), np.array(quat, dtype=float)

    def fk(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        self._pin.framesForwardKinematics(self.model, self._data, self._q(q))
        return self._pose()

    def jacobian(self, q: np.ndarray) -> np.ndarray:
        return np.array(self._pin.computeFrameJacobian(
            self.model, self._data, self._q(q), self._fid, self._pin.LOCAL_WORLD_ALIGNED))

    def _jacobian_and_xyzquat(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(jacobian, [x, y, z, qx, qy, qz, qw] of the TCP) in two pinocchio calls.

        computeFrameJacobian runs the forward kinematics; updateFramePlacement then
        recomputes oMf[frame] from the same oMi (the same product: the same bits) and
        returns it directly: reading ``data.oMf[fid]`` copies the SE3 through the
        vector binding (~3 µs), and ``Quaternion(R).coeffs()`` costs ~5 µs more than
        ``SE3ToXYZQUAT``, whose quaternion is the same Shoemake conversion (Eigen's;
        a test checks both agree bit for bit). The Jacobian pinocchio returns is a
        fresh array per call, so it needs no copy.
        """
        pin = self._pin
        jac = pin.computeFrameJacobian(self.model, self._data, self._q(q), self._fid,
                                       pin.LOCAL_WORLD_ALIGNED)
        xyzquat = pin.SE3ToXYZQUAT(pin.updateFramePlacement(self.model, self._data, self._fid))
        return jac, xyzquat

    def fk_jacobian(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        jac, xyzquat = self._jacobian_and_xyzquat(q)
        return xyzquat[:3], xyzquat[3:], jac

    def orientation_jacobian(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        jac, xyzquat = self._jacobian_and_xyzquat(q)
        return xyzquat[3:], jac

    # -- placing the arm (the plant's start, tests driving the arm) --------------------
    def pose(self, q: np.ndarray, frame: str | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(position (3,), rotation matrix (3, 3)) of the TCP (or ``frame``), base frame."""
        model = self.model
        if frame is None:
            fid = self._fid
        elif model.existFrame(frame):
            fid = model.getFrameId(frame)
        else:
            raise ValueError(f"frame: {frame!r} is not a frame of the model")
        self._pin.framesForwardKinematics(model, self._data, np.asarray(q, dtype=float))
        m = self._data.oMf[fid]
        return np.array(m.translation), np.array(m.rotation)

    def _ik_jacobian(self, q: np.ndarray) -> np.ndarray:
        # The plant's start has always been solved with these calls (joint Jacobians,
        # then the frame's): the same bits as before the modules were merged.
        pin = self._pin
        q = np.asarray(q, dtype=float)
        pin.computeJointJacobians(self.model, self._data, q)
        pin.updateFramePlacements(self.model, self._data)
        return np.array(pin.getFrameJacobian(self.model, self._data, self._fid,
                                             pin.LOCAL_WORLD_ALIGNED))

    def qdot_for_twist(self, q: np.ndarray, twist: np.ndarray) -> np.ndarray:
        """Joint velocities giving TCP ``twist`` (base frame), undamped: solve (6-DoF) or
        min-norm (tests that drive the arm as a robot server would)."""
        j = self._ik_jacobian(q)
        v = np.asarray(twist, dtype=float)
        if j.shape[1] == 6:
            return np.asarray(np.linalg.solve(j, v))
        return np.asarray(j.T @ np.linalg.solve(j @ j.T, v))

    def ik(
        self,
        position: np.ndarray,
        rotation: np.ndarray,
        q0: np.ndarray,
        *,
        max_iter: int = 500,
        tol: float = 1e-10,
        damping: float = 1e-10,
    ) -> np.ndarray:
        """A configuration near ``q0`` whose TCP has ``position`` and ``rotation``.

        Damped Gauss-Newton on the SE(3) log error; for redundant arms the null-space
        step pulls toward ``q0`` so the solution stays in the same comfortable pose.
        Raises :class:`IkError` if it does not converge in ``max_iter`` steps or
        leaves the joint limits.
        """
        pin = self._pin
        target = pin.SE3(np.asarray(rotation, dtype=float), np.asarray(position, dtype=float))
        q0 = np.asarray(q0, dtype=float)
        q = q0.copy()
        nq = self.model.nq
        err = np.inf
        for _ in range(max_iter):
            pin.framesForwardKinematics(self.model, self._data, q)
            cur = self._data.oMf[self._fid]
            # Error in the LOCAL_WORLD_ALIGNED sense: translation in base axes, rotation
            # as a base-frame rotation vector.
            e_lin = target.translation - cur.translation
            e_ang = pin.log3(target.rotation @ cur.rotation.T)
            e = np.concatenate([e_lin, e_ang])
            err = float(np.linalg.norm(e))
            if err < tol:
                break
            j = self._ik_jacobian(q)
            jjt = j @ j.T + damping * np.eye(6)
            dq = j.T @ np.linalg.solve(jjt, e)
            # The null-space pull only while far: near the solution it would keep
            # stirring the task error and stall the quadratic convergence.
            if nq > 6 and err > 1e-6:
                null = np.eye(nq) - j.T @ np.linalg.solve(jjt, j)
                dq += null @ (0.1 * (q0 - q))
            q = q + dq
        if err >= tol:
            raise IkError(f"IK did not converge: error {err:.3g} after {max_iter} iterations")
        lower, upper = self.lower, self.upper
        if np.any(q < lower - 1e-9) or np.any(q > upper + 1e-9):
            raise IkError(f"IK solution {np.round(q, 4).tolist()} leaves the joint limits")
        return q
