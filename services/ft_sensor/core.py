"""``FtSensorCore``: the emulated F/T sensor as a deterministic service core.

Every GroundTruth updates the anti-alias filter once (one update per physics
step, timed by the message's ``sim_ns``). On the period grid ``k * period_ns``
the core samples the filtered wrench as it stood at that instant, adds the
sensor's errors, and sends the sample into its output link; what the link
delivers is published as :class:`~protocol.WrenchSample` on ``Topic.WRENCH``.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from protocol import GroundTruth, Message, Topic, WrenchSample
from services.core import Outbound, ServiceCore
from services.ft_sensor.filters import ButterworthLowpass
from services.ft_sensor.model import SensorModel
from services.links import Link, LinkConfig

__all__ = ["MAX_CATCHUP_SAMPLES", "MAX_GAP_STEPS", "FtSensorCore", "quaternion_to_matrix"]

#: A truth gap longer than this many physics steps re-initialises the filter
#: instead of replaying it step by step (bounds the work per message).
MAX_GAP_STEPS = 10_000
#: At most this many grid instants are sampled individually after a time jump;
#: older ones are counted as skipped.
MAX_CATCHUP_SAMPLES = 10_000


def quaternion_to_matrix(xyzw: tuple[float, ...] | np.ndarray) -> np.ndarray:
    """Rotation matrix of a unit quaternion (x, y, z, w); normalises it first."""
    x, y, z, w = (float(v) for v in xyzw)
    n = math.sqrt(x * x + y * y + z * z + w * w)
    x, y, z, w = x / n, y / n, z / n, w / n
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


@dataclass(frozen=True)
class _Sample:
    """A sample in flight on the output link (seq and stamp are set on delivery)."""

    sample_ns: int
    force_N: tuple[float, ...]
    torque_Nm: tuple[float, ...]
    saturated: bool


class FtSensorCore(ServiceCore):
    """The F/T sensor service.

    model: the sensor model.
    link: the sensor -> controller link model.
    physics_step_ns: the plant's step; ``model.period_ms`` must be a whole multiple.
    rng: randomness (one child stream for the sensor's noise and drift, one for the link).
    link_min_delay_ns: the link's delivery floor; ``None`` means one physics step.
    max_truth_age_ns: a sample instant with no GroundTruth at most this old is
        not published (counted in ``samples_missing_truth``); ``None`` means one period.
    """

    name = "ft_sensor"
    inputs = (Topic.TRUTH,)
    outputs = (Topic.WRENCH, Topic.EVENTS)
    passive_inputs = (Topic.TRUTH,)

    def __init__(
        self,
        model: SensorModel,
        link: LinkConfig,
        physics_step_ns: int,
        rng: np.random.Generator,
        *,
        link_min_delay_ns: int | None = None,
        max_truth_age_ns: int | None = None,
    ) -> None:
        super().__init__()
        if isinstance(physics_step_ns, bool) or not isinstance(physics_step_ns, int) \
                or physics_step_ns <= 0:
            raise ValueError(f"physics_step_ns: {physics_step_ns!r} must be an int > 0")
        period_ns = model.period_ns
        if abs(model.period_ms * 1e6 - period_ns) > 1e-3 or period_ns % physics_step_ns != 0:
            raise ValueError(
                f"period_ms: {model.period_ms:g} ms is not a whole multiple of the physics step "
                f"({physics_step_ns / 1e6:g} ms)"
            )
        rate_hz = 1e9 / physics_step_ns
        if model.lowpass_order > 0 and model.lowpass_cutoff_hz >= rate_hz / 2:
            raise ValueError(
                f"lowpass_cutoff_hz: {model.lowpass_cutoff_hz:g} Hz must be below half the "
                f"physics rate ({rate_hz / 2:g} Hz)"
            )
        if max_truth_age_ns is not None and max_truth_age_ns < 0:
            raise ValueError(f"max_truth_age_ns: {max_truth_age_ns!r} must be >= 0")
        self.model = model
        self.link_config = link
        self.physics_step_ns = physics_step_ns
        self.period_ns = period_ns
        self.max_truth_age_ns = period_ns if max_truth_age_ns is None else max_truth_age_ns
        sensor_rng, link_rng = rng.spawn(2)
        self._rng = sensor_rng
        self.link: Link[_Sample] = Link(
            link, link_rng, physics_step_ns if link_min_delay_ns is None else link_min_delay_ns
        )
        self._filter = ButterworthLowpass(model.lowpass_order, model.lowpass_cutoff_hz, rate_hz)
        self._noise_std = np.array(model.noise_std_N + model.noise_std_Nm, dtype=np.float64)
        self._bias = np.array(model.bias_N + model.bias_Nm, dtype=np.float64)
        self._drift_step_std = np.array(
            model.drift_std_N_per_sqrt_s + model.drift_std_Nm_per_sqrt_s, dtype=np.float64
        ) * math.sqrt(period_ns / 1e9)
        self._drift = np.zeros(6)
        self._quant = np.array([model.quantisation_N] * 3 + [model.quantisation_Nm] * 3)
        limits = np.full(6, np.inf)
        if model.saturation_N is not None:
            limits[:3] = model.saturation_N
        if model.saturation_Nm is not None:
            limits[3:] = model.saturation_Nm
        self._limits = limits
        self._saturates = bool(np.isfinite(limits).any())
        self._quantise = bool((self._quant > 0).any())
        self._quant_safe = np.where(self._quant > 0, self._quant, 1.0)
        self._tool_gravity = model.tool_mass_kg > 0 and not model.gravity_compensation
        self._weight_base = np.array([0.0, 0.0, -model.tool_mass_kg * model.gravity_m_s2])
        self._com = np.array(model.tool_com_m, dtype=np.float64)

        self._started = False
        self._grid_ns = 0  # next grid instant not yet captured
        self._captured: deque[tuple[int, np.ndarray | None]] = deque()
        self._pending_drift_steps = 0
        self._last_sim_ns: int | None = None
        self._last_input: list[float] | None = None
        self.counters: dict[str, int] = {
            "truth_received": 0,
            "truth_out_of_order": 0,
            "truth_gaps": 0,
            "samples_taken": 0,
            "samples_missing_truth": 0,
            "samples_stale_truth": 0,
            "samples_skipped": 0,
            "samples_saturated": 0,
            "samples_published": 0,
        }

    # -- sensor physics ----------------------------------------------------------
    def measured_input(self, truth: GroundTruth,
                       wrench: Sequence[float] | None = None) -> np.ndarray:
        """The wrench the transducer sees: the true wrench, plus the tool's weight if raw.

        ``wrench``: one entry of ``truth.wrench_trace`` instead of ``wrench_sensor``
        (the tool orientation of ``truth`` is used for its weight: it changes
        negligibly within one publish period).
        """
        w = np.array(truth.wrench_sensor if wrench is None else wrench, dtype=np.float64)
        if self._tool_gravity:
            rot = quaternion_to_matrix(truth.tool_orientation_xyzw)
            force = rot.T @ self._weight_base
            w[:3] += force
            w[3:] += np.cross(self._com, force)
        return w

    def _measured_floats(self, truth: GroundTruth,
                         wrench: Sequence[float] | None = None) -> list[float]:
        """:meth:`measured_input` as a list of floats (what the filter works on)."""
        if self._tool_gravity:
            values: list[float] = self.measured_input(truth, wrench).tolist()
            return values
        # float() of each element: what the float64 array and its tolist() gave.
        return list(map(float, truth.wrench_sensor if wrench is None else wrench))

    def _filter_truth(self, sim_ns: int, w: list[float]) -> None:
        if self._last_sim_ns is None or self._last_input is None:
            self._filter.reset(np.array(w))
        else:
            steps = max(1, round((sim_ns - self._last_sim_ns) / self.physics_step_ns))
            if steps > MAX_GAP_STEPS:
                self.counters["truth_gaps"] += 1
                self._filter.reset(np.array(w))
            else:
                if steps > 1:
                    self.counters["truth_gaps"] += 1
                    # The missing steps hold the previous input (zero-order hold).
                    for _ in range(steps - 1):
                        self._filter.step_floats(self._last_input)
                self._filter.step_floats(w)
        self._last_sim_ns = sim_ns
        self._last_input = w

    def _capture_until(self, limit_ns: int) -> None:
        """Capture the filtered wrench for every grid instant <= ``limit_ns``."""
        if limit_ns < self._grid_ns:
            return
        count = (limit_ns - self._grid_ns) // self.period_ns + 1
        if count > MAX_CATCHUP_SAMPLES:
            skipped = count - MAX_CATCHUP_SAMPLES
            self.counters["samples_skipped"] += skipped
            self._pending_drift_steps += skipped
            self._grid_ns += skipped * self.period_ns
            count = MAX_CATCHUP_SAMPLES
        for _ in range(count):
            g = self._grid_ns
            value: np.ndarray | None = None
            if self._last_sim_ns is not None and self._last_sim_ns <= g \
                    and g - self._last_sim_ns <= self.max_truth_age_ns:
                value = self._filter.output
            elif self._last_sim_ns is not None and self._last_sim_ns <= g:
                # a truth, but too old: the plant fell behind (not the start of a run)
                self.counters["samples_stale_truth"] += 1
            self._captured.append((g, value))
            self._grid_ns += self.period_ns

    def _take_sample(self, sample_ns: int, filtered: np.ndarray | None) -> None:
        steps = 1 + self._pending_drift_steps
        self._pending_drift_steps = 0
        # Drawn whether or not each error is enabled, so switching one error on
        # does not change the random sequence of the others.
        z = self._rng.standard_normal(12)
        if steps == 1:
            self._drift += self._drift_step_std * z[:6]
        else:
            self._drift += self._drift_step_std * math.sqrt(steps) * z[:6]
        if filtered is None:
            self.counters["samples_missing_truth"] += 1
            return
        self.counters["samples_taken"] += 1
        value = filtered + self._bias + self._drift + self._noise_std * z[6:]
        if self._quantise:
            q = self._quant_safe
            value = np.where(self._quant > 0, np.round(value / q) * q, value)
        saturated = False
        if self._saturates and bool(np.any(np.abs(value) > self._limits)):
            saturated = True
            self.counters["samples_saturated"] += 1
            value = np.clip(value, -self._limits, self._limits)
        v = value.tolist()
        self.link.send(_Sample(sample_ns, tuple(v[:3]), tuple(v[3:]), saturated), sample_ns)

    def _publish_due(self, now_ns: int) -> list[Outbound]:
        out: list[Outbound] = []
        for s in self.link.pop_due(now_ns):
            msg = WrenchSample(
                seq=self.next_seq(Topic.WRENCH),
                stamp_ns=now_ns,
                source=self.name,
                sample_ns=s.sample_ns,
                force_N=s.force_N,
                torque_Nm=s.torque_Nm,
                saturated=s.saturated,
            )
            out.append(Outbound(Topic.WRENCH, msg))
        self.counters["samples_published"] += len(out)
        return out

    # -- ServiceCore -------------------------------------------------------------
    def start(self, now_ns: int) -> list[Outbound]:
        self._started = True
        # First grid instant at or after the start time.
        self._grid_ns = -(-now_ns // self.period_ns) * self.period_ns
        return []

    def on_message(self, topic: Topic, message: Message, now_ns: int) -> list[Outbound]:
        if topic is not Topic.TRUTH or not isinstance(message, GroundTruth):
            self.rejected[topic.value] += 1
            return []
        if self._last_sim_ns is not None and message.sim_ns <= self._last_sim_ns:
            self.counters["truth_out_of_order"] += 1
            return []
        if self._tool_gravity:
            qn = math.sqrt(sum(v * v for v in message.tool_orientation_xyzw))
            if not 0.5 < qn < 2.0:
                self.rejected[topic.value] += 1
                return []
        self.counters["truth_received"] += 1
        # The steps between the previous truth and this one (a plant that publishes
        # only at its consumers' instants): the filter still sees every step.
        trace = message.wrench_trace
        n = len(trace) // 6
        for i in range(n):
            t_i = message.sim_ns - (n - i) * self.physics_step_ns
            if self._last_sim_ns is not None and t_i <= self._last_sim_ns:
                continue
            if t_i > self._grid_ns:  # else _capture_until(t_i - 1) has nothing to do
                self._capture_until(t_i - 1)
            self._filter_truth(t_i, self._measured_floats(message, trace[6 * i: 6 * i + 6]))
        # Grid instants before this truth see the state as it was: capture them first,
        # so the result does not depend on how a runtime interleaves truths and timers.
        self._capture_until(message.sim_ns - 1)
        self._filter_truth(message.sim_ns, self._measured_floats(message))
        return []

    def on_timer(self, now_ns: int) -> list[Outbound]:
        self._capture_until(now_ns)
        while self._captured and self._captured[0][0] <= now_ns:
            g, value = self._captured.popleft()
            self._take_sample(g, value)
        return self._publish_due(now_ns)

    def next_wakeup_ns(self) -> int | None:
        candidates = [self._grid_ns]
        if self._captured:
            candidates.append(self._captured[0][0])
        due = self.link.next_due_ns()
        if due is not None:
            candidates.append(due)
        return min(candidates)

    def link_latencies(self) -> dict[str, float]:
        """The output link's counters and scheduled latencies (a host publishes them)."""
        return self.link.stats("wrench.")

    def stats_values(self) -> dict[str, float]:
        """Counters and link statistics, for a ServiceStats message."""
        values = {k: float(v) for k, v in self.counters.items()}
        values.update(self.link.stats("link.wrench."))
        return values
