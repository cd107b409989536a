"""Recorder: MCAP recording of every message, run metrics (paper eq. 34), force plots.

``services.recorder.plots`` (matplotlib) is not imported here, so that a
recorder service starts without paying for matplotlib.
"""

from services.recorder.mcap_writer import McapRecorder, RecordedMessage, Recording, read_recording
from services.recorder.metrics import (
    compute_metrics,
    force_statistics,
    pressing_force,
    write_metrics,
)
from services.recorder.outputs import RecorderSink, RunOutputs, subscription_key, write_outputs

__all__ = [
    "McapRecorder",
    "RecordedMessage",
    "RecorderSink",
    "Recording",
    "RunOutputs",
    "compute_metrics",
    "force_statistics",
    "pressing_force",
    "read_recording",
    "subscription_key",
    "write_metrics",
    "write_outputs",
]
