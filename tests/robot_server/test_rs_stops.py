"""Stops are the robot's own braking (issue 17): distance v^2/(2a), bypassing T_R."""

from __future__ import annotations

import numpy as np
import pytest
from rs_rig import STEP_NS, Rig, command

from protocol import Topic, WrenchSample
from services.robot_server import CartesianPointKinematics, RobotServerConfig
from services.robot_server.server import VelocityShaper

MS = 1_000_000
Q0 = np.array([0.4, 0.0, 0.3])
V = 0.25  # m/s, the UR5 profile's max tool speed


def _cfg(**kw: object) -> RobotServerConfig:
    base: dict[str, object] = dict(period_ms=8.0, T_R_s=0.1, max_accel_m_s2=2.0,
                                   stop_decel_m_s2=4.0, max_tool_speed_m_s=V)
    base.update(kw)
    return RobotServerConfig(**base)  # type: ignore[arg-type]


def _spring(z_surface: float, k: float):  # type: ignore[no-untyped-def]
    def force(p: np.ndarray) -> np.ndarray:
        return np.array([0.0, 0.0, max(0.0, k * (z_surface - p[2]))])
    return force


def _stream(rig: Rig, twist: tuple[float, ...], t0: int, t1: int, period: int,
            seq0: int = 0, accel: float = 2.0) -> int:
    seq = seq0
    for t in range(t0, t1, period):
        rig.at(t, Topic.COMMAND, command(seq, t, twist, accel=accel))
        seq += 1
    return seq


def _z_at(rig: Rig, t_ns: int) -> float:
    return float(dict(rig.positions)[t_ns][2])


@pytest.mark.parametrize("period_ms,T_R", [(8.0, 0.1), (1.0, 0.0075), (8.0, 0.0)])
def test_protective_stop_travels_v2_over_2a_from_its_tick(period_ms: float, T_R: float) -> None:
    """Full speed into a stiff spring: from the stop tick the tool travels exactly
    v^2/(2 a_stop); from the first over-limit step at most one more tick at v."""
    k, limit, a_stop = 2e4, 50.0, 4.0
    period = round(period_ms * MS)
    z_surface = Q0[2] - 0.45  # reached after ~1.8 s at 0.25 m/s: the lag has settled
    rig = Rig(_cfg(period_ms=period_ms, T_R_s=T_R, stop_decel_m_s2=a_stop),
              CartesianPointKinematics(), Q0, force_fn=_spring(z_surface, k))
    _stream(rig, (0, 0, -V, 0, 0, 0), 0, 2600 * MS, period)
    rig.run_until(2600 * MS)
    (t_stop, _), = rig.events("protective_stop")
    assert 1500 * MS < t_stop < 2000 * MS
    travel = _z_at(rig, t_stop) - rig.positions[-1][1][2]
    assert travel == pytest.approx(V * V / (2 * a_stop), rel=1e-6)
    over = [t for t, p in rig.positions if k * (z_surface - p[2]) > limit]
    z_over = _z_at(rig, over[0])
    assert z_over - rig.positions[-1][1][2] <= V * V / (2 * a_stop) + V * period / 1e9 + 1e-9
    # Braked in v/a (rounded up to whole ticks), then at rest and stopped for good.
    qd = [(t, float(q[2])) for t, q in rig.joint_targets() if t >= t_stop]
    moving = [t for t, v in qd if v != 0.0]
    assert moving[-1] - t_stop < V / a_stop * 1e9 + period
    assert {s.mode for s in rig.states() if s.measured_ns > t_stop} == {"protective_stop"}
    assert rig.core.shaper.at_rest


def test_the_stop_decelerates_at_a_stop_not_through_the_lag() -> None:
    """Per tick, the joint speed drops by exactly a_stop*dt while braking (the lag's
    exponential tail, which the old stop went through, would drop by less at first)."""
    rig = Rig(_cfg(), CartesianPointKinematics(), Q0, force_fn=_spring(Q0[2] - 0.45, 2e4))
    _stream(rig, (0, 0, -V, 0, 0, 0), 0, 2400 * MS, 8 * MS)
    rig.run_until(2400 * MS)
    (t_stop, _), = rig.events("protective_stop")
    vz = [-float(q[2]) for t, q in rig.joint_targets() if t >= t_stop]
    moving = [v for v in vz if v != 0.0]
    assert len(moving) == int(V / (4.0 * 0.008)) + 1  # 0.25 m/s at 32 mm/s per tick
    drops = -np.diff(moving)
    full = drops[:-1]  # the last tick comes to rest inside the tick
    np.testing.assert_allclose(full, 4.0 * 0.008, rtol=1e-6)
    assert all(v == 0.0 for v in vz[len(moving):])
    assert vz[0] == pytest.approx(V - 0.5 * 4.0 * 0.008, rel=1e-5)  # mean of the first tick


def test_watchdog_stop_brakes_the_same_and_resumes_without_a_jump() -> None:
    a_stop = 1.5
    rig = Rig(_cfg(stop_decel_m_s2=a_stop), CartesianPointKinematics(), Q0)
    seq = 0
    for t in range(0, 1600 * MS, 8 * MS):
        rig.at(t, Topic.COMMAND, command(seq, t, (V, 0, 0, 0, 0, 0), accel=2.0,
                                         watchdog_ns=50 * MS))
        seq += 1
    # Silence, then a command again while the stop is still braking.
    t_resume = 1600 * MS + 50 * MS + 80 * MS
    rig.at(t_resume, Topic.COMMAND, command(seq, t_resume, (V, 0, 0, 0, 0, 0), accel=2.0,
                                            watchdog_ns=50 * MS))
    rig.run_until(t_resume + 16 * MS)
    (t_stop, _), = rig.events("watchdog_stop")
    assert rig.events("running")
    vx = sorted((t, float(q[0])) for t, q in rig.joint_targets())
    braking = [v for t, v in vx if t_stop <= t < t_resume]
    np.testing.assert_allclose(-np.diff(braking), a_stop * 0.008, rtol=1e-9)
    after = [v for t, v in vx if t >= t_resume]
    # Resumes from the braked velocity through the lag: no step back up to V.
    assert abs(after[0] - braking[-1]) < 2.0 * 0.008 + 1e-9


