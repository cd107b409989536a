"""Fast constructors and checks of the robot server's per-tick paths (1 kHz on the
Xmate7Pro): message instances built without ``dataclasses.replace``'s cost, and the
finite-vector check of every input. Tests check each against the plain formulation
(tests/robot_server/test_rs_fast_paths.py).
"""

from __future__ import annotations

import math

import numpy as np

from protocol import JointTargets, RobotState

__all__ = ["_finite_vec", "_floats", "_is_int", "_joint_targets", "_restamped", "_robot_state"]


def _is_int(x: object) -> bool:
    return isinstance(x, int) and not isinstance(x, bool)


def _restamped(state: RobotState, seq: int, stamp_ns: int) -> RobotState:
    """``dataclasses.replace(state, seq=seq, stamp_ns=stamp_ns)`` without its cost.

    RobotState's ``__init__`` only stores its fields (frozen, no ``__post_init__``),
    so a copy of the instance dict with the two fields changed is the same object
    ``replace`` builds (same fields, same order); 1 kHz on the Xmate7Pro.
    """
    new: RobotState = object.__new__(RobotState)
    d = new.__dict__
    d.update(state.__dict__)
    d["seq"] = seq
    d["stamp_ns"] = stamp_ns
    return new


def _robot_state(**values: object) -> RobotState:
    """``RobotState(**values)`` given every field, in field order (see _restamped;
    a test checks both against the dataclass)."""
    new: RobotState = object.__new__(RobotState)
    new.__dict__.update(values)
    return new


def _joint_targets(**values: object) -> JointTargets:
    """``JointTargets(**values)`` given every field, in field order (as _robot_state)."""
    new: JointTargets = object.__new__(JointTargets)
    new.__dict__.update(values)
    return new


def _floats(a: np.ndarray) -> tuple[float, ...]:
    # ndarray.tolist() gives float(x) of each float64 element in one C call.
    if type(a) is np.ndarray and a.dtype == np.float64:
        return tuple(a.tolist())
    return tuple(float(x) for x in a)


#: Element types the fast check of :func:`_finite_vec` accepts as they are.
_PLAIN_NUMBERS = frozenset((float, int))


def _finite_vec(x: object, n: int | None) -> bool:
    if not isinstance(x, tuple) or (n is not None and len(x) != n):
        return False
    # Fast path (this runs for 4 fields of every GroundTruth, at 1 kHz): only exact
    # floats and ints (so no bool, no numpy scalar), and a finite sum: a NaN or inf
    # in any element makes the sum non-finite. An overflowing sum of finite values
    # takes the exact per-element check below.
    if _PLAIN_NUMBERS.issuperset(map(type, x)):
        try:
            if math.isfinite(sum(x)):
                return True
        except OverflowError:
            pass
    return all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
               for v in x)
