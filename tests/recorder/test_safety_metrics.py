"""Safety metrics (issue 17) and the moving-mean settle time (issue 18): fast, no network."""

from __future__ import annotations

import numpy as np
import pytest

from protocol import Event, GroundTruth
from services.recorder.metrics import (
    compute_metrics,
    force_limit_from_metadata,
    moving_mean,
    safety_report,
    time_above,
    truth_steps,
)

MS = 1_000_000


def _truth(seq: int, t_ns: int, fz: float, z: float, vz: float = 0.0,
           trace: tuple[float, ...] = ()) -> GroundTruth:
    # Sensor z is -base z: pressing fz N reads -fz on sensor z.
    return GroundTruth(
        seq=seq, stamp_ns=t_ns, source="plant", sim_ns=t_ns, q_rad=(0.0,) * 3,
        qdot_rad_s=(0.0,) * 3, tool_position_m=(0.0, 0.0, z),
        tool_orientation_xyzw=(1.0, 0.0, 0.0, 0.0), tool_twist=(0.0, 0.0, vz, 0.0, 0.0, 0.0),
        wrench_sensor=(0.0, 0.0, -fz, 0.0, 0.0, 0.0), wrench_base=(0.0, 0.0, fz, 0.0, 0.0, 0.0),
        contact=fz > 0.0, penetration_m=0.0, wrench_trace=trace)


def _event(seq: int, t_ns: int, kind: str, source: str = "robot_server") -> Event:
    return Event(seq=seq, stamp_ns=t_ns, source=source, kind=kind, severity="error")


def test_truth_steps_expand_the_trace_evenly() -> None:
    tr = (0.0, 0.0, -20.0, 0, 0, 0, 3.0, 4.0, 0.0, 0, 0, 0)  # two steps between the truths
    msgs = [_truth(0, 0, 10.0, 0.3), _truth(1, 3 * MS, 30.0, 0.3, trace=tr)]
    t, fmag, fp = truth_steps(msgs)
    np.testing.assert_allclose(t, [0.0, 0.001, 0.002, 0.003])
    np.testing.assert_allclose(fmag, [10.0, 20.0, 5.0, 30.0])
    np.testing.assert_allclose(fp, [10.0, 20.0, 0.0, 30.0])


def test_time_above_is_sample_and_hold() -> None:
    t = np.array([0.0, 1.0, 3.0, 4.0, 10.0])
    f = np.array([0.0, 60.0, 60.0, 10.0, 99.0])  # the last sample holds for no time
    assert time_above(t, f, 50.0) == pytest.approx(3.0)
    assert time_above(t, f, 100.0) == 0.0
    assert time_above(t[:1], f[:1], 0.0) == 0.0


def test_safety_report_per_stop_travel_and_peak() -> None:
    # 1 kHz truths: the force ramps to 80 N at 100 ms while the tool goes down 1 mm/ms
    # until 104 ms (the stop is at 100 ms), then rests; re-enabled at 300 ms; a
    # second, watchdog, stop at 400 ms with no motion.
    msgs = []
    for i in range(0, 501):
        t = i * MS
        z = 0.3 - 0.001 * min(i, 104)
        f = 0.8 * min(i, 104) if i < 200 else 20.0
        msgs.append(_truth(i, t, f, z, vz=-1.0 if i < 104 else 0.0))
    events = [_event(0, 100 * MS, "protective_stop"), _event(1, 300 * MS, "unlocked"),
              _event(2, 400 * MS, "watchdog_stop"),
              _event(3, 150 * MS, "protective_stop", source="plant")]  # not the robot's
    r = safety_report(msgs, events, F_d=10.0, force_limit_N=50.0)
    assert r["force_source"] == "truth"
    # |F| > 50 from step 63 (50.4 N) to step 199 (83.2 N): 137 steps of 1 ms.
    assert r["time_above_force_limit_s"] == pytest.approx(0.137)
    # F_p > 20 from step 26 (20.8 N) to 199; at 20 N exactly it is not above.
    assert r["time_above_2F_d_s"] == pytest.approx(0.174)
    assert r["peak_force_magnitude_N"] == pytest.approx(83.2)
    first, second = r["stops"]
    assert first["kind"] == "protective_stop"
    assert (first["t_s"], first["until_s"]) == pytest.approx((0.1, 0.3))
    assert first["speed_at_stop_m_s"] == pytest.approx(1.0)
    assert first["travel_m"] == pytest.approx(0.004)
    assert first["peak_force_N"] == pytest.approx(83.2)
    assert first["peak_time_s"] == pytest.approx(0.104)
    assert (second["kind"], second["until_s"], second["travel_m"]) == ("watchdog_stop", None, 0.0)
    assert second["peak_force_N"] == pytest.approx(20.0)
    # Stopped 200 ms (protective, to the unlock) + 100 ms (watchdog, to the end at 500 ms).
    assert r["time_in_protective_stop_s"] == pytest.approx(0.2)
    assert r["time_stopped_s"] == pytest.approx(0.3)
    assert r["stopped_at_end"] is True


