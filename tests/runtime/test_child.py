"""A user's command as a child: run directly when it can be, stopped by process group."""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import pytest

from services.child import command_argv, group_alive, start_command, stop_group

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
                   "python x.py | tee log", "python *.py", "python x.py; echo done"):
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
