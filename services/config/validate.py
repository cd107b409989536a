"""``forcehil validate FILE``: load a config file and report the first problem."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from services.config.typed import ConfigError, build

__all__ = ["validate_file"]


def validate_file(path: str, overrides: list[str] | None = None) -> str:
    """Validate ``path`` as the kind of config its folder says; returns a summary.

    Files under ``robots/``, ``environments/``, ``controllers/`` and ``sensors/`` are
    checked as those parts; anything else as a scenario. Raises ConfigError.
    """
    from services.config import scenario as sc

    p = Path(path)
    kind = p.parent.name
    if kind in ("robots", "environments", "controllers", "sensors") and p.suffix in (
        ".yaml",
        ".yml",
    ):
        if p.name == "materials.yaml":
            data = sc._read_yaml(p)
            table = data.get("materials") if isinstance(data, dict) else None
            if not isinstance(table, dict):
                raise ConfigError(str(p), "materials", "expected a mapping of materials")
            from services.plant.environment import Material

            for name, fields in table.items():
                build(
                    Material,
                    {"name": name, **(fields or {})},
                    where=str(p),
                    path=f"materials.{name}",
                )
            return f"{p}: ok ({len(table)} materials)"
        data = sc._read_yaml(p)
        if not isinstance(data, dict):
            raise ConfigError(str(p), "", "expected a mapping at the top level")
        wrapped: dict[str, Any] = {
            "robots": {"robot": data},
            "environments": {"environment": data},
            "controllers": {"controller": data},
        }.get(kind, {})
        if kind == "sensors":
            from services.ft_sensor.model import SensorModel

            build(SensorModel, data, where=str(p))
            return f"{p}: ok (sensor)"
        resolved = sc._resolve(wrapped, str(p))
        part = next(iter(resolved.values()))
        cls = {
            "robots": sc.RobotProfile,
            "environments": sc.Environment,
            "controllers": sc.ControllerSpec,
        }[kind]
        try:
            build(cls, part, where=str(p))
        except ConfigError as exc:
            raise ConfigError(str(p), exc.field, exc.message) from None
        return f"{p}: ok ({kind[:-1]})"
    s = sc.load_scenario(path, overrides or [])
    return (
        f"{p}: ok (scenario {s.name}: {s.robot.name}, {s.environment.name}, "
        f"{s.controller.type}, {s.plant}, {s.duration_s:g} s)"
    )


