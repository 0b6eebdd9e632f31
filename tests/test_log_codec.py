"""The channel codec on its own (:mod:`offboard.log.codec`): a declaration gives a ros1msg schema that documents
every field, an encoder in the ROS 1 wire format and a decoder that hands the values back bit for bit.

The wire format is checked against ``struct`` layouts written out here and against an independent ROS 1
implementation (mcap-ros1-support's genpy, fed only the schema text), both ways.
"""

from __future__ import annotations

import io
import math
import struct
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from mcap.records import Schema
from mcap_ros1.decoder import DecoderFactory as Ros1Decoders

from offboard.log.codec import MESSAGE_ENCODING, SCHEMA_ENCODING, Channel, Field, Kind
from offboard.log.recorder import _MALFORMED


@dataclass(frozen=True)
class Built:
    t_ns: int
    values: tuple


def _build(t_ns: int, *values: Any) -> Built:
    return Built(t_ns, values)


def _flip(v: tuple[float, float, float]) -> tuple[float, float, float]:
    return (v[2], v[1], v[0])


EVERY_KIND = Channel(
    "/test/every_kind",
    "test/EveryKind",
    "One field of each kind, variable-length ones between fixed ones",
    (
        Field("scalar", Kind.SCALAR, "m", "A float64"),
        Field("name", Kind.STRING, "", "A string in the middle"),
        Field("vec", Kind.VEC3, "m/s", "A vector"),
        Field("q", Kind.QUAT, "", "A quaternion, w first"),
        Field("blob", Kind.BYTES, "", "Bytes in the middle"),
        Field("R", Kind.MAT3, "", "A matrix, row-major"),
        Field("angles", Kind.EULER, "rad", "Euler angles"),
        Field("flag", Kind.BOOL, "", "A bool"),
        Field("u8", Kind.UINT8, "", "A uint8"),
        Field("u16", Kind.UINT16, "", "A uint16"),
        Field("u32", Kind.UINT32, "", "A uint32"),
        Field("i32", Kind.INT32, "", "An int32"),
        Field("flipped", Kind.VEC3, "m/s", "The vector reversed (derived)", "vec", _flip),
        Field("blob_size", Kind.UINT32, "B", "Length of blob (derived)", "blob", len),
        Field("label", Kind.STRING, "", "The name upper-cased (derived)", "name", str.upper),
        Field("last", Kind.SCALAR, "s", "A float64 after everything"),
    ),
    _build,
)

floats = st.floats(allow_nan=True, allow_infinity=True, width=64)
vec3 = st.tuples(floats, floats, floats)
texts = st.text(alphabet=st.characters(exclude_categories=("Cs",)), max_size=40)  # surrogates are not UTF-8
blobs = st.binary(max_size=64)
every_kind_values = st.tuples(
    floats,
    texts,
    vec3,
    st.tuples(floats, floats, floats, floats),
    blobs,
    st.tuples(vec3, vec3, vec3),
    vec3,
    st.booleans(),
    st.integers(0, 2**8 - 1),
    st.integers(0, 2**16 - 1),
    st.integers(0, 2**32 - 1),
    st.integers(-(2**31), 2**31 - 1),
    floats,
)


def _bits(value: Any) -> Any:
    """A value with its floats as their bit patterns, so NaN == NaN and -0.0 != 0.0."""
    if isinstance(value, float):
        return struct.pack("<d", value)
    if isinstance(value, tuple):
        return tuple(_bits(v) for v in value)
    return value


def _ros1_layout(values: tuple) -> bytes:
    """The ROS 1 wire format of EVERY_KIND, written out by hand: little endian, packed, length-prefixed."""
    scalar, name, vec, q, blob, R, angles, flag, u8, u16, u32, i32, last = values
    n, label = name.encode(), name.upper().encode()
    return b"".join((
        struct.pack("<d", scalar),
        struct.pack("<I", len(n)), n,
        struct.pack("<3d4d", *vec, *q),
        struct.pack("<I", len(blob)), blob,
        struct.pack("<9d3d?BHIi3dI", *R[0], *R[1], *R[2], *angles, flag, u8, u16, u32, i32, *_flip(vec), len(blob)),
        struct.pack("<I", len(label)), label,
        struct.pack("<d", last),
    ))  # fmt: skip


def _independent(channel: Channel) -> Callable[[bytes], Any]:
    """mcap-ros1-support's decoder, built from the schema text alone."""
    decode = Ros1Decoders().decoder_for(
        MESSAGE_ENCODING,
        Schema(id=1, name=channel.schema_name, encoding=SCHEMA_ENCODING, data=channel.schema_text.encode()),
    )
    assert decode is not None
    return decode


