"""The recording's JSON: one JSON schema per message type, and the encoding of a
message to the exact bytes the C ``json`` encoder would give (field by field,
reusing float tuples already encoded), and back.

MCAP channels are JSON-encoded so that Foxglove and the ``mcap`` reader open a
recording without this package; the wire is MessagePack, the file is not.
"""

from __future__ import annotations

import json
import math
from typing import Any

import protocol
from protocol.codec import wire_fields
from protocol.schema import (
    Bool,
    BoolVec,
    Enum,
    Float,
    FloatMap,
    Int,
    IntMap,
    Str,
    StrVec,
    Vec,
    WireType,
)

__all__ = [
    "BY_SCHEMA_NAME",
    "MESSAGE_CLASSES",
    "SCHEMA_PREFIX",
    "json_schema",
    "message_from_json",
    "message_to_json",
    "schema_name",
]

SCHEMA_PREFIX = "forcehil."
BY_SCHEMA_NAME: dict[str, type[protocol.Message]] = {
    SCHEMA_PREFIX + cls.__name__: cls for cls in protocol.MESSAGE_TYPES.values()
}

#: The classes ``record`` accepts: exactly those ``read_recording`` can map back.
MESSAGE_CLASSES = frozenset(BY_SCHEMA_NAME.values())


# -- JSON schema ------------------------------------------------------------------
_SCHEMA_CACHE: dict[type[protocol.Message], dict[str, Any]] = {}


def _field_schema(wt: WireType) -> dict[str, Any]:
    """JSON Schema of one wire type (the subset Foxglove understands)."""
    if isinstance(wt, Int):
        s: dict[str, Any] = {"type": "integer"}
        # Only bounds that say something: the int64 defaults are noise.
        if wt.lo > protocol.schema.INT64_MIN:
            s["minimum"] = wt.lo
        if wt.hi < protocol.schema.INT64_MAX:
            s["maximum"] = wt.hi
        return s
    if isinstance(wt, Float):
        s = {"type": "number"}
        if wt.lo != float("-inf"):
            s["minimum"] = wt.lo
        if wt.hi != float("inf"):
            s["maximum"] = wt.hi
        return s
    if isinstance(wt, Bool):
        return {"type": "boolean"}
    if isinstance(wt, Enum):
        return {"type": "string", "enum": list(wt.values)}
    if isinstance(wt, Str):
        return {"type": "string", "maxLength": wt.max_len}
    if isinstance(wt, Vec):
        if wt.n is not None:
            return {"type": "array", "items": {"type": "number"},
                    "minItems": wt.n, "maxItems": wt.n}
        return {"type": "array", "items": {"type": "number"}, "minItems": wt.min_n,
                "maxItems": wt.max_n}
    if isinstance(wt, BoolVec):
        return {"type": "array", "items": {"type": "boolean"},
                "maxItems": protocol.schema.MAX_VEC}
    if isinstance(wt, StrVec):
        return {"type": "array", "items": {"type": "string"},
                "maxItems": protocol.schema.MAX_VEC}
    if isinstance(wt, IntMap):
        return {"type": "object", "additionalProperties": {"type": "integer"},
                "maxProperties": protocol.schema.MAX_MAP}
    if isinstance(wt, FloatMap):
        return {"type": "object", "additionalProperties": {"type": "number"},
                "maxProperties": protocol.schema.MAX_MAP}
    # A new wire type must be mapped here, not silently recorded untyped.
    raise TypeError(f"no JSON schema for wire type {type(wt).__name__}")


def schema_name(cls: type[protocol.Message]) -> str:
    """MCAP schema name of a message class, e.g. ``forcehil.WrenchSample``."""
    return SCHEMA_PREFIX + cls.__name__


