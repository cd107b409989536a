"""ESE: fixed admittance tracking a desired trajectory from estimated stiffness (eqs. 10-13).

    k̂_e   = F_p / (x_e - x_p)                                              (eq. 10)
    K̂_ef  = K_p k̂_e / (K_p + k̂_e)                                          (eq. 11)
    x̂_d   = x_e - F_d / K̂_ef                                               (eq. 12)
    a_c    = (F_p + B_p (ẋ_d - ẋ_p) + K_p (x̂_d - x_p)) / M_p + ẍ_d          (eq. 13)
    ẋ_c(t+1) = ẋ_p(t) + a_c Δt

(eq. 13 prints K_p(ẋ_d - x_p); the position x̂_d is meant, as eq. 5 requires.)

The environment position x_e is the measured tool position along n at the
first sample with F_p >= ``contact_force_N`` (first contact). It lies
F_contact/k_e below the true surface, which biases k̂_e but cancels exactly
in the steady state (docs/controllers.md). Before contact x_e is unknown and
the target is x_d = x_start - F_d/K_p (what eq. 12 gives with k̂_e -> inf,
x_e = x_start), which drives the approach. k̂_e is updated only while
x_e - x_p >= ``min_deflection_m`` (a tiny deflection gives 0/0); until the
first estimate K̂_ef = K_p, or uses ``k_e_initial_N_per_m`` when given.
ẋ_d and ẍ_d (Remark 1) are backward differences of x̂_d over sample intervals
(s); they restart from zero where x_d switches law: at first contact, and at
the first k̂_e estimate (before it K̂_ef = K_p is a placeholder, not an
estimate, and x̂_d steps by F_d/k̂_e there; a difference across that step is
no derivative of eq. 12's trajectory). Dropped with ``desired_derivatives: false``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from services.controller.admittance import check_mbk, next_velocity
from services.controller.base import (
    CommonParams,
    Controller,
    ControlTask,
    Measurement,
    params_from_mapping,
)
from services.controller.registry import register

__all__ = ["EseController", "EseParams"]


@dataclass(frozen=True, kw_only=True)
class EseParams(CommonParams):
    """ESE admittance (Table 2: M_p, B_p, K_p) and estimator options.

    min_deflection_m: smallest x_e - x_p (m) at which k̂_e is re-estimated.
    k_e_initial_N_per_m: k̂_e before the first estimate, None for K̂_ef = K_p.
    desired_derivatives: use ẋ_d and ẍ_d in eq. 13.
    """

    M_p: float
    B_p: float
    K_p: float
    min_deflection_m: float = 1e-4
    k_e_initial_N_per_m: float | None = None
    desired_derivatives: bool = True

    def __post_init__(self) -> None:
        super().__post_init__()
        check_mbk(self.M_p, self.B_p, self.K_p)
        if self.K_p <= 0.0:
            raise ValueError(f"K_p: {self.K_p} must be > 0 (eq. 12 divides by K_ef)")
        if not (math.isfinite(self.min_deflection_m) and self.min_deflection_m > 0.0):
            raise ValueError(f"min_deflection_m: {self.min_deflection_m} must be finite and > 0")
        k0 = self.k_e_initial_N_per_m
        if k0 is not None and not (math.isfinite(k0) and k0 > 0.0):
            raise ValueError(f"k_e_initial_N_per_m: {k0} must be finite and > 0, or null")


class EseController(Controller):
    """ESE (eqs. 10-13) with x_e taken at first contact."""

    uses_position = True

    def __init__(self, params: EseParams, task: ControlTask) -> None:
        self.params = params
        super().__init__(task, params)

    def _reset_law(self) -> None:
        p = self.params
        self.x_e: float | None = None
        self._x_start: float | None = None
        # k̂_e in N per law length unit (m or mm).
        k0 = p.k_e_initial_N_per_m
        self.k_e_hat: float | None = None if k0 is None else k0 / self._scale
        self.x_d: float | None = None
        self._xd_dot = 0.0
        self._xd_ddot = 0.0

    def _desired(self, m: Measurement) -> float:
        p = self.params
        f_d = self.task.desired_force_N
        if self.x_e is None:
            assert self._x_start is not None
            return self._x_start - f_d / p.K_p
        deflection = self.x_e - m.x
        if m.in_contact and deflection >= p.min_deflection_m * self._scale:
            self.k_e_hat = m.F_p_N / deflection
        if self.k_e_hat is None:
            k_ef = p.K_p
        else:
            k_ef = p.K_p * self.k_e_hat / (p.K_p + self.k_e_hat)
        return self.x_e - f_d / k_ef

    def _law(self, m: Measurement) -> float:
        p = self.params
        if self._x_start is None:
            self._x_start = m.x
        switched = False
        if self.x_e is None and m.in_contact:
            self.x_e = m.x
            switched = True
        had_estimate = self.k_e_hat is not None
        x_d = self._desired(m)
        # The first estimate replaces the K_p placeholder: a switch of law, like contact.
        switched = switched or (not had_estimate and self.k_e_hat is not None)
        if p.desired_derivatives and m.dt_s is not None and self.x_d is not None and not switched:
            xd_dot = (x_d - self.x_d) / m.dt_s
            self._xd_ddot = (xd_dot - self._xd_dot) / m.dt_s
            self._xd_dot = xd_dot
        else:
            self._xd_dot = 0.0
            self._xd_ddot = 0.0
        self.x_d = x_d
        accel = (
            m.F_p_N + p.B_p * (self._xd_dot - m.xdot) + p.K_p * (x_d - m.x)
        ) / p.M_p + self._xd_ddot
        return next_velocity(m, accel)


def _factory(params: object, task: ControlTask) -> EseController:
    return EseController(params_from_mapping(EseParams, params), task)  # type: ignore[arg-type]


register("ese", _factory, EseParams)
