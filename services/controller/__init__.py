"""Control laws (NVTS, NVTS+Impc, ESE, VTS, fixed admittance), their registry and the core.

Importing this package imports every module in it, so each law registers itself
(its factory and its params dataclass) with :mod:`services.controller.registry`:
a new law is a new module here, listed nowhere else.
"""

import importlib
import pkgutil

from services.controller.base import CommonParams, Controller, ControlOutput, ControlTask
from services.controller.registry import make, register, registered

__all__ = [
    "CommonParams",
    "ControlOutput",
    "ControlTask",
    "Controller",
    "make",
    "register",
    "registered",
]

for _m in sorted(m.name for m in pkgutil.iter_modules(__path__)):
    importlib.import_module(f"{__name__}.{_m}")  # each law's module registers it
