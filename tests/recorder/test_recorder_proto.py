"""The recording's protobuf encoding, checked against Google's protobuf runtime.

``proto_codec`` writes the schemas (FileDescriptorSets) and the messages with
``struct``; here the ``protobuf`` package, an independent implementation, parses
those schemas as Foxglove would, decodes every message with them and must get
every field back, and its own serialization must decode with ours.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from recorder_samples import google_class, sample_messages

import protocol
from protocol import GroundTruth, ServiceStats, WrenchSample
from protocol.codec import wire_fields
from services.recorder import proto_codec as pc


def _google_class(cls: type[protocol.Message]) -> Any:
    return google_class(pc.file_descriptor_set(cls), f"forcehil.{cls.__name__}")


def _as_python(value: Any, like: Any) -> Any:
    if isinstance(like, dict):
        return dict(value)
    if isinstance(like, tuple):
        return tuple(value)
    return value


SAMPLES = [m for _, m in sample_messages()]


def test_every_message_type_has_a_sample() -> None:
    assert {type(m) for m in SAMPLES} == set(protocol.MESSAGE_TYPES.values())


@pytest.mark.parametrize("msg", SAMPLES, ids=lambda m: m.TYPE)
def test_google_protobuf_decodes_what_we_write(msg: protocol.Message) -> None:
    g = _google_class(type(msg)).FromString(pc.message_to_proto(msg))
    names = [n for n, _, _ in wire_fields(type(msg))]
    assert [f.name for f in g.DESCRIPTOR.fields] == names  # wire order, numbered from 1
    assert [f.number for f in g.DESCRIPTOR.fields] == list(range(1, len(names) + 1))
    for name in names:
        ours = getattr(msg, name)
        assert _as_python(getattr(g, name), ours) == ours, name


@pytest.mark.parametrize("msg", SAMPLES, ids=lambda m: m.TYPE)
def test_we_decode_what_google_protobuf_writes(msg: protocol.Message) -> None:
    G = _google_class(type(msg))
    g = G.FromString(pc.message_to_proto(msg))
    # Google's writer leaves proto3 zeros out and may order map entries its own way:
    # what comes back is the message all the same.
    assert pc.message_from_proto(type(msg), g.SerializeToString()) == msg
    assert pc.message_from_proto(type(msg), pc.message_to_proto(msg), validate=True) == msg


def test_doubles_keep_their_bits() -> None:
    tiny = (5e-324, -0.0, 1e308, 0.1 + 0.2, -1.0000000000000002, 2.0 ** -1074 * 3)
    msg = dataclasses.replace(SAMPLES[0], force_N=tiny[:3], torque_Nm=tiny[3:])
    back = pc.message_from_proto(type(msg), pc.message_to_proto(msg))
    assert isinstance(back, WrenchSample)
    assert [math.copysign(1, x) for x in back.force_N] == [math.copysign(1, x) for x in tiny[:3]]
    assert back.force_N + back.torque_Nm == tiny


@given(st.dictionaries(st.text(max_size=12), st.floats(allow_nan=False, allow_infinity=False),
                       max_size=8),
       st.integers(min_value=0, max_value=2**63 - 1), st.text(max_size=20))
@settings(max_examples=60, deadline=None)
def test_maps_ints_and_strings_round_trip(values: dict[str, float], stamp: int,
                                          source: str) -> None:
    msg = ServiceStats(seq=3, stamp_ns=stamp, source=source, values=values)
    data = pc.message_to_proto(msg)
    assert pc.message_from_proto(ServiceStats, data) == msg
    g = _google_class(ServiceStats).FromString(data)
    assert (dict(g.values), g.stamp_ns, g.source) == (values, stamp, source)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_floats_are_refused(bad: float) -> None:
    truth = next(m for m in SAMPLES if isinstance(m, GroundTruth))
    for msg in (dataclasses.replace(truth, penetration_m=bad),
                dataclasses.replace(truth, q_rad=(0.0, bad, *truth.q_rad[2:]))):
        with pytest.raises(ValueError, match="out of range"):
            pc.message_to_proto(msg)


def test_unknown_fields_are_skipped_and_a_torn_message_is_an_error() -> None:
    msg = SAMPLES[0]
    data = pc.message_to_proto(msg)
    # Field 99 as a varint, a fixed64 and a length-delimited record: a newer writer.
    extra = b"\x98\x06\x05" + b"\x99\x06" + bytes(8) + b"\x9a\x06\x02ab"
    assert pc.message_from_proto(type(msg), extra + data) == msg
    # Cut inside the first field (tag and 8 bytes) and inside the last one. (A cut
    # between fields is a shorter valid message: in a file, the chunk's CRC catches it.)
    for cut in (1, 5, len(data) - 1):
        with pytest.raises(ValueError):
            pc.message_from_proto(type(msg), data[:cut])
