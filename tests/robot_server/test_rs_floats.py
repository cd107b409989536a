"""The robot server's float-list maths equals, bit for bit, the numpy formulation it replaced.

The references below are the numpy code of ``services/robot_server/server.py`` before the
tick moved to Python floats (kept here verbatim as the oracle).
"""

from __future__ import annotations

import math

import numpy as np

from services.robot_server.server import (
    REST_EPS,
    VelocityShaper,
    _norm3,
    clamp_angular,
    clamp_twist,
    quat_integrate,
    quat_integrate_floats,
    rotation_error,
    rotation_error_floats,
)
from services.robot_server.server import _norm as server_norm


def _bits(a: object) -> list[int]:
    return np.asarray(a, dtype=np.float64).view(np.int64).tolist()


def _sumsq(v: np.ndarray) -> float:
    """The oracle's dot product: the ordered sum the robot server computes on every CPU
    (``ndarray.dot`` may fuse or reorder it, depending on the CPU)."""
    total = 0.0
    for x in v.tolist():
        total = total + x * x
    return total


def _norm(v: np.ndarray) -> float:
    return math.sqrt(_sumsq(v))


def _limit_norm(v: np.ndarray, limit: float) -> np.ndarray:
    n = _norm(v)
    return v if n <= limit else v * (limit / n)


def _rate_limit(current: np.ndarray, target: np.ndarray, max_step: float) -> np.ndarray:
    delta = target - current
    return current + np.concatenate([_limit_norm(delta[:3], max_step),
                                     _limit_norm(delta[3:], max_step)])


class _NumpyShaper:
    def __init__(self, T_R_s: float) -> None:
        self.T_R_s = T_R_s
        self.tracked = np.zeros(6)
        self.lag_state = np.zeros(6)
        self.output = np.zeros(6)
        self._braking = False

    def step(self, target: np.ndarray, accel: float, dt_s: float) -> np.ndarray:
        self._braking = False
        if self.T_R_s > 0.0:
            a = math.exp(-dt_s / self.T_R_s)
            self.lag_state = a * self.lag_state + (1.0 - a) * self.tracked
            self.tracked = _rate_limit(self.tracked, target, accel * dt_s)
            mean_gain = (self.T_R_s / dt_s) * (1.0 - a) if dt_s > 0.0 else 1.0
            self.output = self.tracked + (self.lag_state - self.tracked) * mean_gain
        else:
            self.lag_state = self.tracked.copy()
            self.tracked = _rate_limit(self.tracked, target, accel * dt_s)
            self.output = self.tracked.copy()
        rest = max(REST_EPS, accel * dt_s)
        if not self.tracked.any() and _norm(self.lag_state[:3]) <= rest \
                and _norm(self.lag_state[3:]) <= rest:
            self.lag_state[:] = 0.0
            self.output[:] = 0.0
        return self.output

    def brake(self, decel: float, dt_s: float) -> np.ndarray:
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
                mean[sl] = part * (n / (2.0 * step))
        self.lag_state = end
        self.tracked = end.copy()
        self.output = mean
        return self.output


def test_norms_are_the_left_to_right_sum_whatever_the_cpu() -> None:
    """What _norm3 and quat_integrate_floats rely on: every norm is the ordered sum of
    squares, never ``ndarray.dot`` (whose summation depends on the CPU), so the robot
    server's numbers, and the recordings, are the same bits on every machine."""
    rng = np.random.default_rng(11)
    for k in range(20000):
        v = rng.standard_normal(3 + k % 4) * 10.0 ** rng.integers(-12, 12)
        x = v.tolist()
        s = 0.0
        for e in x:
            s = s + e * e
        assert _bits(server_norm(v)) == _bits(math.sqrt(s))
        if len(x) == 3:
            assert _bits(_norm3(*x)) == _bits(math.sqrt(s))


def _random_target(rng: np.random.Generator, held: np.ndarray) -> np.ndarray:
    r = rng.random()
    if r < 0.3:
        return held  # a held command
    t = rng.standard_normal(6) * rng.choice([0.0, 1e-6, 0.01, 0.3])
    t[rng.integers(0, 6)] = -0.0 if rng.random() < 0.5 else 0.0
    return t


def test_shaper_matches_the_numpy_shaper_through_commands_holds_and_stops() -> None:
    rng = np.random.default_rng(12)
    for T_R in (0.0, 0.0075, 0.05):
        new, old = VelocityShaper(T_R), _NumpyShaper(T_R)
        target = np.zeros(6)
        for k in range(6000):
            dt = 0.001 if k % 97 else float(rng.choice([0.0, 0.002, 0.008]))
            accel = float(rng.choice([0.0, 0.5, 2.0, 100.0]))
            if (k // 300) % 5 == 4:
                got, want = new.brake_floats(2.0, dt), old.brake(2.0, dt)
            else:
                if k % 40 == 0:
                    target = _random_target(rng, target)
                got = new.step_floats(tuple(target.tolist()), accel, dt)
                want = old.step(target, accel, dt)
            assert _bits(got) == _bits(want)
            assert _bits(new.tracked_floats) == _bits(old.tracked)
            assert _bits(new.lag_floats) == _bits(old.lag_state)
            assert new.at_rest == (not (old.tracked.any() or old.lag_state.any()
                                        or old.output.any()))


def test_held_command_keeps_the_tracked_tuple() -> None:
    sh = VelocityShaper(0.0075)
    target = (0.01, 0.0, -0.0, 0.0, 0.02, 0.0)
    for _ in range(100):
        sh.step_floats(target, 1.0, 0.001)
    held = sh.tracked_floats
    assert _bits(held) == _bits((0.01, 0.0, 0.0, 0.0, 0.02, 0.0))  # -0.0 + 0.0 is +0.0
    sh.step_floats(target, 1.0, 0.001)
    assert sh.tracked_floats is held


def test_orientation_hold_floats_match_the_array_functions() -> None:
    rng = np.random.default_rng(13)
    for i in range(3000):
        a = rng.standard_normal(4)
        a /= np.linalg.norm(a)
        b = a + rng.standard_normal(4) * 10.0 ** rng.uniform(-9, 0)
        b /= np.linalg.norm(b)
        if i % 7 == 0:
            b = a.copy()
        assert _bits(rotation_error_floats(a.tolist(), b.tolist())) == _bits(rotation_error(a, b))
        w = rng.standard_normal(3) * (0.0 if i % 5 == 0 else 0.1)
        assert _bits(quat_integrate_floats(a.tolist(), *w.tolist(), 1e-3)) \
            == _bits(quat_integrate(a, w, 1e-3))
        t = rng.standard_normal(6) * rng.uniform(0.0, 2.0)
        t[i % 6] = -0.0
        assert _bits(clamp_angular(t.tolist(), 1.0)) == _bits(clamp_twist(t, math.inf, 1.0)[0])
