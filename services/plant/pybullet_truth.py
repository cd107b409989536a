"""What one PyBullet step leaves to read, and the wrench and limit flags made of it.

The plant reads PyBullet once per step (joint states, three link states, the
tool's contact points: C calls, immutable tuples) and makes the full
:class:`~services.plant.base.PlantTruth` of them only when someone asks
(``truth()``, at the instants truth is published). The steps in between need only
the sensor wrench and the limit flags (:func:`contact_wrench`,
:func:`limit_flags`): the same arithmetic on the same reads, so the same bits.
Plain float arithmetic throughout: this runs every physics step, and numpy's
per-call overhead on 3-vectors exceeds the arithmetic many times over.
"""

from __future__ import annotations

import operator
from collections.abc import Sequence
from typing import Any, NamedTuple

from services.plant.pybullet_config import cross3

__all__ = ["StepReads", "contact_wrench", "limit_flags"]


class StepReads(NamedTuple):
    """PyBullet's state after one step, as read then (nothing here changes later)."""

    sim_ns: int
    joints: Sequence[Any]  # getJointStates: (q, qdot, reaction wrench, applied torque) each
    sensor: Sequence[Any]  # getLinkStates of the sensor, TCP and tool links
    tcp: Sequence[Any]
    tool: Sequence[Any]
    contacts: Sequence[Any]  # getContactPoints between tool (body A) and surface
    disturbance: tuple[float, float, float]  # vibration force applied during the step, N
    sensor_matrix: Sequence[float]  # row-major sensor -> base rotation
    limit_hit: Sequence[bool]  # the reference was clipped at a joint limit in the step


Wrench = tuple[float, float, float, float, float, float]


def contact_wrench(r: StepReads) -> tuple[Wrench, Wrench, bool]:
    """(wrench on the tool in the sensor frame about the sensor origin, the same in
    the base frame about the TCP, whether the tool touches)."""
    pt = r.tcp[4]
    ps = r.sensor[4]
    m = r.sensor_matrix
    fx, fy, fz = r.disturbance
    tsx, tsy, tsz = cross3((pt[0] - ps[0], pt[1] - ps[1], pt[2] - ps[2]), (fx, fy, fz))
    ttx = tty = ttz = 0.0
    touching = False
    for cp in r.contacts:
        # Force on the tool (body A): the normal points from B to A; both friction
        # directions with their signed magnitudes.
        n, nv, f1, d1, f2, d2 = cp[9], cp[7], cp[10], cp[11], cp[12], cp[13]
        f = (
            n * nv[0] + f1 * d1[0] + f2 * d2[0],
            n * nv[1] + f1 * d1[1] + f2 * d2[1],
            n * nv[2] + f1 * d1[2] + f2 * d2[2],
        )
        at = cp[5]
        fx, fy, fz = fx + f[0], fy + f[1], fz + f[2]
        a = cross3((at[0] - ps[0], at[1] - ps[1], at[2] - ps[2]), f)
        tsx, tsy, tsz = tsx + a[0], tsy + a[1], tsz + a[2]
        b = cross3((at[0] - pt[0], at[1] - pt[1], at[2] - pt[2]), f)
        ttx, tty, ttz = ttx + b[0], tty + b[1], ttz + b[2]
        touching = touching or cp[8] <= 0.0
    # Base -> sensor: multiply by the transpose of m.
    w_sensor = (
        m[0] * fx + m[3] * fy + m[6] * fz,
        m[1] * fx + m[4] * fy + m[7] * fz,
        m[2] * fx + m[5] * fy + m[8] * fz,
        m[0] * tsx + m[3] * tsy + m[6] * tsz,
        m[1] * tsx + m[4] * tsy + m[7] * tsz,
        m[2] * tsx + m[5] * tsy + m[8] * tsz,
    )
    return w_sensor, (fx, fy, fz, ttx, tty, ttz), touching


def limit_flags(r: StepReads, lower_tol: Sequence[float], upper_tol: Sequence[float],
                effort_flag: Sequence[float]) -> tuple[tuple[bool, ...], tuple[bool, ...]]:
    """Per joint: at (or clipped to) its position limit; at its effort limit."""
    js = r.joints
    n = len(js)
    if not any(r.limit_hit):
        # The usual step: every joint strictly inside its band and below its effort
        # flag (the same comparisons as below, negated): the flags are all False.
        q = [s[0] for s in js]
        if (all(map(operator.gt, q, lower_tol)) and all(map(operator.lt, q, upper_tol))
                and all(abs(s[3]) < e for s, e in zip(js, effort_flag, strict=True))):
            return (False,) * n, (False,) * n
    at_pos = tuple(
        h or s[0] <= lo or s[0] >= hi
        for h, s, lo, hi in zip(r.limit_hit, r.joints, lower_tol, upper_tol, strict=True)
    )
    at_eff = tuple(abs(s[3]) >= e for s, e in zip(r.joints, effort_flag, strict=True))
    return at_pos, at_eff
