"""Adding a law touches only its own module and its config file.

The law here lives in this test module: its params dataclass, its ``Controller``,
and one ``register`` call. Nothing in ``services/`` knows it, yet a config file
for it (in a config folder of its own, ``FORCEHIL_CONFIG_DIR``) loads through the
scenario loader, bad parameters are named, and a run answers samples with it.
"""

from __future__ import annotations

import math
import shutil
from dataclasses import dataclass
from pathlib import Path

import pytest

from protocol import Topic
from services.assembly import build_cores
from services.config.scenario import dump_scenario, load_scenario
from services.config.typed import ConfigError
from services.controller import Controller, ControlTask, register, registered
from services.controller.base import CommonParams, Measurement, params_from_mapping
from services.controller.core import ControllerConfig, ControllerCore
from services.runtime.inprocess import run_inprocess

REPO_CONFIGS = Path(__file__).resolve().parents[2] / "configs"
LAW = "test_proportional"


@dataclass(frozen=True, kw_only=True)
class ProportionalParams(CommonParams):
    """gain_m_s_per_N: normal velocity per newton of force error (m/s/N)."""

    gain_m_s_per_N: float
    bias_m_s: float = 0.0

    def __post_init__(self) -> None:
        super().__post_init__()
        if not (math.isfinite(self.gain_m_s_per_N) and self.gain_m_s_per_N > 0):
            raise ValueError(f"gain_m_s_per_N: {self.gain_m_s_per_N} must be a finite number > 0")


class ProportionalLaw(Controller):
    """xdot_c = gain (F_p - F_d) + bias: approaches out of contact, backs off above F_d."""

    def __init__(self, params: ProportionalParams, task: ControlTask) -> None:
        self.params = params
        self.calls = 0
        super().__init__(task, params)

    def _reset_law(self) -> None:
        pass

    def _law(self, m: Measurement) -> float:
        self.calls += 1
        p = self.params
        return p.gain_m_s_per_N * (m.F_p_N - self.task.desired_force_N) + p.bias_m_s


def _factory(params: object, task: ControlTask) -> ProportionalLaw:
    return ProportionalLaw(params_from_mapping(ProportionalParams, params), task)  # type: ignore[arg-type]


if LAW not in registered():  # once per process
    register(LAW, _factory, ProportionalParams)


@pytest.fixture
def config_dir(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """The repository's configs plus this law's config file, and a scenario using it."""
    d = tmp_path / "configs"
    shutil.copytree(REPO_CONFIGS, d)
    (d / "controllers" / "proportional_ur5.yaml").write_text(
        f"type: {LAW}\nparams:\n  gain_m_s_per_N: 0.0005\n  max_normal_speed_m_s: 0.01\n",
        encoding="utf-8")
    (d / "scenarios" / "proportional.yaml").write_text(
        (d / "scenarios" / "default.yaml").read_text(encoding="utf-8").replace(
            "controller: nvts_ur5", "controller: proportional_ur5"), encoding="utf-8")
    monkeypatch.setenv("FORCEHIL_CONFIG_DIR", str(d))
    return d


def test_a_law_registered_elsewhere_loads_from_its_config_file(config_dir: Path) -> None:
    s = load_scenario("proportional", duration_s=0.5)
    assert s.controller.type == LAW
    assert s.controller.params == ProportionalParams(gain_m_s_per_N=0.0005,
                                                     max_normal_speed_m_s=0.01)
    cfg = s.controller_config
    assert isinstance(cfg.params, ProportionalParams)
    # the resolved scenario a run writes (and its child processes read) says the same
    resolved = config_dir / "resolved.yaml"
    resolved.write_text(dump_scenario(s), encoding="utf-8")
    assert load_scenario(resolved).controller == s.controller
    # and a run answers the sensor's samples with it
    cores = build_cores(s, runtime="inprocess")
    summary = run_inprocess(cores, s.duration_ns, rig=s.rig)
    ctrl = next(c for c in cores if isinstance(c, ControllerCore))
    assert isinstance(ctrl.controller, ProportionalLaw) and ctrl.controller.calls > 0
    assert summary.published[f"forcehil/{s.rig}/{Topic.COMMAND.value}"] == ctrl.controller.calls


@pytest.mark.parametrize(("params", "field", "what"), [
    ({"gain_m_s_per_N": 0.001, "kp": 0.4}, "controller.params.kp", "not a parameter of"),
    ({"gain_m_s_per_N": -1.0}, "controller.params.gain_m_s_per_N", "> 0"),
    ({"gain_m_s_per_N": "fast"}, "controller.params.gain_m_s_per_N", "number"),
])
def test_its_bad_parameters_are_named(config_dir: Path, params: dict[str, object], field: str,
                                      what: str) -> None:
    sets = [f"controller.params.{k}={v}" for k, v in params.items()]
    with pytest.raises(ConfigError) as err:
        load_scenario("proportional", sets)
    assert err.value.field == field and what in err.value.message


def test_the_service_config_takes_a_mapping_or_the_dataclass() -> None:
    a = ControllerConfig(type=LAW, params={"gain_m_s_per_N": 0.002})
    b = ControllerConfig(type=LAW, params=ProportionalParams(gain_m_s_per_N=0.002))
    assert a == b and isinstance(a.params, ProportionalParams)
    with pytest.raises(ValueError, match=r"^params\.bias_m_s: 'x' must be a number"):
        ControllerConfig(type=LAW, params={"gain_m_s_per_N": 0.002, "bias_m_s": "x"})
