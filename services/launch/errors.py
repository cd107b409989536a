"""The launcher's one failure type."""

from __future__ import annotations

__all__ = ["RunFailed"]


class RunFailed(RuntimeError):
    """A run that did not complete (a service died, a timeout, a failed stop)."""
