"""Wire types of message fields: how each is checked and coerced on decode.

A message dataclass declares each field's wire type in its field metadata
(``field(metadata=wire(Vec(3)))``); the codec walks those declarations, so the
schema, the validation and the documentation test all read one source.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Any

from protocol.errors import NonFiniteValue, OutOfRange, WrongLength, WrongType

__all__ = [
    "Bool",
    "BoolVec",
    "Enum",
    "Float",
    "FloatMap",
    "Int",
    "IntMap",
    "Str",
    "StrVec",
    "Vec",
    "WireType",
    "wire",
]

# Bounds that keep an adversarial payload from costing memory or time in a
# service: real messages are far below them.
MAX_STR = 4096
MAX_VEC = 64
MAX_MAP = 256
INT64_MIN = -(2**63)
INT64_MAX = 2**63 - 1


class WireType(ABC):
    """Checks one decoded MessagePack value and returns the Python value."""

    doc: str = ""

    @abstractmethod
    def check(self, name: str, value: Any) -> Any:
        """The checked (and coerced) value; raises a DecodeError naming ``name``."""

    def encode(self, value: Any) -> Any:
        return value


def wire(t: WireType) -> dict[str, WireType]:
    """Field metadata carrying the wire type."""
    return {"wire": t}


def _finite(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise WrongType(name, f"expected a number, got {type(value).__name__}")
    f = float(value)
    if not math.isfinite(f):
        raise NonFiniteValue(name, f"{f!r} is not finite")
    return f


@dataclass(frozen=True)
class Int(WireType):
    lo: int = INT64_MIN
    hi: int = INT64_MAX

    @property
    def doc(self) -> str:  # type: ignore[override]
        return "int"

    def check(self, name: str, value: Any) -> int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise WrongType(name, f"expected an integer, got {type(value).__name__}")
        if not self.lo <= value <= self.hi:
            raise OutOfRange(name, f"{value} is outside [{self.lo}, {self.hi}]")
        return value


@dataclass(frozen=True)
class Float(WireType):
    lo: float = -math.inf
    hi: float = math.inf

    @property
    def doc(self) -> str:  # type: ignore[override]
        return "float64"

    def check(self, name: str, value: Any) -> float:
        f = _finite(name, value)
        if not self.lo <= f <= self.hi:
            raise OutOfRange(name, f"{f} is outside [{self.lo}, {self.hi}]")
        return f

    def encode(self, value: Any) -> float:
        return float(value)


@dataclass(frozen=True)
class Bool(WireType):
    @property
    def doc(self) -> str:  # type: ignore[override]
        return "bool"

    def check(self, name: str, value: Any) -> bool:
        if not isinstance(value, bool):
            raise WrongType(name, f"expected a boolean, got {type(value).__name__}")
        return value


@dataclass(frozen=True)
class Str(WireType):
    max_len: int = 256

    @property
    def doc(self) -> str:  # type: ignore[override]
        return "str"

    def check(self, name: str, value: Any) -> str:
        if not isinstance(value, str):
            raise WrongType(name, f"expected a string, got {type(value).__name__}")
        if len(value) > self.max_len:
            raise OutOfRange(name, f"string of {len(value)} chars exceeds {self.max_len}")
        return value


@dataclass(frozen=True)
class Enum(WireType):
    values: tuple[str, ...]

    @property
    def doc(self) -> str:  # type: ignore[override]
        return "str, one of " + ", ".join(f"`{v}`" for v in self.values)

    def check(self, name: str, value: Any) -> str:
        if not isinstance(value, str):
            raise WrongType(name, f"expected a string, got {type(value).__name__}")
        if value not in self.values:
            raise OutOfRange(name, f"{value!r} is not one of {list(self.values)}")
        return value


@dataclass(frozen=True)
class Vec(WireType):
    """Array of finite float64.

    ``n`` fixes the length; with ``n=None`` the length is ``min_n..max_n`` and a
    whole multiple of ``multiple`` (e.g. 6 for a flattened list of wrenches).
    """

    n: int | None = None
    max_n: int = MAX_VEC
    min_n: int = 1
    multiple: int = 1
    what: str = "one per joint"

    @property
    def doc(self) -> str:  # type: ignore[override]
        return f"array of {self.n} float64" if self.n else f"array of float64 ({self.what})"

    def check(self, name: str, value: Any) -> tuple[float, ...]:
        if not isinstance(value, (list, tuple)):
            raise WrongType(name, f"expected an array, got {type(value).__name__}")
        if self.n is not None and len(value) != self.n:
            raise WrongLength(name, f"expected {self.n} elements, got {len(value)}")
        if self.n is None and not (self.min_n <= len(value) <= self.max_n
                                   and len(value) % self.multiple == 0):
            raise WrongLength(name, f"expected {self.min_n}..{self.max_n} elements"
                              + (f" in multiples of {self.multiple}" if self.multiple > 1 else "")
                              + f", got {len(value)}")
        return _finite_vec(name, value)

    def encode(self, value: Any) -> list[float]:
        return list(map(float, value))


_NUMBER_TYPES = frozenset((float, int))


def _finite_vec(name: str, value: list[Any] | tuple[Any, ...]) -> tuple[float, ...]:
    # Fast path, C-level: every element exactly a float (or int, never bool) and
    # the exact sum finite means every element is finite. Anything else takes
    # the per-element path, which names the first bad element.
    types = set(map(type, value))
    if types <= _NUMBER_TYPES:
        try:
            total = math.fsum(value)
        except OverflowError:
            total = math.inf
        if math.isfinite(total):
            return tuple(value) if types == {float} else tuple(map(float, value))
    return tuple(_finite(f"{name}[{i}]", v) for i, v in enumerate(value))


@dataclass(frozen=True)
class BoolVec(WireType):
    @property
    def doc(self) -> str:  # type: ignore[override]
        return "array of bool (one per joint)"

    def check(self, name: str, value: Any) -> tuple[bool, ...]:
        if not isinstance(value, (list, tuple)):
            raise WrongType(name, f"expected an array, got {type(value).__name__}")
        if len(value) > MAX_VEC:
            raise WrongLength(name, f"expected at most {MAX_VEC} elements, got {len(value)}")
        out = []
        for i, v in enumerate(value):
            if not isinstance(v, bool):
                raise WrongType(f"{name}[{i}]", f"expected a boolean, got {type(v).__name__}")
            out.append(v)
        return tuple(out)

    def encode(self, value: Any) -> list[bool]:
        return list(map(bool, value))


@dataclass(frozen=True)
class StrVec(WireType):
    @property
    def doc(self) -> str:  # type: ignore[override]
        return "array of str"

    def check(self, name: str, value: Any) -> tuple[str, ...]:
        if not isinstance(value, (list, tuple)):
            raise WrongType(name, f"expected an array, got {type(value).__name__}")
        if len(value) > MAX_VEC:
            raise WrongLength(name, f"expected at most {MAX_VEC} elements, got {len(value)}")
        return tuple(Str().check(f"{name}[{i}]", v) for i, v in enumerate(value))

    def encode(self, value: Any) -> list[str]:
        return list(value)


def _check_map(name: str, value: Any) -> dict[Any, Any]:
    if not isinstance(value, dict):
        raise WrongType(name, f"expected a map, got {type(value).__name__}")
    if len(value) > MAX_MAP:
        raise WrongLength(name, f"expected at most {MAX_MAP} entries, got {len(value)}")
    for k in value:
        if not isinstance(k, str):
            raise WrongType(f"{name}.<key>", f"expected string keys, got {type(k).__name__}")
    return value


@dataclass(frozen=True)
class IntMap(WireType):
    @property
    def doc(self) -> str:  # type: ignore[override]
        return "map str -> int"

    def check(self, name: str, value: Any) -> dict[str, int]:
        m = _check_map(name, value)
        return {k: Int().check(f"{name}.{k}", v) for k, v in m.items()}

    def encode(self, value: Any) -> dict[str, int]:
        return dict(value)


@dataclass(frozen=True)
class FloatMap(WireType):
    @property
    def doc(self) -> str:  # type: ignore[override]
        return "map str -> float64"

    def check(self, name: str, value: Any) -> dict[str, float]:
        m = _check_map(name, value)
        return {k: _finite(f"{name}.{k}", v) for k, v in m.items()}

    def encode(self, value: Any) -> dict[str, float]:
        return {k: float(v) for k, v in value.items()}