# --- round trips -----------------------------------------------------------------------------------------------------


@settings(max_examples=300, deadline=None)
@given(values=every_kind_values)
def test_every_kind_round_trips_bit_for_bit(values: tuple) -> None:
    data = EVERY_KIND.encode(*values)
    assert _bits(EVERY_KIND.decode(data)) == _bits(values)
    record = EVERY_KIND.record(1234, data)
    assert record.t_ns == 1234 and _bits(record.values) == _bits(values)
    assert isinstance(EVERY_KIND.decode(data)[4], bytes)


@settings(max_examples=200, deadline=None)
@given(values=every_kind_values)
def test_the_encoding_is_the_ros1_wire_format(values: tuple) -> None:
    assert EVERY_KIND.encode(*values) == _ros1_layout(values)


EVERY_KIND_DECODE = _independent(EVERY_KIND)


@settings(max_examples=200, deadline=None)
@given(values=every_kind_values)
def test_an_independent_ros1_decoder_reads_the_same_values_and_writes_the_same_bytes(values: tuple) -> None:
    data = EVERY_KIND.encode(*values)
    m = EVERY_KIND_DECODE(data)
    name, vec, blob = values[1], values[2], values[4]
    got = (
        m.scalar, m.name, (m.vec.x, m.vec.y, m.vec.z), (m.q.w, m.q.x, m.q.y, m.q.z), bytes(m.blob),
        (tuple(m.R[0:3]), tuple(m.R[3:6]), tuple(m.R[6:9])), (m.angles.roll, m.angles.pitch, m.angles.yaw),
        bool(m.flag), m.u8, m.u16, m.u32, m.i32, m.last,
    )  # fmt: skip
    assert _bits(got) == _bits(values)
    assert _bits((m.flipped.x, m.flipped.y, m.flipped.z)) == _bits(_flip(vec))
    assert (m.blob_size, m.label) == (len(blob), name.upper())
    out = io.BytesIO()
    m.serialize(out)
    assert out.getvalue() == data


@pytest.mark.parametrize(
    ("kind", "value", "layout"),
    [
        (Kind.SCALAR, -0.0, struct.pack("<d", -0.0)),
        (Kind.VEC3, (1.0, math.nan, -math.inf), struct.pack("<3d", 1.0, math.nan, -math.inf)),
        (Kind.QUAT, (1.0, 0.0, 0.0, 0.0), struct.pack("<4d", 1.0, 0.0, 0.0, 0.0)),
        (Kind.MAT3, ((1.0, 2.0, 3.0), (4.0, 5.0, 6.0), (7.0, 8.0, 9.0)), struct.pack("<9d", *range(1, 10))),
        (Kind.EULER, (0.1, 0.2, 0.3), struct.pack("<3d", 0.1, 0.2, 0.3)),
        (Kind.BOOL, True, b"\x01"),
        (Kind.UINT8, 255, b"\xff"),
        (Kind.UINT16, 65535, b"\xff\xff"),
        (Kind.UINT32, 2**32 - 1, b"\xff\xff\xff\xff"),
        (Kind.INT32, -1, b"\xff\xff\xff\xff"),
        (Kind.STRING, "", b"\x00\x00\x00\x00"),
        (Kind.STRING, "héllo", b"\x06\x00\x00\x00h\xc3\xa9llo"),
        (Kind.BYTES, b"", b"\x00\x00\x00\x00"),
        (Kind.BYTES, b"\x00\xff", b"\x02\x00\x00\x00\x00\xff"),
    ],
    ids=lambda x: x.name if isinstance(x, Kind) else None,
)
def test_a_single_field_of_each_kind(kind: Kind, value: Any, layout: bytes) -> None:
    channel = Channel("/one", "test/One", "One field", (Field("value", kind, "", "The value"),))
    data = channel.encode(value)
    assert data == layout
    assert _bits(channel.decode(data)) == (_bits(value),)
    m = _independent(channel)(data)
    assert _bits(m.value if kind.size <= 1 else _independent_value(kind, m.value)) == _bits(value)


def _independent_value(kind: Kind, v: Any) -> Any:
    if kind is Kind.QUAT:
        return (v.w, v.x, v.y, v.z)
    if kind is Kind.EULER:
        return (v.roll, v.pitch, v.yaw)
    if kind is Kind.MAT3:
        return (tuple(v[0:3]), tuple(v[3:6]), tuple(v[6:9]))
    return (v.x, v.y, v.z)


