"""The latency-injection suite: sweeps, stability criterion, bisection, report, conformance.

``forcehil suite`` (:func:`suite_command`) and ``forcehil check-controller``
(:func:`check_controller_command`); ``docs/suite.md`` is the user's page.
Heavy modules (the launcher, zenoh, matplotlib) load only when used.
"""

from __future__ import annotations

from services.apps.suite.bisect import BisectResult, bisect_critical
from services.apps.suite.cli import check_controller_command, default_runtime, suite_command
from services.apps.suite.criterion import DEFAULT_CRITERION, StabilityCriterion, Verdict, judge
from services.apps.suite.require import (
    RequireError,
    Requirement,
    RequirementResult,
    check_requirement,
    parse_requirement,
)

__all__ = [
    "DEFAULT_CRITERION",
    "BisectResult",
    "RequireError",
    "Requirement",
    "RequirementResult",
    "StabilityCriterion",
    "Verdict",
    "bisect_critical",
    "check_controller_command",
    "check_requirement",
    "default_runtime",
    "judge",
    "parse_requirement",
    "suite_command",
]
