"""Scenario loading: composition by name, overrides, and one clear error per bad file."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import pytest
import yaml

from services.config import ConfigError, build
from services.config.scenario import (
    PROFILES_MATCH_NOTE,
    Scenario,
    apply_overrides,
    config_dir,
    load_scenario,
    rng_for,
)
from services.config.validate import validate_file

DEFAULT = config_dir() / "scenarios" / "default.yaml"


def write(tmp_path: Path, data: object, name: str = "s.yaml") -> Path:
    p = tmp_path / name
    p.write_text(yaml.safe_dump(data) if not isinstance(data, str) else data)
    return p


def base() -> dict:
    return yaml.safe_load(DEFAULT.read_text())


def test_default_scenario_loads_typed() -> None:
    s = load_scenario(DEFAULT)
    assert isinstance(s, Scenario)
    assert s.robot.sensor.period_ms == 50.0
    assert s.robot.server.period_ms == 8.0
    assert s.controller.type == "nvts"
    assert s.environment.material.k_e_N_per_m > 0
    assert s.physics_step_ns == 1_000_000
    assert s.duration_ns == round(s.duration_s * 1e9)


def test_every_shipped_scenario_and_part_validates() -> None:
    root = config_dir()
    files = sorted(root.glob("*/*.yaml"))
    assert files
    for f in files:
        validate_file(str(f))


def test_overrides_by_dotted_path() -> None:
    s = load_scenario(
        DEFAULT,
        [
            "links.sensor.delay_ms=20",
            "controller.params.kp=0.5",
            "robot.server.T_R_s=0.02",
            "motion.tangential_velocity_m_s=[0.002, 0, 0]",
        ],
        seed=7,
        duration_s=5.0,
    )
    assert s.links.sensor.delay_ms == 20.0
    assert s.controller.params.kp == 0.5
    assert s.robot.server.T_R_s == 0.02
    assert s.motion.tangential_velocity_m_s == (0.002, 0.0, 0.0)
    assert s.seed == 7 and s.duration_s == 5.0
    # the statistics window keeps its fraction of a shortened run
    assert s.steady_from_s == pytest.approx(5.0 * 40.0 / 100.0)


def test_override_swaps_whole_parts_by_name() -> None:
    s = load_scenario(DEFAULT, ["robot=xmate7pro", "controller=nvts_xmate7pro",
                                "robot.server.T_R_s=0.01", "robot.sensor=ur5e_2ms",
                                "environment=flat_sponge_pad"])
    assert s.robot.name == "xmate7pro" and s.robot.server.T_R_s == 0.01
    assert s.robot.sensor.period_ms == 2.0
    assert s.controller.params.kp == 4.0
    assert s.environment.material.name == "sponge_pad"


def test_override_does_not_touch_file_data() -> None:
    d = {"a": {"b": 1}}
    out = apply_overrides(d, ["a.b=2", "c.d=x"])
    assert d == {"a": {"b": 1}} and out == {"a": {"b": 2}, "c": {"d": "x"}}


@pytest.mark.parametrize(
    ("mutate", "field", "text"),
    [
        (lambda d: d.update(bogus=1), "bogus", "unknown key"),
        (lambda d: d.pop("seed"), "seed", "required"),
        (lambda d: d.update(seed="one"), "seed", "integer"),
        (lambda d: d.update(desired_force_N=-1), "desired_force_N", "> 0"),
        (lambda d: d.update(plant="gazebo"), "plant", "not one of"),
        (lambda d: d.update(robot="nonexistent_bot"), "robot", "no robots named"),
        (
            lambda d: d.update(controller={"type": "nvts", "params": {"kp": "x"}}),
            "controller.params.kp",
            "number",
        ),
        (
            lambda d: d.update(controller={"type": "nvts", "params": {"kq": 1}}),
            "controller.params.kq",
            "unknown",
        ),
        (
            lambda d: d.update(controller={"type": "vts", "params": {"ki": 1}}),
            "controller.params.ki",
            "not a parameter of 'vts'",
        ),
        (
            lambda d: d["links"].update(sensor={"delay_ms": 0.0}),
            "links.sensor.delay_ms",
            "physics step",
        ),
        (
            lambda d: d["links"].update(command={"delay_ms": "fast"}),
            "links.command.delay_ms",
            "number",
        ),
        (lambda d: d.update(steady_from_s=1000), "steady_from_s", "duration_s"),
        (lambda d: d.update(physics_step_ms=3.0), "robot.sensor.period_ms", "whole number"),
        (lambda d: d.update(rig="bad rig!"), "rig", "rig name"),
        (
            lambda d: d["motion"].update(tangential_velocity_m_s=[0, 0, 0.01]),
            "motion.tangential_velocity_m_s",
            "orthogonal",
        ),
        (
            lambda d: d.update(
                environment={"material": "unobtainium", "geometry": {"kind": "flat"}}
            ),
            "environment.material",
            "no material",
        ),
        (lambda d: d.update(dome_top_offset_m=[0.1, 0.0]), "dome_top_offset_m",
         "needs a curved environment"),
        (
            lambda d: d.update(environment="curved_engineering_plastic_cushion_r1m",
                               dome_top_offset_m=[0.4, 0.4]),
            "dome_top_offset_m",
            "more than half the dome's radius",
        ),
        (lambda d: d.update(dome_top_offset_m=[0.1]), "dome_top_offset_m", "2 elements"),
    ],
)
def test_bad_scenario_one_error_naming_field(tmp_path: Path, mutate, field: str, text: str) -> None:
    d = base()
    mutate(d)
    p = write(tmp_path, d)
    with pytest.raises(ConfigError) as e:
        load_scenario(p)
    assert e.value.field == field, str(e.value)
    assert text in str(e.value)
    assert str(p) in str(e.value)


@pytest.mark.parametrize("text", ["a: [1, 2", "- just\n- a list\n", ""])
def test_unparsable_or_non_mapping_file(tmp_path: Path, text: str) -> None:
    with pytest.raises(ConfigError) as e:
        load_scenario(write(tmp_path, text))
    assert str(tmp_path) in str(e.value)


def test_missing_file() -> None:
    with pytest.raises(ConfigError, match="no such scenario"):
        load_scenario("/nonexistent/s.yaml")


def test_bad_override_syntax() -> None:
    with pytest.raises(ConfigError, match="PATH=VALUE"):
        load_scenario(DEFAULT, ["novalue"])


def test_rng_streams_independent_and_reproducible() -> None:
    a = rng_for(1, "ft_sensor").normal(size=4)
    assert (a == rng_for(1, "ft_sensor").normal(size=4)).all()
    assert not (a == rng_for(1, "plant").normal(size=4)).any()
    assert not (a == rng_for(2, "ft_sensor").normal(size=4)).any()


def test_sensor_profiles_match_code() -> None:
    from services.config.scenario import _read_yaml
    from services.ft_sensor.model import PROFILES, SensorModel

    for name, model in PROFILES.items():
        data = _read_yaml(config_dir() / "sensors" / f"{name}.yaml")
        assert build(SensorModel, data) == model, PROFILES_MATCH_NOTE


@dataclass(frozen=True)
class _Inner:
    x: float = 1.0

    def __post_init__(self) -> None:
        if self.x < 0:
            raise ValueError("x: must be >= 0")


@dataclass(frozen=True)
class _Outer:
    mode: Literal["a", "b"]
    inner: _Inner = field(default_factory=_Inner)
    vec: tuple[float, ...] = (0.0,)
    opt: int | None = None
    flag: bool = False


def test_builder_types_and_post_init_paths() -> None:
    o = build(_Outer, {"mode": "a", "inner": {"x": 2}, "vec": [1, 2], "opt": None, "flag": True})
    assert o == _Outer("a", _Inner(2.0), (1.0, 2.0), None, True)
    cases = [
        ({"mode": "c"}, "mode"),
        ({"mode": "a", "inner": {"x": -1}}, "inner.x"),
        ({"mode": "a", "vec": "abc"}, "vec"),
        ({"mode": "a", "vec": [1, "z"]}, "vec[1]"),
        ({"mode": "a", "opt": 1.5}, "opt"),
        ({"mode": "a", "flag": "yes"}, "flag"),
        ({"mode": "a", "inner": {"x": float("nan")}}, "inner.x"),
    ]
    for data, fld in cases:
        with pytest.raises(ConfigError) as e:
            build(_Outer, data, where="f.yaml")
        assert e.value.field == fld and e.value.where == "f.yaml"


def test_default_is_the_papers_group2_flat_case() -> None:
    import dataclasses

    d = load_scenario(DEFAULT)
    g = load_scenario(config_dir() / "scenarios" / "group2_flat.yaml")
    assert dataclasses.replace(d, name=g.name) == g


@pytest.mark.parametrize("step", [1e308, float("inf"), float("nan"), -1.0, 0.0, 250.0])
def test_physics_step_out_of_range_is_one_error(tmp_path: Path, step: float) -> None:
    """A huge step once overflowed to a traceback (1e308 ms * 1e6 = inf ns)."""
    d = base()
    d["physics_step_ms"] = step
    p = write(tmp_path, d)
    with pytest.raises(ConfigError) as e:
        load_scenario(p)
    assert e.value.field == "physics_step_ms", str(e.value)
