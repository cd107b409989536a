"""MessagePack encoding and validating decoding of protocol messages.

On the wire every message is one MessagePack map with string keys: ``v``
(``[major, minor]``), ``type`` (the message's ``TYPE``), then one entry per
dataclass field under the field's own name. Decoding checks every field and
raises exactly one :class:`~protocol.errors.DecodeError` subclass naming the
first bad field; it never lets a ``KeyError`` or ``TypeError`` escape.
"""

from __future__ import annotations

import dataclasses
import threading
from collections.abc import Callable
from typing import Any, TypeVar

import msgpack

from protocol.errors import (
    DecodeError,
    MalformedPayload,
    MissingField,
    UnsupportedVersion,
    WrongMessageType,
    WrongType,
)
from protocol.messages import MESSAGE_TYPES, PROTOCOL_VERSION, Message
from protocol.schema import WireType

__all__ = ["MAX_PAYLOAD_BYTES", "decode", "decode_any", "encode", "wire_fields"]

M = TypeVar("M", bound=Message)

#: Payloads larger than this are rejected before unpacking.
MAX_PAYLOAD_BYTES = 1 << 20


_FIELDS: dict[type[Message], tuple[tuple[str, WireType, bool], ...]] = {}


def wire_fields(cls: type[Message]) -> tuple[tuple[str, WireType, bool], ...]:
    """(name, wire type, required) for each field of ``cls``, in order."""
    cached = _FIELDS.get(cls)
    if cached is None:
        cached = tuple(
            (
                f.name,
                f.metadata["wire"],
                f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING,
            )
            for f in dataclasses.fields(cls)
        )
        _FIELDS[cls] = cached
    return cached


#: Per class: (field name, the wire type's ``encode``, or None where it is the identity).
_ENCODERS: dict[type[Message], tuple[tuple[str, Callable[[Any], Any] | None], ...]] = {}
_NO_DICT: dict[str, Any] = {}


def _encoders(cls: type[Message]) -> tuple[tuple[str, Callable[[Any], Any] | None], ...]:
    got = _ENCODERS.get(cls)
    if got is None:
        got = _ENCODERS[cls] = tuple(
            (name, None if type(wt).encode is WireType.encode else wt.encode)
            for name, wt, _ in wire_fields(cls))
    return got


def _encode_reference(msg: Message) -> bytes:
    """:func:`encode` without its shortcuts: what it must give byte for byte (tests)."""
    data: dict[str, Any] = {"v": list(PROTOCOL_VERSION), "type": msg.TYPE}
    for name, wt, _ in wire_fields(type(msg)):
        data[name] = wt.encode(getattr(msg, name))
    return msgpack.packb(data, use_bin_type=True)


def encode(msg: Message) -> bytes:
    """Serialise ``msg`` to MessagePack bytes."""
    # Every message of every service goes through here (1 kHz x several streams):
    # the fields' encoders are looked up once per class and identities skipped.
    data: dict[str, Any] = {"v": list(PROTOCOL_VERSION), "type": msg.TYPE}
    d = getattr(msg, "__dict__", _NO_DICT)
    for name, enc in _encoders(type(msg)):
        v = d[name] if name in d else getattr(msg, name)
        data[name] = v if enc is None else enc(v)
    packer = getattr(_PACKERS, "packer", None)
    if packer is None:
        packer = _PACKERS.packer = msgpack.Packer(use_bin_type=True)
    return packer.pack(data)


#: One Packer per thread (a Packer is not thread-safe; building one per call costs ~1 µs).
_PACKERS = threading.local()


def _unpack(payload: bytes | bytearray | memoryview) -> dict[str, Any]:
    if not isinstance(payload, (bytes, bytearray, memoryview)):
        raise MalformedPayload("<payload>", f"expected bytes, got {type(payload).__name__}")
    if len(payload) > MAX_PAYLOAD_BYTES:
        raise MalformedPayload("<payload>", f"{len(payload)} bytes exceeds {MAX_PAYLOAD_BYTES}")
    try:
        data = msgpack.unpackb(
            bytes(payload),
            raw=False,
            strict_map_key=False,
        )
    except (msgpack.ExtraData, msgpack.FormatError, msgpack.StackError) as exc:
        raise MalformedPayload("<payload>", f"not a MessagePack value: {exc}") from None
    except (ValueError, TypeError, OverflowError, UnicodeDecodeError) as exc:
        raise MalformedPayload("<payload>", f"not a MessagePack value: {exc}") from None
    if not isinstance(data, dict):
        raise MalformedPayload("<payload>", f"expected a map, got {type(data).__name__}")
    return data


def _check_version(data: dict[str, Any]) -> None:
    if "v" not in data:
        raise MissingField("v", "protocol version missing")
    v = data["v"]
    if (
        not isinstance(v, (list, tuple))
        or len(v) != 2
        or not all(isinstance(x, int) and not isinstance(x, bool) for x in v)
    ):
        raise WrongType("v", f"expected [major, minor] integers, got {v!r}")
    if v[0] != PROTOCOL_VERSION[0]:
        raise UnsupportedVersion(
            "v", f"protocol major {v[0]} is not supported (this side speaks {PROTOCOL_VERSION[0]})"
        )


def _build(cls: type[M], data: dict[str, Any]) -> M:
    kwargs: dict[str, Any] = {}
    for name, wt, required in wire_fields(cls):
        if name not in data:
            if required:
                raise MissingField(name, f"required by {cls.TYPE}")
            continue
        kwargs[name] = wt.check(name, data[name])
    return cls(**kwargs)


def decode(payload: bytes | bytearray | memoryview, cls: type[M]) -> M:
    """Decode ``payload`` as a ``cls`` message, validating every field."""
    data = _unpack(payload)
    _check_version(data)
    t = data.get("type")
    if t != cls.TYPE:
        raise WrongMessageType("type", f"expected {cls.TYPE!r}, got {t!r}")
    return _build(cls, data)


def decode_any(payload: bytes | bytearray | memoryview) -> Message:
    """Decode a payload of any known message type (for recorders and tools)."""
    data = _unpack(payload)
    _check_version(data)
    t = data.get("type")
    cls = MESSAGE_TYPES.get(t) if isinstance(t, str) else None
    if cls is None:
        raise WrongMessageType("type", f"unknown message type {t!r}")
    return _build(cls, data)


# Re-exported so ``except protocol.codec.DecodeError`` reads naturally.
DecodeError = DecodeError
