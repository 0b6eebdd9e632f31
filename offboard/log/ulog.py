"""PX4's own log beside the flight log: ``offboard log merge FLIGHT.mcap PX4.ulg -o MERGED.mcap``.

The merged MCAP holds everything of the flight log as it was (schemas, channels, messages in file order,
attachments, metadata) plus, on the same timeline, the uORB topics PX4 logged that say what the autopilot estimated,
knew (SIH's ground truth), used and did (:data:`PX4_TOPICS`, whichever the ULog has), each on a ``/px4/<topic>``
channel whose JSON Schema is derived from the ULog's field list; and SIH's ground truth as the project's own
``offboard.VehicleState`` (``/px4/truth``, in the flight's local NED frame) and a ``foxglove.PoseInFrame``
(``/px4/truth/pose``, frame ``ned``), so Foxglove's 3-D panel and plots show truth beside the estimate and
``offboard replay`` can measure the tracking error against truth.

Time. A ULog timestamp is microseconds since PX4 booted, the clock the flight log's ``t`` fields carry (the state's
``t`` is ATTITUDE_QUATERNION's ``time_boot_ms``, which PX4 fills from ``vehicle_attitude.timestamp``). The flight
log's *log times* are the host clock, and the two clocks need not run at the same rate: a PX4 SITL that cannot keep
up with real time runs its clock slower (the hover this was developed on: 0.54x). So vehicle time is mapped to log
time piecewise linearly (:class:`ClockMap`) through the ``(time_boot_ms, receive time)`` of every
ATTITUDE_QUATERNION in ``/mavlink/in`` (from the moment the app connected, before it flew; a log without raw
MAVLink uses the ``(t, log time)`` of its ``/vehicle/state`` records): a PX4 message appears at the log time the app
received PX4's attitude of the same vehicle time. PX4's messages outside the flight log's time span (before the
recorder opened, after it closed) are left out: the clocks have no common reference there, and the merged log keeps
the flight's span (so its summary's ``wall_time_s`` is the flight's).

Frames. The flight's positions are in the estimator's local frame (EKF2's origin ``ref_lat/ref_lon/ref_alt`` in
``vehicle_local_position``); SIH's ground truth is in SIH's own local frame (its home). Both origins are in the
ULog, and the truth is carried into the estimator's frame through them with PX4's azimuthal equidistant projection
(``lib/geo``'s ``MapProjection``), so a truth error does not include the distance between the two origins. With no
valid estimator origin in the log (no global position), the truth stays in SIH's frame and the merge says so.

Functional core: the ULog check, the field-tree schema and encoder, the projection, the clock map and the truth
are pure; :func:`read_ulog`, :func:`merge` and :func:`read_truth` do the I/O. pyulog is imported only when a ULog is
read, so the rest of the program does not pay for it.

Sources: PX4 ULog file format (docs.px4.io, dev_log/ulog_file_format), PX4-Autopilot ``src/lib/geo/geo.cpp``
(MapProjection::project/reproject, CONSTANTS_RADIUS_OF_EARTH = 6371000 m), MAVLink ATTITUDE_QUATERNION stream.
"""

from __future__ import annotations

import contextlib
import heapq
import io
import itertools
import json
import math
import os
import re
import tempfile
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import mcap
import numpy as np
from mcap.records import Attachment as McapAttachment
from mcap.records import Channel, Header, Message, Metadata, Schema
from mcap.writer import CompressionType, Writer

from offboard import __version__
from offboard.geometry import Quat, Vec3, quat_to_rot
from offboard.link.framing import frame_ids
from offboard.log import schema, views
from offboard.log.codec import MESSAGE_ENCODING, SCHEMA_ENCODING
from offboard.log.reader import FlightLog, _records, read_error
from offboard.log.schema import LogError, StateRecord
from offboard.state import RigidBodyState

PX4_TOPICS: tuple[str, ...] = (
    # the estimate
    "vehicle_local_position",
    "vehicle_attitude",
    # SIH's ground truth
    "vehicle_local_position_groundtruth",
    "vehicle_attitude_groundtruth",
    "vehicle_angular_velocity_groundtruth",
    # the setpoints PX4's controllers actually used
    "vehicle_attitude_setpoint",
    "vehicle_rates_setpoint",
    "vehicle_thrust_setpoint",
    "vehicle_torque_setpoint",
    # what it sent to the motors
    "actuator_motors",
    "actuator_outputs",
    # failsafes and state
    "failsafe_flags",
    "vehicle_status",
    "vehicle_land_detected",
    "hover_thrust_estimate",
    "estimator_status_flags",
)
"""The uORB topics a merge brings over, when the ULog has them."""

