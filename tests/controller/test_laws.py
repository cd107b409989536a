"""Control laws in a closed loop with Spring1DPlant (no noise), and their unit behaviour."""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from ctrl_loop import run_loop, sample_from, state_from

from protocol import RobotState, WrenchSample
from services.controller import Controller, ControlTask, make, register
from services.controller.core import ControllerConfig
from services.controller.ese import EseController
from services.controller.nvts import NvtsController
from services.controller.nvts_impc import NvtsImpcController
from services.plant.spring1d import Spring1DConfig, Spring1DPlant

CONFIGS = Path(__file__).resolve().parents[2] / "configs" / "controllers"
F_D = 10.0


def _load(name: str) -> ControllerConfig:
    return ControllerConfig.from_mapping(yaml.safe_load((CONFIGS / f"{name}.yaml").read_text()))


def _make(name: str, **task: Any) -> Controller:
    cfg = _load(name)
    return make(cfg.type, asdict(cfg.params), ControlTask(**task))


def _sample(seq: int, t_ns: int, f_p: float) -> WrenchSample:
    # Tool pointing down: a pressing force F_p reads -F_p on sensor z.
    return WrenchSample(seq=seq, stamp_ns=t_ns, source="ft_sensor", sample_ns=t_ns,
                        force_N=(0.0, 0.0, -f_p), torque_Nm=(0.0, 0.0, 0.0))


@pytest.mark.parametrize("k_e", [2e3, 5e3, 8e3])
@pytest.mark.parametrize("start_m", [0.001, 0.003])
def test_nvts_ur5_overshoots_at_contact_then_settles(k_e: float, start_m: float) -> None:
    ctrl = _make("nvts_ur5")
    r = run_loop(ctrl, duration_s=120.0, t_p_ms=50, k_e_N_per_m=k_e, T_R_s=0.05,
                 start_height_m=start_m)
    assert r.first_contact_s is not None and 1.0 < r.first_contact_s < 4.0
    assert 13.0 <= r.force_N.max() <= 18.0
    tail = r.window(110.0)
    assert np.max(np.abs(tail - F_D)) <= 0.05


@pytest.mark.parametrize("k_e", [2e3, 8e3])
def test_nvts_xmate_has_no_overshoot_and_creeps_to_fd(k_e: float) -> None:
    ctrl = _make("nvts_xmate7pro")
    r = run_loop(ctrl, duration_s=90.0, t_p_ms=4, k_e_N_per_m=k_e, T_R_s=0.01,
                 start_height_m=0.001)
    assert r.force_N.max() <= F_D + 0.1
    # Jumps to about kp/(1+kp)·F_d = 8 N at contact, then the 0.35 /s integral creeps up.
    assert 7.5 < r.window(1.0, 2.0).mean() < 8.8
    assert abs(r.window(80.0).mean() - F_D) < 0.05


def test_xmate_gains_with_integral_in_seconds_stick_at_8_newton() -> None:
    cfg = _load("nvts_xmate7pro")
    params = {**asdict(cfg.params), "integral_time_unit": "s"}
    r = run_loop(make("nvts", params), duration_s=30.0, t_p_ms=4, k_e_N_per_m=5e3,
                 T_R_s=0.01, start_height_m=0.001)
    assert abs(r.window(25.0).mean() - F_D * 4.0 / 5.0) < 0.1


def test_vts_settles_at_the_written_static_error() -> None:
    r = run_loop(_make("vts_ur5"), duration_s=100.0, t_p_ms=50, k_e_N_per_m=8e3,
                 start_height_m=0.0005)
    expected = F_D * 0.4 / 1.4
    assert np.max(np.abs(r.window(90.0) - expected)) < 0.01


@pytest.mark.parametrize("k_e", [1e3, 8e3, 2e4])
def test_ese_settles_to_fd(k_e: float) -> None:
    r = run_loop(_make("ese_ur5"), duration_s=60.0, t_p_ms=50, k_e_N_per_m=k_e,
                 start_height_m=0.002)
    assert np.max(np.abs(r.window(50.0) - F_D)) < 0.05


def test_ese_contact_overshoot_grows_with_stiffness() -> None:
    peaks = [run_loop(_make("ese_ur5"), duration_s=15.0, t_p_ms=50, k_e_N_per_m=k,
                      start_height_m=0.002).force_N.max() for k in (1e3, 8e3, 2e4)]
    assert peaks[0] < peaks[1] < peaks[2]
    assert peaks[0] > F_D


def _state(t_ns: int, z_m: float, vz_m_s: float) -> RobotState:
    return RobotState(seq=0, stamp_ns=t_ns, source="robot_server", measured_ns=t_ns,
                      mode="running", q_rad=(0.0, 0.0, z_m), qdot_rad_s=(0.0, 0.0, vz_m_s),
                      tool_position_m=(0.0, 0.0, z_m), tool_orientation_xyzw=(1.0, 0.0, 0.0, 0.0),
                      tool_twist=(0.0, 0.0, vz_m_s, 0.0, 0.0, 0.0), commanded_twist=(0.0,) * 6)