def test_strings_and_bytes_back_to_back_and_at_both_ends() -> None:
    channel = Channel(
        "/var",
        "test/Var",
        "Only variable-length fields, then a number",
        (
            Field("a", Kind.STRING, "", "first"),
            Field("b", Kind.BYTES, "", "second"),
            Field("c", Kind.STRING, "", "third"),
            Field("n", Kind.UINT8, "", "a number"),
            Field("d", Kind.BYTES, "", "last"),
        ),
    )
    values = ("x" * 300, bytes(range(256)), "", 7, b"\x00" * 3)
    data = channel.encode(*values)
    assert len(data) == 4 + 300 + 4 + 256 + 4 + 0 + 1 + 4 + 3
    assert channel.decode(data) == values
    assert channel.decode(memoryview(data)) == values  # as the reader may hand it over
    assert channel.decode(data + b"trailing") == values


def test_derived_fields_are_written_and_not_read_back() -> None:
    calls = []

    def norm(v: tuple[float, float, float]) -> float:
        calls.append(v)
        return math.sqrt(sum(x * x for x in v))

    channel = Channel(
        "/d",
        "test/Derived",
        "A vector and its norm",
        (Field("v", Kind.VEC3, "m", "vector"), Field("norm", Kind.SCALAR, "m", "its norm", "v", norm)),
        _build,
    )
    assert [f.name for f in channel.inputs] == ["v"]
    data = channel.encode((3.0, 4.0, 0.0))
    assert calls == [(3.0, 4.0, 0.0)]
    assert data == struct.pack("<4d", 3.0, 4.0, 0.0, 5.0)
    assert channel.decode(data) == ((3.0, 4.0, 0.0),)
    assert channel.record(9, data) == Built(9, ((3.0, 4.0, 0.0),))
    assert calls == [(3.0, 4.0, 0.0)]  # decoding never derives
    with pytest.raises(TypeError):
        channel.encode((3.0, 4.0, 0.0), 5.0)  # a derived field is not an input


# --- the schema text -------------------------------------------------------------------------------------------------


def test_the_schema_text_lists_every_field_with_its_unit_and_description() -> None:
    lines = EVERY_KIND.schema_text.splitlines()
    assert lines[0] == "# One field of each kind, variable-length ones between fixed ones"
    body = lines[1 : 1 + len(EVERY_KIND.fields)]
    for line, f in zip(body, EVERY_KIND.fields, strict=True):
        note = f"{f.description} [{f.unit}]" if f.unit else f.description
        assert line == f"{f.kind.ros_type} {f.name}  # {note}"
    assert "float64 scalar  # A float64 [m]" in lines
    assert "uint8[] blob  # Bytes in the middle" in lines
    assert "float64[9] R  # A matrix, row-major" in lines
    assert EVERY_KIND.schema_text.endswith("\n")


def test_nested_types_appear_once_each_and_only_when_used() -> None:
    text = EVERY_KIND.schema_text
    sections = text.split("=" * 80 + "\n")
    assert len(sections) == 4  # the message, then Vec3, Quaternion, Euler
    headers = [s.splitlines()[0] for s in sections[1:]]
    assert sorted(headers) == ["MSG: offboard/Euler", "MSG: offboard/Quaternion", "MSG: offboard/Vec3"]
    assert text.count("MSG: offboard/Vec3") == 1  # two VEC3 fields, one definition
    quat = next(s for s in sections if s.startswith("MSG: offboard/Quaternion"))
    assert [x for x in quat.splitlines() if not x.startswith("#")][1:] == [
        "float64 w",
        "float64 x",
        "float64 y",
        "float64 z",
    ]
    euler = next(s for s in sections if s.startswith("MSG: offboard/Euler"))
    assert [x for x in euler.splitlines() if not x.startswith("#")][1:] == [
        "float64 roll",
        "float64 pitch",
        "float64 yaw",
    ]
    plain = Channel("/p", "test/Plain", "Plain", (Field("a", Kind.SCALAR, "", ""), Field("b", Kind.MAT3, "", "")))
    assert plain.schema_text == "# Plain\nfloat64 a\nfloat64[9] b\n"  # no comment without a note, no MSG sections


# --- declarations that are refused, records ---------------------------------------------------------------------------


