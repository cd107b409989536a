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
    "clamp_twist",
    "quat_integrate",
    "rate_limit",
    "rotation_error",
]

#: Floor (m/s or rad/s) of the threshold below which a decaying lag state is
#: snapped to exactly zero, so that "at rest" is a state the robot reaches.
REST_EPS = 1e-9


def _norm(v: np.ndarray) -> float:
    """``float(np.linalg.norm(v))`` of a 1-D vector, without its ~5 µs of dispatch.

    For a real 1-D array ``np.linalg.norm`` computes ``sqrt(v.dot(v))``; this does
    the same two operations (both sqrt's are correctly rounded), so the result is
    bit-identical. Other dtypes take ``np.linalg.norm`` itself.
    """
    if type(v) is np.ndarray and v.dtype == np.float64 and v.ndim == 1:
        return math.sqrt(v.dot(v))
    return float(np.linalg.norm(v))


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


def rate_limit(current: np.ndarray, target: np.ndarray, max_step: float) -> np.ndarray:
    """Move ``current`` toward ``target`` by at most ``max_step`` in each part's norm."""
    delta = target - current
    lin, _ = _limit_norm(delta[:3], max_step)
    ang, _ = _limit_norm(delta[3:], max_step)
    return current + np.concatenate([lin, ang])


class VelocityShaper:
    """Acceleration limit followed by the exact first-order lag, one tick at a time."""

    def __init__(self, T_R_s: float) -> None:
        if not (math.isfinite(T_R_s) and T_R_s >= 0.0):
            raise ValueError("T_R_s: must be a finite number >= 0")
        self.T_R_s = T_R_s
        #: u: the rate-limited twist being tracked (before the lag).
        self.tracked = np.zeros(6)
        #: v(t_k): the lag output at the last tick.
        self.lag_state = np.zeros(6)
        #: Mean lag output over the coming tick: what the joints are driven with.
        self.output = np.zeros(6)
        #: The last tick was a stop's braking tick (lag_state is then the actual velocity).
        self._braking = False

    def step(self, target: np.ndarray, accel: float, dt_s: float) -> np.ndarray:
        """Advance one tick of ``dt_s`` toward ``target`` at ``accel``; returns the output twist."""
        self._braking = False
        if self.T_R_s > 0.0:
            a = math.exp(-dt_s / self.T_R_s)
            self.lag_state = a * self.lag_state + (1.0 - a) * self.tracked
            self.tracked = rate_limit(self.tracked, target, accel * dt_s)
            mean_gain = (self.T_R_s / dt_s) * (1.0 - a) if dt_s > 0.0 else 1.0
            self.output = self.tracked + (self.lag_state - self.tracked) * mean_gain
        else:
            self.lag_state = self.tracked.copy()
            self.tracked = rate_limit(self.tracked, target, accel * dt_s)
            self.output = self.tracked.copy()
        # Once the tracked twist is zero, the lag's exponential tail is cut when
        # it is within one tick's allowed velocity change, so a stop ends at
        # exactly zero in finite time without exceeding the acceleration limit.
        rest = max(REST_EPS, accel * dt_s)
        if not self.tracked.any() and _norm(self.lag_state[:3]) <= rest \
                and _norm(self.lag_state[3:]) <= rest:
            self.lag_state[:] = 0.0
            self.output[:] = 0.0
        return self.output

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
        if not self._braking and self.T_R_s > 0.0:
            a = math.exp(-dt_s / self.T_R_s)
            self.lag_state = a * self.lag_state + (1.0 - a) * self.tracked
        self._braking = True
        v0 = self.lag_state
        step = decel * dt_s
        end = np.zeros(6)
        mean = np.zeros(6)
        for sl in (slice(0, 3), slice(3, 6)):
            part = v0[sl]
            n = _norm(part)
            if n == 0.0:
                continue
            if n > step:
                end[sl] = part * (1.0 - step / n)
                mean[sl] = 0.5 * (part + end[sl])
            else:
                # Comes to rest inside this tick: the distance n^2 / (2 decel) over dt.
                mean[sl] = part * (n / (2.0 * step))
        self.lag_state = end
        self.tracked = end.copy()
        self.output = mean
        return self.output

    @property
    def at_rest(self) -> bool:
        """Tracked twist, lag state and output are all exactly zero."""
        return not (self.tracked.any() or self.lag_state.any() or self.output.any())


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


def rotation_error(reference_xyzw: np.ndarray, current_xyzw: np.ndarray) -> np.ndarray:
    """Rotation vector (rad, base frame) taking ``current`` to ``reference``: log(R_ref R^T)."""
    cx, cy, cz, cw = np.asarray(current_xyzw, dtype=float).tolist()
    q = _quat_mul_floats(np.asarray(reference_xyzw, dtype=float).tolist(), [-cx, -cy, -cz, cw])
    if q[3] < 0.0:
        q = [-v for v in q]  # the short way round
    v = np.array(q[:3])
    s = _norm(v)
    if s < 1e-12:
        return 2.0 * v
    return (2.0 * math.atan2(s, q[3]) / s) * v


def quat_integrate(q_xyzw: np.ndarray, omega: np.ndarray, dt_s: float) -> np.ndarray:
    """Orientation after turning at the base-frame angular velocity ``omega`` for ``dt_s``."""
    n = _norm(omega)
    theta = n * dt_s
    if theta == 0.0:
        return np.asarray(q_xyzw, dtype=float).copy()
    axis = omega / n
    dq = np.concatenate([axis * math.sin(theta / 2.0), [math.cos(theta / 2.0)]])
    out = _quat_mul(dq, np.asarray(q_xyzw, dtype=float))
    return out / _norm(out)
