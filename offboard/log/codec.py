"""One declaration per log channel, and the binary schema, encoder and decoder derived from it.

A :class:`Channel` names a topic, a schema and its fields; each :class:`Field` has a :class:`Kind` (scalar, vec3,
quat, mat3, ...), a unit and a description. From that one list come

- the schema text Foxglove reads (``ros1msg``: the ROS 1 message definition language, with each field's unit and
  description as a comment, and the nested ``offboard/Vec3``, ``offboard/Quaternion``, ``offboard/Euler`` types);
- the encoder: the ROS 1 wire format (little endian, packed; strings and byte arrays prefixed with their length)
  compiled into one ``struct`` call per run of fixed-size fields, so a message costs about a microsecond;
- the decoder, which hands the fields back as the tuples the project uses (a mat3 as three rows).

ROS 1 is the binary encoding every Foxglove panel reads from MCAP, floats go through it bit for bit (NaN and
infinities included, unlike JSON), and raw bytes are stored as bytes. Quaternions keep the project's w-x-y-z order
in their own type, so a reader never meets ROS's x-y-z-w by surprise.

A field may be *derived*: computed at encoding time from another field of the same message (a quaternion and Euler
angles from a rotation matrix, so that Foxglove can plot them), written to the log and not read back.
"""

from __future__ import annotations

import enum
import struct
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

SCHEMA_ENCODING = "ros1msg"
MESSAGE_ENCODING = "ros1"


class Kind(enum.Enum):
    """A field's kind: its ROS 1 type and how many float64 (or other) values it packs."""

    SCALAR = ("float64", "d", 1)
    VEC3 = ("offboard/Vec3", "ddd", 3)
    QUAT = ("offboard/Quaternion", "dddd", 4)
    MAT3 = ("float64[9]", "9d", 9)  # row-major
    EULER = ("offboard/Euler", "ddd", 3)
    BOOL = ("bool", "?", 1)
    UINT8 = ("uint8", "B", 1)
    UINT16 = ("uint16", "H", 1)
    UINT32 = ("uint32", "I", 1)
    INT32 = ("int32", "i", 1)
    STRING = ("string", "", 0)  # variable length: uint32 length + UTF-8
    BYTES = ("uint8[]", "", 0)  # variable length: uint32 length + bytes

    def __init__(self, ros_type: str, fmt: str, size: int) -> None:
        self.ros_type = ros_type
        self.fmt = fmt
        self.size = size

    @property
    def variable(self) -> bool:
        return self.size == 0


_NESTED = {
    Kind.VEC3: "float64 x\nfloat64 y\nfloat64 z",
    Kind.QUAT: "# w first (MAVLink order), unlike ROS's geometry_msgs/Quaternion\nfloat64 w\nfloat64 x\nfloat64 y\n"
    "float64 z",
    Kind.EULER: "# ZYX Tait-Bryan angles, rad\nfloat64 roll\nfloat64 pitch\nfloat64 yaw",
}
_SEPARATOR = "=" * 80


@dataclass(frozen=True)
class Field:
    """One field of a channel: ``name``, ``kind``, ``unit`` (SI; "" for none), ``description``. A derived field is
    ``derive(value of the field named source)``, written but not read back."""

    name: str
    kind: Kind
    unit: str
    description: str
    source: str | None = None
    derive: Callable[[Any], Any] | None = None

    @property
    def derived(self) -> bool:
        return self.source is not None


_LEN = struct.Struct("<I")


