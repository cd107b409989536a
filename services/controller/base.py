"""The control-law interface shared by NVTS, NVTS+Impc, ESE, VTS and fixed admittance.

Frames and signs (one convention for every law):

* The force-controlled axis is the outward surface normal ``n`` (base frame,
  unit vector, default +z). Positions and velocities along it are
  ``x = n·p`` and ``xdot = n·v``: positive is *away* from the surface, so an
  approach has a negative velocity (paper eq. 8, F_p = k_e (x_e - x_p)).
* A :class:`~protocol.WrenchSample` holds the force *acting on the tool*, in
  the sensor frame, which is aligned with the TCP frame. It is turned into the
  base frame with the robot state's tool orientation (or, before any state
  arrived, ``ControlTask.default_tool_orientation_xyzw``). The pressing force
  is ``F_p = n · (R_base<-sensor · force_N)``: the surface pushes the tool
  outward along ``n`` when pressed, so F_p > 0 in contact. With the tool pointing
  down (sensor z = -base z) a press reads negative on sensor z and F_p > 0.
* Time comes only from ``sample.sample_ns``: dt is the difference to the
  previous accepted sample. A sample whose ``sample_ns`` does not advance
  (duplicate, reordered) is skipped without touching any state and
  :meth:`Controller.update` returns ``None``. The first sample has no dt: laws
  neither integrate nor differentiate on it.
* Tangential motion: the constant base-frame velocity
  ``ControlTask.tangential_velocity_m_s`` (orthogonal to ``n``) is added once
  contact was first seen (F_p >= ``contact_force_N``) and stays on after
  (latched, so a bounce does not stop the scan). Angular velocity is zero.
* Measured position/velocity along ``n`` (ESE, VTS, admittance) come from the
  robot state's ``tool_position_m`` / ``tool_twist``; until a state arrives,
  from the law's own planned trajectory (the integral of its commands), which
  starts at 0: only differences of positions are ever used.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from abc import ABC, abstractmethod
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Literal, TypeVar

from protocol import RobotState, WrenchSample

__all__ = [
    "TIME_UNIT_SECONDS",
    "CommonParams",
    "ControlOutput",
    "ControlTask",
    "Controller",
    "Measurement",
    "TimeUnit",
    "dt_in_unit",
    "params_from_mapping",
    "quat_to_matrix",
]

#: Time unit of an integral or derivative: seconds, milliseconds, or per sample
#: (a plain sum / a plain difference, dt counted as 1).
TimeUnit = Literal["s", "ms", "sample"]

#: Seconds per unit, for ``s`` and ``ms``; ``sample`` is handled apart.
TIME_UNIT_SECONDS: dict[str, float] = {"s": 1.0, "ms": 1e-3}

_TOOL_DOWN = (1.0, 0.0, 0.0, 0.0)


def _finite(name: str, value: float) -> None:
    if not math.isfinite(value):
        raise ValueError(f"{name}: {value} must be finite")


def _unit_vector(name: str, v: tuple[float, ...]) -> tuple[float, float, float]:
    if len(v) != 3 or not all(math.isfinite(c) for c in v):
        raise ValueError(f"{name}: {v} must be three finite numbers")
    norm = math.sqrt(sum(c * c for c in v))
    if norm < 1e-9:
        raise ValueError(f"{name}: {v} must be a non-zero vector")
    return (v[0] / norm, v[1] / norm, v[2] / norm)


def quat_to_matrix(q: tuple[float, ...]) -> tuple[tuple[float, float, float], ...]:
    """Rotation matrix (rows) of the unit quaternion ``q = (x, y, z, w)``, normalised first."""
    x, y, z, w = q
    n = math.sqrt(x * x + y * y + z * z + w * w)
    if not math.isfinite(n) or n < 1e-9:
        raise ValueError(f"quaternion {q} is not a rotation")
    x, y, z, w = x / n, y / n, z / n, w / n
    return (
        (1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)),
        (2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)),
        (2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)),
    )


@dataclass(frozen=True)
class ControlTask:
    """What every law is asked to do, independent of its gains.

    desired_force_N: F_d, the pressing force to hold (N), > 0.
    normal: outward surface normal n in the base frame (normalised here).
    tangential_velocity_m_s: base-frame scan velocity (m/s), orthogonal to n,
        applied from first contact on.
    contact_force_N: F_p at or above this counts as contact (N), > 0.
    default_tool_orientation_xyzw: tool orientation used before any robot
        state arrived (default: pointing down, pi about base x).
    """

    desired_force_N: float = 10.0
    normal: tuple[float, ...] = (0.0, 0.0, 1.0)
    tangential_velocity_m_s: tuple[float, ...] = (0.0, 0.0, 0.0)
    contact_force_N: float = 0.5
    default_tool_orientation_xyzw: tuple[float, ...] = _TOOL_DOWN

    def __post_init__(self) -> None:
        _finite("desired_force_N", self.desired_force_N)
        if self.desired_force_N <= 0.0:
            raise ValueError(f"desired_force_N: {self.desired_force_N} must be > 0")
        n = _unit_vector("normal", self.normal)
        object.__setattr__(self, "normal", n)
        t = self.tangential_velocity_m_s
        if len(t) != 3 or not all(math.isfinite(c) for c in t):
            raise ValueError(f"tangential_velocity_m_s: {t} must be three finite numbers")
        speed = math.sqrt(sum(c * c for c in t))
        if abs(sum(a * b for a, b in zip(t, n, strict=True))) > 1e-9 + 1e-6 * speed:
            raise ValueError(f"tangential_velocity_m_s: {t} must be orthogonal to normal {n}")
        _finite("contact_force_N", self.contact_force_N)
        if self.contact_force_N <= 0.0:
            raise ValueError(f"contact_force_N: {self.contact_force_N} must be > 0")
        q = self.default_tool_orientation_xyzw
        if len(q) != 4:
            raise ValueError(f"default_tool_orientation_xyzw: {q} must have 4 numbers (x y z w)")
        try:
            quat_to_matrix(q)
        except ValueError as exc:
            raise ValueError(f"default_tool_orientation_xyzw: {exc}") from None


@dataclass(frozen=True, kw_only=True)
class CommonParams:
    """Options every law shares: length unit, output limit, anti-windup (off in the paper's sets).

    velocity_unit: unit the law's equations work in: ``m/s`` (lengths in m) or
        ``mm/s`` (lengths in mm); measurements are converted in and the output
        back to m/s. The paper's sets are all ``m/s`` (docs/controllers.md).
    max_normal_speed_m_s: bound on |xdot_c| along n (m/s), None for none.
    anti_windup: integrators (NVTS's integral) only run in contact
        (F_p >= contact_force_N) and stop while the output is at its limit and
        the error would drive it further.
    integral_limit_N: bound on the integral term's contribution ``|k_i·∫e_f|``
        (N), None for none.
    """

    velocity_unit: Literal["m/s", "mm/s"] = "m/s"
    max_normal_speed_m_s: float | None = None
    anti_windup: bool = False
    integral_limit_N: float | None = None

    def __post_init__(self) -> None:
        if self.velocity_unit not in ("m/s", "mm/s"):
            raise ValueError(f"velocity_unit: {self.velocity_unit!r} must be 'm/s' or 'mm/s'")
        for name in ("max_normal_speed_m_s", "integral_limit_N"):
            v = getattr(self, name)
            if v is not None and not (math.isfinite(v) and v > 0.0):
                raise ValueError(f"{name}: {v} must be a finite number > 0 or null")


@dataclass(frozen=True)
class Measurement:
    """What a law sees at one accepted sample (all along n, SI).

    F_p_N: pressing force. dt_s: time since the previous accepted sample, None
    on the first. x / xdot: measured (or planned, see module doc) tool
    position and velocity along n, in the law's length unit (m or mm, per
    ``CommonParams.velocity_unit``). in_contact: F_p >= contact_force_N.
    """

    F_p_N: float
    dt_s: float | None
    x: float
    xdot: float
    in_contact: bool


@dataclass(frozen=True)
class ControlOutput:
    """A law's answer to one sample.

    twist: base-frame tool twist to command (m/s, rad/s), angular part zero.
    normal_velocity_m_s: xdot_c along n after limits (negative = approach).
    pressing_force_N: F_p of the sample.
    in_contact: F_p >= contact_force_N at this sample.
    saturated: the output limit clipped xdot_c.
    """

    twist: tuple[float, ...]
    normal_velocity_m_s: float
    pressing_force_N: float
    in_contact: bool
    saturated: bool


def dt_in_unit(unit: str, dt_s: float) -> float:
    """The step ``dt_s`` expressed in ``unit`` (``sample`` counts every step as 1)."""
    if unit == "sample":
        return 1.0
    return dt_s / TIME_UNIT_SECONDS[unit]


P = TypeVar("P")


def _coerce(name: str, annotation: Any, value: Any) -> Any:
    """Check/convert one YAML value against a params field's annotation."""
    origin = typing.get_origin(annotation)
    if origin in (typing.Union, types.UnionType):
        args = typing.get_args(annotation)
        if value is None:
            if type(None) in args:
                return None
            raise ValueError(f"{name}: null is not allowed")
        inner = [a for a in args if a is not type(None)]
        return _coerce(name, inner[0], value)
    if origin is Literal:
        allowed = typing.get_args(annotation)
        if value not in allowed:
            raise ValueError(f"{name}: {value!r} is not one of {list(allowed)}")
        return value
    if annotation is bool:
        if not isinstance(value, bool):
            raise ValueError(f"{name}: {value!r} must be true or false")
        return value
    if annotation is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ValueError(f"{name}: {value!r} must be an integer")
        return value
    if annotation is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ValueError(f"{name}: {value!r} must be a number")
        return float(value)
    if annotation is str:
        if not isinstance(value, str):
            raise ValueError(f"{name}: {value!r} must be a string")
        return value
    return value


def params_from_mapping(cls: type[P], data: Mapping[str, Any] | P) -> P:
    """Build the params dataclass ``cls`` from a mapping, naming any bad field.

    Accepts an instance of ``cls`` as is. Unknown keys are an error (a typo
    must not silently fall back to a default).
    """
    if isinstance(data, cls):
        return data
    if not isinstance(data, Mapping):
        raise ValueError(f"params: expected a mapping, got {type(data).__name__}")
    if not dataclasses.is_dataclass(cls):
        raise TypeError(f"{cls!r} is not a dataclass")
    hints = typing.get_type_hints(cls)
    fields = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - fields)
    if unknown:
        raise ValueError(
            f"{unknown[0]}: not a parameter of {cls.__name__} (allowed: {sorted(fields)})"
        )
    kwargs = {k: _coerce(k, hints[k], v) for k, v in data.items()}
    try:
        return cls(**kwargs)
    except TypeError as exc:
        raise ValueError(f"params: {exc}") from None


