"""The recorder as a runtime sees it: a sink for messages, and the end-of-run outputs.

Two entry points, one recorder:

- in-process: ``sink(key, message, encoded)`` - the runtime already holds the
  decoded message; the log time is the message's ``stamp_ns`` (the in-process
  clock delivers at publish time), so the recording is deterministic; a message
  from outside the rig (a swapped controller's command) is logged at the rig's
  receive time instead (:mod:`services.recorder.rig_clock`);
- Zenoh: ``sink.record(key, payload, arrival_ns)`` - the service host
  (``services/runtime/``) subscribes to :func:`subscription_key` and hands over
  raw bytes with its arrival time. Payloads that fail
  :func:`protocol.decode_any` are counted per key, never recorded.

Zenoh delivers from its own threads, so every entry point takes one lock.
``stop(now_ns)`` flushes and closes; afterwards late deliveries are counted
(``late``), not written. The recorder is not a :class:`ServiceCore`: it never
publishes, and it is never on the critical path.
"""

from __future__ import annotations

import os
import threading
from collections import Counter
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import protocol
from protocol import rig_key, rig_prefix
from services.config.scenario import Scenario, dump_scenario
from services.recorder.mcap_writer import McapRecorder, Recording, read_recording
from services.recorder.metrics import (
    METRICS_TYPES,
    compute_metrics,
    pressing_force,
    write_metrics,
)
from services.recorder.rig_clock import RigClock

__all__ = [
    "RecorderSink",
    "RunOutputs",
    "finish_run",
    "run_metadata",
    "subscription_key",
    "write_outputs",
]


def subscription_key(rig: str) -> str:
    """Key expression a recorder subscribes to: everything of one rig."""
    return rig_key(rig, "**")


