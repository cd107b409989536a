"""Launching runs: child processes, the networked run's parent side, ``run_scenario``."""

from services.launch.errors import RunFailed
from services.launch.networked import NetworkOptions
from services.launch.run import default_out_dir, run_scenario

__all__ = ["NetworkOptions", "RunFailed", "default_out_dir", "run_scenario"]