def test_safety_report_counts_unlock_requests_with_their_reasons() -> None:
    msgs = [_truth(i, i * 100 * MS, 10.0, 0.3) for i in range(101)]  # 0 .. 10 s

    def answer(seq: int, t_s: float, kind: str, detail: str, since: float) -> Event:
        return Event(seq=seq, stamp_ns=round(t_s * 1e9), source="robot_server", kind=kind,
                     severity="info", detail=detail, values={"since_stop_s": since})

    refused = "refused: 2.0 s since the stop, the minimum is 5.0 s"
    events = [_event(0, 1000 * MS, "protective_stop"),
              answer(1, 3.0, "unlock_refused", f"request: {refused}", 2.0),
              answer(2, 7.0, "unlocked", "operator: unlocked 6.000 s after the stop", 6.0),
              _event(3, 8000 * MS, "protective_stop")]
    r = safety_report(msgs, events, F_d=10.0, force_limit_N=50.0)
    u = r["unlock"]
    assert (u["accepted"], u["refused"]) == (1, 1)
    assert u["refused_reasons"] == {refused: 1}
    assert u["requests"] == [
        {"t_s": 3.0, "accepted": False, "by": "request", "reason": refused,
         "since_stop_s": 2.0},
        {"t_s": 7.0, "accepted": True, "by": "operator",
         "reason": "unlocked 6.000 s after the stop", "since_stop_s": 6.0}]
    first, second = r["stops"]
    assert (first["until_s"], second["until_s"]) == (pytest.approx(7.0), None)
    # 1 -> 7 s, then 8 s to the last truth at 10 s: stopped 8 s, and at the end.
    assert r["time_in_protective_stop_s"] == pytest.approx(8.0)
    assert r["time_stopped_s"] == pytest.approx(8.0)
    assert r["stopped_at_end"] is True
    calm = safety_report(msgs, [], F_d=10.0, force_limit_N=50.0)
    assert (calm["time_stopped_s"], calm["stopped_at_end"]) == (0.0, False)
    assert calm["unlock"] == {"accepted": 0, "refused": 0, "refused_reasons": {},
                              "requests": []}


def test_safety_report_without_truth_uses_the_sensor() -> None:
    from protocol import WrenchSample
    samples = [WrenchSample(seq=i, stamp_ns=i * 4 * MS, source="ft_sensor",
                            sample_ns=i * 4 * MS, force_N=(0.0, 0.0, -(60.0 if i == 2 else 10.0)),
                            torque_Nm=(0.0, 0.0, 0.0)) for i in range(5)]
    r = safety_report(samples, [], F_d=10.0, force_limit_N=50.0)
    assert r["force_source"] == "sensor"
    assert r["time_above_force_limit_s"] == pytest.approx(0.004)
    assert r["stops"] == []
    assert safety_report(samples, [], F_d=10.0, force_limit_N=None)[
        "time_above_force_limit_s"] is None


def test_moving_mean_and_the_noisy_settle_time() -> None:
    t = np.arange(0, 10.0, 0.05)
    np.testing.assert_allclose(moving_mean(t, np.ones_like(t), 1.0), 1.0)
    step = np.where(t < 2.0, 0.0, 10.0)
    m = moving_mean(t, step, 1.0)
    assert m[np.searchsorted(t, 2.5)] == pytest.approx(10.0 * 11 / 20)  # 2.0..2.5 of (1.5, 2.5]
    with pytest.raises(ValueError, match="settle_window_s"):
        moving_mean(t, step, -1.0)
    # Noise of std 0.29 N (the default run's) on a settled 10 N: the raw band is crossed
    # near the end, the 1 s mean is not, so settling is where the plot settles.
    rng = np.random.default_rng(3)
    tt = np.arange(0.0, 100.0, 0.05)
    f = np.where(tt < 40.0, 10.0 + 5.0 * np.exp(-tt / 8.0) * np.cos(tt / 3.0), 10.0)
    f = f + rng.normal(0.0, 0.29, size=tt.shape)
    from services.recorder.metrics import force_statistics
    s = force_statistics(tt, f, F_d=10.0, steady_from_s=40.0)
    assert s.settle_time_raw_s is None or s.settle_time_raw_s > 90.0
    assert s.settle_time_s is not None and 15.0 < s.settle_time_s < 41.0


def test_force_limit_comes_from_the_recorded_scenario() -> None:
    cfg = "robot:\n  server:\n    force_limit_N: 42.0\n"
    assert force_limit_from_metadata({"config": cfg}) == 42.0
    assert force_limit_from_metadata({}) is None
    assert force_limit_from_metadata({"config": "robot: 3"}) is None


def test_compute_metrics_has_the_safety_block() -> None:
    from services.recorder.mcap_writer import RecordedMessage
    msgs = [_truth(i, i * MS, 60.0 if 10 <= i < 20 else 10.0, 0.3) for i in range(50)]
    items = [RecordedMessage(topic="forcehil/default/plant/truth", log_time_ns=m.stamp_ns,
                             publish_time_ns=m.stamp_ns, message=m) for m in msgs]
    m = compute_metrics(items, F_d=10.0, steady_from_s=0.0, force_limit_N=50.0)
    assert m["safety"]["time_above_force_limit_s"] == pytest.approx(0.010)
    assert m["safety"]["time_above_2F_d_s"] == pytest.approx(0.010)
