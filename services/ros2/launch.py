"""How the launcher starts the bridge beside a user's ROS 2 command.

The bridge runs as the rig's controller process (``logs/controller.log``) with a Zenoh
controller's environment; the user's command runs beside it as :data:`NODE_PROCESS`
(``logs/ros2_node.log``), with the same ``FORCEHIL_*`` environment, process group and
SIGTERM handling. No ROS is imported here.
"""

from __future__ import annotations

import shlex
import sys
from pathlib import Path

__all__ = ["BRIDGE_TOKEN", "NODE_PROCESS", "bridge_command", "bridged_command"]

#: The name (and log file) of the user's ROS 2 command in a run.
NODE_PROCESS = "ros2_node"
#: The bridge's own liveliness token (``alive/ros2_bridge``), declared as soon as its Zenoh
#: session is open: the launcher's 30 s for the node count from there, not from a
#: start-up (rclpy, the message packages) that a busy machine makes slow.
BRIDGE_TOKEN = "ros2_bridge"


def bridge_command(scenario: Path | str | None, python: str | None = None) -> str:
    """The command line of ``forcehil ros2-bridge`` for ``scenario`` (None: the bridge
    reads ``$FORCEHIL_SCENARIO_FILE``); the rig, runtime and Zenoh endpoints come from
    the controller's environment."""
    argv = [python or sys.executable, "-m", "services.apps.cli", "ros2-bridge"]
    return shlex.join(argv + (["--scenario", str(scenario)] if scenario is not None else []))


def bridged_command(ros2_cmd: str, scenario: Path | str | None = None) -> str:
    """One shell command that starts the bridge in the background and ``ros2_cmd`` beside
    it: a ROS 2 controller as a Zenoh controller command, for the places that start one
    command and stop its process group (the suite's runs, check-controller, the pytest
    plugin). Both write to that command's log."""
    if not ros2_cmd.strip():
        raise ValueError("--ros2-controller: empty command")
    return f"{bridge_command(scenario)} & {ros2_cmd}"