def test_ese_first_stiffness_estimate_is_a_switch_without_derivative_kick() -> None:
    """Before the first k̂_e, K̂_ef = K_p is a placeholder and x̂_d steps by F_d/k̂_e when
    the estimate arrives (10 mm at k_e 1e3). A backward difference across that step
    is no derivative of eq. 12's trajectory: it commanded ẋ_d ≈ -0.2 m/s and
    ẍ_d Δt ≈ -0.2 m/s at once. Like first contact, the derivatives restart there."""
    ctl = _make("ese_ur5")
    assert isinstance(ctl, EseController)
    dt_ns, v = 50_000_000, -0.7e-3
    z = [0.0, -0.035e-3, -0.07e-3, -0.105e-3, -0.14e-3]      # x_e = 0 at first contact
    forces = [0.6, 0.63, 0.67, 0.7, 0.74]                      # biased k̂ = F / (x_e - x)
    for i, (zi, fi) in enumerate(zip(z, forces, strict=True)):
        out = ctl.update(_sample(i + 1, (i + 1) * dt_ns, fi), _state((i + 1) * dt_ns, zi, v))
        assert out is not None
        if i == 3:   # deflection 0.105 mm >= min_deflection_m: the first estimate
            assert ctl.k_e_hat == pytest.approx(0.7 / 0.105e-3)
            assert ctl._xd_dot == 0.0 and ctl._xd_ddot == 0.0
            p = ctl.params
            x_d = ctl.x_d
            assert x_d is not None
            accel = (0.7 + p.B_p * (0.0 - v) + p.K_p * (x_d - zi)) / p.M_p
            assert out.normal_velocity_m_s == pytest.approx(v + accel * 0.05, abs=1e-12)
    # the next sample differentiates estimate to estimate again
    assert ctl._xd_dot != 0.0


def test_ese_first_estimate_restart_lowers_the_noise_free_contact_peak() -> None:
    """Noise-free 1-D loop, T_R 50 ms, start 2 mm: the contact peaks with the restart
    (10.37 / 14.48 / 19.60 N at k_e 1e3 / 8e3 / 2e4) are below those with the derivative
    taken across the placeholder step (11.51 / 16.60 / 22.06 N)."""
    peaks = [run_loop(_make("ese_ur5"), duration_s=15.0, t_p_ms=50, k_e_N_per_m=k,
                      start_height_m=0.002).force_N.max() for k in (1e3, 8e3, 2e4)]
    assert peaks == pytest.approx([10.37, 14.48, 19.60], abs=0.05)


def test_admittance_keeps_the_fixed_stiffness_static_error() -> None:
    k_e, h = 5e3, 0.002
    r = run_loop(_make("admittance_ur5"), duration_s=60.0, t_p_ms=50, k_e_N_per_m=k_e,
                 start_height_m=h)
    expected = (F_D - 300.0 * h) / (1.0 + 300.0 / k_e)
    assert np.max(np.abs(r.window(50.0) - expected)) < 0.01


def test_impc_damping_follows_a1_a3() -> None:
    cfg = _load("nvts_impc_xmate7pro")
    ctrl = make("nvts_impc", asdict(cfg.params))
    assert isinstance(ctrl, NvtsImpcController)
    rng = np.random.default_rng(12345)
    forces = F_D + rng.normal(0.0, 0.3, 400) + np.where(np.arange(400) > 200, 1.0, 0.0)
    seen_above = seen_below = 0
    for k, f in enumerate(forces):
        out = ctrl.update(_sample(k, k * 4_000_000, float(f)), None)
        assert out is not None
        b = ctrl.current_damping
        if k < 9:
            assert b == 300.0
            continue
        window = forces[k - 9:k + 1]
        impact = 10 * abs(window.mean() - F_D)
        assert ctrl.impact == pytest.approx(impact, rel=1e-9)
        if impact <= 1.5:
            assert b == 300.0
            seen_below += 1
        else:
            assert 280.0 <= b <= 380.0
            assert b == pytest.approx(np.tanh(impact / 7.5) * 100.0 + 280.0, rel=1e-12)
            seen_above += 1
    assert seen_above > 50 and seen_below > 50


def test_impc_in_closed_loop_keeps_b_bounded() -> None:
    ctrl = _make("nvts_impc_xmate7pro")
    assert isinstance(ctrl, NvtsImpcController)
    plant = Spring1DPlant(Spring1DConfig(k_e_N_per_m=5e3, T_R_s=0.01, start_height_m=0.001))
    bs = []
    for k in range(5000):
        if k % 4 == 0:
            out = ctrl.update(sample_from(plant, k), state_from(plant, k))
            assert out is not None
            bs.append(ctrl.current_damping)
            plant.set_joint_velocity_targets(np.array(out.twist[:3]))
        plant.step()
    b = np.array(bs)
    assert np.all((b == 300.0) | ((b >= 280.0) & (b <= 380.0)))
    assert np.any(b != 300.0)


