"""A link: schedules each message sent on it for delivery later, or never.

The same code serves every runtime. In simulated time a delayed message is an
event at ``next_due_ns()``; in realtime the runtime calls ``pop_due(now)`` at
wall-clock deadlines. A :class:`Link` holds no clock: every call is given the
time, and all randomness comes from the generator handed to the constructor.
"""

from __future__ import annotations

import heapq
import math
from collections import deque
from dataclasses import dataclass
from typing import Generic, TypeVar

import numpy as np

from services.links.config import LinkConfig

__all__ = ["PARETO_CAP", "Delivery", "Link", "pareto_variate", "standard_variate"]

T = TypeVar("T")

#: netem's distribution tables are int16 in units of 1/8192: a standardised
#: variate never exceeds 32767/8192 (≈ 4.0).
PARETO_CAP = 32767 / 8192
#: netem's Pareto table uses shape a = 3.
_PARETO_SHAPE = 3.0
_SQRT2 = math.sqrt(2.0)


def pareto_variate(upper_tail: float) -> float:
    """netem's standardised Pareto value at upper-tail probability ``upper_tail`` (0..1].

    X = upper_tail**(-1/3) is Pareto(x_m = 1, a = 3) with mean 1.5; netem stores
    (X - 1.5) * 4/3, capped at :data:`PARETO_CAP`.
    """
    if upper_tail <= 0.0:
        return PARETO_CAP
    x = upper_tail ** (-1.0 / _PARETO_SHAPE)
    return min((x - 1.5) * (4.0 / 3.0), PARETO_CAP)


def standard_variate(distribution: str, z: float) -> float:
    """The standardised jitter variate of ``distribution`` for a standard-normal ``z``.

    Every distribution is a monotone transform of one standard-normal latent, so
    correlating the latent correlates the delays while each keeps its marginal
    distribution (a Gaussian copula; netem instead mixes uniforms, which shrinks
    the spread as correlation grows).
    """
    if distribution == "normal":
        return z
    upper = 0.5 * math.erfc(z / _SQRT2)  # 1 - Phi(z), exact in the upper tail
    if distribution == "uniform":
        return 1.0 - 2.0 * upper  # 2u - 1 in [-1, 1]
    if distribution == "pareto":
        return pareto_variate(upper)
    if distribution == "paretonormal":
        # netem pairs the normal and Pareto tables at the same quantile: (n + 3p) / 4.
        return 0.25 * z + 0.75 * pareto_variate(upper)
    raise ValueError(f"jitter_distribution: {distribution!r} has no variate")


@dataclass(frozen=True)
class Delivery(Generic[T]):
    """One message popped from a link.

    message: what was sent.
    sent_ns: the ``now_ns`` it was sent at.
    due_ns: when the link scheduled it (>= sent_ns + min_delay_ns).
    copy: 0 for the original, 1 for a duplicate.
    """

    message: T
    sent_ns: int
    due_ns: int
    copy: int