def test_a_repeated_field_name_is_refused() -> None:
    with pytest.raises(ValueError, match=r"test/Dup: a field name repeats"):
        Channel("/dup", "test/Dup", "", (Field("a", Kind.SCALAR, "", ""), Field("a", Kind.VEC3, "", "")))
    with pytest.raises(ValueError, match="repeats"):  # a derived field counts too
        Channel("/dup", "test/Dup", "", (Field("a", Kind.SCALAR, "", ""), Field("a", Kind.SCALAR, "", "", "a", abs)))


def test_a_field_derived_from_an_unknown_field_or_without_a_function_is_refused() -> None:
    with pytest.raises(ValueError, match=r"test/Bad\.b: derived from an unknown field"):
        Channel("/bad", "test/Bad", "", (Field("a", Kind.SCALAR, "", ""), Field("b", Kind.SCALAR, "", "", "c", abs)))
    with pytest.raises(ValueError, match="unknown field"):
        Channel("/bad", "test/Bad", "", (Field("a", Kind.SCALAR, "", ""), Field("b", Kind.SCALAR, "", "", "a")))


def test_a_channel_without_a_record_type_says_so() -> None:
    channel = Channel("/plain", "test/Plain", "", (Field("a", Kind.SCALAR, "", ""),))
    with pytest.raises(TypeError, match="/plain has no typed record"):
        channel.record(0, channel.encode(1.0))
    assert repr(channel) == "Channel('/plain', 'test/Plain')"


@pytest.mark.parametrize(
    "values",
    [
        (1.0, "n", (1.0, 2.0), (1.0, 0.0, 0.0, 0.0), b"", ((0.0,) * 3,) * 3, (0.0,) * 3, True, 0, 0, 0, 0, 0.0),
        (1.0, "n", (1.0, 2.0, 3.0), (1.0, 0.0, 0.0, 0.0), b"", ((0.0,) * 3,) * 3, (0.0,) * 3, True, 256, 0, 0, 0, 0.0),
        ("x", "n", (1.0, 2.0, 3.0), (1.0, 0.0, 0.0, 0.0), b"", ((0.0,) * 3,) * 3, (0.0,) * 3, True, 0, 0, 0, 0, 0.0),
        (1.0, None, (1.0, 2.0, 3.0), (1.0, 0.0, 0.0, 0.0), b"", ((0.0,) * 3,) * 3, (0.0,) * 3, True, 0, 0, 0, 0, 0.0),
        (1.0, "\ud800", (1.0, 2.0, 3.0), (1.0, 0.0, 0.0, 0.0), b"", ((0.0,) * 3,) * 3, (0.0,) * 3, 1, 0, 0, 0, 0, 0.0),
        # Errors that cancel out in the count of a run's values must not shift the fields: each one is refused.
        (1.0, "n", (1.0, 2.0), (1.0, 0.0, 0.0, 0.0, 0.0), b"", ((0.0,) * 3,) * 3, (0.0,) * 3, 1, 0, 0, 0, 0, 0.0),
        (
            1.0,
            "n",
            (1.0, 2.0, 3.0),
            (1.0, 0.0, 0.0, 0.0),
            b"",
            ((0.0,) * 2, (0.0,) * 4, (0.0,) * 3),
            (0.0,) * 3,
            1,
            0,
            0,
            0,
            0,
            0.0,
        ),
        (1.0, "n", (1.0, 2.0, 3.0, 4.0), (1.0, 0.0, 0.0, 0.0), b"", ((0.0,) * 3,) * 3, (0.0,) * 3, 1, 0, 0, 0, 0, 0.0),
    ],
    ids=[
        "short-vector",
        "uint8-overflow",
        "string-for-float",
        "none-for-string",
        "lone-surrogate",
        "short-vector-then-long-quaternion",
        "matrix-rows-of-2-and-4",
        "long-vector",
    ],
)
def test_a_malformed_value_raises_what_the_recorder_drops(values: tuple) -> None:
    """The recorder leaves out a record whose encoding raises one of these, a derived field's function included."""
    with pytest.raises(_MALFORMED):
        EVERY_KIND.encode(*values)


def test_a_short_message_does_not_decode() -> None:
    data = EVERY_KIND.encode(1.0, "n", (1.0, 2.0, 3.0), (1.0, 0.0, 0.0, 0.0), b"abc", ((0.0,) * 3,) * 3, (0.0,) * 3,
                             True, 1, 2, 3, 4, 5.0)  # fmt: skip
    with pytest.raises(struct.error):
        EVERY_KIND.decode(data[:-1])