@pytest.mark.parametrize("name", ["nvts_ur5", "nvts_impc_xmate7pro", "ese_ur5", "vts_ur5",
                                  "admittance_ur5", "nvts_ur5_safe"])
def test_same_samples_give_bit_identical_commands(name: str) -> None:
    rng = np.random.default_rng(7)
    forces = np.concatenate([np.zeros(20), 10.0 + rng.normal(0, 2.0, 200)])
    runs = []
    for _ in range(2):
        ctrl = _make(name)
        runs.append([ctrl.update(_sample(k, k * 50_000_000, float(f)), None)
                     for k, f in enumerate(forces)])
    assert runs[0] == runs[1]
    ctrl = _make(name)
    ctrl.update(_sample(0, 0, 1.0), None)
    ctrl.reset()
    assert [ctrl.update(_sample(k, k * 50_000_000, float(f)), None)
            for k, f in enumerate(forces)] == runs[0]


def test_duplicate_and_reordered_samples_do_not_integrate() -> None:
    a = _make("nvts_ur5")
    b = _make("nvts_ur5")
    assert isinstance(a, NvtsController) and isinstance(b, NvtsController)
    t = 50_000_000
    for k, f in enumerate([0.0, 2.0, 5.0]):
        assert a.update(_sample(k, k * t, f), None) == b.update(_sample(k, k * t, f), None)
    integral = a.integral
    # Duplicate, then one from the past, then a NaN sample: no answer, no state change.
    assert a.update(_sample(2, 2 * t, 5.0), None) is None
    assert a.update(_sample(9, 1 * t, 30.0), None) is None
    assert a.update(_sample(10, 3 * t, float("nan")), None) is None
    assert a.integral == integral and a.skipped_samples == 3
    assert a.update(_sample(3, 3 * t, 7.0), None) == b.update(_sample(3, 3 * t, 7.0), None)


def test_first_sample_neither_integrates_nor_differentiates() -> None:
    c = _make("nvts_ur5")
    assert isinstance(c, NvtsController)
    out = c.update(_sample(0, 123, 4.0), None)
    assert out is not None and c.integral == 0.0 and c.derivative == 0.0
    # eq. 24 with e_f = -6: ((0.4 + 1)(-6) + 10) / 15000
    assert out.normal_velocity_m_s == pytest.approx((1.4 * -6.0 + 10.0) / 15000.0)


def test_pressing_force_frame_and_tangential_motion_from_contact() -> None:
    c = _make("nvts_ur5", tangential_velocity_m_s=(0.005, 0.0, 0.0))
    free = c.update(_sample(0, 0, 0.0), None)
    assert free is not None and free.twist[:2] == (0.0, 0.0) and free.twist[2] < 0.0
    touch = c.update(_sample(1, 50_000_000, 3.0), None)
    assert touch is not None and touch.pressing_force_N == pytest.approx(3.0)
    assert touch.twist[0] == 0.005 and touch.twist[3:] == (0.0, 0.0, 0.0)
    lost = c.update(_sample(2, 100_000_000, 0.0), None)
    assert lost is not None and lost.twist[0] == 0.005  # latched after first contact
    # Another normal: surface normal +x, tool pointing along -x (pi/2 about y turns
    # tool z onto -base x): a press reads -F on sensor z again.
    q = (0.0, np.sin(-np.pi / 4), 0.0, np.cos(-np.pi / 4))
    c2 = _make("nvts_ur5", normal=(1.0, 0.0, 0.0), default_tool_orientation_xyzw=q)
    out = c2.update(_sample(0, 0, 4.0), None)
    assert out is not None and out.pressing_force_N == pytest.approx(4.0)
    assert out.twist[0] == pytest.approx(out.normal_velocity_m_s) and out.twist[2] == 0.0
    # e_f = -6 N: eq. 24 gives (1.4·(-6) + 10)/15000 > 0 on the first sample (moves off +x).
    assert out.twist[0] == pytest.approx(1.6 / 15000.0)


