"""Starting and stopping a user's command (a swapped controller) as a child process.

A command line with no shell syntax runs directly, so the signals the launcher sends
reach the user's program and its exit status is the program's own: a ``/bin/sh -c``
that does not ``exec`` (dash) would take the SIGTERM itself and report -15 for a
controller that exits cleanly. Anything with shell syntax (pipes, ``&&``, ``$VAR``,
globs, comments, ``VAR=value cmd``, a builtin such as ``exec`` or ``cd`` first) still
goes through ``/bin/sh -c``.

Every child gets its own session, so stopping it means its whole process group:
SIGTERM, then up to ``grace_s`` for the group to empty (a handler that flushes
a file gets its time), then SIGKILL for whatever is left.

:class:`InterruptiblePool` is a process pool whose runs stop on :meth:`interrupt`
(each run's own clean-up, via KeyboardInterrupt) and whose queued runs never start.
"""

from __future__ import annotations

import contextlib
import errno
import multiprocessing
import os
import re
import shlex
import signal
import subprocess
import threading
import time
import weakref
from collections.abc import Callable, Iterator, Mapping, Sequence
from concurrent.futures import Future, ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any, TypeVar

__all__ = [
    "InterruptiblePool",
    "ServiceProcess",
    "command_argv",
    "group_alive",
    "no_interrupts",
    "spawn",
    "start_command",
    "stop_all",
    "stop_group",
]

T = TypeVar("T")

#: Characters that only mean something to a shell (expansion, globbing, quoting
#: inside words, redirection, job control, comments).
_SHELL_CHARS = re.compile(r"[$`*?\[\]~{}|&;<>()\\#\n]")
_ASSIGNMENT = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*=")
#: A first word that is a shell builtin or keyword, not a program on PATH.
_SHELL_WORDS = frozenset({
    "exec", "cd", ".", "source", "time", "!", "ulimit", "umask", "export", "set",
    "unset", "eval", "command", "builtin", "trap", "wait", "if", "for", "while",
    "until", "case", "nohup"})


def command_argv(cmd: str) -> list[str]:
    """The argv that runs ``cmd``: split directly when it has no shell syntax."""
    if not cmd.strip():
        raise ValueError("command: empty")
    if _SHELL_CHARS.search(cmd) is None:
        try:
            argv = shlex.split(cmd)
        except ValueError:
            argv = []
        if argv and _ASSIGNMENT.match(argv[0]) is None and argv[0] not in _SHELL_WORDS:
            return argv
    return ["/bin/sh", "-c", cmd]


def start_argv(argv: Sequence[str], env: Mapping[str, str], log: IO[Any] | int
               ) -> subprocess.Popen[bytes]:
    """Start ``argv`` in a session of its own (so its whole group can be stopped), stdin
    closed, stdout and stderr to ``log``: the one way every child process starts."""
    return subprocess.Popen(list(argv), stdin=subprocess.DEVNULL, stdout=log,
                            stderr=subprocess.STDOUT, env=dict(env), start_new_session=True)


def start_command(cmd: str, env: Mapping[str, str], log: IO[Any] | int
                  ) -> subprocess.Popen[bytes]:
    """Start ``cmd`` in its own session with output to ``log``.

    Raises ``OSError`` (``FileNotFoundError``, ``PermissionError``, ...) naming the
    program when a directly run program cannot be executed. A script without a
    ``#!`` line is handed to ``/bin/sh``, as a shell would.
    """
    argv = command_argv(cmd)
    for attempt in (argv, ["/bin/sh", "-c", cmd]):
        try:
            return start_argv(attempt, env, log)
        except OSError as exc:
            if exc.errno == errno.ENOEXEC and attempt is argv:
                continue
            raise type(exc)(exc.errno, f"cannot run {attempt[0]!r} (from {cmd!r}): "
                                       f"{exc.strerror}") from None
    raise AssertionError("unreachable")


def _group_processes(pgid: int) -> Iterator[tuple[str, str]]:
    """(pid, state letter) of each process of group ``pgid`` (from /proc)."""
    for entry in os.scandir("/proc"):
        if not entry.name.isdigit():
            continue
        try:
            with open(f"/proc/{entry.name}/stat", "rb") as f:
                stat = f.read().decode(errors="replace")
        except OSError:
            continue
        # pid (comm) state ppid pgrp ...: comm may hold spaces and parentheses.
        fields = stat[stat.rfind(")") + 2:].split()
        if len(fields) >= 3 and fields[2] == str(pgid):
            yield entry.name, fields[0]


