"""The speedl motion pipeline: speed clamp, acceleration limit, first-order lag.

Per control tick of length dt, for a target twist v* (already clamped to the
speed limits):

1. the lag state is advanced exactly over the elapsed tick with the input that
   was held during it: ``v(t_k) = a v(t_{k-1}) + (1 - a) u_{k-1}``,
   ``a = exp(-dt / T_R)`` (paper eq. 26, zero-order-hold discretisation);
2. the tracked twist ``u`` moves toward v* by at most ``accel * dt`` (norm of
   the linear part in m/s, of the angular part in rad/s: directions kept);
3. the twist sent to the joints for the next tick is the *mean* of the lag
   output over that tick, ``u_k + (v(t_k) - u_k) (T_R / dt)(1 - a)``, so the
   TCP position at every tick equals that of the continuous G_R(s) driven by
   the staircase ``u`` — no extra half-tick delay from sampling.

With ``T_R = 0`` the output is ``u_k`` itself. Latency (the command link)
comes before all of this, so the controller sees: transport delay, then the
rate limit, then the lag.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = [
    "VelocityShaper",
    "clamp_angular",
    "clamp_twist",
    "quat_integrate",
    "quat_integrate_floats",
    "rate_limit",
    "rotation_error",
    "rotation_error_floats",
]

#: Floor (m/s or rad/s) of the threshold below which a decaying lag state is
#: snapped to exactly zero, so that "at rest" is a state the robot reaches.
REST_EPS = 1e-9


def _sumsq(values: list[float]) -> float:
    """Sum of squares, left to right, on Python floats.

    Not ``ndarray.dot``: how numpy sums a dot product (in order, pairwise, with SIMD
    lanes or FMA) depends on the CPU it runs on (on an AMD EPYC host ``v.dot(v)`` of
    3 floats differs from the ordered sum in the last bit), and a recording must not.
    """
    total = 0.0
    for x in values:
        total = total + x * x
    return total


def _norm(v: np.ndarray) -> float:
    """Euclidean norm of a 1-D vector, the same bits on every CPU (see ``_sumsq``)."""
    if type(v) is np.ndarray and v.dtype == np.float64 and v.ndim == 1:
        if v.shape == (3,):
            x, y, z = v.tolist()
            return _norm3(x, y, z)
        return math.sqrt(_sumsq(v.tolist()))
    return float(np.linalg.norm(v))


def _norm3(x: float, y: float, z: float) -> float:
    """``_norm`` of a float64 3-vector on Python floats: ``(x*x + y*y) + z*z``, the
    left-to-right sum of ``_sumsq``, without building a list."""
    return math.sqrt(x * x + y * y + z * z)


def _limit_norm(v: np.ndarray, limit: float) -> tuple[np.ndarray, bool]:
    n = _norm(v)
    if n <= limit:
        return v, False
    return v * (limit / n), True


def clamp_twist(twist: np.ndarray, max_lin: float, max_ang: float) -> tuple[np.ndarray, bool]:
    """Scale the linear and angular parts of ``twist`` down to their norm limits."""
    lin, c1 = _limit_norm(twist[:3], max_lin)
    ang, c2 = _limit_norm(twist[3:], max_ang)
    if not (c1 or c2) and type(twist) is np.ndarray and twist.shape == (6,):
        # Nothing scaled: the concatenation of the two halves is a copy of twist.
        return twist.copy(), False
    return np.concatenate([lin, ang]), c1 or c2


def _limit3(x: float, y: float, z: float, limit: float) -> tuple[float, float, float]:
    """:func:`_limit_norm` of a 3-vector on Python floats (same operations)."""
    n = math.sqrt(x * x + y * y + z * z)
    if n <= limit:
        return x, y, z
    k = limit / n
    return x * k, y * k, z * k


def clamp_angular(twist: list[float], max_ang: float) -> list[float]:
    """``clamp_twist(twist, inf, max_ang)[0]`` of a 6-list, on Python floats."""
    x, y, z = _limit3(twist[0], twist[1], twist[2], math.inf)
    a, b, c = _limit3(twist[3], twist[4], twist[5], max_ang)
    return [x, y, z, a, b, c]


def _rate_limit_floats(current: tuple[float, ...], target: tuple[float, ...] | list[float],
                       max_step: float) -> tuple[float, ...]:
    """:func:`rate_limit` on Python floats; returns ``current`` itself when the result
    is the same bits (the target reached: every delta zero, no -0.0 in current, which
    ``-0.0 + 0.0`` would turn into +0.0)."""
    c0, c1, c2, c3, c4, c5 = current
    d0, d1, d2 = _limit3(target[0] - c0, target[1] - c1, target[2] - c2, max_step)
    d3, d4, d5 = _limit3(target[3] - c3, target[4] - c4, target[5] - c5, max_step)
    if not (d0 or d1 or d2 or d3 or d4 or d5):
        cs = math.copysign  # a zero of current must be +0.0 (-0.0 + 0.0 is +0.0)
        if (c0 or cs(1.0, c0) > 0.0) and (c1 or cs(1.0, c1) > 0.0) \
                and (c2 or cs(1.0, c2) > 0.0) and (c3 or cs(1.0, c3) > 0.0) \
                and (c4 or cs(1.0, c4) > 0.0) and (c5 or cs(1.0, c5) > 0.0):
            return current
    return (c0 + d0, c1 + d1, c2 + d2, c3 + d3, c4 + d4, c5 + d5)


def rate_limit(current: np.ndarray, target: np.ndarray, max_step: float) -> np.ndarray:
    """Move ``current`` toward ``target`` by at most ``max_step`` in each part's norm."""
    delta = target - current
    lin, _ = _limit_norm(delta[:3], max_step)
    ang, _ = _limit_norm(delta[3:], max_step)
    return current + np.concatenate([lin, ang])


