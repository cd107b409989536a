"""A protective stop stays a stop until someone unlocks it (issue 24).

The unlock rule on the real profiles (UR5: 5 s, UR's dashboard server; Xmate7Pro: 10 s,
an assumption from ROKAE's SDK example), the zero-twist stream that no longer releases
anything, the pure decision, and the scenario's operator.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from rs_rig import Rig, command

from protocol import Event, Topic
from services.config.scenario import load_scenario
from services.robot_server import CartesianPointKinematics, RobotServerConfig
from services.robot_server.config import OperatorConfig

MS = 1_000_000
S = 1_000_000_000
Q0 = np.array([0.4, 0.0, 0.3])
Z_SURFACE = 0.298
K = 2e4


def _spring(p: np.ndarray) -> np.ndarray:
    return np.array([0.0, 0.0, max(0.0, K * (Z_SURFACE - p[2]))])


def _profile(scenario: str) -> RobotServerConfig:
    """The scenario's robot server config, without lag or orientation hold: the
    point plant of the rig, the profile's period, limit and unlock delay."""
    return replace(load_scenario(scenario).robot.server, T_R_s=0.0)


def _stream(rig: Rig, twist: tuple[float, ...], t0: int, t1: int, every: int,
            seq0: int = 0) -> int:
    seq = seq0
    for t in range(t0, t1, every):
        rig.at(t, Topic.COMMAND, command(seq, t, twist, accel=2.0))
        seq += 1
    return seq


def _dive_and_stop(rig: Rig, every: int) -> tuple[int, int]:
    """Drive into the spring until the force limit stops the robot; (stop time, next seq)."""
    seq = _stream(rig, (0, 0, -0.02, 0, 0, 0), 0, 500 * MS, every)
    rig.run_until(500 * MS)
    (t_stop, _), = rig.events("protective_stop")
    return t_stop, seq


def _event(rig: Rig, kind: str) -> list[Event]:
    return [o.message for _, o in rig.outputs
            if isinstance(o.message, Event) and o.message.kind == kind]


@pytest.mark.parametrize("scenario,early_s,late_s,minimum_s", [
    ("default", 2.0, 6.0, 5.0),  # UR5: 5 s (UR's dashboard server)
    ("group3_flat", 6.0, 10.5, 10.0),  # Xmate7Pro: 10 s (assumption, xCore SDK example)
])
def test_unlock_is_refused_before_the_profile_delay_and_accepted_after(
        scenario: str, early_s: float, late_s: float, minimum_s: float) -> None:
    cfg = _profile(scenario)
    assert cfg.unlock_min_delay_s == minimum_s
    every = round(cfg.period_ms * MS)
    rig = Rig(cfg, CartesianPointKinematics(), Q0, force_fn=_spring)
    # Before any stop: refused, nothing changes.
    rig.unlock_at(100 * MS)
    t_stop, seq = _dive_and_stop(rig, every)
    rig.unlock_at(t_stop + round(early_s * S))
    rig.unlock_at(t_stop + round(late_s * S))
    # The controller keeps commanding: down while stopped, up from late_s on.
    seq = _stream(rig, (0, 0, -0.02, 0, 0, 0), 500 * MS, t_stop + round(late_s * S), every,
                  seq0=seq)
    t_end = t_stop + round((late_s + 0.5) * S)
    _stream(rig, (0, 0, 0.02, 0, 0, 0), t_stop + round(late_s * S), t_end, every, seq0=seq)
    rig.run_until(t_end)
    (t0, r0), (t1, r1), (t2, r2) = rig.replies
    assert t0 == 100 * MS
    assert (r0.accepted, r0.reason) == (False, "not in protective stop (mode running)")
    assert (r1.accepted, r1.reason) == (
        False, f"refused: {early_s:.1f} s since the stop, the minimum is {minimum_s:.1f} s")
    assert r2.accepted and r2.reason == f"unlocked {late_s:.3f} s after the stop"
    assert [r.seq for r in (r0, r1, r2)] == [0, 1, 2]
    assert (r1.stamp_ns, r2.stamp_ns) == (t1, t2)
    refused = _event(rig, "unlock_refused")
    assert [e.detail for e in refused] == [f"request: {r0.reason}", f"request: {r1.reason}"]
    assert refused[1].values["since_stop_s"] == pytest.approx(early_s)
    (unlocked,) = _event(rig, "unlocked")
    assert unlocked.stamp_ns == t2 and unlocked.values["since_stop_s"] == pytest.approx(late_s)
    # Stopped to the unlock, then running: the retreat lifts the tool out of contact.
    modes = [(s.measured_ns, s.mode) for s in rig.states() if s.measured_ns > t_stop]
    assert {m for t, m in modes if t < t2} == {"protective_stop"}
    assert {m for t, m in modes if t > t2 + every} == {"running"}
    assert len(rig.events("protective_stop")) == 1
    assert rig.positions[-1][1][2] > Z_SURFACE


def test_zero_twists_for_10_s_while_stopped_do_not_release_the_stop() -> None:
    """The old re-enable gesture (zero twists held at rest) is gone: a controller that
    answers a stop with zeros, as the built-in laws do, leaves the robot stopped."""
    cfg = _profile("default")
    every = round(cfg.period_ms * MS)
    rig = Rig(cfg, CartesianPointKinematics(), Q0, force_fn=_spring)
    t_stop, seq = _dive_and_stop(rig, every)
    t_end = 500 * MS + 10 * S
    _stream(rig, (0, 0, 0, 0, 0, 0), 500 * MS, t_end, every, seq0=seq)
    rig.run_until(t_end)
    assert rig.core.mode == "protective_stop"
    kinds = {k for _, k in rig.events()} - {"rejected_message"}
    assert kinds == {"protective_stop"}
    assert {s.mode for s in rig.states() if s.measured_ns > t_stop} == {"protective_stop"}
    assert not any(np.any(q) for t, q in rig.joint_targets() if t > t_stop + 100 * MS)
    # Every zero command was valid, counted as ignored, and kept the watchdog fed.
    assert rig.core.ignored_while_stopped >= 10 * S // every
    assert not rig.events("watchdog_stop")