PX4_PREFIX = "/px4/"
TRUTH = "/px4/truth"
TRUTH_POSE = "/px4/truth/pose"
SCHEMA_PREFIX = "px4."
JsonSchema = dict[str, Any]

_MAGIC = b"ULog\x01\x12\x35"
_HEADER_SIZE = 16
_MESSAGE_TYPES = frozenset(b"BFIMPQARDLCSO")  # ULog message types, spec v1 (Q: default parameter, C: tagged log)
_EARTH_RADIUS_M = 6_371_000.0  # PX4's CONSTANTS_RADIUS_OF_EARTH
_INTEGER_TYPES = frozenset(("int8_t", "uint8_t", "int16_t", "uint16_t", "int32_t", "uint32_t", "int64_t", "uint64_t"))
_FLOAT_TYPES = frozenset(("float", "double"))
_NAN_R = ((math.nan,) * 3,) * 3
_NAN3 = (math.nan, math.nan, math.nan)


# --- the ULog check ---------------------------------------------------------------------------------------------


def ulog_problem(data: bytes) -> str | None:
    """Why ``data`` is not a whole ULog file, or None: no ULog header, a message type the format does not have
    (damaged data), or a last message cut off (a truncated file). Walks the 3-byte message headers only."""
    n = len(data)
    if n == 0:
        return "empty file, not a ULog"
    if not data.startswith(_MAGIC[: min(n, len(_MAGIC))]):
        return "not a ULog file (no ULog header)"
    if n < _HEADER_SIZE:
        return f"truncated ULog: the file ends inside its {_HEADER_SIZE}-byte header"
    pos = _HEADER_SIZE
    while pos < n:
        if pos + 3 > n:
            return f"truncated ULog: the file ends inside a message header at byte {pos}"
        size, kind = data[pos] | data[pos + 1] << 8, data[pos + 2]
        if kind not in _MESSAGE_TYPES:
            return f"damaged ULog data: unknown message type 0x{kind:02x} at byte {pos}"
        if pos + 3 + size > n:
            return f"truncated ULog: the message at byte {pos} needs {3 + size} bytes, the file has {n - pos} left"
        pos += 3 + size
    return None


# --- topics, their schemas and their JSON -----------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class Topic:
    """One logged instance of a uORB topic: ``fields`` is pyulog's flattened field list (``q[0]``,
    ``esc[1].esc_rpm``, ...) with each field's ULog type, ``columns`` its values by field name."""

    name: str
    multi_id: int
    fields: tuple[tuple[str, str], ...]
    columns: Mapping[str, np.ndarray]

    @property
    def timestamps_us(self) -> np.ndarray:
        return self.columns["timestamp"]

    def __len__(self) -> int:
        return len(self.columns["timestamp"])


def topic_channel(name: str, multi_id: int) -> str:
    """The merged log's topic for a uORB topic instance: ``/px4/<name>``, ``/px4/<name>_<multi_id>`` past instance 0."""
    return f"{PX4_PREFIX}{name}" if multi_id == 0 else f"{PX4_PREFIX}{name}_{multi_id}"


# The field tree: pyulog flattens nested types and arrays into one name per value; JSON wants them nested again.


@dataclass(frozen=True, slots=True)
class _Leaf:
    column: str
    ulog_type: str


@dataclass(frozen=True, slots=True)
class _Text:
    """A ``char[n]`` field: a string, cut at its first NUL."""

    columns: tuple[str, ...]


@dataclass(frozen=True, slots=True)
class _Array:
    items: tuple[_Node, ...]


@dataclass(frozen=True, slots=True)
class _Struct:
    fields: tuple[tuple[str, _Node], ...]


_Node = _Leaf | _Text | _Array | _Struct
_INDEXED = re.compile(r"(\w+)\[(\d+)\]")


def _tree(fields: Sequence[tuple[str, str]]) -> _Struct:
    """The nested structure of a flat field list (padding left out)."""
    root: dict[str, Any] = {}
    for flat, ulog_type in fields:
        parts = flat.split(".")
        if any(p.startswith("_padding") for p in parts):
            continue
        node: Any = root
        for depth, part in enumerate(parts):
            last = depth == len(parts) - 1
            indexed = _INDEXED.fullmatch(part)
            if indexed is None:
                if last:
                    node[part] = _Leaf(flat, ulog_type)
                else:
                    node = node.setdefault(part, {})
                continue
            items = node.setdefault(indexed[1], [])
            if last:
                items.append(_Leaf(flat, ulog_type))
            else:
                index = int(indexed[2])
                while len(items) <= index:
                    items.append({})
                node = items[index]
    return _freeze(root)  # type: ignore[return-value]