_ZERO6 = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


def _floats6(v: object) -> tuple[float, ...]:
    a = np.asarray(v, dtype=float)
    if a.shape != (6,):
        raise ValueError(f"expected 6 values, got shape {a.shape}")
    return tuple(a.tolist())


class VelocityShaper:
    """Acceleration limit followed by the exact first-order lag, one tick at a time.

    The state is kept as tuples of six Python floats (``*_floats``; the same IEEE
    operations, in the same order, as the numpy formulation on float64 arrays, without
    a dozen array temporaries a tick); ``tracked``, ``lag_state`` and ``output`` give
    (and take) them as arrays. ``tracked_floats`` is the same tuple object for as long
    as the tracked twist keeps its bits (a held command).
    """

    def __init__(self, T_R_s: float) -> None:
        if not (math.isfinite(T_R_s) and T_R_s >= 0.0):
            raise ValueError("T_R_s: must be a finite number >= 0")
        self.T_R_s = T_R_s
        #: u: the rate-limited twist being tracked (before the lag).
        self.tracked_floats: tuple[float, ...] = _ZERO6
        #: v(t_k): the lag output at the last tick.
        self.lag_floats: tuple[float, ...] = _ZERO6
        #: Mean lag output over the coming tick: what the joints are driven with.
        self.output_floats: tuple[float, ...] = _ZERO6
        #: The last tick was a stop's braking tick (lag_state is then the actual velocity).
        self._braking = False

    @property
    def tracked(self) -> np.ndarray:
        return np.array(self.tracked_floats)

    @tracked.setter
    def tracked(self, v: np.ndarray) -> None:
        self.tracked_floats = _floats6(v)

    @property
    def lag_state(self) -> np.ndarray:
        return np.array(self.lag_floats)

    @lag_state.setter
    def lag_state(self, v: np.ndarray) -> None:
        self.lag_floats = _floats6(v)

    @property
    def output(self) -> np.ndarray:
        return np.array(self.output_floats)

    @output.setter
    def output(self, v: np.ndarray) -> None:
        self.output_floats = _floats6(v)

    def step(self, target: np.ndarray, accel: float, dt_s: float) -> np.ndarray:
        """Advance one tick of ``dt_s`` toward ``target`` at ``accel``; returns the output twist."""
        return np.array(self.step_floats(_floats6(target), accel, dt_s))

    def step_floats(self, target: tuple[float, ...] | list[float], accel: float,
                    dt_s: float) -> tuple[float, ...]:
        """:meth:`step` on six floats (``target``: 6 Python floats); returns the output."""
        self._braking = False
        u = self.tracked_floats
        max_step = accel * dt_s
        if self.T_R_s > 0.0:
            a = math.exp(-dt_s / self.T_R_s)
            b = 1.0 - a
            v = self.lag_floats
            lag: tuple[float, ...] = (a * v[0] + b * u[0], a * v[1] + b * u[1], a * v[2] + b * u[2],
                   a * v[3] + b * u[3], a * v[4] + b * u[4], a * v[5] + b * u[5])
            u = _rate_limit_floats(u, target, max_step)
            g = (self.T_R_s / dt_s) * (1.0 - a) if dt_s > 0.0 else 1.0
            out: tuple[float, ...] = (u[0] + (lag[0] - u[0]) * g, u[1] + (lag[1] - u[1]) * g,
                   u[2] + (lag[2] - u[2]) * g, u[3] + (lag[3] - u[3]) * g,
                   u[4] + (lag[4] - u[4]) * g, u[5] + (lag[5] - u[5]) * g)
        else:
            lag = u
            u = out = _rate_limit_floats(u, target, max_step)
        self.tracked_floats = u
        # Once the tracked twist is zero, the lag's exponential tail is cut when
        # it is within one tick's allowed velocity change, so a stop ends at
        # exactly zero in finite time without exceeding the acceleration limit.
        rest = max(REST_EPS, max_step)
        if not (u[0] or u[1] or u[2] or u[3] or u[4] or u[5]) \
                and _norm3(lag[0], lag[1], lag[2]) <= rest \
                and _norm3(lag[3], lag[4], lag[5]) <= rest:
            lag = out = _ZERO6
        self.lag_floats = lag
        self.output_floats = out
        return out

    def brake(self, decel: float, dt_s: float) -> np.ndarray:
        """One tick of a stop: the actual velocity brakes to zero at ``decel``, bypassing T_R.

        A protective or watchdog stop is the robot's own braking motion, not one
        more target through the speedl lag. The actual velocity is the lag output
        ``v(t_k)`` at this tick (the lag is advanced over the elapsed tick first,
        unless that tick already braked); from there the linear part loses
        ``decel * dt`` of its norm per tick, along its direction, and so does the
        angular part (in rad/s). The twist sent to the joints is the exact mean
        of that ramp over the tick, so the tool travels ``|v|^2 / (2 decel)``
        from the stop's first tick. ``tracked`` follows the braked velocity, so a
        run that resumes (a watchdog stop ended by a valid command) continues
        from the actual velocity with no jump.
        """
        return np.array(self.brake_floats(decel, dt_s))

    def brake_floats(self, decel: float, dt_s: float) -> tuple[float, ...]:
        """:meth:`brake` on six floats; returns the output."""
        v0 = self.lag_floats
        if not self._braking and self.T_R_s > 0.0:
            a = math.exp(-dt_s / self.T_R_s)
            b = 1.0 - a
            u = self.tracked_floats
            v0 = tuple(a * v0[i] + b * u[i] for i in range(6))
        self._braking = True
        step = decel * dt_s
        end = [0.0] * 6
        mean = [0.0] * 6
        for i in (0, 3):
            p0, p1, p2 = v0[i], v0[i + 1], v0[i + 2]
            n = _norm3(p0, p1, p2)
            if n == 0.0:
                continue
            if n > step:
                k = 1.0 - step / n
                e0, e1, e2 = p0 * k, p1 * k, p2 * k
                end[i:i + 3] = e0, e1, e2
                mean[i:i + 3] = 0.5 * (p0 + e0), 0.5 * (p1 + e1), 0.5 * (p2 + e2)
            else:
                # Comes to rest inside this tick: the distance n^2 / (2 decel) over dt.
                k = n / (2.0 * step)
                mean[i:i + 3] = p0 * k, p1 * k, p2 * k
        self.lag_floats = self.tracked_floats = tuple(end)
        self.output_floats = out = tuple(mean)
        return out

    @property
    def at_rest(self) -> bool:
        """Tracked twist, lag state and output are all exactly zero."""
        return not (any(self.tracked_floats) or any(self.lag_floats)
                    or any(self.output_floats))