class RecorderSink:
    """Feeds an :class:`McapRecorder` from a runtime; see the module docstring.

    rig: if given, keys outside ``forcehil/<rig>/`` are counted in
        ``foreign`` and not recorded (a shared Zenoh network carries other rigs).
    """

    def __init__(self, recorder: McapRecorder, *, rig: str | None = None) -> None:
        self.recorder = recorder
        self._prefix = rig_prefix(rig) if rig is not None else None
        self._lock = threading.Lock()
        self.invalid: Counter[str] = Counter()
        self.foreign: Counter[str] = Counter()
        self.late: Counter[str] = Counter()
        self.last_error: dict[str, str] = {}
        self.clock = RigClock()

    @classmethod
    def open(cls, path: str | os.PathLike[str], *, rig: str | None = None,
             metadata: Mapping[str, Any] | None = None, **recorder_kw: Any) -> RecorderSink:
        """A sink writing a new MCAP file at ``path``."""
        return cls(McapRecorder(path, metadata=metadata, **recorder_kw), rig=rig)

    def _accept_key(self, key: str) -> bool:
        if self._prefix is not None and not key.startswith(self._prefix):
            self.foreign[key] += 1
            return False
        if self.recorder.closed:
            self.late[key] += 1
            return False
        return True

    #: The in-process entry records the message object; the runtime need not encode.
    needs_bytes = False

    def __call__(self, key: str, message: protocol.Message, encoded: bytes) -> None:
        """In-process entry: record ``message`` with log time = its ``stamp_ns`` on the
        rig's clock (a command: the rig's receive time, see :class:`RigClock`).

        ``encoded`` is what went on the (virtual) wire; it is not needed to
        record, but the signature matches the runtime's sink protocol.
        """
        with self._lock:
            if not self._accept_key(key):
                return
            self._write(self.clock.admit(key, message))

    def _write(self, items: list[tuple[str, protocol.Message, int]]) -> None:
        for key, message, log_ns in items:
            try:
                self.recorder.record(key, message, log_ns)
            except ValueError as exc:
                # An in-process message never went through the decoder; one that
                # cannot be stored (NaN, negative stamp) is counted, and the run
                # goes on rather than losing the recorder.
                self.invalid[key] += 1
                self.last_error[key] = str(exc)

    def record_payload(self, key: str, payload: bytes) -> bool:
        """Zenoh entry of a lockstep recording: decode ``payload`` and record it as
        :meth:`__call__` records a message (log time on the rig's clock, never the
        arrival's). An undecodable payload is counted in ``invalid``. Returns whether
        it was recorded."""
        try:
            msg = protocol.decode_any(payload)
        except protocol.DecodeError as exc:
            with self._lock:
                self.invalid[key] += 1
                self.last_error[key] = str(exc)
            return False
        self(key, msg, payload)
        return True

    def record(self, key: str, payload: bytes | bytearray | memoryview, arrival_ns: int) -> bool:
        """Zenoh entry: decode ``payload`` and record it at ``arrival_ns``.

        Returns whether it was recorded.
        """
        with self._lock:
            if not self._accept_key(key):
                return False
            try:
                msg = protocol.decode_any(payload)
            except protocol.DecodeError as exc:
                self.invalid[key] += 1
                self.last_error[key] = str(exc)
                return False
            self.recorder.record(key, msg, arrival_ns)
            return True

    def tick(self, now_ns: int) -> None:
        """Timer entry: flush if a flush interval has passed (keeps a quiet rig's tail safe)."""
        with self._lock:
            self.recorder.maybe_flush(now_ns)

    def counts(self) -> dict[str, int]:
        """Messages recorded per key (held commands too: :class:`RigClock`)."""
        with self._lock:
            counts = self.recorder.counts()
            for k, n in self.clock.pending_counts().items():
                counts[k] = counts.get(k, 0) + n
            return counts

    def max_seq(self) -> dict[str, int]:
        """Highest ``seq`` recorded per key."""
        with self._lock:
            return self.recorder.max_seq()

    def missing(self, expected_counts: Mapping[str, int]) -> dict[str, int]:
        """Per key, how many of ``expected_counts`` (full key -> messages published)
        have not been recorded yet; empty when the recorder has everything.

        The launcher builds ``expected_counts`` from the publishers' sequence
        counters (``StepDone.published`` / ``ServiceCore.published_counts``).
        """
        have = self.counts()
        return {k: n - have.get(k, 0) for k, n in expected_counts.items() if have.get(k, 0) < n}

    def stop(self, now_ns: int | None = None) -> None:
        """End of run: flush and finalise the file (summary + footer). Idempotent."""
        with self._lock:
            if not self.recorder.closed:
                self._write(self.clock.drain())
                if now_ns is not None:
                    self.recorder.add_metadata("forcehil.run_end", {
                        "stop_ns": now_ns,
                        "counts": self.recorder.counts(),
                        "invalid": dict(self.invalid),
                        "foreign": sum(self.foreign.values()),
                    })
                self.recorder.close()

    close = stop


@dataclass(frozen=True)
class RunOutputs:
    """Files produced at the end of a run."""

    recording: Path
    metrics_json: Path
    force_png: Path
    metrics: dict[str, Any]


def write_outputs(
    recording_path: str | os.PathLike[str],
    out_dir: str | os.PathLike[str],
    *,
    F_d: float,
    steady_from_s: float,
    title: str = "",
    wall_s: float | None = None,
    recorder_invalid: Mapping[str, int] | None = None,
    normal_sensor: Sequence[float] = (0.0, 0.0, 1.0),
    normal_base: Sequence[float] | None = None,
    recording: Recording | None = None,
    **metric_kw: Any,
) -> RunOutputs:
    """Read a (possibly truncated) recording, write ``metrics.json`` and ``force.png``.

    normal_base: the task's force axis in the base frame (``motion.normal``): with it,
    force.png gets a second panel, the commanded velocity along it.
    recording: the file's messages as its writer kept them (``McapRecorder(keep=True)``),
    read from memory instead of from ``recording_path``.
    """
    # Imported here: the recording path of a service should not load matplotlib.
    from services.recorder.plots import plot_force

    # The commands too, for the velocity panel (compute_metrics only counts them).
    types = (*METRICS_TYPES, protocol.VelocityCommand)
    rec = (recording.only(types) if recording is not None
           else read_recording(recording_path, types=types))
    metrics = compute_metrics(rec, F_d=F_d, steady_from_s=steady_from_s, wall_s=wall_s,
                              recorder_invalid=recorder_invalid, normal_sensor=normal_sensor,
                              **metric_kw)
    out = Path(out_dir)
    mpath = write_metrics(metrics, out / "metrics.json")
    # compute_metrics resolved t0 (argument, metadata or 0); plot on the same axis.
    t, f = pressing_force(rec, normal_sensor=normal_sensor,
                          time_field=metric_kw.get("time_field", "sample_ns"),
                          t0_ns=int(metrics["t0_ns"]))
    stops = [(st["t_s"], st["until_s"], st["kind"])
             for st in (metrics.get("safety") or {}).get("stops", [])]
    ppath = plot_force(t, f, F_d, out / "force.png",
                       title or str(metrics.get("scenario") or "force"), steady_from_s,
                       velocity=commanded_normal_velocity(rec, normal_base,
                                                          int(metrics["t0_ns"]))
                       if normal_base is not None else None,
                       stops=stops)
    return RunOutputs(Path(recording_path), mpath, ppath, metrics)


