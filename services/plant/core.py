"""PlantCore: any :class:`~services.plant.base.Plant` as a service core.

One physics step per wake-up, one ``GroundTruth`` per step. Joint velocity
targets are latched at tick boundaries only (``apply_ns`` on), which is what makes
a run deterministic whatever the transport's arrival times (notes: inputs latched
on arrival time are not).

Timing: the core's physics time is the rig time of :meth:`start` plus the plant's
own ``sim_ns``. The step from tick ``t`` to ``t + step`` runs at the wake-up
``t + step`` and uses the newest targets with ``apply_ns <= t``; targets delivered
at ``t + step`` itself (deliveries come before timers) apply from the next step.
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Sequence

import numpy as np

from protocol import GroundTruth, JointTargets, Message, Topic
from protocol.messages import MAX_TRACE_STEPS
from services.core import REJECT_EVENT_INTERVAL_NS, Outbound, ServiceCore
from services.plant.base import Plant, PlantTruth

__all__ = ["MAX_PENDING_TARGETS", "PlantCore", "ground_truth_message"]

#: Future-dated targets held at most; beyond it the latest-dated ones are dropped
#: (and counted), so a flood of messages cannot grow memory.
MAX_PENDING_TARGETS = 1024


def _or(acc: list[bool], flags: Sequence[bool]) -> list[bool]:
    if not any(flags):  # the usual step: nothing to add (acc holds bools only)
        return acc if acc else [False] * len(flags)
    if not acc:
        return [bool(f) for f in flags]
    return [a or bool(f) for a, f in zip(acc, flags, strict=True)]


def _floats(a: np.ndarray) -> tuple[float, ...]:
    # ndarray.tolist() of a float64 array gives exactly float(x) of each element in
    # one C call; a generator of float() costs ~1 µs per element, at 1 kHz x 40.
    if type(a) is np.ndarray and a.dtype == np.float64:
        return tuple(a.tolist())
    return tuple(float(x) for x in a)


def ground_truth_message(
    truth: PlantTruth,
    seq: int,
    stamp_ns: int,
    source: str = "plant",
    time_offset_ns: int = 0,
    *,
    wrench_trace: tuple[float, ...] = (),
    at_position_limit: tuple[bool, ...] | None = None,
    at_effort_limit: tuple[bool, ...] | None = None,
) -> GroundTruth:
    """The wire message for ``truth``; ``sim_ns`` is shifted by ``time_offset_ns``.

    ``wrench_trace`` and the limit flags cover the steps since the previous
    message when the plant does not publish every step.
    """
    return GroundTruth(
        seq=seq,
        stamp_ns=stamp_ns,
        source=source,
        sim_ns=truth.sim_ns + time_offset_ns,
        q_rad=_floats(truth.q),
        qdot_rad_s=_floats(truth.qdot),
        tool_position_m=_floats(truth.tool_position_m),
        tool_orientation_xyzw=_floats(truth.tool_orientation_xyzw),
        tool_twist=_floats(truth.tool_twist),
        wrench_sensor=_floats(truth.wrench_sensor),
        wrench_base=_floats(truth.wrench_base),
        contact=bool(truth.contact),
        penetration_m=max(0.0, float(truth.penetration_m)),
        at_position_limit=(tuple(map(bool, truth.at_position_limit))
                           if at_position_limit is None else at_position_limit),
        at_effort_limit=(tuple(map(bool, truth.at_effort_limit))
                         if at_effort_limit is None else at_effort_limit),
        wrench_trace=wrench_trace,
    )


class PlantCore(ServiceCore):
    """Steps ``plant`` once per wake-up and publishes its truth.

    publish_periods_ns: truth is published at the instants on any of these
        grids (``k * period``, e.g. the sensor's and the robot's periods), and at
        start; the wrenches of the steps in between travel in ``wrench_trace``
        and limit hits in between are OR-ed into the flags. ``None``: every step
        (what a realtime plant does, so consumers never wait a period for truth).

    Counters: ``rejected["plant/joint_targets"]`` (wrong joint count, non-finite, or
    pending overflow), ``applied_targets``.
    """

    name = "plant"
    inputs = (Topic.JOINT_TARGETS,)
    outputs = (Topic.TRUTH, Topic.EVENTS)
    lazy = True
    passive_inputs = (Topic.JOINT_TARGETS,)

    def __init__(self, plant: Plant, publish_periods_ns: Sequence[int] | None = None):
        super().__init__()
        self.plant = plant
        if publish_periods_ns is not None:
            for p in publish_periods_ns:
                if not isinstance(p, int) or p <= 0 or p % plant.step_ns:
                    raise ValueError(f"publish_periods_ns: {p} is not a whole number of "
                                     f"physics steps ({plant.step_ns} ns)")
            if (max(publish_periods_ns) // plant.step_ns) > MAX_TRACE_STEPS:
                raise ValueError(f"publish_periods_ns: longer than {MAX_TRACE_STEPS} steps")
        self._periods = tuple(publish_periods_ns) if publish_periods_ns else None
        self._trace: list[float] = []
        self._pos_hits: list[bool] = []
        self._eff_hits: list[bool] = []
        self._n = len(plant.joint_names)
        self._t0: int | None = None
        # Sorted by (apply_ns, arrival index): ties keep arrival order.
        self._pending: list[tuple[int, int, tuple[float, ...]]] = []
        self._arrivals = 0
        self.applied_targets = 0

    @property
    def sim_ns(self) -> int:
        """Physics time on the rig's time base (ns)."""
        if self._t0 is None:
            raise RuntimeError("PlantCore.start has not been called")
        return self._t0 + self.plant.sim_ns

    def _truth_out(self, now_ns: int) -> Outbound:
        assert self._t0 is not None
        truth = self.plant.truth()
        pos = eff = None
        if self._pos_hits:
            pos = tuple(_or(self._pos_hits, truth.at_position_limit))
        if self._eff_hits:
            eff = tuple(_or(self._eff_hits, truth.at_effort_limit))
        msg = ground_truth_message(
            truth, self.next_seq(Topic.TRUTH), now_ns, self.name, self._t0,
            wrench_trace=tuple(self._trace), at_position_limit=pos, at_effort_limit=eff,
        )
        self._trace.clear()
        self._pos_hits, self._eff_hits = [], []
        return Outbound(Topic.TRUTH, msg)

    def start(self, now_ns: int) -> list[Outbound]:
        if self._t0 is not None:
            raise RuntimeError("PlantCore.start called twice")
        self._t0 = now_ns - self.plant.sim_ns
        return [self._truth_out(now_ns)]

    def _reject(self, topic: Topic, now_ns: int, detail: str) -> list[Outbound]:
        self.rejected[topic.value] += 1
        last = self._last_reject_event_ns.get(topic.value)
        if last is not None and now_ns - last < REJECT_EVENT_INTERVAL_NS:
            return []
        self._last_reject_event_ns[topic.value] = now_ns
        return [
            self.event(
                now_ns, "rejected_message", "warning", f"plant rejected {topic.value}: {detail}",
                count=self.rejected[topic.value],
            )
        ]

    def on_message(self, topic: Topic, message: Message, now_ns: int) -> list[Outbound]:
        if topic is not Topic.JOINT_TARGETS or not isinstance(message, JointTargets):
            return self._reject(topic, now_ns, f"unexpected {type(message).__name__}")
        qdot = message.qdot_rad_s
        if len(qdot) != self._n:
            return self._reject(
                topic, now_ns, f"{len(qdot)} joint velocities, the arm has {self._n}"
            )
        try:
            # One float conversion per element, then one finiteness check on the sum:
            # a NaN or inf in any element makes the sum non-finite; a finite-element
            # sum that overflows falls back to the per-element check.
            values = tuple(map(float, qdot))
            finite = math.isfinite(sum(values)) or all(map(math.isfinite, values))
        except (TypeError, ValueError, OverflowError):
            finite = False
        if not finite:
            return self._reject(topic, now_ns, "non-finite joint velocity")
        entry = (message.apply_ns, self._arrivals, values)
        self._arrivals += 1
        bisect.insort(self._pending, entry)
        if len(self._pending) > MAX_PENDING_TARGETS:
            self._pending.pop()
            return self._reject(topic, now_ns, f"more than {MAX_PENDING_TARGETS} pending targets")
        return []

    def on_timer(self, now_ns: int) -> list[Outbound]:
        # The core wakes only at the instants it publishes at (every step when it
        # publishes every step): it steps the physics through every step up to
        # `now_ns`, each with the newest target due by its tick, and publishes the
        # truth of the last. Nobody observes the plant in between, so a lockstep
        # master need not visit those instants for it.
        if self._t0 is None:
            raise RuntimeError("PlantCore.start has not been called")
        out: list[Outbound] = []
        plant, t0, periods = self.plant, self._t0, self._periods
        trace = self._trace
        for _ in range(MAX_TRACE_STEPS + 1):
            tick = t0 + plant.sim_ns
            if tick >= now_ns:
                break
            self._step_once(tick)
            t = t0 + plant.sim_ns
            # On any publish grid: some t % p is 0 (not all are non-zero).
            if periods is None or not all(map(t.__mod__, periods)):
                out.append(self._truth_out(now_ns))
            else:
                wrench, at_pos, at_eff = plant.step_trace()
                trace.extend(wrench)
                self._pos_hits = _or(self._pos_hits, at_pos)
                self._eff_hits = _or(self._eff_hits, at_eff)
        return out

    def _step_once(self, tick: int | None = None) -> None:
        """One physics step from ``tick`` (default: now) with the newest target due by it."""
        if tick is None:
            tick = self.sim_ns
        # The newest target due by this tick wins; older due ones are superseded.
        pending = self._pending
        if pending and pending[0][0] <= tick:
            due = bisect.bisect_right(pending, tick, key=lambda e: e[0])
            self.plant.set_joint_velocity_targets(np.array(pending[due - 1][2]))
            self.applied_targets += 1
            del pending[:due]
        self.plant.step()

    def next_wakeup_ns(self) -> int | None:
        if self._t0 is None:
            return None
        t = self.sim_ns
        if self._periods is None:
            return t + self.plant.step_ns
        return min((t // p + 1) * p for p in self._periods)
