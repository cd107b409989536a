"""The --require grammar and its exit codes."""

from __future__ import annotations

import argparse

import pytest

from services.apps.suite import suite_command
from services.apps.suite.require import RequireError, check_requirement, parse_requirement


def test_parse_bool_property() -> None:
    r = parse_requirement("latency.sensor<=50ms:stable")
    assert (r.axis, r.op, r.value, r.prop) == ("latency.sensor", "<=", 50.0, "stable")
    assert r.grid_value() == 50.0
    assert r.selects(50) and r.selects(1) and not r.selects(51)


def test_parse_units_and_metric_property() -> None:
    r = parse_requirement(" period.sensor < 0.1s : peak<=20N ")
    assert (r.axis, r.op, r.value) == ("period.sensor", "<", 100.0)
    assert (r.prop, r.prop_op, r.prop_value) == ("peak", "<=", 20.0)
    assert r.grid_value() is None
    r = parse_requirement("loss.burst<=10%:settle<=45s")
    assert r.value == 10.0 and r.prop == "settle" and r.prop_value == 45.0


@pytest.mark.parametrize("spec, match", [
    ("latency.sensor<=50ms", "expected"),
    ("latency.sensor~50ms:stable", "selector"),
    ("latency.bogus<=50ms:stable", "unknown sweep axis"),
    ("latency.sensor<=50kg:stable", "unit 'kg'"),
    ("loss.random<=10ms:stable", "unit 'ms'"),
    ("latency.sensor<=50ms:wobbly", "unknown property"),
    ("latency.sensor<=50ms:peak<=20s", "unit 's'"),
])
def test_bad_specs_say_what_is_wrong(spec: str, match: str) -> None:
    with pytest.raises(RequireError, match=match):
        parse_requirement(spec)


def _v(stable: bool, peak: float, stops: dict[str, int] | None = None) -> dict[str, object]:
    return {"stable": stable, "bounded": peak < 30, "settled": stable, "limit_cycle": False,
            "reasons": [] if stable else ["contact lost 9 times"], "peak_force_N": peak,
            "mean_error_N": 0.1, "std_force_N": 0.3, "max_force_N": 11.0,
            "settle_time_s": 30.0, "stops": stops or {}}


def test_check_requirement_selects_points() -> None:
    pts = [(1.0, _v(True, 16.5)), (50.0, _v(True, 17.0)), (100.0, _v(False, 35.0))]
    assert check_requirement(parse_requirement("latency.sensor<=50ms:stable"), pts).passed
    res = check_requirement(parse_requirement("latency.sensor<=100ms:stable"), pts)
    assert not res.passed and res.checked == 3
    assert "latency.sensor=100" in res.failures[0]
    assert not check_requirement(parse_requirement("latency.sensor<=50ms:peak<=16.8N"),
                                 pts).passed
    assert check_requirement(parse_requirement("latency.sensor<=50ms:error<=0.2N"), pts).passed
    empty = check_requirement(parse_requirement("latency.sensor>600ms:stable"), pts)
    assert not empty.passed and "no tested point" in empty.failures[0]
    stops = [(5.0, _v(True, 16.0, {"watchdog_stop": 1}))]
    assert not check_requirement(parse_requirement("loss.random<=5%:no_stops"), stops).passed


def test_suite_command_exits_2_on_a_bad_spec(capsys: pytest.CaptureFixture[str]) -> None:
    args = argparse.Namespace(controller=None, scenario="default", out="unused",
                              require=["latency.sensor<=50:bogus"], quick=True)
    assert suite_command(args) == 2
    assert "unknown property" in capsys.readouterr().err


def test_cli_exits_2_on_a_bad_spec() -> None:
    from services.apps.cli import main

    assert main(["suite", "--require", "nonsense"]) == 2
