"""Seeded generator of malformed and adversarial payloads, from real encoded messages.

Used by ``tests/robustness/`` against running services; reusable for any key.
Every payload is derived from a *valid* encoded message of the key's type (so
the fuzz stays close to what a receiver really parses: mostly-right maps with
one thing wrong), with one of these mutations:

``truncate``, ``bitflip``, ``garbage`` (random bytes), ``not_a_map``,
``missing_field``, ``wrong_type`` (a field replaced by a value of another wire
type), ``non_finite`` (NaN / ±inf in a float or vector), ``wrong_length``,
``out_of_range`` (ints/floats beyond their wire range), ``wrong_version``
(another major), ``wrong_message`` (a valid message of another type on this
key, or a wrong ``type`` string), ``huge`` (beyond the 1 MiB payload cap),
``deep`` (deeply nested arrays).

:func:`invalid_payloads` keeps only payloads that the protocol decoder rejects
for the key's class (checked here, so a test can demand that every one is
counted), and says for each whether :func:`protocol.decode_any` (what a
recorder runs) rejects it too. :func:`rejected_commands` makes well-formed
``VelocityCommand`` payloads that a robot server must reject itself (over the
speed hard cap, stamped in the future).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import msgpack
import numpy as np

from protocol import DecodeError, Message, decode, decode_any

__all__ = ["MUTATIONS", "FuzzPayload", "invalid_payloads", "mutate", "rejected_commands"]

_HUGE_BYTES = (1 << 20) + 4096


@dataclass(frozen=True)
class FuzzPayload:
    """One payload to publish: how it was made, its bytes, and who must reject it.

    any_invalid: :func:`protocol.decode_any` rejects it too (a recorder counts it
    as invalid); otherwise it is a valid message of some other type (recorded).
    """

    kind: str
    data: bytes
    any_invalid: bool


def _pack(obj: Any) -> bytes:
    return msgpack.packb(obj, use_bin_type=True)


def _unpack(valid: bytes) -> dict[str, Any]:
    d = msgpack.unpackb(valid, raw=False)
    assert isinstance(d, dict)
    return d


def _field_names(d: dict[str, Any]) -> list[str]:
    return [k for k in d if k not in ("v", "type")]


def _wrong_value(rng: np.random.Generator, current: Any) -> Any:
    """A value of another wire type than ``current``."""
    choices: list[Any] = ["x", True, None, {"a": 1}, [1, "b"], b"\x00\x01", -1.5, 7]
    while True:
        c = choices[int(rng.integers(len(choices)))]
        if type(c) is not type(current):
            return c


def _m_truncate(valid: bytes, rng: np.random.Generator, others: Sequence[bytes]) -> bytes:
    return valid[: int(rng.integers(0, len(valid)))]


def _m_bitflip(valid: bytes, rng: np.random.Generator, others: Sequence[bytes]) -> bytes:
    b = bytearray(valid)
    for _ in range(int(rng.integers(1, 6))):
        i = int(rng.integers(len(b)))
        b[i] ^= 1 << int(rng.integers(8))
    return bytes(b)


def _m_garbage(valid: bytes, rng: np.random.Generator, others: Sequence[bytes]) -> bytes:
    return rng.bytes(int(rng.integers(0, 300)))


def _m_not_a_map(valid: bytes, rng: np.random.Generator, others: Sequence[bytes]) -> bytes:
    vals: list[Any] = [list(_unpack(valid).values()), 42, "command", None, True, 3.5, b"raw"]
    return _pack(vals[int(rng.integers(len(vals)))])


def _m_missing(valid: bytes, rng: np.random.Generator, others: Sequence[bytes]) -> bytes:
    d = _unpack(valid)
    names = ["v", "type", *_field_names(d)]
    del d[names[int(rng.integers(len(names)))]]
    return _pack(d)


def _m_wrong_type(valid: bytes, rng: np.random.Generator, others: Sequence[bytes]) -> bytes:
    d = _unpack(valid)
    names = _field_names(d)
    k = names[int(rng.integers(len(names)))]
    d[k] = _wrong_value(rng, d[k])
    return _pack(d)


def _float_slots(d: dict[str, Any]) -> list[tuple[str, int | None]]:
    slots: list[tuple[str, int | None]] = []
    for k in _field_names(d):
        v = d[k]
        if isinstance(v, float):
            slots.append((k, None))
        elif isinstance(v, list) and v and all(isinstance(x, float) for x in v):
            slots += [(k, i) for i in range(len(v))]
    return slots


def _m_non_finite(valid: bytes, rng: np.random.Generator, others: Sequence[bytes]) -> bytes:
    d = _unpack(valid)
    slots = _float_slots(d)
    bad = [math.nan, math.inf, -math.inf][int(rng.integers(3))]
    if not slots:
        return _pack({**d, "v": [1, 0], "type": d.get("type"), "seq": bad})
    k, i = slots[int(rng.integers(len(slots)))]
    if i is None:
        d[k] = bad
    else:
        d[k][i] = bad
    return _pack(d)


def _m_wrong_length(valid: bytes, rng: np.random.Generator, others: Sequence[bytes]) -> bytes:
    d = _unpack(valid)
    vecs = [k for k in _field_names(d) if isinstance(d[k], list) and d[k]
            and all(isinstance(x, float) for x in d[k])]
    if not vecs:
        return _m_wrong_type(valid, rng, others)
    k = vecs[int(rng.integers(len(vecs)))]
    n = len(d[k])
    new_n = [0, n - 1, n + 1, 65, 1000][int(rng.integers(5))]
    d[k] = [0.0] * new_n
    return _pack(d)


def _m_out_of_range(valid: bytes, rng: np.random.Generator, others: Sequence[bytes]) -> bytes:
    d = _unpack(valid)
    ints = [k for k in _field_names(d) if isinstance(d[k], int) and not isinstance(d[k], bool)]
    floats = [k for k in _field_names(d) if isinstance(d[k], float)]
    keys = ints + floats
    k = keys[int(rng.integers(len(keys)))]
    if k in ints:
        d[k] = [-(2**63), -1, 2**64 - 1, 2**63][int(rng.integers(4))]
    else:
        d[k] = [-1e300, 1e300, -1.0][int(rng.integers(3))]
    return _pack(d)


def _m_wrong_version(valid: bytes, rng: np.random.Generator, others: Sequence[bytes]) -> bytes:
    d = _unpack(valid)
    d["v"] = [[2, 0], [0, 9], [255, 255], "1.0", [1], [1, 0, 0], [True, False]][
        int(rng.integers(7))]
    return _pack(d)


def _m_wrong_message(valid: bytes, rng: np.random.Generator, others: Sequence[bytes]) -> bytes:
    if others and rng.random() < 0.5:
        return others[int(rng.integers(len(others)))]
    d = _unpack(valid)
    d["type"] = ["", "wrench2", "COMMAND", 5, None, "ground_truth ", "event"][
        int(rng.integers(7))]
    return _pack(d)


def _m_huge(valid: bytes, rng: np.random.Generator, others: Sequence[bytes]) -> bytes:
    d = _unpack(valid)
    d["padding"] = "x" * _HUGE_BYTES  # unknown fields are ignored, but not beyond the cap
    return _pack(d)


def _m_deep(valid: bytes, rng: np.random.Generator, others: Sequence[bytes]) -> bytes:
    depth = int(rng.integers(1000, 200_000))
    return b"\x81\xa1v" + b"\x91" * depth + b"\x00"


Mutation = Callable[[bytes, np.random.Generator, Sequence[bytes]], bytes]

#: name -> (mutation, relative weight). Huge payloads are rare: each is > 1 MiB.
MUTATIONS: dict[str, tuple[Mutation, float]] = {
    "truncate": (_m_truncate, 10.0),
    "bitflip": (_m_bitflip, 10.0),
    "garbage": (_m_garbage, 6.0),
    "not_a_map": (_m_not_a_map, 4.0),
    "missing_field": (_m_missing, 10.0),
    "wrong_type": (_m_wrong_type, 12.0),
    "non_finite": (_m_non_finite, 12.0),
    "wrong_length": (_m_wrong_length, 8.0),
    "out_of_range": (_m_out_of_range, 8.0),
    "wrong_version": (_m_wrong_version, 6.0),
    "wrong_message": (_m_wrong_message, 8.0),
    "huge": (_m_huge, 0.05),
    "deep": (_m_deep, 1.0),
}


def mutate(valid: bytes, rng: np.random.Generator,
           others: Sequence[bytes] = ()) -> tuple[str, bytes]:
    """One mutation of ``valid`` (``others``: valid payloads of other message types)."""
    names = list(MUTATIONS)
    w = np.array([MUTATIONS[n][1] for n in names])
    name = names[int(rng.choice(len(names), p=w / w.sum()))]
    return name, MUTATIONS[name][0](valid, rng, others)


def _decode_rejects(fn: Callable[[bytes], Message], data: bytes) -> bool:
    try:
        fn(data)
    except DecodeError:
        return True
    return False  # any other exception propagates: a decoder bug


def invalid_payloads(valid: Sequence[bytes], cls: type[Message], n: int, seed: int,
                     others: Sequence[bytes] = ()) -> list[FuzzPayload]:
    """``n`` payloads that ``decode(payload, cls)`` rejects, derived from ``valid``.

    Deterministic for a seed. Mutations that happen to yield a valid message (a
    bit flip in a float's mantissa, a minor version bump) are dropped and
    replaced, so every returned payload must be counted by a receiver.
    Bounded: gives up (AssertionError) after ``50 * n`` attempts.
    """
    rng = np.random.default_rng(seed)
    out: list[FuzzPayload] = []
    for _ in range(50 * n):
        if len(out) == n:
            return out
        base = valid[int(rng.integers(len(valid)))]
        kind, data = mutate(base, rng, others)
        if _decode_rejects(lambda b: decode(b, cls), data):
            out.append(FuzzPayload(kind, data, _decode_rejects(decode_any, data)))
    assert len(out) == n, f"only {len(out)} of {n} invalid payloads in {50 * n} attempts"
    return out


def rejected_commands(valid_command: bytes, n: int, seed: int, *, max_speed_m_s: float,
                      reject_factor: float, seq_base: int = 10**12) -> list[FuzzPayload]:
    """Well-formed VelocityCommand payloads a robot server must reject itself.

    Over the hard speed cap (``reject_factor * max_speed_m_s``, linear), or
    stamped far in the future; each with a huge distinctive ``seq`` so that, if
    one were ever applied, the robot state's ``last_command_seq`` would show it.
    """
    rng = np.random.default_rng(seed)
    base = _unpack(valid_command)
    out: list[FuzzPayload] = []
    for i in range(n):
        d = dict(base)
        d["seq"] = seq_base + i
        d["source"] = "fuzz"
        if rng.random() < 0.5:
            direction = rng.normal(size=3)
            direction /= np.linalg.norm(direction)
            speed = reject_factor * max_speed_m_s * float(rng.uniform(1.05, 20.0))
            d["twist"] = [*(float(x) for x in speed * direction), 0.0, 0.0, 0.0]
            kind = "over_limit"
        else:
            d["stamp_ns"] = int(rng.integers(10**15, 10**18))
            d["twist"] = [float(x) for x in rng.uniform(-0.1, 0.1, size=6)]
            kind = "future"
        out.append(FuzzPayload(kind, _pack(d), False))
    return out