def _freeze(node: Any) -> _Node:
    if isinstance(node, dict):
        return _Struct(tuple((k, _freeze(v)) for k, v in node.items()))
    if isinstance(node, list):
        if node and all(isinstance(i, _Leaf) and i.ulog_type == "char" for i in node):
            return _Text(tuple(i.column for i in node))
        return _Array(tuple(_freeze(i) for i in node))
    return node


def _node_schema(node: _Node) -> JsonSchema:
    match node:
        case _Leaf(ulog_type=t):
            kind = "number" if t in _FLOAT_TYPES else "boolean" if t == "bool" else "integer"
            return {"type": kind, "description": t}
        case _Text(columns=columns):
            return {"type": "string", "description": f"char[{len(columns)}]"}
        case _Array(items=items):
            n = len(items)
            return {"type": "array", "items": _node_schema(items[0]), "minItems": n, "maxItems": n}
        case _Struct(fields=fields):
            return {
                "type": "object",
                "properties": {k: _node_schema(v) for k, v in fields},
                "required": [k for k, _ in fields],
            }
    raise TypeError(node)


def topic_schema(name: str, fields: Sequence[tuple[str, str]]) -> JsonSchema:
    """The JSON Schema (title ``px4.<name>``) of a topic's messages, from its ULog field list: integers, numbers,
    booleans, ``char[n]`` as a string, arrays and nested types as JSON arrays and objects."""
    body = _node_schema(_tree(fields))
    return {
        "title": SCHEMA_PREFIX + name,
        "description": f"PX4 uORB topic {name} as logged in the ULog; timestamp: µs since PX4 boot (the vehicle clock)",
        **body,
    }


def _column_values(values: np.ndarray, ulog_type: str) -> list:
    """A column as JSON-ready Python values: bools as bools, non-finite floats as None (JSON null)."""
    if ulog_type == "bool":
        return values.astype(bool).tolist()
    if ulog_type == "char":
        return (values.astype(np.int64) & 0xFF).tolist()
    out = values.tolist()
    if values.dtype.kind == "f" and not np.isfinite(values).all():
        out = [v if math.isfinite(v) else None for v in out]
    return out


def _builder(node: _Node, columns: Mapping[str, list]) -> Callable[[int], Any]:
    match node:
        case _Leaf(column=c):
            return columns[c].__getitem__
        case _Text(columns=cs):
            chars = [columns[c] for c in cs]
            return lambda i: bytes(c[i] for c in chars).split(b"\0", 1)[0].decode("utf-8", "replace")
        case _Array(items=items):
            parts = [_builder(n, columns) for n in items]
            return lambda i: [f(i) for f in parts]
        case _Struct(fields=fields):
            named = [(k, _builder(n, columns)) for k, n in fields]
            return lambda i: {k: f(i) for k, f in named}
    raise TypeError(node)


def topic_encoder(topic: Topic) -> Callable[[int], bytes]:
    """``encode(i)``: the JSON of the topic's ``i``-th message, shaped as :func:`topic_schema` says. Floats are
    the exact values PX4 logged (a float32 0.1 reads 0.10000000149011612)."""
    tree = _tree(topic.fields)
    types = dict(topic.fields)
    columns = {c: _column_values(topic.columns[c], types[c]) for c in _columns_of(tree)}
    build = _builder(tree, columns)
    dumps = json.JSONEncoder(separators=(",", ":"), allow_nan=False).encode
    return lambda i: dumps(build(i)).encode()


def _columns_of(node: _Node) -> Iterator[str]:
    match node:
        case _Leaf(column=c):
            yield c
        case _Text(columns=cs):
            yield from cs
        case _Array(items=items):
            for n in items:
                yield from _columns_of(n)
        case _Struct(fields=fields):
            for _, n in fields:
                yield from _columns_of(n)


# --- frames -----------------------------------------------------------------------------------------------------


