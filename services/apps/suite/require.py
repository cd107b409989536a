"""``--require`` specs: user-given bounds the suite must meet.

Grammar (whitespace around tokens is ignored)::

    spec      := selector ":" property
    selector  := sweep "." param op number [unit]
    property  := name | metric op number [unit]
    op        := "<=" | "<" | ">=" | ">" | "=="

``sweep.param`` names one swept axis (:data:`AXES`), e.g. ``latency.sensor``,
``latency.loop`` (sensor + command link, half each),
``period.sensor``, ``jitter.normal``, ``loss.burst``. The selector picks every
point of that sweep whose value satisfies the comparison; the property must hold
at all of them. Units: ``ms`` or ``s`` for times (latency, period, jitter),
``%`` for loss; a bare number is in the axis's own unit (ms or %).
Boolean properties: ``stable``, ``bounded``, ``settled``, ``no_limit_cycle``,
``no_stops`` (no stop event of any kind, watchdog included). Metric
properties (N, or s for ``settle``): ``peak``, ``max``, ``std``, ``error``
(``|mean - F_d|``), ``settle``.

Examples: ``latency.sensor<=50ms:stable``, ``period.sensor<=20ms:peak<=20N``,
``loss.random<=10%:no_stops``, ``jitter.normal<=20ms:std<=1N``.

The value of a ``<=``, ``>=`` or ``==`` selector is added to the sweep's grid,
so a bound is always tested at its edge.

``forcehil run --require PROPERTY`` takes the property part alone (one run has
no sweep to select from): ``stable``, ``no_stops``, ``peak<=20N``.
"""

from __future__ import annotations

import math
import operator
import re
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from typing import Any

__all__ = [
    "AXES",
    "BOOL_PROPERTIES",
    "METRIC_PROPERTIES",
    "OPS",
    "RequireError",
    "Requirement",
    "RequirementResult",
    "check_requirement",
    "check_run_requirement",
    "parse_requirement",
    "parse_run_requirement",
]

#: The swept axes a selector can name, with their unit kind.
AXES: dict[str, str] = {
    "latency.sensor": "time",
    "latency.command": "time",
    "latency.state": "time",
    "latency.loop": "time",
    "period.sensor": "time",
    "period.robot": "time",
    "jitter.uniform": "time",
    "jitter.normal": "time",
    "jitter.pareto": "time",
    "loss.random": "percent",
    "loss.burst": "percent",
}

BOOL_PROPERTIES: tuple[str, ...] = ("stable", "bounded", "settled", "no_limit_cycle", "no_stops")
#: metric name -> (verdict key, unit kind)
METRIC_PROPERTIES: dict[str, tuple[str, str]] = {
    "peak": ("peak_force_N", "force"),
    "max": ("max_force_N", "force"),
    "std": ("std_force_N", "force"),
    "error": ("abs_error_N", "force"),
    "settle": ("settle_time_s", "seconds"),
}

OPS: dict[str, Callable[[float, float], bool]] = {
    "<=": operator.le, "<": operator.lt, ">=": operator.ge, ">": operator.gt, "==": operator.eq,
}

_UNITS: dict[str, dict[str, float]] = {
    # factor to the axis's own unit
    "time": {"": 1.0, "ms": 1.0, "s": 1000.0},
    "percent": {"": 1.0, "%": 1.0},
    "force": {"": 1.0, "N": 1.0},
    "seconds": {"": 1.0, "s": 1.0, "ms": 1e-3},
}

_NUM = r"[+-]?(?:\d+(?:\.\d*)?|\.\d+)(?:[eE][+-]?\d+)?"
_CMP = re.compile(rf"^\s*([A-Za-z_][\w.]*)\s*(<=|>=|==|<|>)\s*({_NUM})\s*([A-Za-z%]*)\s*$")


class RequireError(ValueError):
    """A ``--require`` spec that does not parse; the message says what is wrong."""


@dataclass(frozen=True)
class Requirement:
    """One parsed spec.

    axis: ``sweep.param``; op, value: the selector (value in the axis unit).
    prop: property name; prop_op, prop_value: for metric properties (N or s).
    """

    text: str
    axis: str
    op: str
    value: float
    prop: str
    prop_op: str | None = None
    prop_value: float | None = None

    @property
    def sweep(self) -> str:
        return self.axis.split(".", 1)[0]

    def selects(self, x: float) -> bool:
        """Whether a sweep point at ``x`` is covered by this requirement."""
        if self.op == "==":
            return math.isclose(x, self.value, rel_tol=1e-9, abs_tol=1e-9)
        return OPS[self.op](x, self.value)

    def grid_value(self) -> float | None:
        """The value to add to the sweep grid (None for strict bounds)."""
        return self.value if self.op in ("<=", ">=", "==") else None


def _unit_factor(kind: str, unit: str, what: str, text: str) -> float:
    table = _UNITS[kind]
    if unit not in table:
        allowed = ", ".join(u for u in table if u) or "none"
        raise RequireError(f"--require {text!r}: unit {unit!r} of {what} is not allowed "
                           f"(use {allowed})")
    return table[unit]