def _quat_mul_floats(a: list[float], b: list[float]) -> list[float]:
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return [
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
        aw * bw - ax * bx - ay * by - az * bz,
    ]


def _quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    # On Python floats (float64 ndarray.tolist()): the same IEEE operations as on
    # numpy float64 scalars, in the same order, without their per-operation cost.
    return np.array(_quat_mul_floats(np.asarray(a, dtype=float).tolist(),
                                     np.asarray(b, dtype=float).tolist()))


def rotation_error_floats(reference_xyzw: list[float],
                          current_xyzw: list[float]) -> tuple[float, float, float]:
    """:func:`rotation_error` of two quaternions given as 4 Python floats each."""
    cx, cy, cz, cw = current_xyzw
    q = _quat_mul_floats(reference_xyzw, [-cx, -cy, -cz, cw])
    if q[3] < 0.0:
        q = [-v for v in q]  # the short way round
    x, y, z = q[0], q[1], q[2]
    s = _norm3(x, y, z)
    if s < 1e-12:
        return 2.0 * x, 2.0 * y, 2.0 * z
    k = 2.0 * math.atan2(s, q[3]) / s
    return k * x, k * y, k * z


def rotation_error(reference_xyzw: np.ndarray, current_xyzw: np.ndarray) -> np.ndarray:
    """Rotation vector (rad, base frame) taking ``current`` to ``reference``: log(R_ref R^T)."""
    return np.array(rotation_error_floats(np.asarray(reference_xyzw, dtype=float).tolist(),
                                          np.asarray(current_xyzw, dtype=float).tolist()))


def quat_integrate_floats(q_xyzw: list[float], wx: float, wy: float, wz: float,
                          dt_s: float) -> list[float]:
    """:func:`quat_integrate` on Python floats (``q_xyzw``: 4 floats; omega ``wx, wy, wz``)."""
    n = _norm3(wx, wy, wz)
    theta = n * dt_s
    if theta == 0.0:
        return list(q_xyzw)
    s = math.sin(theta / 2.0)
    dq = [wx / n * s, wy / n * s, wz / n * s, math.cos(theta / 2.0)]
    x, y, z, w = _quat_mul_floats(dq, q_xyzw)
    # The left-to-right sum of _sumsq, unrolled.
    m = math.sqrt(x * x + y * y + z * z + w * w)
    return [x / m, y / m, z / m, w / m]


def quat_integrate(q_xyzw: np.ndarray, omega: np.ndarray, dt_s: float) -> np.ndarray:
    """Orientation after turning at the base-frame angular velocity ``omega`` for ``dt_s``."""
    wx, wy, wz = np.asarray(omega, dtype=float).tolist()
    return np.array(quat_integrate_floats(np.asarray(q_xyzw, dtype=float).tolist(),
                                          wx, wy, wz, dt_s))