def test_watchdog_stop_distance_is_v2_over_2a() -> None:
    a_stop = 4.0
    rig = Rig(_cfg(stop_decel_m_s2=a_stop), CartesianPointKinematics(), Q0)
    seq = 0
    for t in range(0, 1600 * MS, 8 * MS):
        rig.at(t, Topic.COMMAND, command(seq, t, (V, 0, 0, 0, 0, 0), accel=2.0,
                                         watchdog_ns=50 * MS))
        seq += 1
    rig.run_until(2200 * MS)
    (t_stop, _), = rig.events("watchdog_stop")
    travel = rig.positions[-1][1][0] - float(dict(rig.positions)[t_stop][0])
    assert travel == pytest.approx(V * V / (2 * a_stop), rel=1e-6)


def test_brake_is_exact_for_rotation_and_ends_at_rest() -> None:
    sh = VelocityShaper(0.0)
    sh.tracked = np.array([0.1, 0.0, 0.0, 0.0, 0.0, 0.5])
    sh.step(sh.tracked.copy(), 1.0, 0.001)
    dist = np.zeros(6)
    for _ in range(1000):
        dist += sh.brake(2.0, 0.001) * 0.001
    assert sh.at_rest
    assert dist[0] == pytest.approx(0.1 ** 2 / 4.0, rel=1e-12)
    assert dist[5] == pytest.approx(0.5 ** 2 / 4.0, rel=1e-12)


def _sample(seq: int, t: int, fz: float) -> WrenchSample:
    return WrenchSample(seq=seq, stamp_ns=t, source="ft_sensor", sample_ns=t,
                        force_N=(0.0, 0.0, fz), torque_Nm=(0.0, 0.0, 0.0))


def test_force_limit_source_sensor_watches_the_wrench_samples() -> None:
    # The true contact force is far over the limit, the sensor reads below it: no stop.
    cfg = _cfg(T_R_s=0.0, force_limit_source="sensor", force_limit_N=50.0)
    rig = Rig(cfg, CartesianPointKinematics(), Q0, force_fn=lambda p: np.array([0, 0, 80.0]))
    _stream(rig, (0, 0, 0, 0, 0, 0), 0, 200 * MS, 8 * MS)
    for i, t in enumerate(range(0, 100 * MS, 4 * MS)):
        rig.at(t, Topic.WRENCH, _sample(i, t, -20.0))
    rig.at(100 * MS + STEP_NS, Topic.WRENCH, _sample(100, 100 * MS, -60.0))
    rig.run_until(200 * MS)
    (t_stop, _), = rig.events("protective_stop")
    assert 100 * MS < t_stop <= 100 * MS + STEP_NS + 8 * MS
    # And the default (contact) trips on the true force at once.
    rig2 = Rig(_cfg(T_R_s=0.0), CartesianPointKinematics(), Q0,
               force_fn=lambda p: np.array([0, 0, 80.0]))
    rig2.run_until(20 * MS)
    assert rig2.events("protective_stop")[0][0] == 0


def test_force_limit_source_is_validated() -> None:
    with pytest.raises(ValueError, match="force_limit_source"):
        RobotServerConfig(force_limit_source="joint_torque_magic")
    with pytest.raises(ValueError, match="reenable_force_margin_N"):
        RobotServerConfig(reenable_force_margin_N=-1.0)


def test_unlock_in_a_jittering_contact_does_not_trip_again_at_rest() -> None:
    """At rest in an over-limit contact the force reading jitters (PyBullet's per-step
    contact, sensor noise): the unlock threshold is the peak held at rest, so the
    unlocked robot at rest does not trip on the next reading; pushing on does."""
    rng = np.random.default_rng(5)
    spring = _spring(Q0[2] - 0.01, 2e4)

    def jittery(p: np.ndarray) -> np.ndarray:
        return spring(p) + np.array([0.0, 0.0, rng.uniform(-0.1, 0.1)])

    rig = Rig(_cfg(T_R_s=0.0, unlock_min_delay_s=0.3), CartesianPointKinematics(), Q0,
              force_fn=jittery)
    seq = _stream(rig, (0, 0, -0.05, 0, 0, 0), 0, 400 * MS, 8 * MS)
    seq = _stream(rig, (0, 0, 0, 0, 0, 0), 400 * MS, 1000 * MS, 8 * MS, seq0=seq)
    rig.unlock_at(800 * MS)
    rig.run_until(1000 * MS)
    kinds = [k for _, k in rig.events() if k in ("protective_stop", "unlocked")]
    assert kinds == ["protective_stop", "unlocked"]
    assert rig.core.mode == "running"
    _stream(rig, (0, 0, -0.01, 0, 0, 0), 1000 * MS, 1200 * MS, 8 * MS, seq0=seq)
    rig.run_until(1200 * MS)
    kinds = [k for _, k in rig.events() if k in ("protective_stop", "unlocked")]
    assert kinds == ["protective_stop", "unlocked", "protective_stop"]