def reproject(ref_lat: np.ndarray, ref_lon: np.ndarray, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Latitude, longitude (deg) of local north/east ``x``, ``y`` (m) about the origin ``ref_lat``, ``ref_lon``
    (deg): PX4's MapProjection::reproject (azimuthal equidistant)."""
    lat0, lon0 = np.radians(ref_lat), np.radians(ref_lon)
    xr, yr = np.asarray(x, float) / _EARTH_RADIUS_M, np.asarray(y, float) / _EARTH_RADIUS_M
    c = np.hypot(xr, yr)
    sin_c, cos_c = np.sin(c), np.cos(c)
    with np.errstate(invalid="ignore", divide="ignore"):
        lat = np.where(c > 0.0, np.arcsin(cos_c * np.sin(lat0) + xr * sin_c * np.cos(lat0) / c), lat0)
        lon = np.where(
            c > 0.0, lon0 + np.arctan2(yr * sin_c, c * np.cos(lat0) * cos_c - xr * np.sin(lat0) * sin_c), lon0
        )
    return np.degrees(lat), np.degrees(lon)


def project(
    ref_lat: np.ndarray, ref_lon: np.ndarray, lat: np.ndarray, lon: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Local north/east (m) of ``lat``, ``lon`` (deg) about the origin ``ref_lat``, ``ref_lon``: PX4's
    MapProjection::project."""
    lat0, lon0 = np.radians(ref_lat), np.radians(ref_lon)
    la, dlon = np.radians(lat), np.radians(lon) - lon0
    arg = np.clip(np.sin(lat0) * np.sin(la) + np.cos(lat0) * np.cos(la) * np.cos(dlon), -1.0, 1.0)
    c = np.arccos(arg)
    with np.errstate(invalid="ignore", divide="ignore"):
        k = np.where(c > 0.0, c / np.sin(c), 1.0)
    x = k * (np.cos(lat0) * np.sin(la) - np.sin(lat0) * np.cos(la) * np.cos(dlon)) * _EARTH_RADIUS_M
    y = k * np.cos(la) * np.sin(dlon) * _EARTH_RADIUS_M
    return x, y


def _origins(topic: Topic) -> tuple[np.ndarray, np.ndarray] | None:
    """(times µs, rows (ref_lat, ref_lon, ref_alt)) of a local-position topic's valid global origins, or None."""
    c = topic.columns
    if not {"ref_lat", "ref_lon", "ref_alt", "xy_global", "z_global"} <= c.keys():
        return None
    ref = np.column_stack([c["ref_lat"], c["ref_lon"], c["ref_alt"]]).astype(float)
    valid = (c["xy_global"] != 0) & (c["z_global"] != 0) & np.isfinite(ref).all(axis=1)
    if not valid.any():
        return None
    return topic.timestamps_us[valid], ref[valid]


def _origin_at(origins: tuple[np.ndarray, np.ndarray], t_us: np.ndarray) -> np.ndarray:
    """The origin in effect at each time: the latest at or before it (the first for earlier times)."""
    times, ref = origins
    index = np.clip(np.searchsorted(times, t_us, side="right") - 1, 0, len(times) - 1)
    return ref[index]


def to_estimator_frame(truth: Topic, estimate: Topic | None) -> tuple[np.ndarray, str]:
    """SIH's ground-truth positions (``vehicle_local_position_groundtruth``), n x 3, in the estimator's local NED
    frame (the origin ``vehicle_local_position`` reports), and a word on the frame they are in."""
    c = truth.columns
    xyz = np.column_stack([c["x"], c["y"], c["z"]]).astype(float)
    sih = _origins(truth)
    ekf = _origins(estimate) if estimate is not None else None
    if sih is None or ekf is None:
        return xyz, "SIH's local frame (the log has no global origin of the estimator to carry it over)"
    t = truth.timestamps_us
    src, dst = _origin_at(sih, t), _origin_at(ekf, t)
    lat, lon = reproject(src[:, 0], src[:, 1], xyz[:, 0], xyz[:, 1])
    north, east = project(dst[:, 0], dst[:, 1], lat, lon)
    down = xyz[:, 2] + dst[:, 2] - src[:, 2]  # altitude = ref_alt - z in both frames
    return np.column_stack([north, east, down]), "the estimator's local frame (through both global origins)"


def _nearest(times: np.ndarray, at: np.ndarray) -> np.ndarray:
    """Index of the sample of ``times`` (sorted) nearest to each of ``at``."""
    if len(times) == 1:
        return np.zeros(len(at), int)
    t = times.astype(float)
    right = np.clip(np.searchsorted(t, at), 1, len(t) - 1)
    left = right - 1
    return np.where(np.abs(t[left] - at) <= np.abs(t[right] - at), left, right)


@dataclass(frozen=True, slots=True)
class Truth:
    """SIH's ground truth as states at its position samples' times (``t_us``, the vehicle clock): position and
    velocity from ``vehicle_local_position_groundtruth``, the nearest ``vehicle_attitude_groundtruth`` and
    ``vehicle_angular_velocity_groundtruth`` samples (NaN without them). ``frame`` says which frame ``x`` is in."""

    t_us: np.ndarray
    states: tuple[RigidBodyState, ...]
    quaternions: tuple[Quat, ...]
    frame: str


def ground_truth(position: Topic, attitude: Topic | None, rates: Topic | None, estimate: Topic | None) -> Truth:
    """The ground truth of SIH's topics, positions in the estimator's frame (:func:`to_estimator_frame`)."""
    t_us = position.timestamps_us
    xyz, frame = to_estimator_frame(position, estimate)
    c = position.columns
    v = np.column_stack([c["vx"], c["vy"], c["vz"]]).astype(float).tolist()
    t_at = t_us.astype(float)
    if attitude is not None and len(attitude):
        a = attitude.columns
        q_all = np.column_stack([a[f"q[{k}]"] for k in range(4)]).astype(float)
        quats = [tuple(q) for q in q_all[_nearest(attitude.timestamps_us, t_at)].tolist()]
    else:
        quats = [(math.nan,) * 4] * len(t_us)
    if rates is not None and len(rates):
        r = rates.columns
        w_all = np.column_stack([r[f"xyz[{k}]"] for k in range(3)]).astype(float)
        omegas = [tuple(w) for w in w_all[_nearest(rates.timestamps_us, t_at)].tolist()]
    else:
        omegas = [_NAN3] * len(t_us)
    states = []
    for t, x, vel, q, w in zip((t_at * 1e-6).tolist(), xyz.tolist(), v, quats, omegas, strict=True):
        R = quat_to_rot(q) if all(map(math.isfinite, q)) else _NAN_R
        states.append(RigidBodyState(t, tuple(x), tuple(vel), R, w))  # type: ignore[arg-type]
    return Truth(t_us, tuple(states), tuple(quats), frame)  # type: ignore[arg-type]


# --- time -------------------------------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class ClockMap:
    """Vehicle time -> log time: piecewise linear through the ``(t_s, log_ns)`` knots (vehicle time strictly
    increasing), and at the knots' average rate outside them."""

    t_s: np.ndarray
    log_ns: np.ndarray

    @staticmethod
    def of(knots: Iterable[tuple[float, int]]) -> ClockMap:
        """The map through ``knots`` in time order; a knot not later in vehicle time than the one before (a
        repeated or reordered datagram) is left out."""
        kept: list[tuple[float, int]] = []
        for t, log_ns in knots:
            if not kept or t > kept[-1][0]:
                kept.append((t, log_ns))
        if not kept:
            raise ValueError("a clock map needs at least one knot")
        t_s, ns = zip(*kept, strict=True)
        return ClockMap(np.asarray(t_s, float), np.asarray(ns, np.int64))

    @property
    def rate(self) -> float:
        """Log nanoseconds per vehicle second over the knots (1e9 with a single knot)."""
        span = self.t_s[-1] - self.t_s[0]
        return float(self.log_ns[-1] - self.log_ns[0]) / float(span) if span > 0.0 else 1e9

    def log_time_ns(self, t_us: np.ndarray) -> np.ndarray:
        """Log times (int64 ns, never negative) of vehicle times in µs (ULog timestamps)."""
        t = np.asarray(t_us, float) * 1e-6
        rel = (self.log_ns - self.log_ns[0]).astype(float)  # relative, so float64 keeps nanoseconds
        t0, t1 = self.t_s[0], self.t_s[-1]
        out = np.interp(t, self.t_s, rel)
        out = np.where(t < t0, (t - t0) * self.rate, out)
        out = np.where(t > t1, rel[-1] + (t - t1) * self.rate, out)
        return np.maximum(self.log_ns[0] + np.round(out).astype(np.int64), 0)


_ATTITUDE_QUATERNION = 31


def attitude_time(datagram: bytes) -> float | None:
    """Vehicle time (s, ``time_boot_ms``) of the ATTITUDE_QUATERNION a datagram starts with, or None if it starts
    with another message (PX4 sends one message per datagram). ``time_boot_ms`` is the payload's first field; MAVLink 2
    trims trailing zero bytes, put back here."""
    ids = frame_ids(datagram)
    if not ids or ids[0] != _ATTITUDE_QUATERNION:
        return None
    start = 10 if datagram[0] == 0xFD else 6  # MAVLink 2 / 1 header sizes
    field = datagram[start : start + min(4, datagram[1])]
    return int.from_bytes(field.ljust(4, b"\0"), "little") * 1e-3


# --- reading ----------------------------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class ULogData:
    """The topics of :data:`PX4_TOPICS` a ULog has (instances in name, multi_id order), its info messages, and the
    vehicle-time span of its data (µs)."""

    path: Path
    topics: tuple[Topic, ...]
    info: Mapping[str, str]
    start_us: int
    last_us: int

    def topic(self, name: str, multi_id: int = 0) -> Topic | None:
        return next((t for t in self.topics if t.name == name and t.multi_id == multi_id), None)


def read_ulog(path: str | os.PathLike[str], topics: Sequence[str] = PX4_TOPICS) -> ULogData:
    """Read ``topics`` of a ULog with pyulog. :class:`LogError` (one line naming the file) for a missing file, one
    that is not a ULog, truncated or damaged; ImportError if pyulog is not installed (the ``px4`` extra)."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise read_error(path, exc, "a ULog") from None
    problem = ulog_problem(data)
    if problem is not None:
        raise LogError(f"{path}: {problem}")
    from pyulog import ULog

    chatter = io.StringIO()  # pyulog prints its warnings; they become the error's text
    with contextlib.redirect_stdout(chatter):
        try:
            ulog = ULog(io.BytesIO(data), list(topics))
        except Exception as exc:  # pyulog raises many kinds for a malformed definition section
            raise LogError(f"{path}: cannot parse the ULog: {type(exc).__name__}: {exc}") from None
    if ulog.file_corruption:
        said = chatter.getvalue().strip().splitlines()
        raise LogError(f"{path}: damaged ULog data ({said[0] if said else 'pyulog skipped damaged bytes'})")
    found = sorted(ulog.data_list, key=lambda d: (d.name, d.multi_id))
    parsed = tuple(
        Topic(d.name, d.multi_id, tuple((f.field_name, f.type_str) for f in d.field_data), d.data) for d in found
    )
    info = {str(k): str(v) for k, v in ulog.msg_info_dict.items()}
    return ULogData(path, parsed, info, int(ulog.start_timestamp), int(ulog.last_timestamp))


@dataclass(frozen=True, slots=True)
class TruthTrack:
    """The ``/px4/truth`` positions of a merged log: vehicle times ``t`` (s) and positions ``x`` (n x 3, NED)."""

    t: np.ndarray
    x: np.ndarray

    def at(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Positions linearly interpolated at times ``t``, and which of ``t`` lie inside the track (the others'
        positions are NaN: no truth is made up past its ends)."""
        t = np.asarray(t, float)
        inside = (t >= self.t[0]) & (t <= self.t[-1])
        x = np.column_stack([np.interp(t, self.t, self.x[:, k]) for k in range(3)])
        x[~inside] = math.nan
        return x, inside


def read_truth(log: FlightLog) -> TruthTrack | None:
    """The ground truth a merge put in ``log`` (``/px4/truth``), or None if it has none."""
    info = log.channels.get(TRUTH)
    if info is None or info.message_count == 0:
        return None
    t, x = [], []
    for record in log.records(TRUTH):
        if isinstance(record, StateRecord):
            t.append(record.state.t)
            x.append(record.state.x)
    if not t:
        return None
    order = np.argsort(np.asarray(t, float), kind="stable")
    return TruthTrack(np.asarray(t, float)[order], np.asarray(x, float)[order])


# --- merging ----------------------------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class MergeResult:
    """What :func:`merge` wrote. ``estimate_match_m``: the median distance between the flight's ``/vehicle/state``
    positions and PX4's ``vehicle_local_position`` interpolated at the states' vehicle times, the check that both
    logs are of one flight on one clock (the median, because an estimator reset makes a few states metres off for
    the moment the app's position is older than the reset; None without that topic)."""

    output: Path
    flight_messages: int
    channels: tuple[tuple[str, int], ...]
    truth_samples: int
    truth_frame: str | None
    estimate_match_m: float | None
    clock_rate: float


@dataclass(frozen=True, slots=True)
class _Px4Channel:
    """A channel to add: the log time of each of its messages, the indices of those inside the flight's span (the
    ones written) and the encoder of message ``i``."""

    topic: str
    schema_name: str
    schema_encoding: str
    schema_data: bytes
    message_encoding: str
    log_ns: np.ndarray
    keep: np.ndarray
    encode: Callable[[int], bytes]


def _px4_channels(ulog: ULogData, clock: ClockMap, span: tuple[int, int]) -> tuple[list[_Px4Channel], Truth | None]:
    def inside(log_ns: np.ndarray) -> np.ndarray:
        return np.flatnonzero((log_ns >= span[0]) & (log_ns <= span[1]))

    channels = []
    for t in ulog.topics:
        log_ns = clock.log_time_ns(t.timestamps_us)
        channel = topic_channel(t.name, t.multi_id)
        schema_ = topic_schema(t.name, t.fields)
        channels.append(
            _Px4Channel(
                channel,
                SCHEMA_PREFIX + t.name,
                "jsonschema",
                json.dumps(schema_).encode(),
                "json",
                log_ns,
                inside(log_ns),
                topic_encoder(t),
            )
        )
    position = ulog.topic("vehicle_local_position_groundtruth")
    if position is None or not len(position):
        return channels, None
    truth = ground_truth(
        position,
        ulog.topic("vehicle_attitude_groundtruth"),
        ulog.topic("vehicle_angular_velocity_groundtruth"),
        ulog.topic("vehicle_local_position"),
    )
    log_ns = clock.log_time_ns(truth.t_us)
    keep = inside(log_ns)
    states, quats, stamps = truth.states, truth.quaternions, log_ns.tolist()
    state = schema.VEHICLE_STATE
    channels.append(
        _Px4Channel(
            TRUTH,
            state.schema_name,
            SCHEMA_ENCODING,
            state.schema_text.encode(),
            MESSAGE_ENCODING,
            log_ns,
            keep,
            lambda i: state.encode(states[i].t, states[i].x, states[i].v, states[i].R, states[i].Omega),
        )
    )
    pose = views.POSE_IN_FRAME
    channels.append(
        _Px4Channel(
            TRUTH_POSE,
            pose.name,
            pose.encoding,
            pose.data,
            "protobuf",
            log_ns,
            keep,
            lambda i: views.pose_in_frame(stamps[i], states[i].x, quats[i]),
        )
    )
    return channels, truth


def _estimate_match(states: Sequence[tuple[float, Vec3]], estimate: Topic | None) -> float | None:
    if estimate is None or not len(estimate):
        return None
    t_est = estimate.timestamps_us.astype(float) * 1e-6
    t = np.asarray([s[0] for s in states])
    inside = (t >= t_est[0]) & (t <= t_est[-1])
    if not inside.any():
        return None
    x = np.asarray([s[1] for s in states])[inside]
    c = estimate.columns
    at = np.column_stack([np.interp(t[inside], t_est, c[k].astype(float)) for k in "xyz"])
    return float(np.median(np.linalg.norm(x - at, axis=1)))


def merge(flight: FlightLog, ulog: ULogData, output: str | os.PathLike[str]) -> MergeResult:
    """Write ``output``: the flight log with PX4's topics and ground truth on its timeline (see the module's doc).
    :class:`LogError` if the two logs cannot be put on one timeline or the file cannot be written."""
    output = Path(output)
    received: list[tuple[float, int]] = []
    states: list[tuple[float, Vec3, int]] = []
    for r in flight.records(schema.MAVLINK_IN, schema.STATE):
        if isinstance(r, StateRecord):
            states.append((r.state.t, r.state.x, r.log_time_ns))
        elif (t := attitude_time(r.data)) is not None:  # type: ignore[union-attr]
            received.append((t, r.log_time_ns))
    if not received and not states:
        raise LogError(
            f"{flight.path}: no ATTITUDE_QUATERNION in {schema.MAVLINK_IN} and no {schema.STATE}: nothing to put "
            "PX4's clock on the flight's timeline with"
        )
    clock = ClockMap.of(received or [(t, log_ns) for t, _, log_ns in states])
    t_first, t_last = float(clock.t_s[0]), float(clock.t_s[-1])
    if ulog.last_us * 1e-6 < t_first or ulog.start_us * 1e-6 > t_last:
        raise LogError(
            f"{ulog.path}: PX4's log covers vehicle time {ulog.start_us * 1e-6:.1f}..{ulog.last_us * 1e-6:.1f} s, "
            f"the flight {t_first:.1f}..{t_last:.1f} s: not the same flight"
        )
    span = (flight.start_ns, flight.end_ns)
    every, truth = _px4_channels(ulog, clock, span)  # type: ignore[arg-type]
    channels = [c for c in every if len(c.keep)]  # a topic PX4 logged only outside the flight adds no channel
    truth_samples = sum(len(c.keep) for c in channels if c.topic == TRUTH)
    estimate_match = _estimate_match([(t, x) for t, x, _ in states], ulog.topic("vehicle_local_position"))
    info = {
        "ulog": str(ulog.path),
        **{k: ulog.info[k] for k in ("sys_name", "ver_sw", "ver_sw_release", "ver_hw") if k in ulog.info},
        "clock": "vehicle time -> log time piecewise linear through "
        + ("the receive times of ATTITUDE_QUATERNION" if received else "the flight's /vehicle/state (t, log time)"),
        "clock_rate": repr(clock.rate * 1e-9),
        "topics": ",".join(c.topic for c in channels),
    }
    if truth_samples:
        info["truth_frame"] = truth.frame  # type: ignore[union-attr]
    if estimate_match is not None:
        info["estimate_match_m"] = repr(estimate_match)
    try:
        output.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp_name = tempfile.mkstemp(prefix=f".{output.name}.", suffix=".part", dir=output.parent)
    except OSError as exc:
        raise LogError(f"{output}: cannot write the merged log: {exc.strerror}") from None
    tmp = Path(tmp_name)
    try:
        with os.fdopen(fd, "wb") as file:
            copied = _write(file, flight, channels, info)
        os.replace(tmp, output)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise LogError(f"{output}: cannot write the merged log: {exc.strerror or exc}") from None
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return MergeResult(
        output,
        copied,
        tuple((c.topic, len(c.keep)) for c in channels),
        truth_samples,
        truth.frame if truth_samples else None,  # type: ignore[union-attr]
        estimate_match,
        clock.rate * 1e-9,
    )


def _stream(k: int, channel: _Px4Channel) -> Iterator[tuple[int, int, int]]:
    """(log time, channel, message index) of one PX4 channel's messages, for the merge by log time."""
    log_ns = channel.log_ns
    for i in channel.keep.tolist():
        yield int(log_ns[i]), k, i


def _write(file: io.BufferedWriter, flight: FlightLog, channels: Sequence[_Px4Channel], info: dict[str, str]) -> int:
    """The flight's records in file order, PX4's messages merged in by log time; returns the flight messages."""
    writer = Writer(file, compression=CompressionType.ZSTD)
    records = _records(flight.path, flight._size, strict=flight.complete)
    first = next(records, None)
    profile = first.profile if isinstance(first, Header) else ""
    records = itertools.chain([first] if first is not None else [], records)
    writer.start(profile=profile, library=f"offboard {__version__} log merge, mcap-python {mcap.__version__}")
    ids = []
    for c in channels:
        schema_id = writer.register_schema(c.schema_name, c.schema_encoding, c.schema_data)
        ids.append(writer.register_channel(c.topic, c.message_encoding, schema_id))
    writer.add_metadata("px4", info)
    px4 = heapq.merge(*(_stream(k, c) for k, c in enumerate(channels)))
    sequence = [0] * len(channels)

    def emit(item: tuple[int, int, int]) -> None:
        t, k, i = item
        writer.add_message(ids[k], t, channels[k].encode(i), t, sequence[k])
        sequence[k] += 1

    pending = next(px4, None)
    schemas: dict[int, int] = {}
    flight_channels: dict[int, int] = {}
    copied = 0
    for record in records:
        kind = type(record)
        if kind is Message:
            while pending is not None and pending[0] <= record.log_time:
                emit(pending)
                pending = next(px4, None)
            writer.add_message(
                flight_channels[record.channel_id], record.log_time, record.data, record.publish_time,
                record.sequence,
            )  # fmt: skip
            copied += 1
        elif kind is Schema and record.id not in schemas:  # the summary section repeats schemas and channels
            schemas[record.id] = writer.register_schema(record.name, record.encoding, record.data)
        elif kind is Channel and record.id not in flight_channels:
            flight_channels[record.id] = writer.register_channel(
                record.topic, record.message_encoding, schemas.get(record.schema_id, 0), dict(record.metadata)
            )
        elif kind is McapAttachment:
            writer.add_attachment(record.create_time, record.log_time, record.name, record.media_type, record.data)
        elif kind is Metadata:
            writer.add_metadata(record.name, dict(record.metadata))
    while pending is not None:
        emit(pending)
        pending = next(px4, None)
    writer.finish()
    return copied


__all__ = [
    "PX4_TOPICS",
    "TRUTH",
    "TRUTH_POSE",
    "ClockMap",
    "MergeResult",
    "Topic",
    "Truth",
    "TruthTrack",
    "ULogData",
    "ground_truth",
    "merge",
    "project",
    "read_truth",
    "read_ulog",
    "reproject",
    "to_estimator_frame",
    "topic_channel",
    "topic_encoder",
    "topic_schema",
    "ulog_problem",
]
