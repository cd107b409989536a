"""The recording's protobuf: one proto3 message per protocol message type, with its
``FileDescriptorSet`` as the MCAP schema, and the encoding of a message to protobuf
bytes and back, written here with ``struct`` (no protobuf runtime needed).

Why protobuf: Foxglove and every MCAP reader with protobuf support decode it from
the schema alone, field names and all (``force_N[2]`` plots as in JSON), and a
float costs 8 bytes of ``struct.pack`` instead of Python's shortest-``repr``
formatting (about 1 µs a float): a 1 kHz GroundTruth records in a tenth of the
time. Doubles go out as their IEEE bits, so a value read back is the value
recorded, bit for bit.

The mapping, field numbers in the dataclass's wire order from 1:

========================  ==========================  =============================
wire type                 proto3 field                on the wire
========================  ==========================  =============================
``Int``                   ``sfixed64``                fixed64 (two's complement)
``Float``                 ``double``                  fixed64
``Bool``                  ``bool``                    varint 0 / 1
``Str``, ``Enum``         ``string``                  length-delimited UTF-8
``Vec``                   ``repeated double``         packed
``BoolVec``               ``repeated bool``           packed
``StrVec``                ``repeated string``         one record per element
``FloatMap``, ``IntMap``  ``map<string, double>``,    one entry message per item,
                          ``map<string, int64>``      in the dict's order
========================  ==========================  =============================

The writer always writes every field, zeros and empty arrays included (proto3
would leave them out; a reader must not need defaults to know what was sent).
The reader takes fields in any order, skips unknown ones, concatenates repeated
ones, and gives proto3's zero value to a field that is absent.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable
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
    "MESSAGE_ENCODING",
    "SCHEMA_ENCODING",
    "file_descriptor_set",
    "message_from_proto",
    "message_to_proto",
]

SCHEMA_ENCODING = "protobuf"
MESSAGE_ENCODING = "protobuf"
_PACKAGE = "forcehil"

# Field kinds.
_INT, _FLOAT, _BOOL, _STR, _VEC, _BOOLVEC, _STRVEC, _FLOATMAP, _INTMAP = range(9)
# Protobuf wire types.
_WT_VARINT, _WT_I64, _WT_LEN, _WT_I32 = 0, 1, 2, 5
#: Kinds written as one record per element (not packed).
_REPEATED = frozenset((_STRVEC, _FLOATMAP, _INTMAP))
_U64 = (1 << 64) - 1
_I64_SIGN = 1 << 63


def _kind(wt: WireType) -> int:
    for cls, kind in ((Int, _INT), (Float, _FLOAT), (Bool, _BOOL), (Enum, _STR), (Str, _STR),
                      (Vec, _VEC), (BoolVec, _BOOLVEC), (StrVec, _STRVEC),
                      (FloatMap, _FLOATMAP), (IntMap, _INTMAP)):
        if isinstance(wt, cls):
            return kind
    # A new wire type must be mapped here, not silently recorded untyped.
    raise TypeError(f"no protobuf mapping for wire type {type(wt).__name__}")


def _varint(n: int) -> bytes:
    """Base-128 varint of ``n`` (negative: its 64-bit two's complement, 10 bytes)."""
    if 0 <= n < 0x80:
        return _SMALL[n]
    n &= _U64
    out = bytearray()
    while n > 0x7F:
        out.append((n & 0x7F) | 0x80)
        n >>= 7
    out.append(n)
    return bytes(out)


_SMALL = [bytes((i,)) for i in range(0x80)]


def _key(number: int, wire_type: int) -> bytes:
    return _varint((number << 3) | wire_type)


_DOUBLE = struct.Struct("<d")
_INT64 = struct.Struct("<q")
_DOUBLES: dict[int, Callable[..., bytes]] = {}


def _pack_doubles(n: int) -> Callable[..., bytes]:
    pack = _DOUBLES.get(n)
    if pack is None:
        pack = _DOUBLES[n] = struct.Struct(f"<{n}d").pack
    return pack


# -- plans ---------------------------------------------------------------------------
#: Per class: (name, kind, field number, key bytes) in wire order.
_Plan = tuple[tuple[str, int, int, bytes], ...]
_PLANS: dict[type[protocol.Message], _Plan] = {}
_WIRE_TYPE = {_INT: _WT_I64, _FLOAT: _WT_I64, _BOOL: _WT_VARINT, _STR: _WT_LEN,
              _VEC: _WT_LEN, _BOOLVEC: _WT_LEN, _STRVEC: _WT_LEN, _FLOATMAP: _WT_LEN,
              _INTMAP: _WT_LEN}


def _plan(cls: type[protocol.Message]) -> _Plan:
    got = _PLANS.get(cls)
    if got is None:
        rows = []
        for i, (name, wt, _) in enumerate(wire_fields(cls)):
            kind = _kind(wt)
            rows.append((name, kind, i + 1, _key(i + 1, _WIRE_TYPE[kind])))
        got = _PLANS[cls] = tuple(rows)
    return got


# -- encoding ------------------------------------------------------------------------
#: Encoded strings by value (source names, modes, kinds: a handful per run), bounded.
_STR_CACHE: dict[str, bytes] = {}
_CACHE_MAX = 256
_NO_DICT: dict[str, Any] = {}


def _str_bytes(v: str) -> bytes:
    """Length prefix and UTF-8 bytes of ``v``."""
    got = _STR_CACHE.get(v)
    if got is None:
        b = v.encode()
        got = _varint(len(b)) + b
        if len(_STR_CACHE) >= _CACHE_MAX:
            _STR_CACHE.clear()
        _STR_CACHE[v] = got
    return got


def _finite(name: str, values: Any) -> None:
    # A finite sum means every element is finite (a NaN or inf makes it
    # non-finite); an overflowing finite sum takes the element-wise check.
    if not (math.isfinite(sum(values)) or all(map(math.isfinite, values))):
        raise ValueError(f"{name}: out of range float values are not recorded: "
                         f"{[x for x in values if not math.isfinite(x)][:3]}")


def message_to_proto(msg: protocol.Message) -> bytes:
    """Protobuf bytes of ``msg`` (every field, see the module doc).

    Raises ``ValueError`` for a non-finite float, as the JSON encoding does: the
    protocol's values are finite, and a NaN here is a bug upstream.
    """
    parts: list[bytes] = []
    append = parts.append
    d = getattr(msg, "__dict__", _NO_DICT)
    for name, kind, _, key in _plan(type(msg)):
        v = d[name] if name in d else getattr(msg, name)
        if kind in _REPEATED:  # one record per element, each with the key
            _encode_repeated(parts, name, kind, key, v)
            continue
        append(key)
        if kind == _VEC:
            n = len(v)
            if n:
                _finite(name, v)
            append(_varint(8 * n))
            append(_pack_doubles(n)(*v))
        elif kind == _INT:
            append(_INT64.pack(v))
        elif kind == _FLOAT:
            if v - v != 0.0:  # NaN or inf (inf - inf is NaN)
                raise ValueError(f"{name}: out of range float value is not recorded: {v!r}")
            append(_DOUBLE.pack(v))
        elif kind == _STR:
            append(_str_bytes(v))
        elif kind == _BOOL:
            append(b"\x01" if v else b"\x00")
        else:  # _BOOLVEC
            append(_varint(len(v)))
            append(bytes(map(bool, v)))
    return b"".join(parts)


def _encode_repeated(parts: list[bytes], name: str, kind: int, key: bytes, v: Any) -> None:
    if kind == _STRVEC:
        for s in v:
            parts.append(key)
            parts.append(_str_bytes(s))
        return
    for k, x in v.items():
        if kind == _FLOATMAP:
            if x - x != 0.0:
                raise ValueError(f"{name}[{k!r}]: out of range float value is not recorded")
            entry = b"\x0a" + _str_bytes(k) + b"\x11" + _DOUBLE.pack(x)
        else:
            entry = b"\x0a" + _str_bytes(k) + b"\x10" + _varint(x)
        parts.append(key)
        parts.append(_varint(len(entry)))
        parts.append(entry)


# -- decoding ------------------------------------------------------------------------
def _read_varint(data: bytes, i: int) -> tuple[int, int]:
    b = data[i]
    if b < 0x80:
        return b, i + 1
    result = b & 0x7F
    shift = 7
    i += 1
    while True:
        if shift > 63:
            raise ValueError("varint longer than 10 bytes")
        b = data[i]
        result |= (b & 0x7F) << shift
        i += 1
        if b < 0x80:
            return result, i
        shift += 7


def _skip(data: bytes, i: int, wire_type: int) -> int:
    if wire_type == _WT_VARINT:
        return _read_varint(data, i)[1]
    if wire_type == _WT_I64:
        return i + 8
    if wire_type == _WT_LEN:
        n, i = _read_varint(data, i)
        return i + n
    if wire_type == _WT_I32:
        return i + 4
    raise ValueError(f"wire type {wire_type} is not supported")


def _map_entry(data: bytes, kind: int) -> tuple[str, Any]:
    k, v, i, n = "", 0.0 if kind == _FLOATMAP else 0, 0, len(data)
    while i < n:
        tag, i = _read_varint(data, i)
        if tag == 0x0A:
            ln, i = _read_varint(data, i)
            k = data[i:i + ln].decode()
            i += ln
        elif tag == 0x11 and kind == _FLOATMAP:
            v = _DOUBLE.unpack_from(data, i)[0]
            i += 8
        elif tag == 0x10 and kind == _INTMAP:
            x, i = _read_varint(data, i)
            v = x - (1 << 64) if x & _I64_SIGN else x
        else:
            i = _skip(data, i, tag & 7)
    return k, v


_ZERO: dict[int, Any] = {_INT: 0, _FLOAT: 0.0, _BOOL: False, _STR: "", _VEC: (),
                         _BOOLVEC: (), _STRVEC: ()}


#: Per class: field number -> (name, kind, the wire type we write it with).
_BY_NUMBER: dict[type[protocol.Message], dict[int, tuple[str, int, int]]] = {}


def _by_number(cls: type[protocol.Message]) -> dict[int, tuple[str, int, int]]:
    got = _BY_NUMBER.get(cls)
    if got is None:
        got = _BY_NUMBER[cls] = {num: (name, kind, _WIRE_TYPE[kind])
                                 for name, kind, num, _ in _plan(cls)}
    return got


def message_from_proto(
    cls: type[protocol.Message], data: bytes, *, validate: bool = False
) -> protocol.Message:
    """Inverse of :func:`message_to_proto`; ``validate`` checks every field with its
    wire type, as the codec does. Raises ``ValueError`` for bytes that are not a
    message of this form (the reader reports it as a bad record)."""
    # Long: one pass over the fields as they come, dispatching on the field's kind;
    # the kinds share the read position, so splitting would pass it back and forth.
    # One-byte tags and lengths (every field of ours but the longest arrays) are read
    # inline: this runs for every message read back.
    by_number = _by_number(cls)
    values: dict[str, Any] = {}
    i, n = 0, len(data)
    try:
        while i < n:
            tag = data[i]
            if tag < 0x80:
                i += 1
            else:
                tag, i = _read_varint(data, i)
            field = by_number.get(tag >> 3)
            if field is None or tag & 7 != field[2]:
                i = _skip(data, i, tag & 7)  # unknown, or not the type we write
                continue
            name, kind, _ = field
            if kind == _INT:
                values[name] = _INT64.unpack_from(data, i)[0]
                i += 8
            elif kind == _FLOAT:
                values[name] = _DOUBLE.unpack_from(data, i)[0]
                i += 8
            elif kind == _BOOL:
                x, i = _read_varint(data, i)
                values[name] = x != 0
            else:
                ln = data[i]
                if ln < 0x80:
                    i += 1
                else:
                    ln, i = _read_varint(data, i)
                end = i + ln
                if end > n:
                    raise ValueError(f"{name}: field runs past the end of the message")
                if kind == _VEC:
                    if ln % 8:
                        raise ValueError(f"{name}: {ln} bytes is not a whole number of doubles")
                    got = _unpack_doubles(ln >> 3)(data, i)
                    values[name] = values[name] + got if name in values else got
                elif kind == _STR:
                    values[name] = data[i:end].decode()
                elif kind == _BOOLVEC:
                    values[name] = values.get(name, ()) + tuple(b != 0 for b in data[i:end])
                elif kind == _STRVEC:
                    values[name] = (*values.get(name, ()), data[i:end].decode())
                else:
                    k, v = _map_entry(data[i:end], kind)
                    values.setdefault(name, {})[k] = v
                i = end
        if i != n:
            raise ValueError("the last field runs past the end of the message")
    except (IndexError, struct.error, UnicodeDecodeError) as exc:
        raise ValueError(f"{cls.__name__}: not a protobuf message of this type: {exc}") from None
    if len(values) != len(by_number):  # another writer left proto3 zeros out
        for name, kind, _, _ in _plan(cls):
            if name not in values:
                values[name] = {} if kind in (_FLOATMAP, _INTMAP) else _ZERO[kind]
    if validate:
        for name, wt, _ in wire_fields(cls):
            values[name] = wt.check(name, values[name])
    return cls(**values)


_UNPACK: dict[int, Callable[[bytes, int], tuple[float, ...]]] = {}


def _unpack_doubles(n: int) -> Callable[[bytes, int], tuple[float, ...]]:
    got = _UNPACK.get(n)
    if got is None:
        got = _UNPACK[n] = struct.Struct(f"<{n}d").unpack_from
    return got


# -- schema --------------------------------------------------------------------------
# descriptor.proto field numbers and enum values used below.
_F_STRING, _F_DOUBLE, _F_INT64, _F_BOOL, _F_MESSAGE, _F_SFIXED64 = 9, 1, 3, 8, 11, 16
_LABEL_OPTIONAL, _LABEL_REPEATED = 1, 3
_SCALAR_TYPE = {_INT: _F_SFIXED64, _FLOAT: _F_DOUBLE, _BOOL: _F_BOOL, _STR: _F_STRING,
                _VEC: _F_DOUBLE, _BOOLVEC: _F_BOOL, _STRVEC: _F_STRING}


def _ld(number: int, payload: bytes) -> bytes:
    return _key(number, _WT_LEN) + _varint(len(payload)) + payload


def _vi(number: int, value: int) -> bytes:
    return _key(number, _WT_VARINT) + _varint(value)


def _field_proto(name: str, number: int, label: int, ftype: int, type_name: str = "") -> bytes:
    # FieldDescriptorProto: name 1, number 3, label 4, type 5, type_name 6, json_name 10.
    out = _ld(1, name.encode()) + _vi(3, number) + _vi(4, label) + _vi(5, ftype)
    if type_name:
        out += _ld(6, type_name.encode())
    return out + _ld(10, name.encode())


def _entry_name(field_name: str) -> str:
    """protoc's name for a map field's entry type: ``values`` -> ``ValuesEntry``."""
    return "".join(p[:1].upper() + p[1:] for p in field_name.split("_")) + "Entry"


_FDS_CACHE: dict[type[protocol.Message], bytes] = {}


def file_descriptor_set(cls: type[protocol.Message]) -> bytes:
    """The MCAP schema of ``cls``: a serialized ``google.protobuf.FileDescriptorSet``
    with one proto3 file, package ``forcehil``, message ``cls.__name__`` (so the
    schema name ``forcehil.<ClassName>`` is the message's full name)."""
    got = _FDS_CACHE.get(cls)
    if got is not None:
        return got
    fields, nested = b"", b""
    for name, kind, number, _ in _plan(cls):
        if kind in (_FLOATMAP, _INTMAP):
            entry = _entry_name(name)
            value_type = _F_DOUBLE if kind == _FLOATMAP else _F_INT64
            # DescriptorProto: name 1, field 2, options 7 (MessageOptions.map_entry = 7).
            nested += _ld(3, _ld(1, entry.encode())
                          + _ld(2, _field_proto("key", 1, _LABEL_OPTIONAL, _F_STRING))
                          + _ld(2, _field_proto("value", 2, _LABEL_OPTIONAL, value_type))
                          + _ld(7, _vi(7, 1)))
            fields += _ld(2, _field_proto(name, number, _LABEL_REPEATED, _F_MESSAGE,
                                          f".{_PACKAGE}.{cls.__name__}.{entry}"))
        else:
            label = _LABEL_REPEATED if kind in (_VEC, _BOOLVEC, _STRVEC) else _LABEL_OPTIONAL
            fields += _ld(2, _field_proto(name, number, label, _SCALAR_TYPE[kind]))
    message = _ld(1, cls.__name__.encode()) + fields + nested
    # FileDescriptorProto: name 1, package 2, message_type 4, syntax 12.
    fdp = (_ld(1, f"{_PACKAGE}/{cls.__name__}.proto".encode()) + _ld(2, _PACKAGE.encode())
           + _ld(4, message) + _ld(12, b"proto3"))
    got = _FDS_CACHE[cls] = _ld(1, fdp)  # FileDescriptorSet: file 1
    return got
