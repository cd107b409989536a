"""ControllerCore: answers every new WrenchSample with one VelocityCommand.

Inputs: ``Topic.WRENCH`` (WrenchSample) and ``Topic.ROBOT_STATE`` (RobotState).
On a sample newer (``sample_ns``) than the last one answered it runs the law
and publishes on ``Topic.COMMAND`` a VelocityCommand with
``in_reply_to = sample.seq``, ``stamp_ns = now``, and the configured
acceleration and watchdog time. A stale or duplicate sample gets no answer and
changes nothing. The core has no timers: with no samples it publishes nothing,
so the robot's watchdog stops the robot rather than a stale law running away.
The latest robot state (by ``measured_ns``) gives the tool orientation and the
measured position/velocity. While the robot reports ``protective_stop`` the
law is reset and each sample is answered with a zero twist (so nothing winds
up against a stopped robot; after re-enable it starts afresh).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from protocol import Message, RobotState, Topic, VelocityCommand, WrenchSample
from services.controller.base import ControlTask
from services.controller.registry import law_params, make, params_type
from services.core import Outbound, ServiceCore

__all__ = ["ControllerConfig", "ControllerCore"]

_WIRE_MAX_ACCEL = 1e3
_WIRE_MAX_WATCHDOG_NS = 10**11


#: The default law's parameters (NVTS, paper Table 2, UR5).
_DEFAULT_PARAMS: dict[str, Any] = {"kp": 0.4, "ki": 0.8, "kd": 5.0, "B_p": 15000.0}


@dataclass(frozen=True)
class ControllerConfig:
    """Configuration of the controller service.

    type: registered law name (``nvts``, ``nvts_impc``, ``ese``, ``vts``,
        ``admittance``, or any law registered since). params: its parameters
        (configs/controllers/*.yaml): a mapping, or the law's params dataclass,
        held as the dataclass the law registered
        (:func:`~services.controller.registry.law_params`).
    desired_force_N, normal, tangential_velocity_m_s, contact_force_N: the
        :class:`~services.controller.base.ControlTask`.
    accel_m_s2: acceleration of every command (m/s², speedl ``a``).
    watchdog_ms: validity of every command after it is applied (ms).
    """

    type: str = "nvts"
    params: Any = field(default_factory=lambda: dict(_DEFAULT_PARAMS))
    desired_force_N: float = 10.0
    normal: tuple[float, ...] = (0.0, 0.0, 1.0)
    tangential_velocity_m_s: tuple[float, ...] = (0.0, 0.0, 0.0)
    contact_force_N: float = 0.5
    accel_m_s2: float = 0.5
    watchdog_ms: float = 200.0

    def __post_init__(self) -> None:
        params_type(self.type)  # "type: unknown controller ..." before any params error
        try:
            object.__setattr__(self, "params", law_params(self.type, self.params))
        except ValueError as exc:
            raise ValueError(f"params.{exc}") from None
        self.task()
        if not (math.isfinite(self.accel_m_s2) and 0.0 < self.accel_m_s2 <= _WIRE_MAX_ACCEL):
            raise ValueError(f"accel_m_s2: {self.accel_m_s2} must be in (0, {_WIRE_MAX_ACCEL}]")
        ns = self.watchdog_ms * 1e6
        if not (math.isfinite(ns) and 1 <= round(ns) <= _WIRE_MAX_WATCHDOG_NS):
            raise ValueError(f"watchdog_ms: {self.watchdog_ms} must be in [1e-6, 1e5] ms")

    def task(self) -> ControlTask:
        """The control task these fields describe."""
        return ControlTask(
            desired_force_N=self.desired_force_N,
            normal=self.normal,
            tangential_velocity_m_s=self.tangential_velocity_m_s,
            contact_force_N=self.contact_force_N,
        )

    @classmethod
    def from_mapping(cls, data: Mapping[str, Any]) -> ControllerConfig:
        """Build from a mapping like a controller YAML (``{type, params, ...}``)."""
        d = dict(data)
        unknown = sorted(set(d) - {f.name for f in dataclasses.fields(cls)})
        if unknown:
            raise ValueError(f"{unknown[0]}: not a controller config field")
        d["params"] = d.get("params") or {}
        for key in ("normal", "tangential_velocity_m_s"):
            if key in d:
                d[key] = tuple(float(v) for v in d[key])
        return cls(**d)


class ControllerCore(ServiceCore):
    """The controller service core: one command per new wrench sample."""

    name = "controller"
    inputs = (Topic.WRENCH, Topic.ROBOT_STATE)
    outputs = (Topic.COMMAND, Topic.EVENTS)
    passive_inputs = (Topic.ROBOT_STATE,)

    def __init__(self, config: ControllerConfig, rng: np.random.Generator | None = None) -> None:
        super().__init__()
        # rng unused: every law is deterministic; accepted for a uniform constructor.
        self.config = config
        self.controller = make(config.type, config.params, config.task())
        self._watchdog_ns = round(config.watchdog_ms * 1e6)
        self.state: RobotState | None = None
        self._last_sample_ns: int | None = None
        self.stale_samples = 0

    def start(self, now_ns: int) -> list[Outbound]:
        return []

    def on_message(self, topic: Topic, message: Message, now_ns: int) -> list[Outbound]:
        if topic is Topic.ROBOT_STATE and isinstance(message, RobotState):
            if self.state is None or message.measured_ns >= self.state.measured_ns:
                self.state = message
            return []
        if topic is Topic.WRENCH and isinstance(message, WrenchSample):
            return self._on_sample(message, now_ns)
        return []

    def _on_sample(self, sample: WrenchSample, now_ns: int) -> list[Outbound]:
        if self._last_sample_ns is not None and sample.sample_ns <= self._last_sample_ns:
            self.stale_samples += 1
            return []
        if self.state is not None and self.state.mode == "protective_stop":
            self.controller.reset()
            self._last_sample_ns = sample.sample_ns
            return [self._command((0.0,) * 6, sample.seq, now_ns)]
        out = self.controller.update(sample, self.state)
        if out is None:
            self.stale_samples += 1
            return []
        self._last_sample_ns = sample.sample_ns
        return [self._command(out.twist, sample.seq, now_ns)]

    def _command(self, twist: tuple[float, ...], reply_to: int, now_ns: int) -> Outbound:
        cmd = VelocityCommand(
            seq=self.next_seq(Topic.COMMAND),
            stamp_ns=now_ns,
            source=self.name,
            twist=tuple(float(v) for v in twist),
            accel_m_s2=self.config.accel_m_s2,
            watchdog_ns=self._watchdog_ns,
            in_reply_to=reply_to,
        )
        return Outbound(Topic.COMMAND, cmd)

    def on_timer(self, now_ns: int) -> list[Outbound]:
        return []

    def next_wakeup_ns(self) -> int | None:
        return None