def test_unlock_decision_is_pure_and_refuses_while_braking() -> None:
    cfg = RobotServerConfig(period_ms=8.0, T_R_s=0.0, stop_decel_m_s2=0.5,
                            unlock_min_delay_s=0.0)
    rig = Rig(cfg, CartesianPointKinematics(), Q0, force_fn=_spring)
    _stream(rig, (0, 0, -0.05, 0, 0, 0), 0, 600 * MS, 8 * MS)
    rig.run_until(112 * MS)  # 2 mm gap + 2.5 mm to 50 N at 0.05 m/s: the stop's tick
    (t_stop, _), = rig.events("protective_stop")
    rig.run_until(t_stop + 8 * MS)  # at 0.5 m/s^2 the robot brakes for 100 ms
    core = rig.core
    before = (core.mode, core.unlock_requests, len(rig.outputs))
    assert core.unlock_decision(t_stop + 8 * MS) == (False, "refused: the robot is still braking")
    assert core.unlock_decision(t_stop + 8 * MS) == (False, "refused: the robot is still braking")
    assert (core.mode, core.unlock_requests, len(rig.outputs)) == before
    rig.run_until(t_stop + 200 * MS)
    assert core.unlock_decision(t_stop + 200 * MS) == (True, "unlocked 0.200 s after the stop")
    assert core.mode == "protective_stop"  # deciding changed nothing


@pytest.mark.parametrize("after_s", [6.0, 2.0])
def test_the_scenario_operator_unlocks_after_each_stop(after_s: float) -> None:
    """The operator asks once per stop, at its instant; on the UR5 an operator at 2 s is
    refused (5 s minimum) and the robot stays stopped."""
    cfg = _profile("default")
    every = round(cfg.period_ms * MS)
    rig = Rig(cfg, CartesianPointKinematics(), Q0, force_fn=_spring,
              operator=OperatorConfig(unlock_after_s=after_s))
    t_stop, seq = _dive_and_stop(rig, every)
    t_end = t_stop + 9 * S
    _stream(rig, (0, 0, -0.02, 0, 0, 0), 500 * MS, t_end, every, seq0=seq)
    rig.run_until(t_end)
    stops = [t for t, _ in rig.events("protective_stop")]
    if after_s < cfg.unlock_min_delay_s:
        (refused,) = _event(rig, "unlock_refused")
        assert refused.stamp_ns == t_stop + round(after_s * S)
        assert refused.detail == "operator: refused: 2.0 s since the stop, the minimum is 5.0 s"
        assert stops == [t_stop] and rig.core.mode == "protective_stop"
        return
    # Unlocked exactly after_s after the stop; still driven down, it stops again, and the
    # operator unlocks that one too.
    unlocked = _event(rig, "unlocked")
    assert len(stops) >= 2
    assert [e.stamp_ns for e in unlocked] == [t + round(after_s * S) for t in stops
                                              if t + round(after_s * S) <= t_end]
    assert all(e.detail.startswith("operator: unlocked") for e in unlocked)


def test_operator_config_is_validated() -> None:
    for bad in (0.0, -1.0, float("nan"), 4000.0):
        with pytest.raises(ValueError, match="unlock_after_s"):
            OperatorConfig(unlock_after_s=bad)
    assert OperatorConfig().unlock_after_ns is None
    assert OperatorConfig(unlock_after_s=6).unlock_after_ns == 6 * S
    with pytest.raises(ValueError, match="unlock_min_delay_s"):
        RobotServerConfig(unlock_min_delay_s=-1.0)


def test_after_an_unlock_in_contact_the_threshold_follows_the_force_down() -> None:
    """Unlocked at ~58 N (limit 50 N): backing off lowers the threshold with the force
    (plus the 1 N margin), so pushing back in trips below the force held at the unlock,
    while the backing off itself, jitter and all, never does."""
    rng = np.random.default_rng(3)

    def jittery(p: np.ndarray) -> np.ndarray:
        return _spring(p) + np.array([0.0, 0.0, rng.uniform(-0.2, 0.2)])

    cfg = RobotServerConfig(period_ms=8.0, T_R_s=0.0, stop_decel_m_s2=4.0,
                            unlock_min_delay_s=0.2)
    rig = Rig(cfg, CartesianPointKinematics(), Q0, force_fn=jittery)
    seq = _stream(rig, (0, 0, -0.05, 0, 0, 0), 0, 400 * MS, 8 * MS)
    rig.unlock_at(400 * MS)
    seq = _stream(rig, (0, 0, 0.002, 0, 0, 0), 400 * MS, 1400 * MS, 8 * MS, seq0=seq)
    rig.run_until(1400 * MS)
    (unlocked,) = _event(rig, "unlocked")
    held = unlocked.values["trip_threshold_N"] - 1.0
    assert held > 55.0
    assert len(rig.events("protective_stop")) == 1  # backing off 2 mm/s: no trip
    f_now = K * (Z_SURFACE - rig.positions[-1][1][2])
    assert f_now < held - 10.0
    _stream(rig, (0, 0, -0.002, 0, 0, 0), 1400 * MS, 2400 * MS, 8 * MS, seq0=seq)
    rig.run_until(2400 * MS)
    first, second = _event(rig, "protective_stop")
    assert first.values["force_N"] > 50.0
    assert second.values["force_N"] < held - 5.0  # tripped on pushing back, below `held`
