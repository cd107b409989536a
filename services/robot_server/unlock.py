"""The unlock rule of a protective stop (issue 24), as a pure function.

``RobotServerCore.unlock_decision`` applies it to the core's state; the reasons are
the ones the ``robot/unlock`` reply and the ``unlock_refused`` / ``unlocked`` events
carry (docs/robot_server.md "Protective stop and unlock").
"""

from __future__ import annotations

import math

__all__ = ["unlock_verdict"]


def unlock_verdict(mode: str, stopped_ns: int | None, now_ns: int, min_delay_s: float,
                   at_rest: bool) -> tuple[bool, str]:
    """Whether an unlock request at ``now_ns`` is accepted, and why.

    Refused when not in protective stop (``stopped_ns``: the stop's tick), within
    ``min_delay_s`` of the stop (UR's dashboard server: 5 s), or while the robot
    still brakes (not ``at_rest``).
    """
    if mode != "protective_stop" or stopped_ns is None:
        return False, f"not in protective stop (mode {mode})"
    since_ns = now_ns - stopped_ns
    if since_ns < round(min_delay_s * 1e9):
        # Rounded down, so a refusal never reads as "5.0 s ..., the minimum is 5.0 s".
        return False, (f"refused: {math.floor(since_ns / 1e8) / 10:.1f} s since the stop, "
                       f"the minimum is {min_delay_s:.1f} s")
    if not at_rest:
        return False, "refused: the robot is still braking"
    return True, f"unlocked {since_ns / 1e9:.3f} s after the stop"
