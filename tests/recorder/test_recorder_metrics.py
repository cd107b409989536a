"""Metrics: pressing-force extraction, eq. 34 statistics, settle/contact time, report."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from protocol import Event, GroundTruth, Message, ServiceStats, Topic, WrenchSample, key
from services.recorder.mcap_writer import McapRecorder, RecordedMessage, read_recording
from services.recorder.metrics import (
    compute_metrics,
    force_statistics,
    pressing_force,
    settle_time,
    write_metrics,
)

RIG = "default"
F_D = 10.0
DT_NS = 4_000_000  # 4 ms sensor period


def _wrench(seq: int, t_ns: int, force: tuple[float, float, float], *,
            stamp_delay_ns: int = 2_000_000) -> WrenchSample:
    return WrenchSample(seq=seq, stamp_ns=t_ns + stamp_delay_ns, source="ft_sensor",
                        sample_ns=t_ns, force_N=force, torque_Nm=(0.0, 0.0, 0.0))


def _profile(t: np.ndarray, a: float = 0.3) -> np.ndarray:
    """Known series: free space to 5 s, a 15 N overshoot for 1 s, +0.8 N until
    10 s, then F_d +/- a alternating sample by sample."""
    f = np.zeros_like(t)
    f[(t >= 5.0) & (t < 6.0)] = 15.0
    f[(t >= 6.0) & (t < 10.0)] = F_D + 0.8
    late = np.flatnonzero(t >= 10.0)
    f[late] = F_D + a * np.where(np.arange(len(late)) % 2 == 0, 1.0, -1.0)
    return f


def _times(n: int = 15_000) -> np.ndarray:
    return np.arange(n) * DT_NS * 1e-9  # 0 .. 60 s at 4 ms


def test_pressing_force_default_axis_is_minus_sensor_z() -> None:
    msgs = [_wrench(i, i * DT_NS, (1.0, 2.0, -float(i))) for i in range(5)]
    t, f = pressing_force(msgs)
    np.testing.assert_allclose(t, np.arange(5) * DT_NS * 1e-9)
    np.testing.assert_allclose(f, np.arange(5, dtype=float))


def test_pressing_force_configurable_normal_is_normalised() -> None:
    msgs = [_wrench(0, 0, (-3.0, 4.0, 100.0))]
    _, fx = pressing_force(msgs, normal_sensor=(2.0, 0.0, 0.0))  # +x into the surface
    assert fx[0] == pytest.approx(3.0)
    _, fd = pressing_force(msgs, normal_sensor=(0.0, -1.0, 0.0))
    assert fd[0] == pytest.approx(4.0)
    with pytest.raises(ValueError, match="normal_sensor"):
        pressing_force(msgs, normal_sensor=(0.0, 0.0, 0.0))


def test_pressing_force_sorts_dedupes_and_filters() -> None:
    a, b, c = (_wrench(i, i * DT_NS, (0.0, 0.0, -float(i))) for i in range(3))
    other = Event(seq=0, stamp_ns=0, source="x", kind="k", severity="info")
    # Out of order, b duplicated, a non-wrench in between.
    items: list[RecordedMessage | Message] = [RecordedMessage("k", c, 0, 0), b, other, a, b]
    t, f = pressing_force(items)
    np.testing.assert_allclose(f, [0.0, 1.0, 2.0])
    t_stamp, _ = pressing_force(items, time_field="stamp_ns")
    np.testing.assert_allclose(t_stamp - t, 2e-3)
    t_rel, _ = pressing_force(items, t0_ns=DT_NS)
    np.testing.assert_allclose(t_rel, t - DT_NS * 1e-9)
    with pytest.raises(ValueError, match="time_field"):
        pressing_force(items, time_field="now")


def test_eq34_statistics_on_a_known_series() -> None:
    t = _times()
    f = _profile(t, a=0.3)
    s = force_statistics(t, f, F_d=F_D, steady_from_s=40.0)
    n = int(np.sum(t >= 40.0))
    assert s.n_steady == n and n % 2 == 0
    # F_d +/- 0.3 alternating, even count: mean F_d, sample std 0.3 * sqrt(n/(n-1)).
    assert s.mean_force_N == pytest.approx(F_D, abs=1e-12)
    assert s.std_force_N == pytest.approx(0.3 * math.sqrt(n / (n - 1)), rel=1e-12)
    assert s.max_force_N == pytest.approx(F_D + 0.3)
    assert s.mean_error_N == pytest.approx(0.0, abs=1e-12)
    assert s.peak_force_N == 15.0
    assert s.peak_time_s == pytest.approx(5.0)
    assert s.contact_time_s == pytest.approx(5.0)
    assert s.settle_time_raw_s == pytest.approx(10.0)  # +0.8 N is outside the 0.5 N band
    assert s.settle_time_s == pytest.approx(_brute_settle(t, f, F_D, 0.5, 1.0))
    assert s.settle_after_contact_s == pytest.approx(s.settle_time_s - 5.0)
    wide = force_statistics(t, f, F_d=F_D, steady_from_s=40.0, settle_band_N=1.0)
    assert wide.settle_time_raw_s == pytest.approx(6.0)
    assert wide.settle_time_s == pytest.approx(_brute_settle(t, f, F_D, 1.0, 1.0))
    raw = force_statistics(t, f, F_d=F_D, steady_from_s=40.0, settle_window_s=0.0)
    assert raw.settle_time_s == raw.settle_time_raw_s == pytest.approx(10.0)


def _brute_settle(t: np.ndarray, f: np.ndarray, F_d: float, band: float,
                  window: float) -> float | None:
    """The settle definition by a direct loop (an independent check of the numpy one)."""
    means = [float(np.mean(f[(t > ti - window) & (t <= ti)])) for ti in t]
    last_out = max((i for i, m in enumerate(means) if abs(m - F_d) > band), default=-1)
    if last_out == len(t) - 1:
        return None
    return float(t[last_out + 1])


def test_std_uses_n_minus_one() -> None:
    t = np.array([0.0, 1.0, 2.0])
    f = np.array([9.0, 10.0, 11.0])
    s = force_statistics(t, f, F_d=10.0, steady_from_s=0.0)
    assert s.std_force_N == pytest.approx(1.0)  # ddof=0 would give sqrt(2/3)


def test_undefined_statistics_are_none() -> None:
    t = np.array([0.0, 1.0])
    f = np.array([0.0, 0.0])
    s = force_statistics(t, f, F_d=10.0, steady_from_s=5.0)
    assert s.mean_force_N is None and s.std_force_N is None and s.max_force_N is None
    assert s.contact_time_s is None and s.settle_time_s is None
    empty = force_statistics(np.array([]), np.array([]), F_d=10.0, steady_from_s=0.0)
    assert empty.peak_force_N is None and empty.n_samples == 0


def test_settle_time_edges() -> None:
    t = np.array([0.0, 1.0, 2.0, 3.0])
    assert settle_time(t, np.array([10.0, 10.1, 9.9, 10.0]), 10.0, 0.5) == 0.0
    assert settle_time(t, np.array([10.0, 10.1, 9.9, 11.0]), 10.0, 0.5) is None
    assert settle_time(t, np.array([0.0, 10.1, 12.0, 10.0]), 10.0, 0.5) == 3.0
    # The band edge counts as inside.
    assert settle_time(t, np.array([0.0, 10.5, 9.5, 10.0]), 10.0, 0.5) == 1.0


def _synthetic_run(path: Path) -> None:
    t = _times()
    f = _profile(t)
    meta = {"scenario": "group2_flat", "seed": 7, "runtime": "inprocess", "duration_s": 60.0}
    wk = key(RIG, Topic.WRENCH)
    with McapRecorder(path, metadata=meta) as rec:
        for i, (ti, fi) in enumerate(zip(t, f, strict=True)):
            t_ns = i * DT_NS
            m = _wrench(i, t_ns, (0.0, 0.0, -float(fi)))
            rec.record(wk, m, m.stamp_ns)
            if i % 250 == 0:  # a few ground-truth states (1 s apart)
                gt = GroundTruth(
                    seq=i, stamp_ns=t_ns, source="plant", sim_ns=t_ns, q_rad=(0.0,),
                    qdot_rad_s=(0.0,), tool_position_m=(0.0, 0.0, 0.0),
                    tool_orientation_xyzw=(0.0, 0.0, 0.0, 1.0), tool_twist=(0.0,) * 6,
                    wrench_sensor=(0.0, 0.0, -float(fi) * 1.01, 0.0, 0.0, 0.0),
                    wrench_base=(0.0,) * 6, contact=bool(ti >= 4.99), penetration_m=0.0)
                rec.record(key(RIG, Topic.TRUTH), gt, t_ns)
        ev = key(RIG, Topic.EVENTS)
        rec.record(ev, Event(seq=0, stamp_ns=3_000_000_000, source="controller",
                             kind="rejected_message", severity="warning",
                             detail="controller rejected a payload on ft/wrench: <payload>: x",
                             values={"count": 1.0}), 3_000_000_000)
        rec.record(ev, Event(seq=1, stamp_ns=4_500_000_000, source="controller",
                             kind="rejected_message", severity="warning",
                             detail="controller rejected a payload on ft/wrench: <payload>: y",
                             values={"count": 4.0}), 4_500_000_000)
        rec.record(ev, Event(seq=0, stamp_ns=5_500_000_000, source="robot_server",
                             kind="protective_stop", severity="error",
                             detail="force 152 N", values={"force_N": 152.0}), 5_500_000_000)
        for k, s_ns in enumerate((10_000_000_000, 59_000_000_000)):
            rec.record(key(RIG, Topic.STATS, "robot_server"), ServiceStats(
                seq=k, stamp_ns=s_ns, source="robot_server",
                values={"period_p50_ns": 8e6 + k, "period_p99_ns": 8.2e6,
                        "link.controller_to_robot.latency_p99_ns": 1.5e6 + k,
                        "rejected.robot/command": 2.0 + k, "invalid": 5.0}), s_ns)


def test_compute_metrics_report(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    _synthetic_run(path)
    rec = read_recording(path)
    m = compute_metrics(rec, F_d=F_D, steady_from_s=40.0, wall_s=12.5,
                        recorder_invalid={"forcehil/default/ft/wrench": 3})
    # Identity from the recording's metadata.
    assert (m["scenario"], m["seed"], m["runtime"], m["duration_s"]) == (
        "group2_flat", 7, "inprocess", 60.0)
    assert m["steady_from_s"] == 40.0
    n = int(np.sum(_times() >= 40.0))
    assert m["mean_force_N"] == pytest.approx(F_D, abs=1e-9)
    assert m["std_force_N"] == pytest.approx(0.3 * math.sqrt(n / (n - 1)), rel=1e-9)
    assert m["max_force_N"] == pytest.approx(F_D + 0.3)
    assert m["peak_force_N"] == pytest.approx(15.0)
    assert m["settle_time_raw_s"] == pytest.approx(10.0)
    t_all = _times()
    assert m["settle_time_s"] == pytest.approx(
        _brute_settle(t_all, _profile(t_all, a=0.3), F_D, 0.5, 1.0))
    assert m["settle_window_s"] == 1.0
    assert m["contact_time_s"] == pytest.approx(5.0)
    assert m["truth"]["peak_force_N"] == pytest.approx(15.15)
    assert m["truth"]["contact_time_s"] == pytest.approx(5.0)
    last_stamp = (len(_times()) - 1) * DT_NS + 2_000_000
    assert m["sim_s"] == pytest.approx(last_stamp * 1e-9)
    assert m["wall_s"] == 12.5
    assert m["rtf"] == pytest.approx(m["sim_s"] / 12.5)
    assert m["messages"][key(RIG, Topic.WRENCH)] == len(_times())
    # Exact counters from the last ServiceStats; lower bound from events otherwise.
    assert m["rejected"]["by_service"]["robot_server"] == {"robot/command": 3.0}
    assert m["rejected"]["by_service"]["controller"] == {"ft/wrench": 4.0}
    assert m["rejected"]["total"] == 7.0
    assert m["rejected"]["events"] == 2
    assert m["rejected"]["undecodable"] == {"robot_server": 5.0}
    assert m["rejected"]["recorder_invalid"] == {"forcehil/default/ft/wrench": 3}
    assert m["stop_event_counts"] == {"protective_stop": 1}
    (stop,) = m["stop_events"]
    assert stop["t_s"] == pytest.approx(5.5) and stop["source"] == "robot_server"
    assert stop["values"] == {"force_N": 152.0}
    assert m["event_counts"] == {"protective_stop": 1, "rejected_message": 2}
    assert m["link_latency"] == {"controller_to_robot": {"latency_p99_ns": 1.5e6 + 1}}
    assert m["service_period"] == {"robot_server": {"period_p50_ns": 8e6 + 1,
                                                    "period_p99_ns": 8.2e6}}
    assert m["services"]["robot_server"]["stamp_ns"] == 59_000_000_000
    assert m["recording"] == {"truncated": False, "tail_error": None,
                              "messages_read": len(rec), "recovered": 0}

    out = write_metrics(m, tmp_path / "out" / "metrics.json")
    assert json.loads(out.read_text()) == json.loads(json.dumps(m))


def test_metrics_arguments_override_metadata_and_json_is_strict(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    with McapRecorder(path, metadata={"scenario": "a", "seed": 1}) as rec:
        rec.record(key(RIG, Topic.WRENCH), _wrench(0, 0, (0.0, 0.0, -1.0)), 0)
    m = compute_metrics(read_recording(path), F_d=F_D, steady_from_s=40.0, scenario="b",
                        seed=2)
    assert (m["scenario"], m["seed"]) == ("b", 2)
    assert m["std_force_N"] is None and m["rtf"] is None
    p = write_metrics({**m, "bad": float("nan")}, tmp_path / "metrics.json")
    assert json.loads(p.read_text())["bad"] is None


def test_metrics_read_with_only_their_types_equal_the_full_read(tmp_path: Path) -> None:
    """write_outputs decodes only METRICS_TYPES: the report must not change."""
    from services.config.scenario import load_scenario
    from services.launch import run_scenario
    from services.recorder.metrics import METRICS_TYPES

    s = load_scenario("default", ["plant=spring1d"], duration_s=1.0)
    run_scenario(s, "inprocess", tmp_path, quiet=True)
    path = tmp_path / "recording.mcap"
    full = read_recording(path)
    part = read_recording(path, types=METRICS_TYPES)
    assert part.skipped and len(part) < len(full)  # commands and robot states not decoded
    assert part.counts() == full.counts() and part.recovered == full.recovered
    assert part.last_stamp_ns() == max(m.message.stamp_ns for m in full)
    kw = {"F_d": s.desired_force_N, "steady_from_s": 0.5, "wall_s": 1.0}
    assert compute_metrics(part, **kw) == compute_metrics(full, **kw)


def test_a_skipped_message_still_sets_the_run_length(tmp_path: Path) -> None:
    from protocol import JointTargets

    path = tmp_path / "run.mcap"
    with McapRecorder(path) as rec:
        rec.record(key(RIG, Topic.WRENCH), _wrench(0, 0, (0.0, 0.0, -1.0)), 2_000_000)
        rec.record(key(RIG, Topic.JOINT_TARGETS), JointTargets(
            seq=0, stamp_ns=9_000_000, source="robot_server", apply_ns=9_000_000,
            qdot_rad_s=(0.0,) * 6), 9_000_000)
    part = read_recording(path, types=[WrenchSample])
    assert len(part) == 1 and part.skipped == {key(RIG, Topic.JOINT_TARGETS): 1}
    m = compute_metrics(part, F_d=F_D, steady_from_s=0.0)
    assert m["sim_s"] == pytest.approx(9e-3)
    assert m["messages"] == {key(RIG, Topic.WRENCH): 1, key(RIG, Topic.JOINT_TARGETS): 1}
