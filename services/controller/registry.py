"""Registry of control laws (Gymnasium-style): ``register(name, factory, Params)``, ``make``.

A factory takes the law's parameters (a mapping, as read from YAML, or the
law's params dataclass) and the :class:`~services.controller.base.ControlTask`
and returns a fresh :class:`~services.controller.base.Controller`. The built-in
laws register themselves when :mod:`services.controller` is imported.

The registry is the one owner of which parameters a law takes: a law registers
its own params dataclass with it, and the config loader asks :func:`law_params`
for a law's parameters by name, so adding a law touches only its own module
(and its config file).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping
from typing import Any

from services.controller.base import Controller, ControlTask, params_from_mapping

__all__ = ["ControllerFactory", "law_params", "make", "params_type", "register", "registered"]

#: ``factory(params, task) -> Controller``.
ControllerFactory = Callable[[Mapping[str, Any] | Any, ControlTask], Controller]

_FACTORIES: dict[str, ControllerFactory] = {}
_PARAMS_TYPES: dict[str, type] = {}


def register(name: str, factory: ControllerFactory, params_cls: type | None = None) -> None:
    """Register ``factory`` under ``name``; a name can be registered only once.

    params_cls: the law's params dataclass, if any (used to check configs).
    """
    if not isinstance(name, str) or not name or not name.replace("_", "").isalnum():
        raise ValueError(f"name: {name!r} must be a non-empty word of letters, digits and _")
    if name in _FACTORIES:
        raise ValueError(f"name: controller {name!r} is already registered")
    if not callable(factory):
        raise ValueError(f"factory: {factory!r} is not callable")
    _FACTORIES[name] = factory
    if params_cls is not None:
        _PARAMS_TYPES[name] = params_cls


def registered() -> tuple[str, ...]:
    """Names of the registered controllers, sorted."""
    return tuple(sorted(_FACTORIES))


def params_type(name: str) -> type | None:
    """The params dataclass registered with ``name`` (None if it gave none)."""
    if name not in _FACTORIES:
        raise ValueError(f"type: unknown controller {name!r} (known: {list(registered())})")
    return _PARAMS_TYPES.get(name)


def law_params(name: str, params: Mapping[str, Any] | Any = None) -> Any:
    """Law ``name``'s parameters from ``params`` (a mapping as read from YAML, or
    already its params dataclass), built and validated as the law's registered params
    dataclass; a ``null`` value in a mapping means the law's default. A law registered
    without one gets the mapping as given. A ``ValueError`` names the parameter.
    """
    cls = params_type(name)
    if params is None:
        params = {}
    if cls is None:
        return dict(params) if isinstance(params, Mapping) else params
    if isinstance(params, Mapping):
        allowed = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(params) - allowed)
        if unknown:
            raise ValueError(f"{unknown[0]}: not a parameter of {name!r} "
                             f"(unknown key; allowed: {sorted(allowed)})")
        params = {k: v for k, v in params.items() if v is not None}
    elif not isinstance(params, cls):
        raise ValueError(f"params: a {type(params).__name__} is not {name!r}'s "
                         f"{cls.__name__}")
    return params_from_mapping(cls, params)


def make(
    name: str, params: Mapping[str, Any] | Any = None, task: ControlTask | None = None
) -> Controller:
    """A new controller ``name`` with ``params`` (mapping or params dataclass) for ``task``."""
    if name not in _FACTORIES:
        raise ValueError(f"type: unknown controller {name!r} (known: {list(registered())})")
    return _FACTORIES[name](params if params is not None else {}, task or ControlTask())