def _parse_property(text: str, prop: str, axis: str, op: str, value: float) -> Requirement:
    prop = prop.strip()
    if prop in BOOL_PROPERTIES:
        return Requirement(text, axis, op, value, prop)
    pm = _CMP.match(prop)
    if pm and pm.group(1) in METRIC_PROPERTIES:
        name, pop, pnum, punit = pm.groups()
        kind = METRIC_PROPERTIES[name][1]
        pval = float(pnum) * _unit_factor(kind, punit, name, text)
        return Requirement(text, axis, op, value, name, pop, pval)
    raise RequireError(
        f"--require {text!r}: unknown property {prop!r} (one of {', '.join(BOOL_PROPERTIES)}, "
        f"or METRIC<op>VALUE with METRIC in {', '.join(METRIC_PROPERTIES)}, e.g. peak<=20N)")


#: The pseudo-axis of a one-run requirement.
RUN_AXIS = "run"


def parse_run_requirement(text: str) -> Requirement:
    """A ``forcehil run --require`` spec: a property alone (``stable``, ``peak<=20N``)."""
    if not isinstance(text, str) or ":" in text:
        raise RequireError(f"--require {text!r}: a run takes a PROPERTY alone (e.g. 'stable', "
                           "'no_stops', 'peak<=20N'); SWEEP.PARAM...:PROPERTY is for the suite")
    return _parse_property(text, text, RUN_AXIS, "==", 0.0)


def check_run_requirement(req: Requirement, verdict: Mapping[str, Any]) -> RequirementResult:
    """Check a :func:`parse_run_requirement` spec on one run's verdict dict."""
    ok, why = _property_holds(req, verdict)
    return RequirementResult(req, ok, 1, () if ok else (why,))


def parse_requirement(text: str) -> Requirement:
    """Parse one spec; raises :class:`RequireError` with what is wrong and what is allowed."""
    if not isinstance(text, str) or ":" not in text:
        raise RequireError(f"--require {text!r}: expected SWEEP.PARAM<op>VALUE[unit]:PROPERTY, "
                           "e.g. 'latency.sensor<=50ms:stable'")
    sel, _, prop = text.partition(":")
    m = _CMP.match(sel)
    if not m:
        raise RequireError(f"--require {text!r}: selector {sel.strip()!r} is not "
                           "SWEEP.PARAM<op>VALUE[unit] (op one of <=, <, >=, >, ==)")
    axis, op, num, unit = m.groups()
    if axis not in AXES:
        raise RequireError(f"--require {text!r}: unknown sweep axis {axis!r} "
                           f"(known: {', '.join(AXES)})")
    value = float(num) * _unit_factor(AXES[axis], unit, axis, text)
    if not math.isfinite(value) or value < 0:
        raise RequireError(f"--require {text!r}: value {num} must be a finite number >= 0")
    return _parse_property(text, prop, axis, op, value)


@dataclass(frozen=True)
class RequirementResult:
    """Outcome of one requirement: passed, and the points that failed it (with why)."""

    requirement: Requirement
    passed: bool
    checked: int
    failures: tuple[str, ...]

    def to_dict(self) -> dict[str, Any]:
        return {"spec": self.requirement.text, "passed": self.passed, "checked": self.checked,
                "failures": list(self.failures)}


def _property_holds(req: Requirement, v: Mapping[str, Any]) -> tuple[bool, str]:
    if req.prop == "stable":
        return bool(v["stable"]), "; ".join(v.get("reasons", ())) or "unstable"
    if req.prop == "bounded":
        return bool(v["bounded"]), "unbounded"
    if req.prop == "settled":
        return bool(v["settled"]), "not settled"
    if req.prop == "no_limit_cycle":
        return not v["limit_cycle"], "limit cycle"
    if req.prop == "no_stops":
        stops = {k: n for k, n in dict(v.get("stops", {})).items() if n}
        return not stops, "stops: " + ", ".join(f"{k} x{n}" for k, n in sorted(stops.items()))
    key, _ = METRIC_PROPERTIES[req.prop]
    if key == "abs_error_N":
        err = v.get("mean_error_N")
        x = None if err is None else abs(float(err))
    else:
        x = v.get(key)
    assert req.prop_op is not None and req.prop_value is not None
    if x is None:
        return False, f"{req.prop} undefined"
    ok = OPS[req.prop_op](float(x), req.prop_value)
    return ok, f"{req.prop} = {float(x):.3g}"


def check_requirement(req: Requirement,
                      points: Iterable[tuple[float, Mapping[str, Any]]]) -> RequirementResult:
    """Check ``req`` on ``(axis value, verdict dict)`` points of its sweep."""
    failures: list[str] = []
    checked = 0
    for x, verdict in points:
        if not req.selects(x):
            continue
        checked += 1
        ok, why = _property_holds(req, verdict)
        if not ok:
            failures.append(f"{req.axis}={x:g}: {why}")
    if checked == 0:
        failures.append(f"no tested point of {req.axis} satisfies {req.op} {req.value:g}")
    return RequirementResult(req, not failures, checked, tuple(failures))
