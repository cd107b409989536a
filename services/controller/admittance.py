"""Fixed M-B-K admittance (paper eq. 5) with the desired force as reference: the baseline.

    M_p ë_p + B_p ė_p + K_p e_p = -(F_p - F_d),     e_p = x_d - x_c

with x_d the tool position along n at the first accepted sample (the start).
Eq. 5 as printed has -F_p alone and needs a hand-placed x_d below the surface;
the F_d reference keeps one parameter set meaningful for any start height. Its
steady state K_p (x_d - x_p) = F_d - F_p gives, with start height h above a
spring k_e, F_p = (F_d - K_p h) / (1 + K_p/k_e): a fixed admittance cannot hold
F_d unless K_p = 0, which is the point of a baseline.

Discretised like eqs. 13 and 19: a_c = (...)/M_p, then
xdot_c(k+1) = xdot_p(k) + a_c Δt with Δt the last sample interval in seconds
(the first sample answers xdot_p).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from services.controller.base import (
    CommonParams,
    Controller,
    ControlTask,
    Measurement,
    params_from_mapping,
)
from services.controller.registry import register

__all__ = ["AdmittanceController", "AdmittanceParams", "check_mbk", "next_velocity"]


def check_mbk(M_p: float, B_p: float, K_p: float) -> None:
    """Validate mass, damping (> 0) and stiffness (>= 0) of an admittance."""
    for name, v, zero_ok in (("M_p", M_p, False), ("B_p", B_p, False), ("K_p", K_p, True)):
        if not (math.isfinite(v) and (v >= 0.0 if zero_ok else v > 0.0)):
            raise ValueError(f"{name}: {v} must be a finite number {'>=' if zero_ok else '>'} 0")


def next_velocity(m: Measurement, accel: float) -> float:
    """xdot_c(k+1) = xdot_p(k) + a_c Δt (second lines of eqs. 13 and 19), Δt in s."""
    if m.dt_s is None:
        return m.xdot
    return m.xdot + accel * m.dt_s


@dataclass(frozen=True, kw_only=True)
class AdmittanceParams(CommonParams):
    """M_p (N·s²/length unit), B_p (N·s/length unit), K_p (N/length unit)."""

    M_p: float
    B_p: float
    K_p: float

    def __post_init__(self) -> None:
        super().__post_init__()
        check_mbk(self.M_p, self.B_p, self.K_p)


class AdmittanceController(Controller):
    """Fixed admittance of eq. 5 with F_d as force reference."""

    uses_position = True

    def __init__(self, params: AdmittanceParams, task: ControlTask) -> None:
        self.params = params
        super().__init__(task, params)

    def _reset_law(self) -> None:
        self.x_d: float | None = None

    def _law(self, m: Measurement) -> float:
        p = self.params
        if self.x_d is None:
            self.x_d = m.x
        accel = (
            (m.F_p_N - self.task.desired_force_N) - p.B_p * m.xdot + p.K_p * (self.x_d - m.x)
        ) / p.M_p
        return next_velocity(m, accel)


def _factory(params: object, task: ControlTask) -> AdmittanceController:
    return AdmittanceController(params_from_mapping(AdmittanceParams, params), task)  # type: ignore[arg-type]


register("admittance", _factory, AdmittanceParams)
