"""What a run says about itself: the suite's verdict and loud warnings, for every run.

``forcehil run`` and every suite point judge their recording with the same
criterion (``services/apps/suite/criterion.py``), so a run's ``metrics.json``
carries ``verdict`` (stable or not, with reasons) and ``warnings``: what went
wrong that a mean and a std hide:

- rejected commands above :data:`REJECTED_WARN_SHARE` of those the controller sent;
- a watchdog stop or a protective stop (any robot stop event);
- a robot that never moved: the tool's largest distance from where it started,
  in ground truth, below :data:`NEVER_MOVED_M`.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

from services.apps.suite.criterion import DEFAULT_CRITERION, StabilityCriterion, Verdict, judge
from services.config.scenario import Scenario

if TYPE_CHECKING:
    from services.recorder.mcap_writer import Recording

__all__ = ["NEVER_MOVED_M", "REJECTED_WARN_SHARE", "judge_run", "reject_examples",
           "run_warnings", "tool_travel_m"]

#: Share of the controller's commands the robot may reject before a run warns.
REJECTED_WARN_SHARE = 0.02
#: Largest tool travel (m) of a robot that "never moved" (sensor-noise scale motion).
NEVER_MOVED_M = 1e-4


def tool_travel_m(recording: Any) -> float | None:
    """The tool's largest distance from its first ground-truth position, None without truth."""
    from protocol import GroundTruth

    p0: tuple[float, ...] | None = None
    far = 0.0
    for m in recording:
        msg = m.message
        if not isinstance(msg, GroundTruth):
            continue
        p = msg.tool_position_m
        if p0 is None:
            p0 = p
            continue
        d = math.dist(p, p0)
        if d > far:
            far = d
    return None if p0 is None else far


def _commands(m: Mapping[str, Any]) -> tuple[float, float]:
    """(commands the robot server received, of them rejected) from a run's metrics."""
    sent = sum(float(n) for k, n in dict(m.get("messages") or {}).items()
               if k.endswith("/robot/command"))
    by = dict((m.get("rejected") or {}).get("by_service") or {})
    rejected = float(dict(by.get("robot_server") or {}).get("robot/command", 0.0))
    return sent, rejected


_REJECTED_COMMAND = re.compile(r"on robot/command: (\w+): (\w+): (.*)$")


def reject_examples(recording: Any) -> dict[str, str]:
    """Per rule the robot server applied (``future``, ``stale``, ...), its first rejection.

    From the robot server's rate-limited ``rejected_message`` events: every rule that
    rejected a command has at least one.
    """
    from protocol import Event

    out: dict[str, str] = {}
    for m in recording:
        ev = m.message
        if isinstance(ev, Event) and ev.kind == "rejected_message" \
                and ev.source == "robot_server":
            hit = _REJECTED_COMMAND.search(ev.detail)
            if hit:
                out.setdefault(hit.group(2), f"{hit.group(1)} {hit.group(3)}")
    return out


def run_warnings(m: Mapping[str, Any], travel_m: float | None,
                 reject_rules: Mapping[str, str] | None = None) -> list[str]:
    """The loud warnings of a run (module doc), from its metrics and tool travel.

    reject_rules: :func:`reject_examples` of the run (named in the warning).
    """
    out: list[str] = []
    sent, rejected = _commands(m)
    if sent > 0 and rejected / sent > REJECTED_WARN_SHARE:
        why = (" (" + "; ".join(f"{k}: e.g. {v}" for k, v in sorted(reject_rules.items())) + ")"
               if reject_rules else "")
        out.append(f"the robot rejected {int(rejected)} of {int(sent)} commands "
                   f"({100 * rejected / sent:.0f} %){why}: see rejected_message events; "
                   "PROTOCOL.md 'Timing contract'")
    elif sent == 0 and m.get("runtime") != "inprocess":
        out.append("the controller sent no command")
    for kind, n in sorted(dict(m.get("stop_event_counts") or {}).items()):
        if n:
            first = next((e for e in m.get("stop_events") or () if e.get("kind") == kind), None)
            at = f", first at t = {first['t_s']:.3f} s: {first['detail']}" if first else ""
            out.append(f"{kind} x{int(n)}{at}")
    if travel_m is not None and travel_m < NEVER_MOVED_M:
        out.append(f"the robot never moved (tool travel {1e3 * travel_m:.3f} mm)")
    return out


def judge_run(s: Scenario, out: Path, m: Mapping[str, Any], *,
              criterion: StabilityCriterion = DEFAULT_CRITERION,
              recording: Recording | None = None) -> tuple[Verdict, list[str]]:
    """The verdict and warnings of the run of ``s`` whose outputs are in ``out``
    (``recording``: its recording as the writer kept it, instead of reading the file)."""
    from protocol import Event, GroundTruth, WrenchSample
    from services.recorder.mcap_writer import read_recording
    from services.recorder.metrics import pressing_force

    types = [WrenchSample, GroundTruth, Event]
    rec = (recording.only(types) if recording is not None
           else read_recording(out / "recording.mcap", types=types))
    normal = m.get("normal_sensor") or (0.0, 0.0, 1.0)
    t, f = pressing_force(rec, normal_sensor=normal, t0_ns=int(m.get("t0_ns") or 0))
    v = judge(t, f, F_d=s.desired_force_N, steady_from_s=s.steady_from_s,
              stops=m.get("stop_event_counts") or {}, settle_time_s=m.get("settle_time_s"),
              criterion=criterion,
              # A decided run (services/recorder/decided.py) ended before its steady window.
              stopped_early=m.get("stopped_early_at_s") is not None)
    return v, run_warnings(m, tool_travel_m(rec), reject_examples(rec))