def test_safe_nvts_bounds_speed_and_does_not_wind_up_in_free_space() -> None:
    c = _make("nvts_ur5_safe")
    assert isinstance(c, NvtsController)
    for k in range(200):
        out = c.update(_sample(k, k * 50_000_000, 0.0), None)
        assert out is not None
    assert c.integral == 0.0
    fast = make("nvts", {**asdict(_load("nvts_xmate7pro_safe").params)})
    out = fast.update(_sample(0, 0, 0.0), None)
    assert out is not None and out.saturated and out.normal_velocity_m_s == -0.02
    # In contact the integral works and the loop still reaches F_d, with less overshoot.
    r = run_loop(_make("nvts_ur5_safe"), duration_s=120.0, t_p_ms=50, k_e_N_per_m=5e3,
                 start_height_m=0.003)
    paper = run_loop(_make("nvts_ur5"), duration_s=30.0, t_p_ms=50, k_e_N_per_m=5e3,
                     start_height_m=0.003)
    assert r.force_N.max() < paper.force_N.max()
    assert abs(r.window(110.0).mean() - F_D) < 0.05


def test_registry_rejects_duplicates_and_unknowns() -> None:
    with pytest.raises(ValueError, match="already registered"):
        register("nvts", lambda params, task: make("nvts", params, task))
    with pytest.raises(ValueError, match="unknown controller"):
        make("no_such_law", {})
    with pytest.raises(ValueError, match=r"^kq: not a parameter"):
        make("nvts", {"kq": 1.0, "kp": 1.0, "ki": 0.0, "kd": 0.0, "B_p": 1.0})
    with pytest.raises(ValueError, match=r"^B_p:"):
        make("nvts", {"kp": 1.0, "ki": 0.0, "kd": 0.0, "B_p": -1.0})
    with pytest.raises(ValueError, match=r"^integral_time_unit:"):
        make("nvts", {"kp": 1.0, "ki": 0.0, "kd": 0.0, "B_p": 1.0, "integral_time_unit": "h"})


def test_every_yaml_loads_and_states_its_units() -> None:
    files = sorted(CONFIGS.glob("*.yaml"))
    assert len(files) == 12
    for f in files:
        cfg = _load(f.stem)
        p = yaml.safe_load(f.read_text())["params"]  # what the file itself states
        assert p["velocity_unit"] == "m/s"
        assert p.get("max_normal_speed_m_s") is not None or "_safe" not in f.stem
        if cfg.type.startswith("nvts"):
            assert "integral_time_unit" in p and "derivative_time_unit" in p
            assert p["anti_windup"] is f.stem.endswith("_safe")
        make(cfg.type, p)
    assert _load("nvts_xmate7pro").params.integral_time_unit == "ms"
    assert _load("nvts_ur5").params.integral_time_unit == "s"
    assert _load("nvts_impc_xmate7pro").params.impact_time_unit == "sample"


def test_controller_config_names_the_bad_field() -> None:
    with pytest.raises(ValueError, match=r"^params\.ki: not a parameter of 'vts'"):
        ControllerConfig.from_mapping({"type": "vts", "params": {"ki": 1.0}})
    with pytest.raises(ValueError, match=r"^params\.kp:"):
        ControllerConfig.from_mapping({"type": "nvts", "params": {"kp": "high"}})
    with pytest.raises(ValueError, match=r"^tangential_velocity_m_s:"):
        ControllerConfig(tangential_velocity_m_s=(0.0, 0.0, 0.01))
    with pytest.raises(ValueError, match=r"^watchdog_ms:"):
        ControllerConfig(watchdog_ms=0.0)


@pytest.mark.parametrize("name", ["ese_ur5", "admittance_ur5"])
def test_position_laws_hold_until_the_first_robot_state(name: str) -> None:
    """ESE and admittance anchor on the first x they see: a sample before any robot
    state must not anchor them on the planned trajectory's x = 0 (the tool is at
    0.3 m), or the approach aims 0.3 m below the tool."""
    plant = Spring1DPlant(Spring1DConfig(step_ms=1, k_e_N_per_m=2e3, start_height_m=0.003))
    ctl = _make(name)
    held = ctl.update(_sample(0, 0, 0.0), None)
    assert held is not None and held.normal_velocity_m_s == 0.0
    assert held.twist == (0.0,) * 6
    reference = _make(name)
    state = state_from(plant, 0)
    # after the hold, the law starts from the state's position, as if the held
    # sample had not been there: the same command as a fresh law given that state
    a = ctl.update(_sample(1, 50_000_000, 0.0), state)
    b = reference.update(_sample(0, 50_000_000, 0.0), state)
    assert a is not None and b is not None
    anchor = "_x_start" if name.startswith("ese") else "x_d"
    assert getattr(ctl, anchor) == getattr(reference, anchor) != 0.0
    # and the commands that follow are those of the fresh law, sample for sample
    for i in range(2, 12):
        st = state_from(plant, i)
        a = ctl.update(_sample(i, (i + 1) * 50_000_000, 0.0), st)
        b = reference.update(_sample(i - 1, (i + 1) * 50_000_000, 0.0), st)
        assert a is not None and b is not None
        assert a.normal_velocity_m_s == pytest.approx(b.normal_velocity_m_s, rel=0.2, abs=1e-6)