def commanded_normal_velocity(rec: Sequence[Any], normal_base: Sequence[float], t0_ns: int
                              ) -> tuple[list[float], list[float]]:
    """(times s, m/s): each command's twist along ``normal_base``, at its log time (the
    rig's receive time: a controller's own stamps do not move it)."""
    n = [float(x) for x in normal_base]
    norm = sum(x * x for x in n) ** 0.5 or 1.0
    ts: list[float] = []
    vs: list[float] = []
    for m in rec:
        if isinstance(m.message, protocol.VelocityCommand):
            tw = m.message.twist
            ts.append((m.log_time_ns - t0_ns) * 1e-9)
            vs.append((tw[0] * n[0] + tw[1] * n[1] + tw[2] * n[2]) / norm)
    return ts, vs


def _controller_label(s: Scenario, cmd: str | None) -> str:
    """``built-in nvts`` or the swapped command, without its interpreter and folders."""
    if not cmd:
        return f"built-in {s.controller.type}"
    words = cmd.split()
    if len(words) > 1 and Path(words[0]).name.startswith("python"):
        words = words[1:]
    return " ".join([Path(words[0]).name, *words[1:]])[:60]


def run_metadata(s: Scenario, runtime: str, t0_ns: int) -> dict[str, Any]:
    """The recording's header metadata: what ran, how, and the resolved scenario."""
    return {
        "scenario": s.name,
        "runtime": runtime,
        "seed": s.seed,
        "duration_s": s.duration_s,
        "steady_from_s": s.steady_from_s,
        "desired_force_N": s.desired_force_N,
        "rig": s.rig,
        "t0_ns": t0_ns,
        "config": dump_scenario(s),
    }


def finish_run(s: Scenario, runtime: str, out: Path, wall_s: float,
               sink_invalid: dict[str, int],
               extra: dict[str, Any] | None = None,
               recording: Recording | None = None) -> dict[str, Any]:
    """Write metrics.json and force.png of the recording in ``out``; returns the metrics
    (``extra`` merged in: what only the launcher knows, such as exit statuses).
    ``recording``: its messages as the writer kept them (not read from the file)."""
    outputs = write_outputs(
        out / "recording.mcap",
        out,
        F_d=s.desired_force_N,
        steady_from_s=s.steady_from_s,
        # Scenario, controller and the run's label (its folder: a suite point's name).
        title=f"{s.name} | {_controller_label(s, (extra or {}).get('controller_cmd'))} | "
              f"{out.name} ({runtime})",
        normal_base=s.motion.normal,
        wall_s=wall_s,
        recorder_invalid=sink_invalid,
        scenario=s.name,
        runtime=runtime,
        seed=s.seed,
        duration_s=s.duration_s,
        recording=recording,
    )
    metrics = outputs.metrics
    if runtime == "realtime":  # beside force.png: timer lateness against time
        from services.recorder.timing_plot import write_lateness_plot

        timing = write_lateness_plot(out / "recording.mcap", out,
                                     f"{s.name} ({runtime}): timer lateness",
                                     int(metrics.get("t0_ns") or 0))
        extra = {**(extra or {}), "realtime_timing": timing}
    if extra:
        metrics.update(extra)
        write_metrics(metrics, out / "metrics.json")
    return metrics
