"""Scenarios: typed, validated compositions of robot, environment, controller and links.

A scenario file names its parts (``robot: ur5`` means ``configs/robots/ur5.yaml``)
or gives them inline. Loading resolves the names, applies ``--set`` overrides to
the resolved tree, builds every typed config and checks the cross-part rules
(periods that are whole numbers of physics steps, windows inside the run), so
that a bad scenario is one :class:`ConfigError` before any process starts.
"""

from __future__ import annotations

import copy
import hashlib
import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
import yaml

from services.config.ros2 import Ros2Config
from services.config.typed import ConfigError, build, to_mapping
from services.controller.base import ControlTask
from services.controller.core import ControllerConfig
from services.controller.registry import law_params, registered
from services.ft_sensor.model import SensorModel
from services.links.config import LinkConfig
from services.plant.disturbance import DisturbanceConfig
from services.plant.environment import Environment
from services.robot_server.config import RobotServerConfig

__all__ = [
    "PROFILES_MATCH_NOTE",
    "ControllerSpec",
    "Links",
    "Motion",
    "PaperReference",
    "RobotProfile",
    "Scenario",
    "apply_overrides",
    "config_dir",
    "dump_scenario",
    "load_scenario",
    "parse_override",
    "resolve_scenario_path",
    "rng_for",
]

#: Longest physics step accepted (ms): a coarser plant cannot resolve a contact.
MAX_PHYSICS_STEP_MS = 100.0

PlantKind = Literal["pybullet", "spring1d"]


def config_dir() -> Path:
    """``$FORCEHIL_CONFIG_DIR``, else the repository's ``configs/``."""
    env = os.environ.get("FORCEHIL_CONFIG_DIR")
    if env:
        return Path(env)
    return Path(__file__).resolve().parents[2] / "configs"


@dataclass(frozen=True)
class RobotProfile:
    """One robot stack: arm model, velocity server and the F/T sensor on it.

    name: profile name (``ur5``, ``xmate7pro``, ``ur5e``).
    model: arm model for the PyBullet plant and pinocchio (``services.models``).
    server: the robot velocity server (control period, T_R, limits).
    sensor: the F/T sensor model (period, filter, noise).
    description: where the numbers come from.
    """

    name: str
    model: str
    server: RobotServerConfig
    sensor: SensorModel
    description: str = ""


@dataclass(frozen=True)
class ControllerSpec:
    """A control law by registry name with its parameters (``configs/controllers/*.yaml``).

    type: registered law (``nvts``, ``nvts_impc``, ``ese``, ``vts``, ``admittance``, or
        any law registered since).
    params: the law's parameters; only fields of the chosen law may be set. The
        registry knows them (:func:`~services.controller.registry.law_params`): read
        as a mapping, held as the params dataclass the law registered.
    accel_m_s2: speedl acceleration sent with each command (m/s²).
    watchdog_ms: speedl watchdog sent with each command (ms).
    contact_force_N: pressing force from which the law counts as in contact.
    description: where the numbers come from.
    """

    type: str
    params: Any = field(default_factory=dict)
    accel_m_s2: float = 0.5
    watchdog_ms: float = 200.0
    contact_force_N: float = 0.5
    description: str = ""

    def __post_init__(self) -> None:
        if self.type not in registered():
            raise ValueError(
                f"type: {self.type!r} is not a registered controller "
                f"(known: {', '.join(registered())})"
            )
        try:
            object.__setattr__(self, "params", law_params(self.type, self.params))
        except ValueError as exc:
            raise ValueError(f"params.{exc}") from None
        self.service_config(ControlTask())

    def service_config(self, task: ControlTask) -> ControllerConfig:
        """The controller service's config for this law and ``task``."""
        return ControllerConfig(
            type=self.type,
            params=self.params,
            desired_force_N=task.desired_force_N,
            normal=task.normal,
            tangential_velocity_m_s=task.tangential_velocity_m_s,
            contact_force_N=self.contact_force_N,
            accel_m_s2=self.accel_m_s2,
            watchdog_ms=self.watchdog_ms,
        )


@dataclass(frozen=True)
class Links:
    """Latency models of the three network links (at least one physics step each).

    sensor: ft_sensor -> controller (wrench samples).
    command: controller -> robot_server (velocity commands).
    state: robot_server -> controller (robot state).
    """

    sensor: LinkConfig = field(default_factory=LinkConfig)
    command: LinkConfig = field(default_factory=LinkConfig)
    state: LinkConfig = field(default_factory=LinkConfig)


