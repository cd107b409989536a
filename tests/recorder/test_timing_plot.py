"""lateness.png and realtime_timing: each service's windows and stall events, from a recording."""

from __future__ import annotations

from pathlib import Path

from protocol import Event, ServiceStats
from services.recorder.mcap_writer import McapRecorder, read_recording
from services.recorder.timing_plot import stall_cause, timing_series, write_lateness_plot

MS = 1_000_000


def _window(source: str, k: int, late_max_ms: float, stalls: int) -> ServiceStats:
    return ServiceStats(seq=k, stamp_ns=k * 1000 * MS, source=source, notes=("realtime",),
                        values={"window.timers": 1000.0, "window.span_ns": 1000.0 * MS,
                                "window.lateness_p99_ns": late_max_ms * MS / 2,
                                "window.lateness_max_ns": late_max_ms * MS,
                                "window.stalls": float(stalls),
                                "window.put_ns": 30.0 * MS, "window.put_offcpu_ns": 25.0 * MS,
                                "window.runqueue_ns": 5.0 * MS, "window.steal_ns": 100.0 * MS})


def _stall(k: int) -> Event:
    return Event(seq=k, stamp_ns=k * 1000 * MS + 5 * MS, source="plant", kind="realtime_stall",
                 severity="warning", detail="plant: timer 20 ms late",
                 values={"lateness_ns": 20.0 * MS, "put_ns": 18.0 * MS,
                         "put_offcpu_ns": 17.0 * MS, "step_ns": 2.0 * MS,
                         "step_offcpu_ns": 0.0, "gc_ns": 1.0 * MS})


def test_windows_and_stalls_make_a_series_a_cause_and_a_plot(tmp_path: Path) -> None:
    path = tmp_path / "recording.mcap"
    with McapRecorder(path) as rec:
        for k in range(1, 6):
            rec.record("forcehil/t/stats/plant", _window("plant", k, 20.0 * k, 2), k * 1000 * MS)
            rec.record("forcehil/t/events/timing/plant", _stall(k), k * 1000 * MS + 5 * MS)
            rec.record("forcehil/t/stats/controller", ServiceStats(
                seq=k, stamp_ns=k * 1000 * MS, source="controller",
                values={"window.timers": 0.0}), k * 1000 * MS)
    series = timing_series(read_recording(path))
    plant = series["plant"]
    assert plant.t_s == [1.0, 2.0, 3.0, 4.0, 5.0] and plant.max_ms[-1] == 100.0
    assert plant.phases_ms[0]["put"] == 30.0 and len(plant.stalls) == 5
    cause = stall_cause(plant)
    assert cause["phase"] == "put" and cause["stalls"] == 10.0
    assert abs(float(cause["offcpu_share"]) - 17 / 20) < 1e-9
    assert abs(float(cause["runqueue_share_of_offcpu"]) - 0.2) < 1e-9
    assert abs(float(cause["steal_share"]) - 0.1) < 1e-9
    summary = write_lateness_plot(path, tmp_path)
    assert set(summary) == {"plant"}  # the controller has no timers of its own
    assert (tmp_path / "lateness.png").stat().st_size > 1000


def test_no_realtime_windows_no_plot(tmp_path: Path) -> None:
    path = tmp_path / "recording.mcap"
    with McapRecorder(path) as rec:
        rec.record("forcehil/t/stats/plant", ServiceStats(seq=0, stamp_ns=0, source="plant",
                                                           values={"overruns": 0.0}), 0)
    assert write_lateness_plot(path, tmp_path) == {}
    assert not (tmp_path / "lateness.png").exists()
