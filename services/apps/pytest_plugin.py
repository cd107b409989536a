"""forcehil's pytest plugin: test a force controller against emulated timing from pytest.

Registered as the ``pytest11`` entry point ``forcehil``, so it is active wherever
forcehil is installed. It adds

- options ``--forcehil-controller CMD`` (a swapped controller process; the rig
  then uses the lockstep runtime), ``--forcehil-ros2-controller CMD`` (a ROS 2
  node behind the ROS 2 bridge, docs/ros2.md), ``--forcehil-scenario S`` (default
  ``default``), ``--forcehil-runtime`` and ``--forcehil-duration S``;
- the marker ``@pytest.mark.forcehil(scenario=..., overrides=[...], duration_s=...)``
  to configure the rig of one test;
- the fixture ``forcehil_rig``: ``forcehil_rig.run(latency_sensor_ms=50)`` runs
  the scenario with those settings and returns a :class:`RigResult` with
  ``.stable``, ``.verdict`` (the suite's criterion, ``docs/suite.md``) and
  ``.metrics``::

      def test_my_controller(forcehil_rig):
          assert forcehil_rig.run(latency_sensor_ms=50).stable

Keyword settings of ``run`` are the suite's axes with ``.`` as ``_`` and the unit
appended: ``latency_sensor_ms``, ``latency_command_ms``, ``latency_state_ms``,
``period_sensor_ms``, ``period_robot_ms``, ``jitter_uniform_ms``,
``jitter_normal_ms``, ``jitter_pareto_ms``, ``loss_random_pct``,
``loss_burst_pct``; ``overrides=[...]`` adds raw ``--set`` paths.
Nothing heavy is imported until a rig runs, so the plugin costs no test run
that does not use it.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest

__all__ = ["KWARG_AXES", "ForcehilRig", "RigResult", "forcehil_rig"]

#: ``run()`` keyword -> suite axis.
KWARG_AXES: dict[str, str] = {
    "latency_sensor_ms": "latency.sensor",
    "latency_command_ms": "latency.command",
    "latency_state_ms": "latency.state",
    "period_sensor_ms": "period.sensor",
    "period_robot_ms": "period.robot",
    "jitter_uniform_ms": "jitter.uniform",
    "jitter_normal_ms": "jitter.normal",
    "jitter_pareto_ms": "jitter.pareto",
    "loss_random_pct": "loss.random",
    "loss_burst_pct": "loss.burst",
}


@dataclass(frozen=True)
class RigResult:
    """One run: ``stable`` and the verdict's numbers; ``metrics`` as in metrics.json."""

    stable: bool
    verdict: Mapping[str, Any]
    metrics: Mapping[str, Any]
    out_dir: Path
    overrides: tuple[str, ...] = field(default_factory=tuple)

    @property
    def reasons(self) -> tuple[str, ...]:
        return tuple(self.verdict.get("reasons", ()))

    def __getattr__(self, name: str) -> Any:
        # verdict numbers as attributes: peak_force_N, std_force_N, ...
        v = self.__dict__.get("verdict")
        if v is not None and name in v:
            return v[name]
        raise AttributeError(name)


class ForcehilRig:
    """Runs one scenario with overrides; what the ``forcehil_rig`` fixture yields."""

    def __init__(self, scenario: str, out_dir: Path, *, controller_cmd: str | None = None,
                 runtime: str | None = None, duration_s: float | None = None,
                 overrides: Sequence[str] = ()) -> None:
        from services.apps.suite.cli import default_runtime

        self.scenario = scenario
        self.out_dir = out_dir
        self.controller_cmd = controller_cmd
        self.runtime = runtime or default_runtime(controller_cmd)
        self.duration_s = duration_s
        self.overrides = tuple(overrides)
        self.results: list[RigResult] = []

    def run(self, *, overrides: Sequence[str] = (), duration_s: float | None = None,
            **settings: float) -> RigResult:
        """Run the scenario with ``settings`` (see the module doc) and judge it."""
        from services.apps.suite.sweeps import axis_overrides, run_point

        unknown = sorted(set(settings) - set(KWARG_AXES))
        if unknown:
            raise TypeError(f"forcehil_rig.run: unknown settings {unknown} "
                            f"(known: {', '.join(KWARG_AXES)})")
        ov = list(self.overrides)
        for k, x in settings.items():
            ov += axis_overrides(KWARG_AXES[k], float(x))
        ov += list(overrides)
        out = self.out_dir / f"run{len(self.results):02d}"
        p = run_point(self.scenario, ov, str(out), runtime=self.runtime,
                      controller_cmd=self.controller_cmd,
                      duration_s=duration_s if duration_s is not None else self.duration_s)
        r = RigResult(p.stable, dict(p.verdict), dict(p.metrics), out, tuple(ov))
        self.results.append(r)
        return r


def pytest_addoption(parser: pytest.Parser) -> None:
    g = parser.getgroup("forcehil", "forcehil controller rig")
    g.addoption("--forcehil-controller", default=None, metavar="CMD",
                help="controller process to test (speaks PROTOCOL.md); default: built-in")
    g.addoption("--forcehil-ros2-controller", default=None, metavar="CMD",
                help="a ROS 2 controller to test, behind forcehil's ROS 2 bridge "
                "(docs/ros2.md; needs the ros2 extra)")
    g.addoption("--forcehil-scenario", default="default", metavar="S",
                help="scenario name or file for forcehil_rig (default: default)")
    g.addoption("--forcehil-runtime", default=None, choices=["inprocess", "lockstep"],
                help="runtime (default: lockstep with --forcehil-controller, else inprocess)")
    g.addoption("--forcehil-duration", default=None, type=float, metavar="S",
                help="override the scenario's duration_s")


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line(
        "markers", "forcehil(scenario=None, overrides=(), duration_s=None, runtime=None): "
        "configure the forcehil_rig of this test")


def _controller_cmd(cmd: str | None, ros2_cmd: str | None) -> str | None:
    """The controller command: ``cmd``, or the ROS 2 ``ros2_cmd`` behind the bridge."""
    if ros2_cmd is None:
        return cmd
    from services.ros2 import bridged_command, rclpy_missing

    if cmd is not None:
        raise pytest.UsageError("--forcehil-controller and --forcehil-ros2-controller: one")
    why = rclpy_missing()
    if why is not None:
        raise pytest.UsageError(f"--forcehil-ros2-controller: {why}")
    return bridged_command(ros2_cmd)


@pytest.fixture
def forcehil_rig(request: pytest.FixtureRequest, tmp_path: Path) -> ForcehilRig:
    """A rig for the configured scenario and controller (options, then the marker)."""
    opt = request.config.getoption
    mark = request.node.get_closest_marker("forcehil")
    kw: dict[str, Any] = dict(mark.kwargs) if mark else {}
    bad = sorted(set(kw) - {"scenario", "overrides", "duration_s", "runtime"})
    if bad:
        raise pytest.UsageError(f"@pytest.mark.forcehil: unknown arguments {bad}")
    return ForcehilRig(
        kw.get("scenario") or opt("--forcehil-scenario"),
        tmp_path / "forcehil",
        controller_cmd=_controller_cmd(opt("--forcehil-controller"),
                                       opt("--forcehil-ros2-controller")),
        runtime=kw.get("runtime") or opt("--forcehil-runtime"),
        duration_s=kw.get("duration_s", opt("--forcehil-duration")),
        overrides=tuple(kw.get("overrides", ())),
    )
