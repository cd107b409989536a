"""System tools some integration tests need beyond Python (docker-compose, iproute2).

``scripts/test.sh`` installs them where it can (root with apt-get). Where it
cannot, a test that needs one is skipped with one line naming the tool and the
command that installs it, except under ``CI=true``, where a missing tool is a
failure: CI must keep running those tests.
"""

from __future__ import annotations

import os
import shutil

import pytest

__all__ = ["RealtimeNotKept", "require", "require_module", "require_realtime_kept",
           "require_root", "require_tool"]


class RealtimeNotKept(pytest.fail.Exception):  # type: ignore[misc,name-defined]
    """A realtime run whose rig fell so far behind that its checks say nothing: a
    failure under ``CI=true`` that ``tests/conftest.py`` runs again."""


def _missing(what: str, *, void_realtime: bool = False) -> None:
    if os.environ.get("CI", "").lower() == "true":
        if void_realtime:
            raise RealtimeNotKept(f"{what} (CI=true: a realtime run that was not realtime "
                                  "fails the run)", pytrace=False)
        pytest.fail(f"{what} (CI=true: a missing tool fails the run)")
    pytest.skip(what)


def require_tool(exe: str, package: str) -> str:
    """The path of ``exe``; skip (fail under CI) naming the Debian package otherwise."""
    path = shutil.which(exe)
    if path is None:
        _missing(f"{exe} is not installed: sudo apt-get install -y {package} "
                 "(bash scripts/test.sh installs it when run as root)")
    assert path is not None
    return path


def require_root(why: str) -> None:
    if os.geteuid() != 0:
        _missing(f"needs root: {why}")


def require_module(name: str, install: str) -> None:
    """Skip (fail under CI) when the optional Python package ``name`` is missing."""
    import importlib.util

    if importlib.util.find_spec(name) is None:
        _missing(f"the {name} package is not installed: {install}")


def require(problem: str | None) -> None:
    """Skip (fail under CI) when ``problem`` says what is missing; nothing when None."""
    if problem is not None:
        _missing(problem)


def require_realtime_kept(problem: str | None) -> None:
    """Skip (under ``CI=true`` fail with ``RealtimeNotKept``, which is run again) when
    ``problem`` says how the run's realtime timing was not kept; nothing when None."""
    if problem is not None:
        _missing(problem, void_realtime=True)