def json_schema(cls: type[protocol.Message]) -> dict[str, Any]:
    """JSON Schema (draft 2020-12) of ``cls``'s JSON form, from its wire types.

    Returns a shared dict: do not mutate it.
    """
    cached = _SCHEMA_CACHE.get(cls)
    if cached is not None:
        return cached
    props = {name: _field_schema(wt) for name, wt, _ in wire_fields(cls)}
    for name, wt, _ in wire_fields(cls):
        # Scalar docs ("int", "float64") only repeat "type"; keep the informative ones.
        if wt.doc not in ("int", "float64", "bool", "str"):
            props[name]["description"] = wt.doc
    schema = {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": schema_name(cls),
        "description": (cls.__doc__ or "").strip().splitlines()[0] if cls.__doc__ else "",
        "type": "object",
        "properties": props,
        # The recorder always writes every field, defaults included.
        "required": [name for name, _, _ in wire_fields(cls)],
        "additionalProperties": False,
    }
    _SCHEMA_CACHE[cls] = schema
    return schema


# allow_nan=False: protocol values are finite; a NaN here is a bug upstream and
# would make the file unreadable for strict JSON parsers (Foxglove).
_JSON = json.JSONEncoder(separators=(",", ":"), allow_nan=False, ensure_ascii=False)
#: The string escaping ``_JSON`` uses (ensure_ascii=False: the C ``encode_basestring``).
_encode_str = json.encoder.encode_basestring


def _json_reference(msg: protocol.Message) -> bytes:
    """The JSON form through the C ``json`` encoder: what :func:`message_to_json` must
    reproduce byte for byte (tests compare the two)."""
    data = {name: getattr(msg, name) for name, _, _ in wire_fields(type(msg))}
    return _JSON.encode(data).encode()


#: Per message class: the field names with the text before each value
#: (``{"seq":``, ``,"stamp_ns":``, ...), as the C encoder writes them.
_JSON_FIELDS: dict[type[protocol.Message], tuple[tuple[str, str], ...]] = {}

#: Encoded float tuples by ``id``, with the tuple itself (kept alive, so its id is
#: not reused while cached). The robot state carries the very tuple objects of the
#: ground truth it was built from (joints, pose, twist), so about 27 of its 33
#: floats were formatted already; ``float.__repr__`` (~1 µs) is the floor of the
#: encoding. Bounded, oldest out first: the hits come within the state link's delay.
_TUPLE_CACHE: dict[int, tuple[tuple[Any, ...], str]] = {}
_TUPLE_CACHE_MAX = 256
_FLOAT_TYPES = frozenset((float,))
_BOOL_TYPES = frozenset((bool,))
#: Encoded bool tuples and exact strings (source names, modes, ...) by value.
_BOOL_TUPLES: dict[tuple[bool, ...], str] = {}
_STRINGS: dict[str, str] = {}
_float_repr = float.__repr__
_NO_DICT: dict[str, Any] = {}
_int_repr = int.__repr__


def _json_fields(cls: type[protocol.Message]) -> tuple[tuple[str, str], ...]:
    got = _JSON_FIELDS.get(cls)
    if got is None:
        got = _JSON_FIELDS[cls] = tuple(
            (name, ("{" if i == 0 else ",") + _JSON.encode(name) + ":")
            for i, (name, _, _) in enumerate(wire_fields(cls)))
    return got


def _json_tuple(v: tuple[Any, ...]) -> str:
    hit = _TUPLE_CACHE.get(id(v))
    if hit is not None and hit[0] is v:
        return hit[1]
    types = set(map(type, v))
    # Only exact floats take the join: a finite sum means every element is finite
    # (a NaN or inf makes it non-finite; an overflowing finite sum takes the C
    # path, which raises for a real NaN/inf exactly as before).
    if types == _FLOAT_TYPES and math.isfinite(sum(v)):
        text = "[" + ",".join(map(_float_repr, v)) + "]"
    elif not v:
        return "[]"
    elif types == _BOOL_TYPES:
        # The per-joint limit flags: a handful of distinct values in a whole run.
        # Keyed by value only after the type check (True == 1 == 1.0 as dict keys).
        text = _BOOL_TUPLES.get(v)  # type: ignore[assignment]
        if text is None:
            text = _BOOL_TUPLES[v] = _JSON.encode(v)
        return text
    else:  # ints, numpy scalars, mixed: the C encoder's own formatting
        text = _JSON.encode(v)
    if len(_TUPLE_CACHE) >= _TUPLE_CACHE_MAX:
        del _TUPLE_CACHE[next(iter(_TUPLE_CACHE))]  # the oldest (dicts keep insertion order)
    _TUPLE_CACHE[id(v)] = (v, text)
    return text


