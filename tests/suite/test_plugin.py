"""The pytest plugin, run through pytester (the fixture, options and marker)."""

from __future__ import annotations

# Imported before pytester takes its sys.modules snapshot: numpy cannot be loaded twice
# in one process, and the inner sessions below import it (a run of this file alone).
import numpy  # noqa: F401
import pytest

pytest_plugins = ["pytester"]

INNER = '''
import pytest

STIFF = ["plant=spring1d", "environment.material.k_e_N_per_m=8000"]

@pytest.mark.forcehil(overrides=STIFF, duration_s=12)
def test_stiff_with_latency_bounces(forcehil_rig):
    r = forcehil_rig.run(latency_sensor_ms=200)
    assert not r.stable
    assert r.contact_losses >= 2 or r.peak_force_N > 30
    # A decided run stops early (docs/suite.md): it sampled every 50 ms until then.
    t_s = r.metrics.get("stopped_early_at_s") or 12.0
    assert r.metrics["n_samples"] >= 0.9 * t_s / 0.05
    assert "links.sensor.delay_ms=200" in r.overrides

@pytest.mark.forcehil(overrides=STIFF, duration_s=12)
def test_claiming_stable_fails(forcehil_rig):
    assert forcehil_rig.run(latency_sensor_ms=200).stable

def test_unknown_setting(forcehil_rig):
    with pytest.raises(TypeError, match="latency_sensor_ms"):
        forcehil_rig.run(latency_sensr_ms=5)

def test_options(forcehil_rig, pytestconfig):
    assert forcehil_rig.scenario == "default"
    want = pytestconfig.getoption("--forcehil-controller")
    assert forcehil_rig.controller_cmd == want
    assert forcehil_rig.runtime == ("lockstep" if want else "inprocess")
'''


def test_plugin_fixture_marker_and_verdicts(pytester: pytest.Pytester) -> None:
    pytester.makepyfile(test_inner=INNER)
    res = pytester.runpytest("-p", "no:cacheprovider", "--forcehil-scenario", "default")
    res.assert_outcomes(passed=3, failed=1)
    res.stdout.fnmatch_lines(["*test_claiming_stable_fails*"])


def test_controller_option_selects_lockstep(pytester: pytest.Pytester) -> None:
    pytester.makepyfile(test_inner=INNER)
    res = pytester.runpytest("-p", "no:cacheprovider", "--forcehil-controller", "true",
                             "-k", "options or unknown")
    res.assert_outcomes(passed=2)


def test_marker_is_registered(pytester: pytest.Pytester) -> None:
    res = pytester.runpytest("--markers")
    res.stdout.fnmatch_lines(["*forcehil(scenario=None*"])
