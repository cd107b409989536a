"""Round trips and every validation path of the wire codec."""

from __future__ import annotations

import dataclasses
import math

import msgpack
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import protocol
from protocol import (
    MESSAGE_TYPES,
    PROTOCOL_VERSION,
    DecodeError,
    MalformedPayload,
    MissingField,
    NonFiniteValue,
    OutOfRange,
    UnsupportedVersion,
    WrongLength,
    WrongMessageType,
    WrongType,
    decode,
    decode_any,
    encode,
)
from protocol.codec import _encode_reference, wire_fields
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

finite = st.floats(allow_nan=False, allow_infinity=False, width=64)


def strategy_for(wt: WireType) -> st.SearchStrategy:
    if isinstance(wt, Int):
        return st.integers(max(wt.lo, -(2**63)), min(wt.hi, 2**63 - 1))
    if isinstance(wt, Float):
        return st.floats(
            min_value=wt.lo if math.isfinite(wt.lo) else None,
            max_value=wt.hi if math.isfinite(wt.hi) else None,
            allow_nan=False,
            allow_infinity=False,
        )
    if isinstance(wt, Bool):
        return st.booleans()
    if isinstance(wt, Enum):
        return st.sampled_from(wt.values)
    if isinstance(wt, Str):
        return st.text(max_size=min(wt.max_len, 40))
    if isinstance(wt, Vec):
        if wt.n is not None:
            return st.tuples(*[finite] * wt.n)
        groups = st.lists(st.tuples(*[finite] * wt.multiple), min_size=max(wt.min_n, 0),
                          max_size=8 // wt.multiple + 1)
        return groups.map(lambda xs: tuple(v for x in xs for v in x))
    if isinstance(wt, BoolVec):
        return st.lists(st.booleans(), max_size=8).map(tuple)
    if isinstance(wt, StrVec):
        return st.lists(st.text(max_size=10), max_size=4).map(tuple)
    if isinstance(wt, IntMap):
        return st.dictionaries(st.text(max_size=10), st.integers(-(2**63), 2**63 - 1), max_size=4)
    if isinstance(wt, FloatMap):
        return st.dictionaries(st.text(max_size=10), finite, max_size=4)
    raise AssertionError(f"no strategy for {wt}")


def message_strategy(cls: type[protocol.Message]) -> st.SearchStrategy:
    return st.builds(cls, **{name: strategy_for(wt) for name, wt, _ in wire_fields(cls)})


@pytest.mark.parametrize("cls", list(MESSAGE_TYPES.values()), ids=list(MESSAGE_TYPES))
def test_round_trip_every_type(cls: type[protocol.Message]) -> None:
    @settings(max_examples=60, deadline=None)
    @given(message_strategy(cls))
    def check(msg: protocol.Message) -> None:
        data = encode(msg)
        assert data == _encode_reference(msg)  # the fast path writes the same bytes
        assert decode(data, cls) == msg
        assert decode_any(data) == msg

    check()


def test_encode_converts_as_the_wire_types_say() -> None:
    """ints and numpy floats in float fields go out as floats, on both paths."""
    import numpy as np

    msg = protocol.WrenchSample(seq=1, stamp_ns=2, source="s", sample_ns=1,
                                force_N=(1, np.float64(2.5), -0.0),  # type: ignore[arg-type]
                                torque_Nm=(0.0, 0.0, 0.0))
    data = encode(msg)
    assert data == _encode_reference(msg)
    assert [type(x) for x in msgpack.unpackb(data)["force_N"]] == [float, float, float]


def sample() -> protocol.WrenchSample:
    return protocol.WrenchSample(
        seq=3,
        stamp_ns=51_000_000,
        source="ft_sensor",
        sample_ns=50_000_000,
        force_N=(0.1, -0.2, -10.0),
        torque_Nm=(0.0, 0.01, 0.0),
    )


def raw(msg: protocol.Message) -> dict:
    return msgpack.unpackb(encode(msg), raw=False)


def pack(d: dict) -> bytes:
    return msgpack.packb(d, use_bin_type=True)


def test_wire_layout_is_a_map_with_version_and_type() -> None:
    d = raw(sample())
    assert d["v"] == list(PROTOCOL_VERSION)
    assert d["type"] == "wrench"
    assert list(d)[:2] == ["v", "type"]
    assert d["force_N"] == [0.1, -0.2, -10.0]


@pytest.mark.parametrize(
    "payload",
    [b"", b"\xc1", b"\x93\x01\x02\x03", b"\xa3abc", pack(sample().__dict__)[:7], b"\x00" * 10],
)
def test_garbage_is_malformed(payload: bytes) -> None:
    with pytest.raises(MalformedPayload):
        decode(payload, protocol.WrenchSample)


def test_truncated_real_message_is_malformed() -> None:
    data = encode(sample())
    for cut in range(len(data)):
        with pytest.raises(DecodeError):
            decode(data[:cut], protocol.WrenchSample)


def test_non_bytes_payload() -> None:
    with pytest.raises(MalformedPayload):
        decode("text", protocol.WrenchSample)  # type: ignore[arg-type]


def test_huge_payload_rejected_before_unpacking() -> None:
    with pytest.raises(MalformedPayload, match="exceeds"):
        decode(b"\x00" * (protocol.MAX_PAYLOAD_BYTES + 1), protocol.WrenchSample)


def test_missing_field_named() -> None:
    d = raw(sample())
    del d["force_N"]
    with pytest.raises(MissingField) as e:
        decode(pack(d), protocol.WrenchSample)
    assert e.value.field == "force_N"


def test_missing_optional_field_takes_default() -> None:
    d = raw(sample())
    del d["saturated"]
    assert decode(pack(d), protocol.WrenchSample).saturated is False


@pytest.mark.parametrize(
    ("field", "value", "exc"),
    [
        ("seq", "3", WrongType),
        ("seq", 1.5, WrongType),
        ("seq", True, WrongType),
        ("seq", -1, OutOfRange),
        ("stamp_ns", 2**64 - 1, OutOfRange),
        ("force_N", [1.0, 2.0], WrongLength),
        ("force_N", [1.0, 2.0, 3.0, 4.0], WrongLength),
        ("force_N", "abc", WrongType),
        ("force_N", [1.0, "x", 3.0], WrongType),
        ("force_N", [1.0, float("nan"), 3.0], NonFiniteValue),
        ("torque_Nm", [float("inf"), 0.0, 0.0], NonFiniteValue),
        ("saturated", 1, WrongType),
        ("source", 5, WrongType),
        ("source", "x" * 65, OutOfRange),
    ],
)
def test_bad_field_raises_specific_error_naming_it(field: str, value: object, exc: type) -> None:
    d = raw(sample())
    d[field] = value
    with pytest.raises(exc) as e:
        decode(pack(d), protocol.WrenchSample)
    assert e.value.field.split("[")[0] == field


def test_nan_in_command_twist() -> None:
    cmd = protocol.VelocityCommand(
        seq=0, stamp_ns=0, source="c", twist=(0.0,) * 6, accel_m_s2=1.0, watchdog_ns=10**8
    )
    d = raw(cmd)
    d["twist"][2] = float("nan")
    with pytest.raises(NonFiniteValue) as e:
        decode(pack(d), protocol.VelocityCommand)
    assert e.value.field == "twist[2]"


def test_enum_field_checked() -> None:
    st_msg = protocol.RobotState(
        seq=0,
        stamp_ns=0,
        source="r",
        measured_ns=0,
        mode="running",
        q_rad=(0.0,),
        qdot_rad_s=(0.0,),
        tool_position_m=(0.0,) * 3,
        tool_orientation_xyzw=(0, 0, 0, 1.0),
        tool_twist=(0.0,) * 6,
        commanded_twist=(0.0,) * 6,
    )
    d = raw(st_msg)
    d["mode"] = "flying"
    with pytest.raises(OutOfRange) as e:
        decode(pack(d), protocol.RobotState)
    assert e.value.field == "mode"


@pytest.mark.parametrize("v", [[2, 0], [0, 9]])
def test_unknown_major_version(v: list[int]) -> None:
    d = raw(sample())
    d["v"] = v
    with pytest.raises(UnsupportedVersion):
        decode(pack(d), protocol.WrenchSample)


def test_newer_minor_with_extra_field_accepted() -> None:
    d = raw(sample())
    d["v"] = [PROTOCOL_VERSION[0], PROTOCOL_VERSION[1] + 3]
    d["future_field"] = 42
    assert decode(pack(d), protocol.WrenchSample) == sample()


@pytest.mark.parametrize("v", [None, "1.0", [1], [1, "0"], [True, 0]])
def test_bad_version_field(v: object) -> None:
    d = raw(sample())
    if v is None:
        del d["v"]
        exc: type = MissingField
    else:
        d["v"] = v
        exc = WrongType
    with pytest.raises(exc) as e:
        decode(pack(d), protocol.WrenchSample)
    assert e.value.field == "v"


def test_wrong_message_type_on_key() -> None:
    with pytest.raises(WrongMessageType):
        decode(encode(sample()), protocol.VelocityCommand)
    d = raw(sample())
    d["type"] = "nonsense"
    with pytest.raises(WrongMessageType):
        decode_any(pack(d))


def test_map_fields_validated() -> None:
    ev = protocol.Event(seq=0, stamp_ns=0, source="x", kind="k", severity="info")
    d = raw(ev)
    d["values"] = {"a": "b"}
    with pytest.raises(WrongType) as e:
        decode(pack(d), protocol.Event)
    assert e.value.field == "values.a"
    d["values"] = {1: 2.0}
    with pytest.raises(WrongType):
        decode(pack(d), protocol.Event)


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=200))
def test_random_bytes_only_raise_decode_error(payload: bytes) -> None:
    for cls in MESSAGE_TYPES.values():
        try:
            decode(payload, cls)
        except DecodeError:
            pass


@settings(max_examples=300, deadline=None)
@given(
    st.dictionaries(
        st.sampled_from(
            [f.name for f in dataclasses.fields(protocol.VelocityCommand)] + ["v", "type"]
        ),
        st.one_of(
            st.none(),
            st.integers(-(2**63), 2**64 - 1),
            finite,
            st.text(max_size=5),
            st.lists(finite, max_size=7),
        ),
    )
)
def test_adversarial_maps_only_raise_decode_error(d: dict) -> None:
    try:
        decode(pack(d), protocol.VelocityCommand)
    except DecodeError:
        pass
