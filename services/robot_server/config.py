"""Configuration of the emulated robot velocity server (speedl-like interface).

Typical control periods: UR5 CB3 8 ms, UR5e 2 ms, ROKAE Xmate7Pro 1 ms. See
``docs/robot_server.md`` for what each limit does and in which order.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from services.kinematics import IkConfig
from services.links.config import LinkConfig

__all__ = ["FORCE_LIMIT_SOURCES", "RobotServerConfig", "WorkspaceBox"]

#: What the force limit can watch (``RobotServerConfig.force_limit_source``).
FORCE_LIMIT_SOURCES: tuple[str, ...] = ("contact", "sensor")


def _positive(name: str, value: float) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float)) \
            or not math.isfinite(value) or value <= 0.0:
        raise ValueError(f"{name}: {value!r} must be a finite number > 0")


def _nonneg(name: str, value: float) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float)) \
            or not math.isfinite(value) or value < 0.0:
        raise ValueError(f"{name}: {value!r} must be a finite number >= 0")


@dataclass(frozen=True)
class WorkspaceBox:
    """Axis-aligned box the TCP must stay in, base frame (m)."""

    min_m: tuple[float, ...] = (-1.5, -1.5, -0.5)
    max_m: tuple[float, ...] = (1.5, 1.5, 2.0)

    def __post_init__(self) -> None:
        for name in ("min_m", "max_m"):
            v = getattr(self, name)
            if len(v) != 3 or not all(isinstance(x, (int, float)) and math.isfinite(x) for x in v):
                raise ValueError(f"{name}: must be 3 finite numbers (x, y, z in m)")
        if not all(lo < hi for lo, hi in zip(self.min_m, self.max_m, strict=True)):
            raise ValueError("max_m: every component must be greater than min_m's")


@dataclass(frozen=True)
class RobotServerConfig:
    """The robot server's period, dynamics, limits and links.

    period_ms: control period (ms); a whole multiple of the physics step.
    T_R_s: time constant of the first-order velocity lag G_R = 1/(1 + T_R s)
        (paper eq. 26), >= 0 (0: no lag).
    max_tool_speed_m_s, max_tool_speed_rad_s: TCP speed limits (norm of the
        linear / angular part); commands above are clamped (direction kept).
    reject_speed_factor: a command faster than this factor times a speed limit
        is rejected instead of clamped (it is a controller fault, not a
        saturation), >= 1.
    max_accel_m_s2: acceleration cap (m/s^2, and the same number in rad/s^2);
        a command asking more, or asking 0, gets this.
    stop_decel_m_s2: deceleration of watchdog and protective stops (m/s^2 and
        rad/s^2).
    default_watchdog_ms: start-up grace: without a first valid command by then
        the robot watchdog-stops.
    max_watchdog_ms: cap on a command's own ``watchdog_ns``.
    force_limit_N: protective stop when the watched force magnitude exceeds
        this (N).
    force_limit_source: which force the limit watches. ``contact``: |force| of
        the true contact wrench at every physics step (the published truths and
        the steps between them), i.e. an ideal joint-torque estimate of the
        contact force; ``sensor``: |force| of each F/T ``WrenchSample`` as the
        robot server receives it (the sensor's period, filter, noise and
        latency). Either way a trip acts at the next control tick.
    workspace: the TCP box; leaving it (or driving further out) is a
        protective stop.
    reenable_hold_ms: a protective stop is cleared by zero-twist commands held
        this long while the robot is at rest and below the force limit.
    reenable_force_margin_N: after a re-enable in a contact above the limit,
        the trip threshold is the peak force seen during the zero-twist hold
        plus this margin (N), until the force falls below the limit: the robot
        may back off, not push harder, and the reading's jitter at rest (sensor
        noise, contact solver) does not trip it again.
    orientation_hold_gain_per_s: proportional gain (1/s) of the correction that
        holds the tool on its reference orientation (0 disables).
    ik: damped least squares parameters.
    command_link: controller -> robot latency model; state_link: robot ->
        controller.
    """

    period_ms: float = 8.0
    T_R_s: float = 0.05
    max_tool_speed_m_s: float = 0.25
    max_tool_speed_rad_s: float = 1.0
    reject_speed_factor: float = 2.0
    max_accel_m_s2: float = 2.0
    stop_decel_m_s2: float = 4.0
    default_watchdog_ms: float = 1000.0
    max_watchdog_ms: float = 1000.0
    force_limit_N: float = 50.0
    force_limit_source: str = "contact"
    workspace: WorkspaceBox = field(default_factory=WorkspaceBox)
    reenable_hold_ms: float = 500.0
    reenable_force_margin_N: float = 1.0
    orientation_hold_gain_per_s: float = 2.0
    ik: IkConfig = field(default_factory=IkConfig)
    command_link: LinkConfig = field(default_factory=LinkConfig)
    state_link: LinkConfig = field(default_factory=LinkConfig)

    def __post_init__(self) -> None:
        _positive("period_ms", self.period_ms)
        if abs(self.period_ms * 1e6 - round(self.period_ms * 1e6)) > 1e-3:
            raise ValueError(f"period_ms: {self.period_ms} is not a whole number of ns")
        _nonneg("T_R_s", self.T_R_s)
        for name in ("max_tool_speed_m_s", "max_tool_speed_rad_s", "max_accel_m_s2",
                     "stop_decel_m_s2", "default_watchdog_ms", "max_watchdog_ms",
                     "force_limit_N"):
            _positive(name, getattr(self, name))
        _positive("reject_speed_factor", self.reject_speed_factor)
        if self.reject_speed_factor < 1.0:
            raise ValueError("reject_speed_factor: must be >= 1 "
                             "(1 rejects every over-limit command)")
        if self.force_limit_source not in FORCE_LIMIT_SOURCES:
            raise ValueError(f"force_limit_source: {self.force_limit_source!r} is not one of "
                             f"{', '.join(FORCE_LIMIT_SOURCES)}")
        _nonneg("reenable_hold_ms", self.reenable_hold_ms)
        _nonneg("reenable_force_margin_N", self.reenable_force_margin_N)
        _nonneg("orientation_hold_gain_per_s", self.orientation_hold_gain_per_s)

    @property
    def period_ns(self) -> int:
        return round(self.period_ms * 1e6)