def _group_members(pgid: int) -> Iterator[str]:
    """The state letter of each process of group ``pgid``."""
    for _pid, state in _group_processes(pgid):
        yield state


def group_schedstat(pgid: int) -> tuple[int, int] | None:
    """(CPU ns, ns ready on a run queue) summed over the live threads of process group
    ``pgid`` (``/proc/<pid>/task/<tid>/schedstat``); None when none is found."""
    cpu = runq = 0
    found = False
    for pid, _state in _group_processes(pgid):
        try:
            for tid in os.listdir(f"/proc/{pid}/task"):
                with open(f"/proc/{pid}/task/{tid}/schedstat", encoding="ascii") as f:
                    a, b, _ = f.read().split()
                cpu, runq, found = cpu + int(a), runq + int(b), True
        except (OSError, ValueError):
            continue
    return (cpu, runq) if found else None


def group_alive(pgid: int) -> bool:
    """True while a process of group ``pgid`` runs; zombies (nobody reaped them,
    e.g. under a PID 1 that does not reap) do not count."""
    try:
        os.killpg(pgid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    if not os.path.isdir("/proc"):
        return True
    return any(state != "Z" for state in _group_members(pgid))


#: Popen objects whose group was seen empty: never signalled again, since the
#: group id may have been reused by an unrelated process by then.
_GONE: weakref.WeakSet[subprocess.Popen[bytes]] = weakref.WeakSet()


def stop_group(p: subprocess.Popen[bytes], grace_s: float, *, terminate: bool = True) -> None:
    """SIGTERM ``p``'s process group, give it ``grace_s`` to end, then SIGKILL the rest.

    The group is signalled even when its leader has exited (``prog &`` in a shell
    command). terminate=False: the caller has already sent the SIGTERM (one signal
    only: a second one would interrupt the program's handler).
    """
    if p in _GONE:
        return
    pgid = p.pid
    if terminate and (p.poll() is None or group_alive(pgid)):
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(pgid, signal.SIGTERM)
    deadline = time.monotonic() + grace_s
    with contextlib.suppress(subprocess.TimeoutExpired):
        p.wait(timeout=max(0.0, deadline - time.monotonic()))
    # The leader has gone (or the grace is up); children of a shell command may
    # still be finishing their SIGTERM handlers in the group.
    while group_alive(pgid) and time.monotonic() < deadline:
        time.sleep(0.02)
    if p.poll() is None or group_alive(pgid):
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(pgid, signal.SIGKILL)
    if p.poll() is None:
        p.wait(timeout=5.0)
    _GONE.add(p)


@contextlib.contextmanager
def no_interrupts() -> Iterator[None]:
    """SIGINT and SIGTERM ignored for the block (in the main thread; elsewhere a
    no-op): a clean-up that stops children must not itself be cut short."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = {s: signal.signal(s, signal.SIG_IGN) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)


# -- a pool whose runs can be interrupted ---------------------------------------------

_ABORT: Any = None


_STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


def _ignore_stop_signals() -> None:
    for s in _STOP_SIGNALS:
        signal.signal(s, signal.SIG_IGN)


def _worker_init(abort: Any) -> None:
    global _ABORT
    _ABORT = abort
    # Idle, a worker ignores SIGINT and SIGTERM (a terminal's Ctrl-C, interrupt(),
    # or `timeout`, which signals the launcher's whole process group): dying in the
    # pool's queue would break the pool and get the busy workers SIGTERMed.
    _ignore_stop_signals()


def _interrupt_run(signum: int, frame: object) -> None:
    # Once: the launcher's interrupt() may follow a group-wide SIGTERM, and a second
    # KeyboardInterrupt would cut the clean-up (stopping this run's children) short.
    _ignore_stop_signals()
    raise KeyboardInterrupt(f"signal {signum}")


def _run_task(fn: Callable[..., T], args: tuple[Any, ...], kwargs: dict[str, Any]) -> T:
    # A busy worker turns SIGINT and SIGTERM into KeyboardInterrupt, which is how
    # run_scenario stops its children: SIGTERM's default (die at once) would leave
    # them running in their own sessions. Handlers first, then the flag: an
    # interrupt() between the two is not lost.
    for s in _STOP_SIGNALS:
        signal.signal(s, _interrupt_run)
    try:
        if _ABORT is not None and _ABORT.is_set():
            raise InterruptedError("the pool was interrupted before this run started")
        return fn(*args, **kwargs)
    finally:
        _ignore_stop_signals()


class InterruptiblePool:
    """A ``ProcessPoolExecutor`` that can stop its runs.

    :meth:`interrupt` sets a shared flag (queued runs, even those already handed to
    a worker, do not start) and sends SIGINT to the workers: a run in progress gets
    KeyboardInterrupt, which is how ``run_scenario`` is told to stop its children.
    """

    def __init__(self, max_workers: int, mp_context: Any = None) -> None:
        ctx = mp_context if mp_context is not None else multiprocessing.get_context()
        self._abort = ctx.Event()
        self._pool = ProcessPoolExecutor(max_workers=max_workers, mp_context=ctx,
                                         initializer=_worker_init, initargs=(self._abort,))

    def submit(self, fn: Callable[..., T], /, *args: Any, **kwargs: Any) -> Future[T]:
        return self._pool.submit(_run_task, fn, args, kwargs)

    def interrupt(self) -> None:
        self._abort.set()
        for proc in list((getattr(self._pool, "_processes", None) or {}).values()):
            with contextlib.suppress(ProcessLookupError, PermissionError, AttributeError):
                if proc.is_alive():
                    os.kill(proc.pid, signal.SIGINT)

    def shutdown(self, *, wait: bool = True, cancel_futures: bool = False) -> None:
        self._pool.shutdown(wait=wait, cancel_futures=cancel_futures)


@dataclass
class ServiceProcess:
    """A child the launcher started (and alone may end), with its log file."""

    name: str
    popen: subprocess.Popen[bytes]
    log_path: Path
    log: IO[bytes]

    def alive(self) -> bool:
        return self.popen.poll() is None

    def tail(self, n: int = 15) -> str:
        try:
            lines = self.log_path.read_text(errors="replace").splitlines()
        except OSError:
            return ""
        return "\n".join(lines[-n:])


def spawn(name: str, cmd: Sequence[str] | str, logs: Path, env: Mapping[str, str],
          into: list[ServiceProcess]) -> ServiceProcess:
    """Start service ``name`` with its output in ``logs/<name>.log`` and append it to
    ``into``: an argv as given, a user's command line by :func:`start_command`.
    Raises ``OSError`` naming the program.

    A SIGINT or SIGTERM arriving meanwhile is held until the child is in ``into``:
    raised between the fork and the append, it would leave a child nobody stops.
    """
    log_path = logs / f"{name}.log"
    log = log_path.open("wb")
    with deferred_interrupts():
        try:
            popen = start_command(cmd, env, log) if isinstance(cmd, str) else \
                start_argv(cmd, env, log)
        except OSError:
            log.close()
            raise
        proc = ServiceProcess(name, popen, log_path, log)
        into.append(proc)
    return proc


@contextlib.contextmanager
def deferred_interrupts() -> Iterator[None]:
    """SIGINT and SIGTERM held for the block and handed on after it (main thread only;
    elsewhere a no-op, since only the main thread runs Python signal handlers)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    pending: list[int] = []
    old = {s: signal.signal(s, lambda signum, _frame: pending.append(signum))
           for s in _STOP_SIGNALS}
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)
        if pending:
            # Through the handler that was in place, whatever it is (SIG_DFL included).
            signal.raise_signal(pending[0])


def stop_all(procs: Sequence[ServiceProcess], grace_s: float = 5.0) -> None:
    """SIGTERM every still-running child's process group, then SIGKILL after ``grace_s``."""
    with no_interrupts():  # a Ctrl-C or SIGTERM now would leave groups running
        for p in procs:
            if p.alive() or group_alive(p.popen.pid):
                with contextlib.suppress(ProcessLookupError, PermissionError):
                    os.killpg(p.popen.pid, signal.SIGTERM)
        deadline = time.monotonic() + grace_s
        for p in procs:
            # One deadline for all: each group (a user's shell command may leave
            # grandchildren finishing their SIGTERM handlers) gets what is left of it.
            stop_group(p.popen, max(0.0, deadline - time.monotonic()), terminate=False)
            if not p.log.closed:
                p.log.close()
