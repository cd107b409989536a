"""Reruns of ``realtime`` tests whose failed attempt ran on a starved machine.

A realtime test judges a rig against the wall clock. When the hypervisor takes a large
share of the CPUs for other guests (``tests/support/starved.py``), or the test itself
found that the rig's timing was void (``RealtimeNotKept``), the attempt says nothing
about the rig, so it is run again, up to ``ATTEMPTS`` in all, after the machine has had
a chance to go quiet. Each rerun is named in the terminal summary with its reason. A
failure on a machine that was not starved fails at once, and the last attempt's outcome
is the test's outcome: a broken rig fails every attempt.
"""

from __future__ import annotations

import os

import pytest
from _pytest.runner import runtestprotocol

from tests.support.starved import STARVED_STEAL, cpu_times, steal_between, wait_for_quiet
from tests.support.tools import RealtimeNotKept

ATTEMPTS = 3
#: Reruns in one session at most: a host starved all along must not stretch a CI run past
#: its limit (each rerun costs its test and up to QUIET_WAIT_S); after these, a failure
#: stands at once, and the summary says the budget ran out. FORCEHIL_MAX_RERUNS overrides.
MAX_RERUNS = int(os.environ.get("FORCEHIL_MAX_RERUNS", "10"))
_RERUNS = pytest.StashKey[list[str]]()
_VOID = pytest.StashKey[bool]()


def pytest_configure(config: pytest.Config) -> None:
    config.stash[_RERUNS] = []


@pytest.hookimpl(wrapper=True)
def pytest_runtest_makereport(item: pytest.Item, call: pytest.CallInfo[None]):  # type: ignore[no-untyped-def]
    report = yield
    if call.excinfo is not None and call.excinfo.errisinstance(RealtimeNotKept):
        item.stash[_VOID] = True
    return report


def _why_void(item: pytest.Item, steal: float) -> str | None:
    """Why this failed attempt is no evidence against the rig; None when it is."""
    stolen = f"the hypervisor took {steal:.0%} of the CPUs"
    if item.stash.get(_VOID, False):
        return f"the rig's timing was void (realtime not kept; {stolen})"
    return stolen if steal >= STARVED_STEAL else None


@pytest.hookimpl(tryfirst=True)
def pytest_runtest_protocol(item: pytest.Item, nextitem: pytest.Item | None) -> bool | None:
    if item.get_closest_marker("realtime") is None:
        return None
    item.ihook.pytest_runtest_logstart(nodeid=item.nodeid, location=item.location)
    for attempt in range(1, ATTEMPTS + 1):
        item.stash[_VOID] = False
        before = cpu_times()
        reports = runtestprotocol(item, nextitem=nextitem, log=False)
        steal = steal_between(before, cpu_times())
        failed = next((r for r in reports if r.failed), None)
        why = _why_void(item, steal) if failed is not None else None
        reruns = item.config.stash[_RERUNS]
        if why is None or attempt == ATTEMPTS:
            break
        if len(reruns) >= MAX_RERUNS:
            reruns.append(f"{item.nodeid}: not run again ({why}): the session's "
                          f"{MAX_RERUNS} reruns are spent")
            break
        first = (failed.longreprtext.strip().splitlines() or [""])[-1][:200]
        quiet = wait_for_quiet()
        reruns.append(
            f"{item.nodeid}: attempt {attempt} failed and was run again: {why} "
            f"(then {quiet:.0%} after the wait); it said: {first}")
    for report in reports:
        item.ihook.pytest_runtest_logreport(report=report)
    item.ihook.pytest_runtest_logfinish(nodeid=item.nodeid, location=item.location)
    return True


def pytest_terminal_summary(terminalreporter, exitstatus: int, config: pytest.Config) -> None:  # type: ignore[no-untyped-def]
    reruns = config.stash.get(_RERUNS, [])
    if reruns:
        terminalreporter.section("realtime tests run again on a starved machine")
        for line in reruns:
            terminalreporter.line(line)