@dataclass(frozen=True)
class Motion:
    """The task's motion.

    start_height_m: tool tip height above the surface at t = 0 (m).
    tangential_velocity_m_s: scan velocity along the surface, base frame (m/s),
        applied from first contact.
    normal: outward surface normal the force is controlled along (base frame).
    """

    start_height_m: float = 0.002
    tangential_velocity_m_s: tuple[float, ...] = (0.005, 0.0, 0.0)
    normal: tuple[float, ...] = (0.0, 0.0, 1.0)

    def __post_init__(self) -> None:
        if not 0.0 <= self.start_height_m <= 0.2:
            raise ValueError(f"start_height_m: {self.start_height_m} must be in [0, 0.2] m")
        if len(self.tangential_velocity_m_s) != 3:
            raise ValueError("tangential_velocity_m_s: must be 3 numbers (m/s)")
        if len(self.normal) != 3:
            raise ValueError("normal: must be 3 numbers")


@dataclass(frozen=True)
class PaperReference:
    """What the paper reports for this case (None where it gives no number).

    group: experiment group 1-4; case: the case label (a, b, c);
    mean_N, std_N, max_N: published eq. 34 statistics over the steady window.
    claims: qualitative findings this case is evidence for.
    """

    group: int
    case: str
    mean_N: float | None = None
    std_N: float | None = None
    max_N: float | None = None
    claims: tuple[str, ...] = ()


@dataclass(frozen=True)
class Scenario:
    """A complete rig and task.

    name: scenario name (the file's stem unless given).
    robot, environment, controller: the parts (names resolved from configs/).
    plant: ``pybullet`` (the arm) or ``spring1d`` (the paper's 1-D model).
    links: latency models of the three network links.
    motion: start height and scan velocity.
    desired_force_N: F_d.
    duration_s: simulated length of the run.
    steady_from_s: start of the statistics window (paper: 40 or 60 s).
    seed: seeds every random generator of the run.
    physics_step_ms: plant step; every period must be a whole number of steps.
    disturbance: polishing-tool vibration at the TCP (off by default).
    contact_point_m: where the tool meets the surface (base frame), None: below home.
    dome_top_offset_m: curved surfaces only: the dome's top relative to the contact
        point in the base x-y plane (m); (0, 0) puts the top at the contact point.
    rig: key prefix segment ``forcehil/<rig>/``.
    reference: the paper's numbers for this case.
    ros2: the ROS 2 bridge's topic and frame names (``--ros2-controller``, docs/ros2.md).
    """

    name: str
    robot: RobotProfile
    environment: Environment
    controller: ControllerSpec
    desired_force_N: float
    duration_s: float
    steady_from_s: float
    seed: int
    plant: PlantKind = "pybullet"
    links: Links = field(default_factory=Links)
    motion: Motion = field(default_factory=Motion)
    physics_step_ms: float = 1.0
    disturbance: DisturbanceConfig = field(default_factory=DisturbanceConfig)
    contact_point_m: tuple[float, ...] | None = None
    dome_top_offset_m: tuple[float, float] = (0.0, 0.0)
    rig: str = "default"
    description: str = ""
    reference: PaperReference | None = None
    ros2: Ros2Config = field(default_factory=Ros2Config)

    def __post_init__(self) -> None:
        if not self.desired_force_N > 0:
            raise ValueError(f"desired_force_N: {self.desired_force_N} must be > 0")
        if not 0 < self.duration_s <= 3600:
            raise ValueError(f"duration_s: {self.duration_s} must be in (0, 3600] s")
        if not 0 <= self.steady_from_s < self.duration_s:
            raise ValueError(
                f"steady_from_s: {self.steady_from_s} must be in [0, duration_s={self.duration_s})"
            )
        if not 0 <= self.seed < 2**63:
            raise ValueError(f"seed: {self.seed} must be in [0, 2^63)")
        if not 0 < self.physics_step_ms <= MAX_PHYSICS_STEP_MS:  # also rejects NaN
            raise ValueError(f"physics_step_ms: {self.physics_step_ms} must be in "
                             f"(0, {MAX_PHYSICS_STEP_MS}] ms")
        step_ns = self.physics_step_ns
        if step_ns <= 0 or abs(self.physics_step_ms * 1e6 - step_ns) > 1e-3:
            raise ValueError(
                f"physics_step_ms: {self.physics_step_ms} must be a whole number of ns > 0"
            )
        periods = {
            "robot.sensor.period_ms": self.robot.sensor.period_ms,
            "robot.server.period_ms": self.robot.server.period_ms,
        }
        for path, ms in periods.items():
            ns = ms * 1e6
            if abs(ns / step_ns - round(ns / step_ns)) > 1e-6 or round(ns / step_ns) < 1:
                raise ValueError(
                    f"{path}: {ms} ms is not a whole number of physics steps "
                    f"({self.physics_step_ms} ms)"
                )
        for name in ("sensor", "command", "state"):
            link: LinkConfig = getattr(self.links, name)
            if link.delay_ms * 1e6 < step_ns - 1e-3:
                raise ValueError(
                    f"links.{name}.delay_ms: {link.delay_ms} ms is below one physics step "
                    f"({self.physics_step_ms} ms): nothing on a network is instantaneous"
                )
        off = self.dome_top_offset_m
        if len(off) != 2 or not all(math.isfinite(v) for v in off):
            raise ValueError(f"dome_top_offset_m: {list(off)} must be 2 finite values (x, y, m)")
        geom = self.environment.geometry
        if any(off) and geom.kind != "curved":
            raise ValueError(f"dome_top_offset_m: {list(off)} needs a curved environment "
                             f"(environment.geometry.kind is {geom.kind!r})")
        if math.hypot(*off) > 0.5 * geom.radius_m:
            raise ValueError(f"dome_top_offset_m: {list(off)} is more than half the dome's "
                             f"radius ({geom.radius_m} m) from the contact point")
        from protocol import validate_rig

        try:
            validate_rig(self.rig)
        except ValueError as exc:
            raise ValueError(f"rig: {exc}") from None
        try:
            ControlTask(
                desired_force_N=self.desired_force_N,
                normal=self.motion.normal,
                tangential_velocity_m_s=self.motion.tangential_velocity_m_s,
            )
        except ValueError as exc:
            raise ValueError(f"motion.{exc}") from None

    @property
    def physics_step_ns(self) -> int:
        return round(self.physics_step_ms * 1e6)

    @property
    def duration_ns(self) -> int:
        return round(self.duration_s * 1e9)

    @property
    def control_task(self) -> ControlTask:
        return ControlTask(
            desired_force_N=self.desired_force_N,
            normal=self.motion.normal,
            tangential_velocity_m_s=self.motion.tangential_velocity_m_s,
            contact_force_N=self.controller.contact_force_N,
        )

    @property
    def controller_config(self) -> ControllerConfig:
        return self.controller.service_config(self.control_task)

    def to_mapping(self) -> dict[str, Any]:
        return to_mapping(self)  # type: ignore[no-any-return]