class Link(Generic[T]):
    """A one-way link with a :class:`LinkConfig` delay / loss model.

    config: the model.
    rng: the only source of randomness (the link spawns one child stream per
        mechanism — jitter, loss, duplication — so the streams are independent).
    min_delay_ns: floor on every delivery: ``due >= sent + min_delay_ns``
        (the rig sets one physics step for network links, so nothing is instantaneous).
    latency_window: how many recent realised latencies :meth:`latencies_ns` keeps.

    Counters: ``sent`` (calls to :meth:`send`), ``duplicated`` (sends that made a
    second copy), ``dropped`` (copies lost), ``delivered`` (copies popped); at any
    time ``sent + duplicated - dropped == delivered + pending``.
    """

    def __init__(
        self,
        config: LinkConfig,
        rng: np.random.Generator,
        min_delay_ns: int = 0,
        latency_window: int = 10_000,
    ) -> None:
        if not isinstance(config, LinkConfig):
            raise TypeError(f"config: expected LinkConfig, got {type(config).__name__}")
        if isinstance(min_delay_ns, bool) or not isinstance(min_delay_ns, int) or min_delay_ns < 0:
            raise ValueError(f"min_delay_ns: {min_delay_ns!r} must be an int >= 0")
        if isinstance(latency_window, bool) or not isinstance(latency_window, int) \
                or latency_window < 1:
            raise ValueError(f"latency_window: {latency_window!r} must be an int >= 1")
        #: The model (a frozen LinkConfig, fixed for the link's life: its derived
        #: values are read once, below).
        self.config = config
        self.min_delay_ns = min_delay_ns
        self._delay_ns = config.delay_ns
        self._jitter_ns = config.jitter_ns
        self._jitter = config.jitter_distribution
        self._dup_p = config.duplicate_probability
        #: No jitter, no loss, no duplicates: every send schedules one copy at a fixed delay.
        self._fixed_delay_ns: int | None = max(config.delay_ns, min_delay_ns) \
            if config.jitter_distribution == "none" and config.loss == "none" \
            and not config.duplicate_probability > 0 else None
        jitter_rng, loss_rng, dup_rng = rng.spawn(3)
        self._jitter_rng = jitter_rng
        self._loss_rng = loss_rng
        self._dup_rng = dup_rng
        self._rho = config.jitter_correlation
        self._rho_c = math.sqrt(max(0.0, 1.0 - self._rho * self._rho))
        self._latent: float | None = None
        self._ge_bad = False
        self._heap: list[tuple[int, int, int, int, T]] = []
        self._order = 0
        self._last_sent_ns: int | None = None
        self._last_due_ns: int | None = None
        self._latencies: deque[int] = deque(maxlen=latency_window)
        self._latency_count = 0
        self._latency_sum = 0
        self._latency_max = 0
        self._latency_min: int | None = None
        self.sent = 0
        self.dropped = 0
        self.duplicated = 0
        self.delivered = 0

    # -- the model ---------------------------------------------------------------
    def _draw_delay_ns(self) -> int:
        if self._jitter == "none":
            return self._delay_ns
        e = float(self._jitter_rng.standard_normal())
        if self._latent is None or self._rho == 0.0:
            z = e
        else:
            z = self._rho * self._latent + self._rho_c * e
        self._latent = z
        v = standard_variate(self._jitter, z)
        return round(self._delay_ns + self._jitter_ns * v)

    def _lost(self) -> bool:
        cfg = self.config
        if cfg.loss == "random":
            return bool(self._loss_rng.random() < cfg.loss_probability)
        if cfg.loss == "gemodel":
            # netem's order: the loss is decided in the current state, the
            # transition drawn for the next message.
            u_transition, u_loss = self._loss_rng.random(2)
            if self._ge_bad:
                lost = bool(u_loss < cfg.ge_1_minus_h)
                if u_transition < cfg.ge_r:
                    self._ge_bad = False
            else:
                lost = bool(u_loss < cfg.ge_1_minus_k)
                if u_transition < cfg.ge_p:
                    self._ge_bad = True
            return lost
        return False

    def _schedule(self, message: T, now_ns: int, copy: int) -> None:
        fixed = self._fixed_delay_ns
        due = now_ns + (max(self._draw_delay_ns(), self.min_delay_ns) if fixed is None else fixed)
        last_due = self._last_due_ns
        if self.config.in_order and last_due is not None and due < last_due:
            due = last_due
        if last_due is None or due > last_due:
            self._last_due_ns = due
        heapq.heappush(self._heap, (due, self._order, now_ns, copy, message))
        self._order += 1

    # -- the interface -----------------------------------------------------------
    def send(self, message: T, now_ns: int) -> int:
        """Send ``message`` at ``now_ns``; returns how many copies were scheduled (0, 1, 2).

        Times must not go backwards between calls (``ValueError``).
        """
        if self._last_sent_ns is not None and now_ns < self._last_sent_ns:
            raise ValueError(
                f"now_ns: {now_ns} is before the previous send at {self._last_sent_ns}"
            )
        self._last_sent_ns = now_ns
        self.sent += 1
        if self._fixed_delay_ns is not None:
            # No loss or duplicate draws to make (the generators are not touched, as below).
            self._schedule(message, now_ns, 0)
            return 1
        copies = 1
        if self._dup_p > 0 and self._dup_rng.random() < self._dup_p:
            copies = 2
            self.duplicated += 1
        scheduled = 0
        for copy in range(copies):
            if self._lost():
                self.dropped += 1
                continue
            self._schedule(message, now_ns, copy)
            scheduled += 1
        return scheduled

    def pop_due_deliveries(self, now_ns: int) -> list[Delivery[T]]:
        """Every pending copy due at or before ``now_ns``, in delivery order.

        Order: ascending due time, ties in send order (original before its duplicate).
        """
        return [Delivery(message, sent_ns, due, copy)
                for due, sent_ns, copy, message in self._pop_due(now_ns)]

    def _pop_due(self, now_ns: int) -> list[tuple[int, int, int, T]]:
        """(due, sent_ns, copy, message) of every copy due, popped and counted."""
        heap = self._heap
        if not heap or heap[0][0] > now_ns:
            return []
        out: list[tuple[int, int, int, T]] = []
        while heap and heap[0][0] <= now_ns:
            due, _, sent_ns, copy, message = heapq.heappop(heap)
            latency = due - sent_ns
            self._latencies.append(latency)
            self._latency_count += 1
            self._latency_sum += latency
            self._latency_max = max(self._latency_max, latency)
            self._latency_min = latency if self._latency_min is None \
                else min(self._latency_min, latency)
            out.append((due, sent_ns, copy, message))
        self.delivered += len(out)
        return out

    def pop_due(self, now_ns: int) -> list[T]:
        """The messages due at or before ``now_ns``, in delivery order."""
        heap = self._heap
        if not heap or heap[0][0] > now_ns:
            return []
        return [d[3] for d in self._pop_due(now_ns)]

    def next_due_ns(self) -> int | None:
        """When the earliest pending copy is due; ``None`` when nothing is pending."""
        return self._heap[0][0] if self._heap else None

    @property
    def pending(self) -> int:
        """Copies scheduled and not yet popped."""
        return len(self._heap)

    def latencies_ns(self) -> list[int]:
        """Realised latencies (due - sent) of the most recent deliveries, in delivery order."""
        return list(self._latencies)

    def stats(self, prefix: str = "") -> dict[str, float]:
        """Counters and latency statistics, keys prefixed (e.g. ``link.wrench.``)."""
        values: dict[str, float] = {
            f"{prefix}sent": float(self.sent),
            f"{prefix}dropped": float(self.dropped),
            f"{prefix}duplicated": float(self.duplicated),
            f"{prefix}delivered": float(self.delivered),
            f"{prefix}pending": float(self.pending),
        }
        if self._latency_count:
            window = np.asarray(self._latencies, dtype=np.float64)
            values[f"{prefix}latency_mean_ns"] = self._latency_sum / self._latency_count
            values[f"{prefix}latency_min_ns"] = float(self._latency_min or 0)
            values[f"{prefix}latency_max_ns"] = float(self._latency_max)
            values[f"{prefix}latency_p50_ns"] = float(np.percentile(window, 50))
            values[f"{prefix}latency_p99_ns"] = float(np.percentile(window, 99))
        return values
