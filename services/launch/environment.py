"""What each child of a run is told: its command line and its environment."""

from __future__ import annotations

import sys
from collections.abc import Mapping, Sequence
from pathlib import Path

from services.config.scenario import Scenario

__all__ = ["child_command", "controller_env", "role_cfg", "role_env", "task_env"]


def role_cfg(user_cfg: str, name: str) -> str:
    """The Zenoh config file for service ``name`` under the user's ``--cfg``.

    The controller gets ``<stem>.controller.json5`` next to ``user_cfg`` when that
    file exists: under access control (docs/security.md) it is the one identity
    allowed to put velocity commands, so it cannot share the rig's credentials.
    """
    p = Path(user_cfg)
    if name == "controller":
        own = p.with_name(f"{p.stem}.controller{p.suffix}")
        if own.is_file():
            return str(own)
    return str(p)


def role_env(env: Mapping[str, str], user_cfg: str | None, name: str) -> dict[str, str]:
    """``env`` plus the service's Zenoh config: ``--cfg`` must reach every child, not
    only the launcher's own session (children read FORCEHIL_ZENOH_CONFIG)."""
    out = dict(env)
    if user_cfg:
        out["FORCEHIL_ZENOH_CONFIG"] = role_cfg(user_cfg, name)
    return out


def child_command(name: str, scenario_file: Path, runtime: str, rig: str, listen: str | None,
                  connect: Sequence[str], mode: str, *, out: Path | None = None) -> list[str]:
    """The ``forcehil service`` command line of one service."""
    cmd = [sys.executable, "-m", "services.apps.cli", "service", name,
           "--scenario", str(scenario_file), "--runtime", runtime, "--rig", rig, "--mode", mode]
    if listen:
        cmd += ["--listen", listen]
    for c in connect:
        cmd += ["--connect", c]
    if out is not None:
        cmd += ["--out", str(out)]
    return cmd


def task_env(s: Scenario) -> dict[str, str]:
    """The task of scenario ``s`` for a swapped controller (protocol/PROTOCOL.md):
    F_d (N), the force axis (unit, base frame, out of the surface) and the scan
    velocity (m/s, base frame), vectors as comma-separated floats."""
    return {
        "FORCEHIL_DESIRED_FORCE_N": repr(float(s.desired_force_N)),
        "FORCEHIL_NORMAL": ",".join(repr(float(v)) for v in s.motion.normal),
        "FORCEHIL_TANGENTIAL_VELOCITY_M_S": ",".join(
            repr(float(v)) for v in s.motion.tangential_velocity_m_s),
    }


def controller_env(env: Mapping[str, str], s: Scenario, runtime: str, mode: str,
                   connect: Sequence[str], listen: str | None, user_cfg: str | None,
                   scenario_file: Path) -> dict[str, str]:
    """The environment of a swapped controller: rig, Zenoh endpoints, runtime, the
    task (:func:`task_env`) and ``FORCEHIL_SCENARIO_FILE`` (every value of the run)."""
    out = dict(env)
    out.update({
        "FORCEHIL_RIG": s.rig,
        "FORCEHIL_ZENOH_MODE": mode,
        "FORCEHIL_ZENOH_CONNECT": ",".join(connect),
        "FORCEHIL_ZENOH_LISTEN": listen or "",
        "FORCEHIL_RUNTIME": runtime,
        "FORCEHIL_SCENARIO_FILE": str(scenario_file.resolve()),
        **task_env(s),
    })
    if user_cfg:
        out["FORCEHIL_ZENOH_CONFIG"] = role_cfg(user_cfg, "controller")
    return out