def rng_for(seed: int, service: str) -> np.random.Generator:
    """The generator of one service: independent streams from one scenario seed."""
    digest = hashlib.sha256(service.encode()).digest()
    return np.random.default_rng([seed, int.from_bytes(digest[:8], "little")])


# -- loading ----------------------------------------------------------------------


def _read_yaml(path: Path) -> Any:
    try:
        with path.open(encoding="utf-8") as f:
            return yaml.safe_load(f)
    except yaml.YAMLError as exc:
        # One line: PyYAML's message spans several (problem, context, a quoted
        # "in <file>, line L, column C"), and the CLI promises a single message.
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise ConfigError(str(path), "", f"not valid YAML{where}: {problem}") from None
    except OSError as exc:
        raise ConfigError(str(path), "", f"cannot read: {exc.strerror}") from None


def _named(kind: str, value: Any, where: str, path: str) -> Any:
    """A part given by name is read from configs/<kind>/<name>.yaml."""
    if isinstance(value, str):
        file = config_dir() / kind / f"{value}.yaml"
        if not file.is_file():
            known = sorted(p.stem for p in (config_dir() / kind).glob("*.yaml"))
            raise ConfigError(where, path, f"no {kind} named {value!r} (known: {', '.join(known)})")
        data = _read_yaml(file)
        if not isinstance(data, Mapping):
            raise ConfigError(str(file), "", "expected a mapping at the top level")
        return dict(data)
    return value