class Controller(ABC):
    """A force-control law along the surface normal, answering one sample at a time.

    Subclasses implement :meth:`_law` (the scalar xdot_c along n, m/s) and
    :meth:`_reset_law`. The base class handles frames, sample timing, the
    skip of non-advancing samples, the tangential motion and the output limit.
    Pure: no clock, no I/O, no randomness.
    """

    #: The law reads the absolute tool position ``m.x``: without a robot state it
    #: holds (zero velocity) instead of running on the planned trajectory.
    uses_position: bool = False

    def __init__(self, task: ControlTask, limits: CommonParams) -> None:
        self.task = task
        self.limits = limits
        # Law units per metre: the law sees x and xdot in its own length unit.
        self._scale = 1000.0 if limits.velocity_unit == "mm/s" else 1.0
        self.skipped_samples = 0
        self.reset()

    # -- public -------------------------------------------------------------------
    def reset(self) -> None:
        """Forget everything learned from samples (integrals, contact, trajectory)."""
        self._last_sample_ns: int | None = None
        self._contact_seen = False
        self._planned_x = 0.0
        self._planned_xdot = 0.0
        self._reset_law()

    @property
    def contact_seen(self) -> bool:
        """Contact was seen at some accepted sample since the last reset."""
        return self._contact_seen

    def pressing_force(self, sample: WrenchSample, state: RobotState | None) -> float:
        """F_p of ``sample``: the force on the tool along the outward normal (N)."""
        q = state.tool_orientation_xyzw if state is not None else None
        rot = quat_to_matrix(q if q is not None else self.task.default_tool_orientation_xyzw)
        f = sample.force_N
        n = self.task.normal
        return sum(
            n[i] * (rot[i][0] * f[0] + rot[i][1] * f[1] + rot[i][2] * f[2]) for i in range(3)
        )

    def update(self, sample: WrenchSample, state: RobotState | None) -> ControlOutput | None:
        """Answer one sample; ``None`` (and no state change) if it does not advance in time."""
        if self._last_sample_ns is not None and sample.sample_ns <= self._last_sample_ns:
            self.skipped_samples += 1
            return None
        if not all(math.isfinite(c) for c in sample.force_N):
            self.skipped_samples += 1
            return None
        dt_s = None
        if self._last_sample_ns is not None:
            dt_s = (sample.sample_ns - self._last_sample_ns) * 1e-9
        self._last_sample_ns = sample.sample_ns
        # The planned trajectory advances by the command held since the last sample.
        if dt_s is not None:
            self._planned_x += self._planned_xdot * dt_s
        f_p = self.pressing_force(sample, state)
        n = self.task.normal
        in_contact = f_p >= self.task.contact_force_N
        if state is not None:
            x = sum(n[i] * state.tool_position_m[i] for i in range(3))
            xdot = sum(n[i] * state.tool_twist[i] for i in range(3))
        elif self.uses_position:
            # No robot state yet (the first sample can come before the first state):
            # the planned x starts at 0, not at the tool's absolute position, and a
            # law anchored on its first x (ESE's x_start, admittance's x_d) would
            # aim metres off. Hold still until the position is known.
            self._planned_xdot = 0.0
            return ControlOutput(twist=(0.0,) * 6, normal_velocity_m_s=0.0,
                                 pressing_force_N=f_p, in_contact=in_contact, saturated=False)
        else:
            x, xdot = self._planned_x, self._planned_xdot
        if in_contact:
            self._contact_seen = True
        k = self._scale
        meas = Measurement(F_p_N=f_p, dt_s=dt_s, x=x * k, xdot=xdot * k, in_contact=in_contact)
        raw = self._law(meas) / k
        v, saturated = self.limit(raw)
        self._planned_xdot = v
        tang = self.task.tangential_velocity_m_s if self._contact_seen else (0.0, 0.0, 0.0)
        twist = (
            n[0] * v + tang[0],
            n[1] * v + tang[1],
            n[2] * v + tang[2],
            0.0,
            0.0,
            0.0,
        )
        return ControlOutput(
            twist=twist,
            normal_velocity_m_s=v,
            pressing_force_N=f_p,
            in_contact=in_contact,
            saturated=saturated,
        )

    def limit(self, xdot: float) -> tuple[float, bool]:
        """``xdot`` clipped to the output limit, and whether it was clipped."""
        vmax = self.limits.max_normal_speed_m_s
        if vmax is None or abs(xdot) <= vmax:
            return xdot, False
        return math.copysign(vmax, xdot), True

    # -- for subclasses --------------------------------------------------------------
    @abstractmethod
    def _reset_law(self) -> None:
        """Reset the law's own state."""

    @abstractmethod
    def _law(self, m: Measurement) -> float:
        """xdot_c along n (law unit per s, before the output limit) for one accepted sample."""
