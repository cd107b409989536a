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

__all__ = ["NODE_PROCESS", "bridge_command"]

#: The name (and log file) of the user's ROS 2 command in a run.
NODE_PROCESS = "ros2_node"


def bridge_command(scenario_file: Path, python: str | None = None) -> str:
    """The command line of ``forcehil ros2-bridge`` for the run's resolved scenario (it
    reads the rig, runtime and Zenoh endpoints from the controller's environment)."""
    return shlex.join([python or sys.executable, "-m", "services.apps.cli", "ros2-bridge",
                       "--scenario", str(scenario_file)])