def _resolve(data: dict[str, Any], where: str) -> dict[str, Any]:
    out = dict(data)
    if "robot" in out:
        robot = _named("robots", out["robot"], where, "robot")
        if isinstance(robot, Mapping):
            robot = dict(robot)
            if isinstance(robot.get("sensor"), str):
                robot["sensor"] = _named("sensors", robot["sensor"], where, "robot.sensor")
        out["robot"] = robot
    if "environment" in out:
        env = _named("environments", out["environment"], where, "environment")
        if isinstance(env, Mapping) and isinstance(env.get("material"), str):
            env = dict(env)
            lib = _read_yaml(config_dir() / "environments" / "materials.yaml") or {}
            table = lib.get("materials", {}) if isinstance(lib, Mapping) else {}
            if env["material"] not in table:
                raise ConfigError(
                    where,
                    "environment.material",
                    f"no material {env['material']!r} (known: {', '.join(table)})",
                )
            env["material"] = {"name": env["material"], **table[env["material"]]}
        out["environment"] = env
    if "controller" in out:
        out["controller"] = _named("controllers", out["controller"], where, "controller")
    return out


_PARTS = ("robot", "environment", "controller")


def parse_override(text: str) -> tuple[str, Any]:
    """``a.b.c=VALUE`` -> (``a.b.c``, YAML-parsed VALUE)."""
    path, sep, value = text.partition("=")
    path = path.strip()
    if not sep or not path:
        raise ConfigError("--set", text, "expected PATH=VALUE, e.g. links.sensor.delay_ms=20")
    try:
        parsed = yaml.safe_load(value) if value.strip() else ""
    except yaml.YAMLError as exc:
        raise ConfigError("--set", path, f"value is not YAML: {exc}") from None
    return path, parsed


def apply_overrides(data: dict[str, Any], overrides: Sequence[str]) -> dict[str, Any]:
    """Set dotted paths in a resolved scenario mapping (creating sub-mappings)."""
    out = copy.deepcopy(data)
    for text in overrides:
        path, value = parse_override(text)
        node: Any = out
        parts = path.split(".")
        for i, part in enumerate(parts[:-1]):
            nxt = node.get(part) if isinstance(node, dict) else None
            if nxt is None:
                nxt = {}
                node[part] = nxt
            elif not isinstance(nxt, dict):
                raise ConfigError("--set", ".".join(parts[: i + 1]), "is not a mapping")
            node = nxt
        node[parts[-1]] = value
    return out


def resolve_scenario_path(name_or_path: str) -> Path:
    """A path to a file, or a name of ``configs/scenarios/<name>.yaml``."""
    p = Path(name_or_path)
    if p.suffix in (".yaml", ".yml") or p.exists():
        return p
    return config_dir() / "scenarios" / f"{name_or_path}.yaml"


def load_scenario(
    name_or_path: str | Path,
    overrides: Sequence[str] = (),
    *,
    seed: int | None = None,
    duration_s: float | None = None,
) -> Scenario:
    """Load, resolve, override and validate one scenario."""
    path = resolve_scenario_path(str(name_or_path))
    where = str(path)
    if not path.is_file():
        raise ConfigError(where, "", "no such scenario file")
    data = _read_yaml(path)
    if not isinstance(data, Mapping):
        raise ConfigError(where, "", "expected a mapping at the top level")
    data = dict(data)
    data.setdefault("name", path.stem)
    # `--set robot=xmate7pro` swaps a whole part by name: such overrides go in
    # before the names are resolved, every other one after (into the resolved
    # tree), and names an override introduced deeper (`robot.sensor=ur5e_2ms`)
    # are resolved in a second pass.
    parts = [o for o in overrides if parse_override(o)[0] in _PARTS]
    rest = [o for o in overrides if parse_override(o)[0] not in _PARTS]
    data = apply_overrides(data, parts)
    resolved = _resolve(data, where)
    extra = [f"seed={seed}"] if seed is not None else []
    resolved = _resolve(apply_overrides(resolved, [*rest, *extra]), where)
    if duration_s is not None:
        # A shortened run keeps its statistics window at the same fraction of
        # the run, so `--duration 10` on a 60 s scenario still reports numbers.
        old_d, old_s = resolved.get("duration_s"), resolved.get("steady_from_s")
        resolved["duration_s"] = duration_s
        if (
            isinstance(old_d, (int, float))
            and isinstance(old_s, (int, float))
            and old_d > 0
            and old_s >= duration_s
        ):
            resolved["steady_from_s"] = duration_s * old_s / old_d
    return build(Scenario, resolved, where=where)


def dump_scenario(s: Scenario) -> str:
    """YAML of the fully resolved scenario (what a run actually used)."""
    return yaml.safe_dump(to_mapping(s), sort_keys=False)


PROFILES_MATCH_NOTE = "configs/sensors/*.yaml and services.ft_sensor.model.PROFILES must agree"