def _json_str(v: str) -> str:
    text = _STRINGS.get(v)
    if text is None:
        if len(_STRINGS) >= _TUPLE_CACHE_MAX:
            _STRINGS.clear()
        text = _STRINGS[v] = _encode_str(v)
    return text


def message_to_json(msg: protocol.Message) -> bytes:
    """UTF-8 JSON object with one entry per field (the wire form without ``v``/``type``).

    Values go out as they are (tuples become arrays): the cost of a per-field
    coercion matters at 1 kHz, and :func:`message_from_json` normalises number
    types on the way back. Raises ``ValueError`` for a non-finite float.

    Byte for byte the C ``json`` encoder's output of the field dict
    (``_json_reference``), assembled per field so that float tuples already
    encoded (the same objects in several messages) are reused; exact ints, floats,
    bools and strings are formatted as that encoder does (``int.__repr__``,
    ``float.__repr__``, ``true``/``false``, the encoder's own string escaping); any
    other value goes through the encoder itself.
    """
    parts: list[str] = []
    append = parts.append
    d = getattr(msg, "__dict__", _NO_DICT)
    for name, prefix in _json_fields(type(msg)):
        v = d[name] if name in d else getattr(msg, name)
        append(prefix)
        t = type(v)
        if t is tuple:
            append(_json_tuple(v))
        elif t is float:
            if v - v != 0.0:  # NaN or inf (inf - inf is NaN)
                raise ValueError(f"Out of range float values are not JSON compliant: {v!r}")
            append(_float_repr(v))
        elif t is int:
            append(_int_repr(v))
        elif t is bool:
            append("true" if v else "false")
        elif t is str:
            append(_json_str(v))
        else:
            append(_JSON.encode(v))
    append("}")
    return "".join(parts).encode()


def _float_tuple(v: Any) -> tuple[float, ...]:
    return tuple(map(float, v))


def _float_map(v: Any) -> dict[str, float]:
    return {k: float(x) for k, x in v.items()}


def _identity(v: Any) -> Any:
    return v


_CONVERTERS: dict[type[protocol.Message], tuple[tuple[str, Any, bool], ...]] = {}


def _converters(cls: type[protocol.Message]) -> tuple[tuple[str, Any, bool], ...]:
    got = _CONVERTERS.get(cls)
    if got is None:
        conv: list[tuple[str, Any, bool]] = []
        for name, wt, required in wire_fields(cls):
            if isinstance(wt, Vec):
                fn: Any = _float_tuple
            elif isinstance(wt, (BoolVec, StrVec)):
                fn = tuple
            elif isinstance(wt, Float):
                fn = float
            elif isinstance(wt, FloatMap):
                fn = _float_map
            elif isinstance(wt, IntMap):
                fn = dict
            else:
                fn = _identity
            conv.append((name, fn, required))
        got = _CONVERTERS[cls] = tuple(conv)
    return got


def message_from_json(
    cls: type[protocol.Message], data: bytes, *, validate: bool = False
) -> protocol.Message:
    """Inverse of :func:`message_to_json`.

    validate=False (default) restores Python types (arrays to tuples, numbers
    to float where the field is float) and requires every required field:
    enough for the recorder's own CRC-checked files, and 2-3x faster.
    validate=True checks every field with its wire type, as the codec does.
    """
    obj = json.loads(data)
    if not isinstance(obj, dict):
        raise protocol.MalformedPayload("<json>", f"expected an object, got {type(obj).__name__}")
    kwargs: dict[str, Any] = {}
    if validate:
        for name, wt, required in wire_fields(cls):
            if name in obj:
                kwargs[name] = wt.check(name, obj[name])
            elif required:
                raise protocol.MissingField(name, f"required by {cls.TYPE}")
        return cls(**kwargs)
    for name, fn, required in _converters(cls):
        if name in obj:
            try:
                kwargs[name] = fn(obj[name])
            except (TypeError, ValueError, AttributeError) as exc:
                raise protocol.WrongType(name, str(exc)) from None
        elif required:
            raise protocol.MissingField(name, f"required by {cls.TYPE}")
    return cls(**kwargs)