class Channel:
    """A channel's declaration and the codec derived from it.

    ``encode(*values)`` takes the non-derived fields' values in declaration order (a vec3 as a 3-tuple, a mat3 as
    three rows, a string as ``str``, bytes as ``bytes``) and returns the message; ``decode(data)`` returns those
    values back as a tuple; ``record(log_time_ns, data)`` is ``build(log_time_ns, *values)``, the channel's typed
    record.
    """

    def __init__(
        self,
        topic: str,
        schema_name: str,
        description: str,
        fields: Sequence[Field],
        build: Callable[..., Any] | None = None,
    ) -> None:
        self.topic = topic
        self.schema_name = schema_name
        self.description = description
        self.fields = tuple(fields)
        self.inputs = tuple(f for f in self.fields if not f.derived)
        self.build = build
        names = [f.name for f in self.fields]
        if len(set(names)) != len(names):
            raise ValueError(f"{schema_name}: a field name repeats")
        for f in self.fields:
            if f.derived and (f.source not in names or f.derive is None):
                raise ValueError(f"{schema_name}.{f.name}: derived from an unknown field")
        self.schema_text = self._schema_text()
        self.encode: Callable[..., bytes] = self._compile_encoder()
        self.decode: Callable[[bytes], tuple] = self._compile_decoder("decode(data)", "({values},)")
        self.record: Callable[[int, bytes], Any] = (
            self._compile_decoder("record(t_ns, data)", "_build(t_ns, {values})") if build else self._no_record
        )

    def __repr__(self) -> str:
        return f"Channel({self.topic!r}, {self.schema_name!r})"

    def _no_record(self, log_time_ns: int, data: bytes) -> Any:
        raise TypeError(f"{self.topic} has no typed record")

    # --- derivation ------------------------------------------------------------------------------------------------

    def _schema_text(self) -> str:
        lines = [f"# {self.description}"]
        for f in self.fields:
            note = f"{f.description} [{f.unit}]" if f.unit else f.description
            lines.append(f"{f.kind.ros_type} {f.name}  # {note}" if note else f"{f.kind.ros_type} {f.name}")
        used = [k for k in _NESTED if any(f.kind is k for f in self.fields)]
        for kind in used:
            lines += [_SEPARATOR, f"MSG: {kind.ros_type}", _NESTED[kind]]
        return "\n".join(lines) + "\n"

    def _runs(self) -> list[list[Field] | Field]:
        """The fields grouped into runs of fixed-size fields (one struct each) and single variable-length fields."""
        runs: list[list[Field] | Field] = []
        for f in self.fields:
            if f.kind.variable:
                runs.append(f)
            elif runs and isinstance(runs[-1], list):
                runs[-1].append(f)
            else:
                runs.append([f])
        return runs

    @staticmethod
    def _flat(f: Field, body: list[str]) -> str:
        """The field's values as arguments of the run's pack. A vector or matrix is unpacked into names first: a
        wrong-sized one raises (ValueError) instead of shifting its neighbours when another is wrong the other way."""
        if f.kind.size == 1:
            return f"v_{f.name}"
        if f.kind is Kind.MAT3:
            rows = [[f"m_{f.name}_{i}{j}" for j in range(3)] for i in range(3)]
            body.append(f"({'), ('.join(', '.join(row) for row in rows)}) = v_{f.name}")
            return ", ".join(name for row in rows for name in row)
        names = [f"m_{f.name}_{k}" for k in range(f.kind.size)]
        body.append(f"{', '.join(names)} = v_{f.name}")
        return ", ".join(names)

    def _compile_encoder(self) -> Callable[..., bytes]:
        # Generated once per channel (as dataclasses and namedtuple do): one struct.pack per run, no loop per field.
        env: dict[str, Any] = {"_len": _LEN.pack}
        args = [f"v_{f.name}" for f in self.inputs]
        body = []
        for f in self.fields:
            if f.derived:
                env[f"_derive_{f.name}"] = f.derive
                body.append(f"v_{f.name} = _derive_{f.name}(v_{f.source})")
        parts = []
        for i, run in enumerate(self._runs()):
            if isinstance(run, list):
                env[f"_s{i}"] = struct.Struct("<" + "".join(f.kind.fmt for f in run)).pack
                parts.append(f"_s{i}({', '.join(self._flat(f, body) for f in run)})")
            elif run.kind is Kind.STRING:
                body.append(f"b_{run.name} = v_{run.name}.encode()")
                parts += [f"_len(len(b_{run.name}))", f"b_{run.name}"]
            else:
                parts += [f"_len(len(v_{run.name}))", f"bytes(v_{run.name})"]
        body.append(f"return b''.join(({', '.join(parts)},))" if len(parts) > 1 else f"return {parts[0]}")
        source = f"def encode({', '.join(args)}):\n" + "\n".join(f"    {line}" for line in body)
        exec(compile(source, f"<encoder of {self.schema_name}>", "exec"), env)
        return env["encode"]

    def _compile_decoder(self, signature: str, result: str) -> Callable[..., Any]:
        """``decode(data)`` (the values as a tuple) or ``record(t_ns, data)`` (``build(t_ns, *values)``), from one
        text: the typed record costs no tuple in between."""
        env: dict[str, Any] = {"_len": _LEN.unpack_from, "_n": _LEN.size, "_build": self.build}
        body = ["o = 0"]
        values = []
        for i, run in enumerate(self._runs()):
            if isinstance(run, list):
                s = struct.Struct("<" + "".join(f.kind.fmt for f in run))
                env[f"_s{i}"] = s.unpack_from
                body += [f"r{i} = _s{i}(data, o)", f"o += {s.size}"]
                k = 0
                for f in run:
                    if not f.derived:
                        values.append(self._value(f, f"r{i}", k))
                    k += f.kind.size
            elif run.derived:  # written for the viewer, never read back: skipped, not copied or decoded
                body += ["(n,) = _len(data, o)", "o += _n + n"]
            else:
                body += [
                    "(n,) = _len(data, o)",
                    f"v_{run.name} = bytes(data[o + _n:o + _n + n])",
                    "o += _n + n",
                ]
                if run.kind is Kind.STRING:
                    body.append(f"v_{run.name} = v_{run.name}.decode()")
                values.append(f"v_{run.name}")
        body.append("return " + result.format(values=", ".join(values)))
        source = f"def {signature}:\n" + "\n".join(f"    {line}" for line in body)
        exec(compile(source, f"<decoder of {self.schema_name}>", "exec"), env)
        return env[signature.split("(")[0]]

    @staticmethod
    def _value(f: Field, r: str, k: int) -> str:
        if f.kind is Kind.MAT3:
            rows = [f"({r}[{k + 3 * i}], {r}[{k + 3 * i + 1}], {r}[{k + 3 * i + 2}])" for i in range(3)]
            return f"({', '.join(rows)})"
        if f.kind.size > 1:
            return f"{r}[{k}:{k + f.kind.size}]"
        return f"{r}[{k}]"


__all__ = ["MESSAGE_ENCODING", "SCHEMA_ENCODING", "Channel", "Field", "Kind"]
