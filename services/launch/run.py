"""``run_scenario``: one scenario, in one of three runtimes, to its output files.

``inprocess`` runs every core in this process; ``lockstep`` and ``realtime`` go
through :mod:`services.launch.networked`. Every run writes
``scenario.resolved.yaml``, ``recording.mcap``, ``metrics.json`` and
``force.png`` (and ``logs/`` when it starts processes) to its output folder.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from services.assembly import build_cores
from services.config.scenario import Scenario, dump_scenario
from services.launch.errors import RunFailed
from services.launch.networked import NetworkOptions, run_networked
from services.recorder.decided import DecidedRule, DecidedWatch
from services.recorder.mcap_writer import Recording
from services.recorder.outputs import RecorderSink, finish_run, run_metadata
from services.runtime.inprocess import run_inprocess

__all__ = ["LATENESS_WARN_NS", "RUNTIMES", "default_out_dir", "machine_line",
           "realtime_cause_lines", "realtime_timing_warnings", "run_scenario"]

RUNTIMES: tuple[str, ...] = ("lockstep", "realtime", "inprocess")


def default_out_dir(s: Scenario) -> Path:
    return Path("out") / s.name


def _run_inprocess(s: Scenario, out: Path, quiet: bool,
                   decided: DecidedRule | None = None,
                   on_recording: Callable[[Recording], None] | None = None) -> dict[str, Any]:
    cores = build_cores(s)
    # The recorder keeps what it writes: metrics, force.png and the verdict are made
    # from it, without reading and decoding the file again (a fifth of a suite point).
    sink = RecorderSink.open(out / "recording.mcap", rig=s.rig,
                             metadata=run_metadata(s, "inprocess", 0), keep=True)
    watch = DecidedWatch(decided, sink) if decided is not None else None
    t_start = time.monotonic()
    try:
        summary = run_inprocess(cores, s.duration_ns, watch or sink, rig=s.rig,
                                stop=watch.decided if watch is not None else None)
    finally:
        sink.stop()
        for c in cores:
            close = getattr(getattr(c, "plant", None), "close", None)
            if close is not None:
                close()
    wall = time.monotonic() - t_start
    if not quiet:
        print(f"inprocess: {s.duration_s:.1f} s simulated in {wall:.1f} s "
              f"({s.duration_s / wall:.1f}x real time)", file=sys.stderr)
    extra: dict[str, Any] = {"published": summary.published}
    if watch is not None:
        # Simulated time at which the decided run ended (None: it ran to the end).
        extra["stopped_early_at_s"] = (summary.final_ns * 1e-9 if summary.stopped_early
                                       else None)
        extra["stopped_early_why"] = watch.why if summary.stopped_early else None
    kept = sink.recorder.kept
    assert kept is not None
    if on_recording is not None:
        on_recording(kept)
    return finish_run(s, "inprocess", out, wall, dict(sink.invalid), extra, recording=kept)


def run_scenario(
    s: Scenario,
    runtime: str,
    out_dir: Path | str | None = None,
    *,
    controller_cmd: str | None = None,
    quiet: bool = True,
    net: NetworkOptions | None = None,
    separate: bool = False,
    shared: bool = False,
    decided: DecidedRule | None = None,
    ros2_controller_cmd: str | None = None,
    recorder_process: bool = False,
    on_recording: Callable[[Recording], None] | None = None,
) -> dict[str, Any]:
    """Run ``s`` and write recording.mcap, metrics.json, force.png (and logs) to ``out_dir``.

    ``decided``: end the run as soon as its verdict is final (in-process and hosted
    lockstep runs; ``stopped_early_at_s`` in the metrics, ``services.recorder.decided``).

    ``separate``: lockstep with every service in its own process (by default the
    emulated hardware shares the launcher's process). ``shared``: realtime with the
    emulated hardware in one process (by default one process per service).
    ``ros2_controller_cmd``: a ROS 2 controller, run beside the ROS 2 bridge
    (docs/ros2.md) in place of the built-in controller. ``recorder_process``:
    lockstep with the recorder as a process of its own (by default the launcher
    records; realtime always has the recorder process). ``on_recording``: called with
    the recording's messages as the recorder kept them, where this process recorded
    (in-process, lockstep): a caller that judges the run then need not read the file.
    Returns the metrics dict. Raises :class:`RunFailed` when the run did not
    complete, and before anything is written when the request cannot run.
    """
    if runtime not in RUNTIMES:
        raise RunFailed(f"unknown runtime {runtime!r} (known: {', '.join(RUNTIMES)})")
    if runtime == "inprocess" and controller_cmd:
        raise RunFailed("--controller needs a networked runtime (lockstep or realtime): "
                        "in-process runs every core in this one process")
    if ros2_controller_cmd is not None:
        _check_ros2(runtime, controller_cmd)
    if recorder_process and runtime != "lockstep":
        raise RunFailed("--recorder-process is lockstep's: realtime always records in a "
                        "process of its own, in-process in the run's process")
    if shared and runtime != "realtime":
        raise RunFailed("--shared-emulator is realtime's: lockstep shares the emulated "
                        "hardware already (unless --separate-processes), in-process all cores")
    out = Path(out_dir) if out_dir is not None else default_out_dir(s)
    out.mkdir(parents=True, exist_ok=True)
    (out / "scenario.resolved.yaml").write_text(dump_scenario(s), encoding="utf-8")
    if runtime == "inprocess":
        return _run_inprocess(s, out, quiet, decided, on_recording)
    return run_networked(s, runtime, out, controller_cmd=controller_cmd, quiet=quiet,
                         net=net, separate=separate, shared=shared,
                         ros2_cmd=ros2_controller_cmd, recorder_process=recorder_process,
                         decided=decided, on_recording=on_recording)


def _check_ros2(runtime: str, controller_cmd: str | None) -> None:
    from services.ros2 import rclpy_missing

    if controller_cmd:
        raise RunFailed("--controller and --ros2-controller: one controller per run")
    if runtime == "inprocess":
        raise RunFailed("--ros2-controller needs a networked runtime (lockstep or realtime)")
    why = rclpy_missing()
    if why is not None:
        raise RunFailed(f"--ros2-controller: {why}")


#: A realtime service whose timers fire later than this at p99 did not keep the
#: configured timing (ns): one physics step of the default scenarios.
LATENESS_WARN_NS = 1_000_000


def realtime_timing_warnings(metrics: Mapping[str, Any],
                             lateness_warn_ns: float = LATENESS_WARN_NS) -> list[str]:
    """One line per realtime service whose timers ran late: p99 lateness above
    ``lateness_warn_ns`` (each service's ServiceStats, ``service_period`` in metrics),
    with what its loop was doing before its late timers (``realtime_timing``)."""
    out = []
    causes = metrics.get("realtime_timing") or {}
    for name, v in sorted((metrics.get("service_period") or {}).items()):
        p99 = v.get("lateness_p99_ns")
        if isinstance(p99, (int, float)) and p99 > lateness_warn_ns:
            mx = v.get("lateness_max_ns") or 0.0
            out.append(f"{name}: timers late by {p99 / 1e6:.1f} ms at p99 (max {mx / 1e6:.1f} ms),"
                       f" {v.get('overruns', 0):.0f} overruns{_cause(causes.get(name) or {})}")
    if out:
        out += realtime_cause_lines(metrics)
    return out


def realtime_cause_lines(metrics: Mapping[str, Any]) -> list[str]:
    """Realtime troubles beside the timers' (they are among
    :func:`realtime_timing_warnings`' lines when timers were late too): a put held in a
    sender thread, messages a full send queue dropped, a swapped controller that waited
    for a CPU."""
    return _tx_lines(metrics) + _sensor_lines(metrics) + _controller_lines(metrics)


def _sensor_lines(metrics: Mapping[str, Any]) -> list[str]:
    """Samples the sensor did not publish because the plant's truth it had was more than
    one sensor period old (``FtSensorCore.max_truth_age_ns``): a plant that fell behind
    its deadlines costs samples, which a user otherwise sees only as a lower count."""
    st = (metrics.get("services") or {}).get("ft_sensor")
    v = st.get("values") or {} if isinstance(st, Mapping) else {}
    stale = float(v.get("count.samples_stale_truth", 0.0))
    if stale <= 0:
        return []
    instants = float(v.get("count.samples_taken", 0.0)) + float(
        v.get("count.samples_missing_truth", 0.0))
    return [f"ft_sensor: {stale:.0f} of {instants:.0f} samples not published: the plant's truth "
            "was more than one sensor period old at the sample instant (the plant ran late)"]


#: A put that waited this long in a realtime session's sender thread is named (ns).
PUT_WARN_NS = 100_000_000


def _tx_lines(metrics: Mapping[str, Any]) -> list[str]:
    """The realtime sender threads' figures (``tx.*``, services/runtime/realtime_tx.py)
    when a put was held or messages were lost, once per session."""
    out, seen = [], set()
    for name, st in sorted((metrics.get("services") or {}).items()):
        v = st.get("values") or {} if isinstance(st, Mapping) else {}
        key = (v.get("tx.queued"), v.get("tx.put_max_ns"))
        if "tx.queued" not in v or key in seen:  # a group's members share one sender
            continue
        seen.add(key)
        lost, longest = v.get("tx.overflow", 0.0), v.get("tx.put_max_ns", 0.0)
        if lost:
            out.append(f"{name}: {lost:.0f} messages dropped, the session's send queue full "
                       "(a rig process it blocks for, the recorder or the emulated hardware, "
                       "stopped reading)")
        if longest > PUT_WARN_NS:
            out.append(f"{name}: a Zenoh put waited {longest / 1e6:.0f} ms in the sender "
                       "thread (a slow subscriber the rig blocks for); the loop went on, the "
                       "messages behind it reached the recorder that much later")
    return out


def _controller_lines(metrics: Mapping[str, Any]) -> list[str]:
    """What the swapped controller got from the OS (``controller_scheduling``), when it
    waited for a CPU a noticeable share of the run."""
    c = metrics.get("controller_scheduling")
    if not isinstance(c, Mapping):
        return []
    rq, cpu, span = (float(c.get(k, 0.0)) for k in ("runqueue_s", "cpu_s", "span_s"))
    if span <= 0 or rq < 0.1 * span:
        return []
    policy = str(c.get("policy", "not set"))
    return [f"controller: the swapped controller ({policy}) waited {rq:.1f} s of the {span:g} s "
            f"run for a CPU (it ran {cpu:.1f} s), so it answered late or not at all; under "
            "FORCEHIL_RT=1 the rig's processes run first: it needs SCHED_FIFO (the launcher "
            "asks for priority 40, which needs CAP_SYS_NICE; or `chrt -f 40 CMD`) or a "
            "machine with a free core (docs/runtimes.md)"]


def _cause(c: Mapping[str, Any]) -> str:
    """Where the time went before the late timers, in words (empty when unknown)."""
    phase = c.get("phase")
    if not isinstance(phase, str):
        return ""
    off = float(c.get("offcpu_share", 0.0))
    rq = c.get("runqueue_share_of_offcpu")
    where = f"; before them the loop was mostly in {phase} ({100 * off:.0f} % of it off CPU"
    steal = c.get("steal_share")
    if isinstance(rq, (int, float)) and off > 0.5:
        where += (", on the OS run queue: the CPUs were busy" if rq > 0.5 else
                  ", not on the run queue: blocked (the GIL, a held Zenoh put) or on a CPU "
                  "the hypervisor took")
    if isinstance(steal, (int, float)) and steal > 0.02:
        where += f"; the hypervisor took {100 * steal:.0f} % of the CPUs"
    return where + ")"


def machine_line(metrics: Mapping[str, Any]) -> str | None:
    """The bare loop's lateness beside a realtime run (``machine_probe``), in words."""
    from services.runtime.machine_probe import machine_line as line

    probe = metrics.get("machine_probe")
    return line(probe) if isinstance(probe, dict) else None
