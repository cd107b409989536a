"""Silence C code that prints on the process's own stdout / stderr file descriptors.

PyBullet's C side prints a build-time banner when imported and ``argv[0]=`` when a
client connects; neither helps a user, and in a ``forcehil suite`` or ``paper`` run
they repeat once per case. Python-level writes are flushed first, so nothing of
ours is lost; the descriptors are restored even if the body raises.
"""

from __future__ import annotations

import contextlib
import os
import sys
from collections.abc import Iterator

__all__ = ["c_stdio_silenced"]


@contextlib.contextmanager
def c_stdio_silenced() -> Iterator[None]:
    """Point fds 1 and 2 at /dev/null for the body (no other thread should print then)."""
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(Exception):  # a closed or replaced stream: nothing to flush
            stream.flush()
    saved = (os.dup(1), os.dup(2))
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 1)
        os.dup2(devnull, 2)
        yield
    finally:
        os.dup2(saved[0], 1)
        os.dup2(saved[1], 2)
        for fd in (*saved, devnull):
            os.close(fd)
