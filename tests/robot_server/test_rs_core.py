"""RobotServerCore: motion pipeline, safety, rejection, latency, lockstep, determinism."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from rs_rig import STEP_NS, Rig, command

from protocol import RobotState, Topic, VelocityCommand, WrenchSample
from services.links import LinkConfig
from services.models import robot_model
from services.robot_server import (
    CartesianPointKinematics,
    PinocchioKinematics,
    RobotServerConfig,
    RobotServerCore,
    WorkspaceBox,
)
from services.robot_server.server import rotation_error

MS = 1_000_000
PERIOD = 8 * MS
Q0 = np.array([0.4, 0.0, 0.3])


def _cfg(**kw: object) -> RobotServerConfig:
    base: dict[str, object] = dict(period_ms=8.0, T_R_s=0.0, max_accel_m_s2=1000.0,
                                   max_tool_speed_m_s=0.25)
    base.update(kw)
    return RobotServerConfig(**base)  # type: ignore[arg-type]


def _rig(cfg: RobotServerConfig, **kw: object) -> Rig:
    return Rig(cfg, CartesianPointKinematics(), Q0, **kw)  # type: ignore[arg-type]


def _vx_at_ticks(rig: Rig) -> dict[int, float]:
    return {t: float(q[0]) for t, q in rig.joint_targets()}


def _hold(rig: Rig, twist: tuple[float, ...], t0: int, t1: int, every: int = 8 * MS,
          seq0: int = 0, **kw: object) -> int:
    """Schedule a stream of commands from t0 to t1; returns the next free seq."""
    seq = seq0
    for t in range(t0, t1, every):
        rig.at(t, Topic.COMMAND, command(seq, t, twist, **kw))  # type: ignore[arg-type]
        seq += 1
    return seq


def test_config_validation() -> None:
    with pytest.raises(ValueError, match="period_ms"):
        RobotServerConfig(period_ms=0.0)
    with pytest.raises(ValueError, match="T_R_s"):
        RobotServerConfig(T_R_s=-1.0)
    with pytest.raises(ValueError, match="reject_speed_factor"):
        RobotServerConfig(reject_speed_factor=0.5)
    with pytest.raises(ValueError, match="max_m"):
        WorkspaceBox(min_m=(0.0, 0.0, 0.0), max_m=(1.0, -1.0, 1.0))
    with pytest.raises(ValueError, match="period_ms"):
        RobotServerCore(RobotServerConfig(period_ms=2.5), CartesianPointKinematics(), MS,
                        np.random.default_rng(0))


def test_first_order_lag_step_response_is_exact_at_ticks() -> None:
    T_R = 0.05
    rig = _rig(_cfg(T_R_s=T_R))
    u = 0.1
    _hold(rig, (u, 0, 0, 0, 0, 0), 0, 400 * MS)
    rig.run_until(400 * MS)
    dt = PERIOD / 1e9
    a = math.exp(-dt / T_R)
    vx = _vx_at_ticks(rig)
    assert vx[0] == 0.0  # the command is delivered 1 physics step after t = 0
    t_on = PERIOD
    for j in range(40):
        expected_mean = u * (1.0 - (T_R / dt) * (1.0 - a) * a**j)
        assert vx[t_on + j * PERIOD] == pytest.approx(expected_mean, rel=1e-12, abs=1e-15)
        assert rig.core.shaper.lag_state[0] <= u
    # Positions at ticks equal the continuous response x(t) = u (t - T_R (1 - e^{-t/T_R})).
    pos = dict(rig.positions)
    x0 = pos[t_on][0]
    for j in (1, 5, 20, 40):
        t = j * dt
        assert pos[t_on + j * PERIOD][0] - x0 == pytest.approx(
            u * (t - T_R * (1.0 - math.exp(-t / T_R))), rel=1e-9)


def test_acceleration_limit_ramps_and_caps() -> None:
    rig = _rig(_cfg(max_accel_m_s2=2.0))
    _hold(rig, (0.1, 0, 0, 0, 0, 0), 0, 300 * MS, accel=0.5)
    rig.run_until(300 * MS)
    vx = _vx_at_ticks(rig)
    for j in range(30):
        assert vx[PERIOD + j * PERIOD] == pytest.approx(min(0.5 * 0.008 * (j + 1), 0.1), abs=1e-12)
    # A command asking more than the cap gets the cap (2 m/s^2).
    rig = _rig(_cfg(max_accel_m_s2=2.0))
    _hold(rig, (0.1, 0, 0, 0, 0, 0), 0, 100 * MS, accel=1000.0)
    rig.run_until(100 * MS)
    vx = _vx_at_ticks(rig)
    assert [vx[PERIOD * (j + 1)] for j in range(3)] == pytest.approx([0.016, 0.032, 0.048])


def test_acceleration_limit_keeps_direction() -> None:
    rig = _rig(_cfg(max_accel_m_s2=1.0))
    _hold(rig, (0.1, -0.2, 0.05, 0, 0, 0), 0, 100 * MS, accel=1.0)
    rig.run_until(100 * MS)
    d = np.array([0.1, -0.2, 0.05]) / np.linalg.norm([0.1, -0.2, 0.05])
    for t, q in rig.joint_targets():
        if t >= PERIOD and np.linalg.norm(q) < 0.2:
            np.testing.assert_allclose(q / np.linalg.norm(q), d, atol=1e-12)
            assert np.linalg.norm(q) == pytest.approx(1.0 * 0.008 * (t // PERIOD), rel=1e-12)


def test_watchdog_stop_within_one_period_then_decelerates_at_the_limit() -> None:
    for T_R in (0.0, 0.05):
        rig = _rig(_cfg(T_R_s=T_R, stop_decel_m_s2=1.5))
        last = 0
        for seq, t in enumerate(range(0, 200 * MS, 8 * MS)):
            rig.at(t, Topic.COMMAND, command(seq, t, (0.2, 0, 0, 0, 0, 0), watchdog_ns=50 * MS))
            last = t
        rig.run_until(700 * MS)
        deadline = last + STEP_NS + 50 * MS  # delivered one physics step after sending
        stops = rig.events("watchdog_stop")
        assert len(stops) == 1
        t_stop = stops[0][0]
        assert deadline <= t_stop < deadline + PERIOD
        vx = sorted(_vx_at_ticks(rig).items())
        after = [v for t, v in vx if t >= t_stop]
        drops = -np.diff([v for t, v in vx if t >= t_stop - PERIOD])
        assert np.all(drops <= 1.5 * 0.008 + 1e-12)
        if T_R == 0.0:
            # The joints get the mean of the braking ramp over each tick: half a
            # tick's change on the first, a full one on the next.
            assert drops[0] == pytest.approx(0.5 * 1.5 * 0.008, rel=1e-9)
            np.testing.assert_allclose(drops[1:5], 1.5 * 0.008, rtol=1e-9)
        assert after[-1] == 0.0
        modes = {s.mode for s in rig.states() if s.measured_ns > t_stop}
        assert modes == {"watchdog_stop"}


def test_watchdog_resumes_on_a_new_valid_command_and_startup_grace() -> None:
    rig = _rig(_cfg(default_watchdog_ms=100.0))
    rig.at(300 * MS, Topic.COMMAND, command(0, 300 * MS, (0.05, 0, 0, 0, 0, 0)))
    rig.run_until(340 * MS)
    (t_stop, _), = rig.events("watchdog_stop")
    assert 100 * MS <= t_stop < 100 * MS + PERIOD
    assert rig.events("running")
    assert _vx_at_ticks(rig)[304 * MS] == pytest.approx(0.05)


def _spring(z_surface: float, k: float):  # type: ignore[no-untyped-def]
    def force(p: np.ndarray) -> np.ndarray:
        return np.array([0.0, 0.0, max(0.0, k * (z_surface - p[2]))])
    return force


def test_protective_stop_on_force_stays_until_unlocked() -> None:
    k, limit = 2e4, 50.0
    cfg = _cfg(force_limit_N=limit, stop_decel_m_s2=5.0, unlock_min_delay_s=0.2)
    rig = _rig(cfg, force_fn=_spring(0.298, k))
    seq = _hold(rig, (0, 0, -0.02, 0, 0, 0), 0, 600 * MS)
    rig.run_until(600 * MS)
    stops = rig.events("protective_stop")
    assert len(stops) == 1
    over = [t for t, p in rig.positions if k * (0.298 - p[2]) > limit]
    assert over[0] <= stops[0][0] < over[0] + PERIOD
    # Still commanded down, but stopped: no motion after deceleration.
    vz = sorted(_vx_items(rig, 2))
    assert all(v == 0.0 for t, v in vz if t > stops[0][0] + 50 * MS)
    assert {s.mode for s in rig.states() if s.measured_ns > stops[0][0]} == {"protective_stop"}
    # An unlock; the robot may then retreat.
    rig.unlock_at(800 * MS)
    _hold(rig, (0, 0, 0.02, 0, 0, 0), 600 * MS, 1100 * MS, seq0=seq)
    rig.run_until(1100 * MS)
    (t_re, _), = rig.events("unlocked")
    assert t_re == 800 * MS
    assert len(rig.events("protective_stop")) == 1
    assert rig.positions[-1][1][2] > 0.298  # backed off out of contact
    assert rig.core.mode == "running"


def test_unlock_in_contact_allows_backing_off_but_not_pushing_harder() -> None:
    k, limit = 2e4, 50.0
    rig = _rig(_cfg(force_limit_N=limit, unlock_min_delay_s=0.1), force_fn=_spring(0.298, k))
    seq = _hold(rig, (0, 0, -0.02, 0, 0, 0), 0, 300 * MS)
    seq = _hold(rig, (0, 0, 0, 0, 0, 0), 300 * MS, 500 * MS, seq0=seq)
    rig.unlock_at(450 * MS)
    _hold(rig, (0, 0, -0.01, 0, 0, 0), 500 * MS, 600 * MS, seq0=seq)
    rig.run_until(600 * MS)
    kinds = [k for _, k in rig.events() if k in ("protective_stop", "unlocked")]
    assert kinds == ["protective_stop", "unlocked", "protective_stop"]


def _vx_items(rig: Rig, axis: int) -> list[tuple[int, float]]:
    return [(t, float(q[axis])) for t, q in rig.joint_targets()]


def test_protective_stop_on_leaving_the_workspace_and_moving_back_in() -> None:
    box = WorkspaceBox(min_m=(-1.0, -1.0, 0.0), max_m=(0.45, 1.0, 1.0))
    rig = _rig(_cfg(workspace=box, unlock_min_delay_s=0.1, stop_decel_m_s2=10.0))
    seq = _hold(rig, (0.1, 0, 0, 0, 0, 0), 0, 800 * MS)
    rig.run_until(800 * MS)
    (t_stop, _), = rig.events("protective_stop")
    outside = [t for t, p in rig.positions if p[0] > 0.45]
    assert outside[0] <= t_stop < outside[0] + PERIOD
    x_stop = rig.positions[-1][1][0]
    assert 0.45 < x_stop < 0.46
    rig.unlock_at(900 * MS)
    _hold(rig, (-0.05, 0, 0, 0, 0, 0), 800 * MS, 1400 * MS, seq0=seq)
    rig.run_until(1400 * MS)
    assert [k for _, k in rig.events() if k != "rejected_message"][-1] == "unlocked"
    assert rig.positions[-1][1][0] < 0.45


@pytest.mark.parametrize("kind", ["nan", "inf", "over_limit", "out_of_order", "stale",
                                  "future", "neg_accel", "zero_watchdog", "short_twist",
                                  "latency_stale"])
def test_invalid_commands_never_change_the_motion(kind: str) -> None:
    link = LinkConfig(delay_ms=60.0) if kind == "latency_stale" else LinkConfig()
    cfg = _cfg(T_R_s=0.02, command_link=link)
    good = _rig(cfg)
    bad = _rig(cfg)
    for rig in (good, bad):
        _hold(rig, (0.05, 0, 0, 0, 0, 0), 0, 400 * MS, every=16 * MS, seq0=10, watchdog_ns=100 * MS)
    t = 100 * MS + 3
    base = command(5, t, (-0.1, 0.0, 0.0, 0.0, 0.0, 0.0))
    base = replace(base, seq=10_000, watchdog_ns=100 * MS)
    msg: VelocityCommand = {
        "nan": replace(base, twist=(math.nan, 0.0, 0.0, 0.0, 0.0, 0.0)),
        "inf": replace(base, twist=(0.0, 0.0, math.inf, 0.0, 0.0, 0.0)),
        "over_limit": replace(base, twist=(0.0, 0.6, 0.0, 0.0, 0.0, 0.0)),
        "out_of_order": replace(base, seq=12),
        "stale": replace(base, stamp_ns=t - 100 * MS),
        "future": replace(base, stamp_ns=t + 50 * MS),
        "neg_accel": replace(base, accel_m_s2=-1.0),
        "zero_watchdog": replace(base, watchdog_ns=0),
        "short_twist": replace(base, twist=(0.0, 0.0, 0.0)),
        "latency_stale": replace(base, watchdog_ns=50 * MS),
    }[kind]
    bad.at(t, Topic.COMMAND, msg)
    good.run_until(400 * MS)
    bad.run_until(400 * MS)
    assert [(t, q.tolist()) for t, q in good.joint_targets()] == \
        [(t, q.tolist()) for t, q in bad.joint_targets()]
    assert bad.core.rejected[Topic.COMMAND.value] == 1
    assert sum(bad.core.reject_reasons.values()) == 1
    assert len(bad.events("rejected_message")) == 1
    assert good.core.rejected[Topic.COMMAND.value] == 0


@st.composite
def _invalid(draw: st.DrawFn, t: int, last_valid_seq: int) -> VelocityCommand:
    base = command(draw(st.integers(0, 10**6)), t, (0.0, 0.0, -0.01, 0.0, 0.0, 0.0))
    kind = draw(st.sampled_from(["nonfinite", "over", "old_seq", "stale", "future", "accel"]))
    if kind == "nonfinite":
        i = draw(st.integers(0, 5))
        tw = [0.0] * 6
        tw[i] = draw(st.sampled_from([math.nan, math.inf, -math.inf]))
        return replace(base, twist=tuple(tw))
    if kind == "over":
        v = draw(st.floats(0.5001, 100.0))
        return replace(base, twist=(0.0, 0.0, v, 0.0, 0.0, 0.0))
    if kind == "old_seq":
        return replace(base, seq=draw(st.integers(0, last_valid_seq)))
    if kind == "stale":
        return replace(base, stamp_ns=t - base.watchdog_ns - draw(st.integers(0, 10**9)))
    if kind == "future":
        return replace(base, stamp_ns=t + PERIOD + draw(st.integers(1, 10**12)))
    return replace(base, accel_m_s2=draw(st.sampled_from([-1.0, math.nan, math.inf])))


@settings(max_examples=25, deadline=None, derandomize=True)
@given(st.data())
def test_property_no_invalid_command_changes_the_commanded_velocity(data: st.DataObject) -> None:
    cfg = _cfg(T_R_s=0.03, max_accel_m_s2=3.0)
    good, bad = _rig(cfg), _rig(cfg)
    seq = 0
    times = list(range(0, 240 * MS, 16 * MS))
    twists = [data.draw(st.tuples(*[st.floats(-0.05, 0.05)] * 3)) for _ in times]
    for t, tw in zip(times, twists, strict=True):
        for rig in (good, bad):
            rig.at(t, Topic.COMMAND, command(seq, t, (*tw, 0.0, 0.0, 0.0), accel=2.0))
        if seq > 0 and data.draw(st.booleans()):
            # Sent 2 physics steps later, after the valid one was delivered.
            bad.at(t + 2 * STEP_NS, Topic.COMMAND, data.draw(_invalid(t + 2 * STEP_NS, seq)))
        seq += 1
    good.run_until(260 * MS)
    bad.run_until(260 * MS)
    assert [(t, q.tolist()) for t, q in good.joint_targets()] == \
        [(t, q.tolist()) for t, q in bad.joint_targets()]
    assert [s.commanded_twist for s in good.states()] == [s.commanded_twist for s in bad.states()]


def test_over_limit_within_the_hard_cap_is_clamped() -> None:
    rig = _rig(_cfg(max_tool_speed_m_s=0.25, reject_speed_factor=2.0))
    _hold(rig, (0.3, 0.4, 0, 0, 0, 0), 0, 50 * MS)  # |v| = 0.5: exactly the hard cap
    rig.run_until(50 * MS)
    np.testing.assert_allclose(rig.joint_targets()[-1][1], [0.15, 0.2, 0.0])
    assert rig.core.clamped > 0 and rig.core.rejected[Topic.COMMAND.value] == 0


def test_command_latency_is_applied() -> None:
    for delay_ms, first_tick in ((0.0, PERIOD), (20.0, 3 * PERIOD), (3.0, PERIOD)):
        rig = _rig(_cfg(command_link=LinkConfig(delay_ms=delay_ms)))
        rig.at(0, Topic.COMMAND, command(0, 0, (0.05, 0, 0, 0, 0, 0)))
        rig.run_until(60 * MS)
        moving = [t for t, q in rig.joint_targets() if q[0] != 0.0]
        assert moving[0] == first_tick
        assert rig.core.command_link.latencies_ns() == [max(round(delay_ms * MS), STEP_NS)]


def test_state_link_delays_robot_state() -> None:
    rig = _rig(_cfg(state_link=LinkConfig(delay_ms=5.0)))
    rig.run_until(40 * MS)
    states = [(t, o.message) for t, o in rig.outputs if isinstance(o.message, RobotState)]
    assert [t for t, _ in states] == [5 * MS, 13 * MS, 21 * MS, 29 * MS, 37 * MS]
    assert [s.measured_ns for _, s in states] == [0, 8 * MS, 16 * MS, 24 * MS, 32 * MS]
    assert [s.seq for _, s in states] == [0, 1, 2, 3, 4]
    assert all(s.stamp_ns == t for t, s in states)


def test_awaiting_reply_to() -> None:
    core = RobotServerCore(_cfg(), CartesianPointKinematics(), MS, np.random.default_rng(0))
    core.start(0)
    assert core.awaiting_reply_to() is None

    def sample(seq: int) -> WrenchSample:
        return WrenchSample(seq=seq, stamp_ns=seq * MS, source="ft_sensor", sample_ns=seq * MS,
                            force_N=(0.0, 0.0, 0.0), torque_Nm=(0.0, 0.0, 0.0))

    core.on_message(Topic.WRENCH, sample(0), 0)
    assert core.awaiting_reply_to() == 0
    core.on_message(Topic.COMMAND, command(0, 0, (0.0,) * 6, in_reply_to=0), 0)
    assert core.awaiting_reply_to() is None
    core.on_message(Topic.WRENCH, sample(1), MS)
    core.on_message(Topic.WRENCH, sample(2), 2 * MS)
    assert core.awaiting_reply_to() == 2
    core.on_message(Topic.COMMAND, command(1, MS, (0.0,) * 6, in_reply_to=1), 2 * MS)
    assert core.awaiting_reply_to() == 2
    # An invalid answer is still an answer: a lockstep round must not stall on it.
    nan = replace(command(2, 2 * MS, (0.0,) * 6, in_reply_to=2), twist=(math.nan,) * 6)
    core.on_message(Topic.COMMAND, nan, 2 * MS)
    assert core.awaiting_reply_to() is None
    assert core.rejected[Topic.COMMAND.value] == 1


def _jittery(seed: int) -> list[tuple[int, str, object]]:
    link = LinkConfig(delay_ms=4.0, jitter_distribution="uniform", jitter_ms=3.0, in_order=False)
    rig = _rig(_cfg(T_R_s=0.02, command_link=link, state_link=link), seed=seed)
    _hold(rig, (0.02, -0.01, 0.0, 0, 0, 0), 0, 300 * MS, every=4 * MS)
    rig.run_until(300 * MS)
    return [(t, o.topic.value, o.message) for t, o in rig.outputs]


def test_determinism() -> None:
    a, b, c = _jittery(1), _jittery(1), _jittery(2)
    assert a == b
    assert a != c


@pytest.mark.parametrize("name", ["ur5", "xmate7pro"])
def test_arm_slide_tracks_the_twist_and_holds_the_tool_orientation(name: str) -> None:
    model = robot_model(name)
    kin = PinocchioKinematics.from_model(model)
    home = np.array(model.home_q)
    _, quat_home = kin.fk(home)
    results = {}
    for gain in (0.0, 2.0):
        cfg = _cfg(T_R_s=0.02, max_accel_m_s2=1.0, orientation_hold_gain_per_s=gain,
                   period_ms=4.0)
        rig = Rig(cfg, kin, home)
        _hold(rig, (0.08, 0.04, 0, 0, 0, 0), 0, 1500 * MS, every=4 * MS, watchdog_ns=50 * MS)
        rig.run_until(200 * MS)
        # A disturbance tilts the tool (a wrist joint jumps by 0.02 rad) mid-slide.
        rig.q[-2] += 0.02
        tilt = float(np.linalg.norm(rotation_error(quat_home, kin.fk(rig.q)[1])))
        pos_a, _ = kin.fk(rig.q)
        rig.run_until(1500 * MS)
        pos_b, quat_end = kin.fk(rig.q)
        results[gain] = (float(np.linalg.norm(rotation_error(quat_home, quat_end))), pos_b - pos_a)
        assert rig.core.joint_limited_ticks == 0
        assert not rig.events("protective_stop") and not rig.events("watchdog_stop")
    assert tilt > 0.015
    drift_free, disp_free = results[0.0]
    drift_held, disp_held = results[2.0]
    # 1.3 s at (0.08, 0.04) m/s: the TCP path stays straight with or without the correction.
    for disp in (disp_free, disp_held):
        assert disp[0] == pytest.approx(0.104, rel=2e-3)
        assert disp[1] == pytest.approx(0.052, rel=2e-3)
        assert abs(disp[2]) < 1e-4
    # Pure velocity control keeps the tilt; the hold decays it like exp(-2/s * t).
    assert drift_free > 0.9 * tilt
    assert drift_held < 0.15 * tilt
