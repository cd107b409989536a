"""A user's command as a child: run directly when it can be, stopped by process group."""

from __future__ import annotations

import multiprocessing
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from services.launch.children import (
    InterruptiblePool,
    ServiceProcess,
    command_argv,
    group_alive,
    spawn,
    start_command,
    stop_all,
    stop_group,
)

# A program that takes 0.3 s to finish its SIGTERM handler, then writes ``path``.
_HANDLER = (
    "import signal, sys, time\n"
    "def h(*_):\n"
    "    time.sleep(0.3)\n"
    "    open(sys.argv[1], 'w').write('clean')\n"
    "    sys.exit(0)\n"
    "signal.signal(signal.SIGTERM, h)\n"
    "open(sys.argv[1] + '.up', 'w').write('up')\n"
    "while True:\n"
    "    time.sleep(0.05)\n"
)


def test_plain_commands_run_without_a_shell() -> None:
    assert command_argv("python3 my_controller.py --gain 2") == [
        "python3", "my_controller.py", "--gain", "2"]
    assert command_argv("python 'my file.py'") == ["python", "my file.py"]
    for shelly in ("cd /tmp && python x.py", "FOO=1 python x.py", "python $HOME/x.py",
                   "python x.py | tee log", "python *.py", "python x.py; echo done",
                   "exec python x.py", "cd /tmp", "python x.py # a note"):
        assert command_argv(shelly) == ["/bin/sh", "-c", shelly], shelly
    with pytest.raises(ValueError, match="empty"):
        command_argv("   ")


def _wait_file(p: Path, timeout_s: float = 10.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not p.exists():
        assert time.monotonic() < deadline, f"{p} never appeared"
        time.sleep(0.02)


@pytest.mark.parametrize("via_shell", [False, True])
def test_stop_gives_a_sigterm_handler_its_grace(tmp_path: Path, via_shell: bool) -> None:
    prog = tmp_path / "ctl.py"
    prog.write_text(_HANDLER)
    done = tmp_path / "done"
    cmd = f"{sys.executable} {prog} {done}"
    if via_shell:
        cmd = f"cd {tmp_path} && {cmd}"  # dash does not exec the last command
    p = start_command(cmd, {}, subprocess.DEVNULL)
    _wait_file(Path(f"{done}.up"))
    stop_group(p, grace_s=5.0)
    assert done.read_text() == "clean"
    assert not group_alive(p.pid)
    if not via_shell:
        assert p.returncode == 0  # the program's own status, not a shell's -15


def test_stop_kills_what_ignores_sigterm(tmp_path: Path) -> None:
    prog = tmp_path / "stubborn.py"
    prog.write_text("import signal, time\nsignal.signal(signal.SIGTERM, signal.SIG_IGN)\n"
                    "open(__file__ + '.up', 'w').write('up')\n"
                    "while True:\n    time.sleep(0.05)\n")
    p = start_command(f"{sys.executable} {prog}", {}, subprocess.DEVNULL)
    _wait_file(Path(f"{prog}.up"))
    t0 = time.monotonic()
    stop_group(p, grace_s=0.5)
    assert p.returncode == -9
    assert 0.4 < time.monotonic() - t0 < 5.0
    assert not group_alive(p.pid)


def test_a_missing_program_is_named() -> None:
    with pytest.raises(FileNotFoundError, match="no-such-controller-xyz"):
        start_command("no-such-controller-xyz --flag", {}, subprocess.DEVNULL)


def test_a_script_without_shebang_runs_through_sh(tmp_path: Path) -> None:
    script = tmp_path / "ctl"
    out = tmp_path / "ran"
    script.write_text(f"echo ok > {out}\n")
    script.chmod(0o755)
    p = start_command(str(script), {"PATH": "/usr/bin:/bin"}, subprocess.DEVNULL)
    assert p.wait(timeout=10) == 0
    assert out.read_text().strip() == "ok"


def _task(path: str, seconds: float) -> str:
    Path(path + ".started").write_text("x")
    try:
        time.sleep(seconds)
    except KeyboardInterrupt:
        Path(path + ".interrupted").write_text("x")  # a run's own clean-up happens
        raise
    return "done"


def test_interrupting_a_pool_stops_the_run_and_starts_no_queued_one(tmp_path: Path) -> None:
    pool = InterruptiblePool(1, mp_context=multiprocessing.get_context("fork"))
    a, b = str(tmp_path / "a"), str(tmp_path / "b")
    try:
        fa = pool.submit(_task, a, 30.0)
        fb = pool.submit(_task, b, 0.0)  # queued behind a (maybe already in the worker's queue)
        _wait_file(Path(a + ".started"))
        t0 = time.monotonic()
        pool.interrupt()
        with pytest.raises(KeyboardInterrupt):
            fa.result(timeout=20)
        with pytest.raises(InterruptedError):
            fb.result(timeout=20)
        assert time.monotonic() - t0 < 10.0
    finally:
        pool.shutdown(wait=True, cancel_futures=True)
    assert Path(a + ".interrupted").exists() and not Path(b + ".started").exists()


def test_an_idle_worker_ignores_sigint(tmp_path: Path) -> None:
    """A worker waiting for work must not die of a Ctrl-C (that breaks the pool)."""
    pool = InterruptiblePool(2, mp_context=multiprocessing.get_context("fork"))
    try:
        assert pool.submit(_task, str(tmp_path / "x"), 0.0).result(timeout=20) == "done"
        for proc in list(pool._pool._processes.values()):
            os.kill(proc.pid, signal.SIGINT)
        time.sleep(0.3)
        assert pool.submit(_task, str(tmp_path / "y"), 0.0).result(timeout=20) == "done"
    finally:
        pool.shutdown(wait=True)


def test_a_signal_during_spawn_waits_until_the_child_is_registered(tmp_path: Path) -> None:
    # The CI failure this guards against: SIGTERM landing between a child's fork and
    # its append to the rig's list left a controller that nobody stopped.
    procs: list[ServiceProcess] = []
    env = dict(os.environ)
    original = subprocess.Popen.__init__

    def signalled_popen(self: subprocess.Popen[bytes], *a: object, **kw: object) -> None:
        original(self, *a, **kw)  # type: ignore[arg-type]
        os.kill(os.getpid(), signal.SIGINT)  # the interrupt lands right after the fork

    subprocess.Popen.__init__ = signalled_popen  # type: ignore[method-assign]
    # Python's own SIGINT handler, as in the CLI: an earlier test in this process may
    # have initialised rclpy, which installs its own (and then no KeyboardInterrupt).
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        with pytest.raises(KeyboardInterrupt):
            spawn("sleeper", [sys.executable, "-c", "import time; time.sleep(60)"],
                  tmp_path, env, procs)
    finally:
        subprocess.Popen.__init__ = original  # type: ignore[method-assign]
        signal.signal(signal.SIGINT, previous)
        stop_all(procs, grace_s=2.0)
    assert [p.name for p in procs] == ["sleeper"]
    assert not group_alive(procs[0].popen.pid)
