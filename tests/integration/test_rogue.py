"""A rogue external controller meets the robot's stop (issue 17), on the UR5 and the Xmate7Pro.

A real controller process over Zenoh (127.0.0.1), lockstep runtime: normal regulation,
then a dive into the surface at the profile's maximum tool speed. The robot must
protective-stop on force, brake at its stop deceleration (not through the speedl
lag), keep the peak force within ``limit + k_e (v^2/(2 a_stop) + v T_tick)`` + 10 %,
and stay stopped, through the rogue's zero twists and its retreat commands, until an
operator unlocks it (issue 24): on the UR5 the scenario's operator 6 s after the stop,
on the Xmate7Pro nobody (stopped to the end).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

from protocol import Event, JointTargets, RobotState
from services.config.scenario import load_scenario
from services.launch import run_scenario
from services.recorder.mcap_writer import read_recording

ROGUE = Path(__file__).with_name("rogue_controller.py")



@pytest.mark.parametrize("scenario,duration_s,unlock_after_s",
                         [("default", 17.0, 6.0), ("group3_flat", 11.0, None)])
def test_rogue_controller_is_stopped_within_the_profile_bound(
        tmp_path: Path, scenario: str, duration_s: float, unlock_after_s: float | None) -> None:
    operator = [] if unlock_after_s is None else [f"operator.unlock_after_s={unlock_after_s}"]
    s = load_scenario(scenario, operator, duration_s=duration_s)
    srv = s.robot.server
    v_max, a_stop = srv.max_tool_speed_m_s, srv.stop_decel_m_s2
    t_tick = srv.period_ms / 1e3
    k_e = s.environment.material.k_e_N_per_m
    limit = srv.force_limit_N
    m = run_scenario(s, "lockstep", tmp_path,
                     controller_cmd=f"{sys.executable} {ROGUE} {v_max} {srv.max_accel_m_s2}")
    assert json.loads((tmp_path / "metrics.json").read_text())["safety"] == m["safety"]
    rec = read_recording(tmp_path / "recording.mcap")
    events = [it.message for it in rec if isinstance(it.message, Event)
              and it.message.source == "robot_server"]
    stops = [e for e in events if e.kind == "protective_stop"]
    assert len(stops) == 1, [(e.kind, e.detail) for e in events]
    assert stops[0].detail.startswith("force:")
    t_stop = stops[0].stamp_ns * 1e-9
    assert m["contact_time_s"] is not None and t_stop > m["contact_time_s"] + 2.5  # the dive
    (report,) = m["safety"]["stops"]
    v = report["speed_at_stop_m_s"]
    assert 0.3 * v_max < v <= v_max * 1.001  # it really dove, at most at the limit
    brake_m = v * v / (2 * a_stop)
    bound = 1.1 * (limit + k_e * (brake_m + v * t_tick))
    bound_vmax = 1.1 * (limit + k_e * (v_max ** 2 / (2 * a_stop) + v_max * t_tick))
    peak = report["peak_force_N"]
    print(f"{scenario}: stop at {t_stop:.3f} s, v {v:.4f} m/s, travel "
          f"{report['travel_m'] * 1e3:.2f} mm (v^2/2a {brake_m * 1e3:.2f} mm), peak "
          f"{peak:.1f} N, bound {bound:.1f} N (at v_max {bound_vmax:.1f} N)")
    assert peak <= bound <= bound_vmax
    assert report["travel_m"] <= 1.1 * (brake_m + v * t_tick)
    assert m["safety"]["time_above_force_limit_s"] > 0.0

    # Stopped until unlocked: mode, and no motion once braked, though commanded down, then
    # held at zero for 1.5 s (the old re-enable gesture), then commanded up.
    assert not [e for e in events if e.kind == "reenabled"]
    unlocked = [e for e in events if e.kind == "unlocked"]
    if unlock_after_s is None:
        assert not unlocked
        assert m["safety"]["stopped_at_end"] is True
        t_re = duration_s
    else:
        (re,) = unlocked
        assert re.stamp_ns - stops[0].stamp_ns == round(unlock_after_s * 1e9)
        t_re = re.stamp_ns * 1e-9
    states = [it.message for it in rec if isinstance(it.message, RobotState)]
    modes = {st.mode for st in states if t_stop < st.measured_ns * 1e-9 < t_re}
    assert modes == {"protective_stop"}
    rest_from = t_stop + v / a_stop + 2 * t_tick
    z = np.array([st.tool_position_m[2] for st in states
                  if rest_from <= st.measured_ns * 1e-9 < t_re])
    # The robot commands no joint motion at all, though the controller still drives down;
    # the tool may only settle by the plant's compliance under the contact force (Xmate7Pro:
    # ~30 um back up), never further in.
    qdot = [it.message.qdot_rad_s for it in rec if isinstance(it.message, JointTargets)
            and rest_from <= it.message.stamp_ns * 1e-9 < t_re]
    assert len(qdot) > 10 and not np.any(qdot)
    assert len(z) > 10 and float(np.ptp(z)) < 1e-4 and float(np.min(z)) >= z[0] - 1e-6
    if unlock_after_s is None:
        return
    # Running again after the unlock: the retreat lifts the tool.
    after = [st for st in states if st.measured_ns * 1e-9 > t_re]
    assert {st.mode for st in after} == {"running"}
    assert after[-1].tool_position_m[2] > z[-1] + 2e-3
