"""Starting and stopping a user's command (a swapped controller) as a child process.

A command line with no shell syntax runs directly, so the signals the launcher sends
reach the user's program and its exit status is the program's own: a ``/bin/sh -c``
that does not ``exec`` (dash) would take the SIGTERM itself and report -15 for a
controller that exits cleanly. Anything with shell syntax (pipes, ``&&``, ``$VAR``,
globs, ``VAR=value cmd``) still goes through ``/bin/sh -c``.

Every child gets its own session, so stopping it means its whole process group:
SIGTERM, then up to ``grace_s`` for the group to empty (a handler that flushes
a file gets its time), then SIGKILL for whatever is left.
"""

from __future__ import annotations

import contextlib
import os
import re
import shlex
import signal
import subprocess
import time
from collections.abc import Mapping
from typing import IO, Any

__all__ = ["command_argv", "group_alive", "interrupt_workers", "start_command", "stop_group"]

#: Characters that only mean something to a shell (expansion, globbing, quoting
#: inside words, redirection, job control).
_SHELL_CHARS = re.compile(r"[$`*?\[\]~{}|&;<>()\\\n]")
_ASSIGNMENT = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*=")


def command_argv(cmd: str) -> list[str]:
    """The argv that runs ``cmd``: split directly when it has no shell syntax."""
    if not cmd.strip():
        raise ValueError("command: empty")
    if _SHELL_CHARS.search(cmd) is None:
        try:
            argv = shlex.split(cmd)
        except ValueError:
            argv = []
        if argv and _ASSIGNMENT.match(argv[0]) is None:
            return argv
    return ["/bin/sh", "-c", cmd]


def start_command(cmd: str, env: Mapping[str, str], log: IO[Any] | int
                  ) -> subprocess.Popen[bytes]:
    """Start ``cmd`` in its own session with output to ``log``.

    Raises ``FileNotFoundError`` / ``PermissionError`` with the program named when
    a directly run program cannot be executed.
    """
    argv = command_argv(cmd)
    try:
        return subprocess.Popen(argv, stdin=subprocess.DEVNULL, stdout=log,
                                stderr=subprocess.STDOUT, env=dict(env),
                                start_new_session=True)
    except (FileNotFoundError, PermissionError) as exc:
        raise type(exc)(f"cannot run {argv[0]!r} (from {cmd!r}): {exc.strerror}") from None


def group_alive(pgid: int) -> bool:
    """True while any process of group ``pgid`` exists (zombies included)."""
    try:
        os.killpg(pgid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def stop_group(p: subprocess.Popen[bytes], grace_s: float, *, terminate: bool = True) -> None:
    """SIGTERM ``p``'s process group, give it ``grace_s`` to end, then SIGKILL the rest.

    terminate=False: the caller has already sent the SIGTERM (one signal only: a
    second one would interrupt the program's handler).
    """
    pgid = p.pid
    if terminate and p.poll() is None:
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(pgid, signal.SIGTERM)
    deadline = time.monotonic() + grace_s
    with contextlib.suppress(subprocess.TimeoutExpired):
        p.wait(timeout=max(0.0, deadline - time.monotonic()))
    # The leader has gone (or the grace is up); children of a shell command may
    # still be finishing their SIGTERM handlers in the group.
    while group_alive(pgid) and time.monotonic() < deadline:
        time.sleep(0.02)
    with contextlib.suppress(ProcessLookupError, PermissionError):
        os.killpg(pgid, signal.SIGKILL)
    if p.poll() is None:
        p.wait(timeout=5.0)


def interrupt_workers(pool: Any) -> None:
    """SIGINT every worker process of a ``concurrent.futures.ProcessPoolExecutor``.

    A worker's run then stops its own children (KeyboardInterrupt is how
    ``run_scenario`` is told to clean up) instead of running to its end or being
    orphaned when the launcher is interrupted or sent SIGTERM.
    """
    for proc in list((getattr(pool, "_processes", None) or {}).values()):
        with contextlib.suppress(ProcessLookupError, PermissionError, AttributeError):
            if proc.is_alive():
                os.kill(proc.pid, signal.SIGINT)
