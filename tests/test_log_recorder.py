"""The flight recorder: every channel with its schema, exact MAVLink bytes, values back bit for bit (NaN and
infinities included), Foxglove's views, and a file that survives a full disk, Ctrl-C, SIGTERM, a normal exit without
close(), and kill -9.

Logs are written from a synthetic closed loop (a vehicle that lags a hover-then-circle-then-tilt reference, made-up
controller outputs, real MAVLink bytes packed with pymavlink), one ``Recorder.step`` per control step as the runner
does, and read back twice: with :func:`offboard.log.reader.open_log`, and independently with the plain ``mcap``
reader and the ROS 1 and protobuf decoders of ``mcap-ros1-support`` and ``mcap-protobuf-support``, which know
nothing of this project but the schema stored in the log.
"""

from __future__ import annotations

import io
import itertools
import json
import math
import signal
import struct
import subprocess
import sys
import warnings
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest
from google.protobuf.descriptor_pb2 import FileDescriptorSet
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory as ProtobufDecoders
from mcap_ros1.decoder import DecoderFactory as Ros1Decoders
from pymavlink.dialects.v20 import common as mavlink

from offboard import __version__
from offboard.control.lee import ControlOutput
from offboard.control.setpoint import AttitudeSetpoint, RateSetpoint
from offboard.control.thrust import HoverThrustTracker, track
from offboard.geometry import Mat3, Quat, Vec3, matvec, quat_to_rot, so3_exp
from offboard.link.framing import frame_ids
from offboard.link.transport import Frame
from offboard.log import schema, views
from offboard.log.reader import TruncatedLogWarning, open_log
from offboard.log.recorder import Recorder
from offboard.log.schema import EventKind, LogError
from offboard.reference import AttitudePoint, TrajectoryPoint
from offboard.state import RigidBodyState

STEP_S = 0.004  # 250 Hz control
VIEW_PERIOD_NS = 20_000_000  # the 3-D views at <= 50 Hz


class ManualClock:
    def __init__(self, t: float = 1000.0) -> None:
        self.t = t

    def __call__(self) -> float:
        return self.t


@dataclass
class Flight:
    """What a synthetic flight handed the recorder, in order."""

    path: Path
    datagrams_in: list[tuple[float, bytes]] = field(default_factory=list)
    datagrams_out: list[tuple[float, bytes]] = field(default_factory=list)
    states: list[RigidBodyState] = field(default_factory=list)
    rotations: list[Vec3] = field(default_factory=list)  # the rotation vector each state's R was made from
    references: list[tuple[str, TrajectoryPoint | AttitudePoint]] = field(default_factory=list)
    controls: list[ControlOutput] = field(default_factory=list)
    setpoints: list[tuple[int, Quat, Vec3, float, float]] = field(default_factory=list)
    hover: list[HoverThrustTracker] = field(default_factory=list)
    events: list[tuple[str, str, dict]] = field(default_factory=list)
    paths: dict[str, list[Vec3]] = field(default_factory=dict)


SEGMENTS = (("hover", "position"), ("circle", "position"), ("tilt", "attitude"))
TILT = (0.1, 0.0, 0.0)


def _segment_at(k: int, steps: int) -> tuple[str, str]:
    return SEGMENTS[0] if k < steps // 2 else SEGMENTS[1] if k < steps - steps // 10 else SEGMENTS[2]


def _reference(k: int, steps: int) -> TrajectoryPoint | AttitudePoint:
    t = k * STEP_S
    name, _ = _segment_at(k, steps)
    if name == "hover":
        return TrajectoryPoint(x=(0.0, 0.0, -1.5))
    if name == "circle":
        c, s = math.cos(2.0 * t), math.sin(2.0 * t)
        return TrajectoryPoint(x=(c - 1.0, s, -1.5), v=(-2 * s, 2 * c, 0.0), a=(-4 * c, -4 * s, 0.0), b1=(c, s, 0.0))
    return AttitudePoint(R=so3_exp(TILT), Omega=(0.2, 0.0, 0.0), dOmega=(0.0, 0.0, 0.0))


def fly_synthetic(
    path: Path, steps: int = 200, *, flush_every: int | None = None, close: bool = True, **recorder_kwargs: Any
) -> tuple[Flight, Recorder]:
    """A vehicle at 250 Hz that follows its reference with a first-order lag, recorded as the runner records it:
    datagrams as they cross the link, events as they happen, one ``step`` after the setpoint is out."""
    clock = recorder_kwargs.pop("clock", ManualClock())
    recorder_kwargs.setdefault("epoch_ns", 0)
    vehicle = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    app = mavlink.MAVLink(None, srcSystem=1, srcComponent=191)
    flight = Flight(path)
    rec = Recorder(path, plan="synthetic", clock=clock, **recorder_kwargs)

    def event(kind: str, text: str, **fields: object) -> None:
        rec.event(kind, text, **fields)
        flight.events.append((kind, text, fields))

    x: Vec3 = (0.3, -0.2, 0.0)
    segment = None
    tracker: HoverThrustTracker | None = None
    for k in range(steps):
        t_vehicle = 12.0 + k * STEP_S
        clock.t += STEP_S
        ref = _reference(k, steps)
        target = ref.x if isinstance(ref, TrajectoryPoint) else x
        x = tuple(xi + 0.2 * (ti - xi) for xi, ti in zip(x, target, strict=True))  # type: ignore[assignment]
        v = tuple((ti - xi) * 5.0 for xi, ti in zip(x, target, strict=True))
        rotation = (0.01 * math.sin(k), -0.02 * math.cos(k), 0.003 * k)
        R = so3_exp(rotation)
        Omega = (0.01 * k, -0.02, 0.3)
        state = RigidBodyState(t_vehicle, x, v, R, Omega)  # type: ignore[arg-type]
        q = schema.quat_of(R)
        boot_ms = round(t_vehicle * 1e3)
        att = _pack(vehicle, mavlink.MAVLink_attitude_quaternion_message(boot_ms, *q, *Omega, [0.0, 0.0, 0.0, 0.0]))
        pos = _pack(vehicle, mavlink.MAVLink_local_position_ned_message(boot_ms, *x, *v))
        t_recv = clock.t - 0.0007
        for data in (att, pos):
            rec.mavlink_in(t_recv, data)
            flight.datagrams_in.append((t_recv, data))
        name, mode = _segment_at(k, steps)
        if name != segment:
            if segment is None:
                event(EventKind.ARMED, "armed")
                event(EventKind.MODE, "OFFBOARD", mode="OFFBOARD")
            event(EventKind.SEGMENT_START, name, name=name, mode=mode)
            if mode == "position":
                points = [_reference(j, steps).x for j in range(k, steps) if _segment_at(j, steps)[0] == name]
                rec.plan_path(name, points)  # type: ignore[arg-type]
                flight.paths[name] = points  # type: ignore[assignment]
            segment = name
        e_x = tuple(xi - ti for xi, ti in zip(x, target, strict=True))
        M = (0.01, -0.02, 0.001 * k)
        out = ControlOutput(9.81 + k * 1e-3, M, R, Omega, (0.0, 0.1, 0.0), e_x, v, (0.01, 0.0, -0.01), (0.0, 0.02, 0.0),
                            1e-4 * k)  # type: ignore[arg-type]  # fmt: skip
        thrust, latency = 0.49 + 1e-4 * k, 0.0007 + 1e-6 * k
        tracker = HoverThrustTracker.start(state) if tracker is None else track(tracker, state, thrust)
        if mode == "position":
            setpoint: AttitudeSetpoint | RateSetpoint = AttitudeSetpoint(q, thrust)
            expected = (AttitudeSetpoint.TYPE_MASK, q, (0.0, 0.0, 0.0), thrust, latency)
        else:
            setpoint = RateSetpoint((0.2, -0.1, 0.05), thrust)
            expected = (RateSetpoint.TYPE_MASK, (1.0, 0.0, 0.0, 0.0), (0.2, -0.1, 0.05), thrust, latency)
        t_send = clock.t
        sent = _pack(app, mavlink.MAVLink_set_attitude_target_message(boot_ms, 1, 1, setpoint.TYPE_MASK, q,
                                                                      *expected[2], thrust))  # fmt: skip
        rec.mavlink_out(t_send, sent)
        flight.datagrams_out.append((t_send, sent))
        rec.step(
            state,
            setpoint=setpoint,
            latency_s=latency,
            segment=name,
            reference=ref,
            control=out,
            hover_thrust=tracker,
        )
        flight.states.append(state)
        flight.rotations.append(rotation)
        flight.references.append((name, ref))
        flight.controls.append(out)
        flight.hover.append(tracker)
        flight.setpoints.append(expected)
        if k == steps // 3:
            event(EventKind.STATUSTEXT, "Takeoff detected", severity=6)
        if flush_every and (k + 1) % flush_every == 0:
            rec.flush()
    event(EventKind.PLAN_COMPLETED, "plan completed")
    if close:
        rec.close()
    return flight, rec


@pytest.fixture(scope="module")
def flight(tmp_path_factory: pytest.TempPathFactory) -> Flight:
    return fly_synthetic(tmp_path_factory.mktemp("log") / "flight.mcap")[0]


def _pack(mav: mavlink.MAVLink, msg: mavlink.MAVLink_message) -> bytes:
    """Pack and advance the sequence number as ``MAVLink.send`` does."""
    data = msg.pack(mav)
    mav.seq = (mav.seq + 1) % 256
    return data


def _decoded(path: Path, topic: str) -> list[tuple[int, Any]]:
    """(log time, message) of every message of ``topic``, decoded independently of this project: ROS 1 by
    mcap-ros1-support from the ros1msg text in the log, protobuf by mcap-protobuf-support from the log's
    FileDescriptorSet, JSON by json."""
    ros1, protobuf = Ros1Decoders(), ProtobufDecoders()
    out = []
    with open(path, "rb") as f:
        for sch, channel, message in make_reader(f).iter_messages(topics=[topic]):
            if channel.message_encoding == "json":
                decode: Callable[[bytes], Any] | None = json.loads
            else:
                decode = ros1.decoder_for(channel.message_encoding, sch) or protobuf.decoder_for(
                    channel.message_encoding, sch
                )
            assert decode is not None, f"{topic}: no independent decoder for {channel.message_encoding}"
            out.append((message.log_time, decode(message.data)))
    return out


def _bits(x: float) -> bytes:
    return struct.pack("<d", x)


def _vec(m: Any) -> Vec3:
    return (m.x, m.y, m.z)


def _quat_wxyz(m: Any) -> Quat:
    return (m.w, m.x, m.y, m.z)


def _matrix(flat: Any) -> Mat3:
    flat = list(flat)
    return (tuple(flat[0:3]), tuple(flat[3:6]), tuple(flat[6:9]))  # type: ignore[return-value]


def _view_times_ok(view_ns: list[int], source_ns: list[int]) -> bool:
    """At most 50 Hz, never skipping more than one source step past the period."""
    gaps = [b - a for a, b in itertools.pairwise(view_ns)]
    step = max(b - a for a, b in itertools.pairwise(source_ns))
    return set(view_ns) <= set(source_ns) and all(VIEW_PERIOD_NS <= g < VIEW_PERIOD_NS + step for g in gaps)


def _quat_of_rotation_vector(w: Vec3) -> Quat:
    """The quaternion of exp([w]x), straight from the axis and angle: independent of any matrix -> quaternion code."""
    angle = math.sqrt(sum(c * c for c in w))
    s = math.sin(angle / 2) / angle
    return (math.cos(angle / 2), w[0] * s, w[1] * s, w[2] * s)


def _rot_of_euler(roll: float, pitch: float, yaw: float) -> Mat3:
    """R = Rz(yaw) Ry(pitch) Rx(roll), written out."""
    cr, sr, cp, sp, cy, sy = (f(a) for a in (roll, pitch, yaw) for f in (math.cos, math.sin))
    return (
        (cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr),
        (sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr),
        (-sp, cp * sr, cp * cr),
    )


def _flat(R: Mat3) -> list[float]:
    return [x for row in R for x in row]


# --- channels, schemas, bytes ----------------------------------------------------------------------------------------


def test_every_channel_has_its_schema_encoding_and_message_count(flight: Flight) -> None:
    with open(flight.path, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None and summary.statistics is not None
    channels = {ch.topic: ch for ch in summary.channels.values()}
    data = {c.topic: c for c in schema.DATA_CHANNELS}
    view_schemas = {
        schema.VEHICLE_POSE: views.POSE_IN_FRAME,
        schema.TF: views.FRAME_TRANSFORM,
        schema.TF_STATIC: views.FRAME_TRANSFORM,
        schema.REFERENCE_POSE: views.POSE_IN_FRAME,
        schema.PLAN_PATH: views.SCENE_UPDATE,
        schema.LOG: views.LOG,
    }
    assert set(channels) == {*data, *view_schemas, schema.EVENTS}
    for topic, ch in channels.items():
        sch = summary.schemas[ch.schema_id]
        if topic in data:
            assert (ch.message_encoding, sch.encoding, sch.name) == ("ros1", "ros1msg", data[topic].schema_name)
            assert sch.data.decode() == data[topic].schema_text
        elif topic in view_schemas:
            fg = view_schemas[topic]
            assert (ch.message_encoding, sch.encoding, sch.name, sch.data) == ("protobuf", "protobuf", fg.name, fg.data)
        else:
            assert (ch.message_encoding, sch.encoding, sch.name) == ("json", "jsonschema", schema.EVENT_SCHEMA_NAME)
            assert json.loads(sch.data) == schema.EVENT_SCHEMA
    counts = {topic: summary.statistics.channel_message_counts.get(ch.id, 0) for topic, ch in channels.items()}
    n = len(flight.states)
    n_trajectory = sum(isinstance(r, TrajectoryPoint) for _, r in flight.references)
    assert counts[schema.MAVLINK_IN] == 2 * n
    assert counts[schema.MAVLINK_OUT] == counts[schema.STATE] == counts[schema.CONTROL] == counts[schema.SETPOINT] == n
    assert counts[schema.HOVER_THRUST] == n
    assert counts[schema.REFERENCE_TRAJECTORY] == n_trajectory
    assert counts[schema.REFERENCE_ATTITUDE] == n - n_trajectory
    assert counts[schema.EVENTS] == counts[schema.LOG] == len(flight.events)
    assert counts[schema.PLAN_PATH] == len(flight.paths)
    assert counts[schema.TF_STATIC] == 1
    state_ns = [t for t, _ in _decoded(flight.path, schema.STATE)]
    for topic in (schema.TF, schema.VEHICLE_POSE):
        assert _view_times_ok([t for t, _ in _decoded(flight.path, topic)], state_ns), topic
    reference_ns = [t for t, _ in _decoded(flight.path, schema.REFERENCE_TRAJECTORY)]
    assert _view_times_ok([t for t, _ in _decoded(flight.path, schema.REFERENCE_POSE)], reference_ns)


def test_raw_mavlink_bytes_round_trip_exactly_and_reparse(flight: Flight) -> None:
    log = open_log(flight.path)
    for topic, sent in ((schema.MAVLINK_IN, flight.datagrams_in), (schema.MAVLINK_OUT, flight.datagrams_out)):
        records = list(log.records(topic))
        independent = _decoded(flight.path, topic)
        assert len(records) == len(independent) == len(sent)
        parser = mavlink.MAVLink(None)
        for record, (t_ns, message), (t, data) in zip(records, independent, sent, strict=True):
            assert record.data == bytes(message.data) == data
            assert record.log_time_ns == t_ns == round(t * 1e9)
            assert record.direction == topic.rsplit("/", 1)[1]
            (msg,) = parser.parse_buffer(record.data)
            assert msg.get_msgbuf() == data
            assert message.messages == msg.get_type()  # the derived label Foxglove shows and filters on


def test_datagram_labels_walk_datagrams_of_several_signed_and_torn_frames() -> None:
    mav = mavlink.MAVLink(None, srcSystem=7, srcComponent=8)
    a = mavlink.MAVLink_heartbeat_message(2, 12, 0, 0, 4, 3).pack(mav)
    mav.seq = 1  # pack() leaves the sequence to send()
    b = mavlink.MAVLink_system_time_message(1, 2).pack(mav)
    mav.seq = 2
    mav.signing.secret_key = bytes(range(32))
    mav.signing.sign_outgoing = True
    mav.signing.link_id = 1
    mav.signing.timestamp = 1
    c = mavlink.MAVLink_heartbeat_message(2, 12, 0, 0, 4, 3).pack(mav)
    assert len(c) == len(a) + 13
    v1 = mavlink.MAVLink_heartbeat_message(2, 12, 0, 0, 4, 3)
    v1_frame = mavlink.MAVLink(None, srcSystem=7, srcComponent=8)
    v1_frame.WIRE_PROTOCOL_VERSION = "1.0"
    old = v1.pack(v1_frame, force_mavlink1=True)
    assert old[0] == 0xFE
    assert frame_ids(a + b + c) == [0, 2, 0]
    assert frame_ids(old + b) == [0, 2]
    assert frame_ids(a + b[:-1]) == [0]  # a torn frame is not a frame
    assert frame_ids(b"\x00garbage" + a) == []
    assert frame_ids(b"") == []
    assert schema.message_names(a) == "HEARTBEAT"
    assert schema.message_names(a + b + c) == "HEARTBEAT,SYSTEM_TIME,HEARTBEAT"
    unknown = bytearray(a)
    unknown[7:10] = (54321).to_bytes(3, "little")  # an id common.xml does not have
    assert schema.message_names(bytes(unknown)) == "UNKNOWN_54321"
    data = schema.DATAGRAM_IN.encode(b"\x00garbage")
    assert schema.DATAGRAM_IN.decode(data) == (b"\x00garbage",)
    assert data == struct.pack("<I", 8) + b"\x00garbage" + struct.pack("<I", 0)  # messages: ""


def test_values_read_back_bit_for_bit(flight: Flight) -> None:
    log = open_log(flight.path)
    states = list(log.records(schema.STATE))
    assert [r.state for r in states] == flight.states
    refs = list(log.records(schema.REFERENCE_TRAJECTORY, schema.REFERENCE_ATTITUDE))
    assert [(r.segment, r.point) for r in refs] == flight.references
    assert [r.t for r in refs] == [s.t for s in flight.states]
    controls = list(log.records(schema.CONTROL))
    assert [c.control for c in controls] == flight.controls
    assert [c.t for c in controls] == [s.t for s in flight.states]
    setpoints = [(s.type_mask, s.q, s.body_rates, s.thrust, s.latency_s) for s in log.records(schema.SETPOINT)]
    assert setpoints == flight.setpoints
    fields = ("hover_thrust", "variance", "valid", "in_air", "accel_z", "thrust_z", "innovation",
              "innovation_variance", "test_ratio", "accel_noise_var")  # fmt: skip
    hover = [(h.t, *(getattr(h, f) for f in fields)) for h in log.records(schema.HOVER_THRUST)]
    assert hover == [(s.t, h.estimate.hover_thrust, h.estimate.hover_thrust_var, h.estimate.valid, h.in_air,
                      h.accel_z, h.thrust_z, h.estimate.innov, h.estimate.innov_var, h.estimate.test_ratio,
                      h.estimate.accel_var) for s, h in zip(flight.states, flight.hover, strict=True)]  # fmt: skip
    events = [(e.kind, e.text, e.fields) for e in log.records(schema.EVENTS)]
    assert events == flight.events
    # Every record of one step carries the step's log time: the recorder's clock when step() was called.
    step_ns = [r.log_time_ns for r in states]
    assert [r.log_time_ns for r in controls] == step_ns == [r.log_time_ns for r in log.records(schema.SETPOINT)]


def test_non_finite_values_read_back_natively(tmp_path: Path) -> None:
    """NaN (with its payload and sign), infinities and -0.0 go through bit for bit, in the typed records and for an
    independent ROS 1 decoder alike."""
    path = tmp_path / "nan.mcap"
    odd_nan = struct.unpack("<d", struct.pack("<Q", 0xFFF8_0000_DEAD_BEEF))[0]
    x = (math.inf, -math.inf, -0.0)
    v = (math.nan, odd_nan, 5e-324)
    R = ((math.nan,) * 3,) * 3
    control = ControlOutput(math.nan, (0.0, -0.0, math.inf), R, (0.0,) * 3, (0.0,) * 3, (math.nan,) * 3, (0.0,) * 3,
                            (0.0,) * 3, (0.0,) * 3, -math.inf)  # type: ignore[arg-type]  # fmt: skip
    with Recorder(path, epoch_ns=0, clock=ManualClock()) as rec:
        rec.step(RigidBodyState(1.0, x, v, R), control=control, setpoint=AttitudeSetpoint((1.0, 0.0, 0.0, 0.0), 0.5))
    log = open_log(path)
    (s,) = log.records(schema.STATE)
    assert [_bits(a) for a in (*s.state.x, *s.state.v)] == [_bits(a) for a in (*x, *v)]
    assert all(math.isnan(a) for row in s.state.R for a in row)
    (c,) = log.records(schema.CONTROL)
    assert math.isnan(c.control.f) and c.control.Psi == -math.inf
    assert [_bits(a) for a in c.control.M] == [_bits(a) for a in control.M]
    (sp,) = log.records(schema.SETPOINT)
    assert math.isnan(sp.latency_s)  # the default: no latency measured
    ((_, state),) = _decoded(path, schema.STATE)
    assert [_bits(a) for a in (*_vec(state.x), *_vec(state.v))] == [_bits(a) for a in (*x, *v)]
    # A degenerate attitude (a controller gone wrong) is still logged: its quaternion and angles are NaN.
    assert all(math.isnan(a) for a in (*_quat_wxyz(state.q), state.euler.roll, state.euler.pitch, state.euler.yaw))
    ((_, ctl),) = _decoded(path, schema.CONTROL)
    assert all(math.isnan(a) for a in _quat_wxyz(ctl.q_c))


def test_link_frames_are_recorded_with_their_times(tmp_path: Path) -> None:
    path = tmp_path / "frames.mcap"
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    rx = Frame(50.25, "rx", mavlink.MAVLink_heartbeat_message(2, 12, 0, 0, 4, 3).pack(mav), ("127.0.0.1", 14580))
    tx = Frame(50.5, "tx", mavlink.MAVLink_system_time_message(1, 2).pack(mav), ("127.0.0.1", 14580))
    with Recorder(path, epoch_ns=0) as rec:
        rec.frame(rx)
        rec.frame(tx)
    log = open_log(path)
    assert [(r.direction, r.log_time_ns, r.data) for r in log.records(schema.MAVLINK_IN, schema.MAVLINK_OUT)] == [
        ("in", 50_250_000_000, rx.data),
        ("out", 50_500_000_000, tx.data),
    ]


def test_derived_fields_for_plots(flight: Flight) -> None:
    """The quaternion and Euler angles written beside each attitude matrix, checked against computations that share
    no code with the recorder's: the quaternion from the rotation vector the matrix was made from, the matrix
    rebuilt from the angles."""
    states = _decoded(flight.path, schema.STATE)
    controls = _decoded(flight.path, schema.CONTROL)
    assert len(states) == len(controls) == len(flight.states)
    for (_, state), (_, control), s, w in zip(states, controls, flight.states, flight.rotations, strict=True):
        assert _flat(s.R) == list(state.R)
        q = _quat_wxyz(state.q)
        expected = _quat_of_rotation_vector(w)
        if expected[0] < 0:
            expected = tuple(-c for c in expected)
        assert q == pytest.approx(expected, abs=1e-12)
        assert q[0] >= 0.0 and sum(c * c for c in q) == pytest.approx(1.0, abs=1e-14)
        e = state.euler
        assert abs(e.pitch) <= math.pi / 2 and -math.pi <= e.roll <= math.pi and -math.pi <= e.yaw <= math.pi
        assert _flat(_rot_of_euler(e.roll, e.pitch, e.yaw)) == pytest.approx(list(state.R), abs=1e-12)
        assert _quat_wxyz(control.q_c) == q  # R_c is R in the synthetic flight
        ec = control.euler_c
        assert (ec.roll, ec.pitch, ec.yaw) == (e.roll, e.pitch, e.yaw)
    tilt = [ref for _, ref in _decoded(flight.path, schema.REFERENCE_ATTITUDE)]
    assert tilt
    for ref in tilt:
        assert _quat_wxyz(ref.q) == pytest.approx(_quat_of_rotation_vector(TILT), abs=1e-12)
        assert (ref.euler.roll, ref.euler.pitch, ref.euler.yaw) == pytest.approx((TILT[0], 0.0, 0.0), abs=1e-12)


def test_every_data_message_decodes_the_same_with_an_independent_ros1_decoder(flight: Flight) -> None:
    """Each ros1msg schema in the log parses as a ROS 1 message definition (mcap-ros1-support generates a class
    from it), its layout is exactly the encoded one (the class reads each message to its end and writes it back byte
    for byte), and the values it reads are the typed records'."""
    with open(flight.path, "rb") as f:
        raw = {}
        for _, channel, message in make_reader(f).iter_messages():
            raw.setdefault(channel.topic, []).append(message.data)
    log = open_log(flight.path)
    for channel in schema.DATA_CHANNELS:
        decoded = [m for _, m in _decoded(flight.path, channel.topic)]
        records = list(log.records(channel.topic))
        assert len(decoded) == len(records) == len(raw[channel.topic]) > 0, channel.topic
        for message, data in zip(decoded, raw[channel.topic], strict=True):
            out = io.BytesIO()
            message.serialize(out)
            assert out.getvalue() == data, channel.topic
            assert channel.decode(data) == tuple(_ros1_values(channel, message)), channel.topic


def _ros1_values(channel: schema.Channel, message: Any) -> Iterator[Any]:
    """A decoded ROS 1 message's non-derived fields, in the project's shapes."""
    for f in channel.inputs:
        value = getattr(message, f.name)
        match f.kind:
            case schema.Kind.VEC3:
                yield _vec(value)
            case schema.Kind.QUAT:
                yield _quat_wxyz(value)
            case schema.Kind.MAT3:
                yield _matrix(value)
            case schema.Kind.BYTES:
                yield bytes(value)
            case _:
                yield value


def test_the_ros1msg_schemas_document_every_field() -> None:
    for channel in schema.DATA_CHANNELS:
        text = channel.schema_text
        assert text.startswith(f"# {channel.description}\n")
        for f in channel.fields:
            line = next(x for x in text.splitlines() if x.split("  #")[0] == f"{f.kind.ros_type} {f.name}")
            assert f.description in line and (not f.unit or f"[{f.unit}]" in line), line


def test_the_view_schemas_are_foxgloves(flight: Flight) -> None:
    """Foxglove's own protobuf schemas, as foxglove-sdk ships them: names, fields and enums as Foxglove publishes,
    so its 3-D and Log panels treat these channels as their own."""
    with open(flight.path, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    stored = {ch.topic: summary.schemas[ch.schema_id] for ch in summary.channels.values()}
    names = {schema.TF: "FrameTransform", schema.TF_STATIC: "FrameTransform", schema.VEHICLE_POSE: "PoseInFrame",
             schema.REFERENCE_POSE: "PoseInFrame", schema.PLAN_PATH: "SceneUpdate", schema.LOG: "Log"}  # fmt: skip
    for topic, name in names.items():
        assert stored[topic].name == f"foxglove.{name}"
        assert stored[topic].encoding == "protobuf"
    messages = {}
    for topic in names:
        for file in FileDescriptorSet.FromString(stored[topic].data).file:
            for m in file.message_type:
                messages[f"{file.package}.{m.name}"] = m
    fields = {name: [f.name for f in m.field] for name, m in messages.items()}
    assert fields["foxglove.FrameTransform"] == ["timestamp", "parent_frame_id", "child_frame_id", "translation",
                                                 "rotation"]  # fmt: skip
    assert fields["foxglove.Quaternion"] == ["x", "y", "z", "w"]
    assert fields["foxglove.PoseInFrame"] == ["timestamp", "frame_id", "pose"]
    assert fields["foxglove.Pose"] == ["position", "orientation"]
    assert fields["foxglove.Log"] == ["timestamp", "level", "message", "name", "file", "line"]
    assert fields["foxglove.SceneUpdate"] == ["deletions", "entities"]
    assert fields["foxglove.SceneEntity"][:5] == ["timestamp", "frame_id", "id", "lifetime", "frame_locked"]
    assert "lines" in fields["foxglove.SceneEntity"]
    assert fields["google.protobuf.Timestamp"] == ["seconds", "nanos"]
    (level,) = messages["foxglove.Log"].enum_type
    assert [(v.name, v.number) for v in level.value] == [("UNKNOWN", 0), ("DEBUG", 1), ("INFO", 2), ("WARNING", 3),
                                                         ("ERROR", 4), ("FATAL", 5)]  # fmt: skip
    (line_type,) = messages["foxglove.LinePrimitive"].enum_type
    assert [v.name for v in line_type.value] == ["LINE_STRIP", "LINE_LOOP", "LINE_LIST"]
    assert (views.UNKNOWN, views.DEBUG, views.INFO, views.WARNING, views.ERROR, views.FATAL) == (0, 1, 2, 3, 4, 5)


def _rotate(q: Any, v: Vec3) -> Vec3:
    return matvec(quat_to_rot((q.w, q.x, q.y, q.z)), v)


def test_ned_hangs_under_an_enu_world_and_the_body_moves_in_ned(flight: Flight) -> None:
    ((_, static),) = _decoded(flight.path, schema.TF_STATIC)
    assert (static.parent_frame_id, static.child_frame_id) == ("world", "ned")
    assert _vec(static.translation) == (0.0, 0.0, 0.0)
    rotate = lambda v: _rotate(static.rotation, v)  # noqa: E731
    assert rotate((1.0, 0.0, 0.0)) == pytest.approx((0.0, 1.0, 0.0))  # north is ENU y
    assert rotate((0.0, 1.0, 0.0)) == pytest.approx((1.0, 0.0, 0.0))  # east is ENU x
    assert rotate((0.0, 0.0, 1.0)) == pytest.approx((0.0, 0.0, -1.0))  # down is -z
    states = dict(_decoded(flight.path, schema.STATE))
    tfs = _decoded(flight.path, schema.TF)
    assert len(tfs) > 5
    for t_ns, tf in tfs:
        state = states[t_ns]
        assert (tf.parent_frame_id, tf.child_frame_id) == ("ned", "body")
        assert (tf.timestamp.seconds, tf.timestamp.nanos) == (t_ns // 10**9, t_ns % 10**9)
        assert _vec(tf.translation) == _vec(state.x)
        for axis in ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)):
            assert _rotate(tf.rotation, axis) == pytest.approx(matvec(_matrix(state.R), axis), abs=1e-12)
    for t_ns, pose in _decoded(flight.path, schema.VEHICLE_POSE):
        state = states[t_ns]
        assert pose.frame_id == "ned" and (pose.timestamp.seconds, pose.timestamp.nanos) == divmod(t_ns, 10**9)
        assert _vec(pose.pose.position) == _vec(state.x)
        assert _rotate(pose.pose.orientation, (1.0, 0.0, 0.0)) == pytest.approx(matvec(_matrix(state.R), (1, 0, 0)))
    references = dict(_decoded(flight.path, schema.REFERENCE_TRAJECTORY))
    for t_ns, pose in _decoded(flight.path, schema.REFERENCE_POSE):
        ref = references[t_ns]
        assert _vec(pose.pose.position) == _vec(ref.x)
        b1 = _vec(ref.b1)
        heading = _rotate(pose.pose.orientation, (1.0, 0.0, 0.0))  # level, facing b1
        assert heading == pytest.approx((b1[0], b1[1], 0.0), abs=1e-12)


def test_planned_paths_accumulate_in_one_scene(flight: Flight) -> None:
    updates = _decoded(flight.path, schema.PLAN_PATH)
    assert len(updates) == len(flight.paths) == 2
    for n, (_, update) in enumerate(updates, start=1):
        assert [e.id for e in update.entities] == list(flight.paths)[:n]  # every update carries all paths so far
    last = updates[-1][1]
    for entity in last.entities:
        assert entity.frame_id == "ned"
        (line,) = entity.lines
        assert line.type == 0  # LINE_STRIP
        assert [(p.x, p.y, p.z) for p in line.points] == flight.paths[entity.id]


# --- metadata, events ------------------------------------------------------------------------------------------------


def test_plan_settings_and_version_are_in_the_log(tmp_path: Path) -> None:
    @dataclass(frozen=True)
    class Vehicle:
        mass: float = 1.0
        inertia: tuple[float, float, float] = (0.025, 0.025, 0.030)

    plan = tmp_path / "hover.toml"
    plan.write_bytes(b'name = "hover"\n[[segment]]\nkind = "hover"\n')
    path = tmp_path / "meta.mcap"
    with Recorder(path, plan="hover", plan_file=plan, settings={"vehicle": Vehicle(), "controller": {"k_x": [4, 4, 6]}},
                  metadata={"operator": "test"}):  # fmt: skip
        pass
    log = open_log(path)
    assert log.plan == "hover"
    info = log.metadata["offboard"]
    assert info["version"] == __version__ and info["operator"] == "test"
    assert info["frames"] == "world ENU (root) -> ned (static) -> body FRD"
    assert info["foxglove_sdk"] and info["pymavlink"] and info["started_utc"]
    assert log.metadata["vehicle"] == {"mass": "1.0", "inertia": "[0.025, 0.025, 0.03]"}
    assert log.metadata["controller"] == {"k_x": "[4, 4, 6]"}
    assert log.attachments["hover.toml"].data == plan.read_bytes()
    assert log.attachments["hover.toml"].media_type == "application/toml"
    assert json.loads(log.attachments["vehicle.json"].data) == {"mass": 1.0, "inertia": [0.025, 0.025, 0.03]}
    assert log.attachments["controller.json"].media_type == "application/json"


def test_events_need_their_fields_and_show_in_the_log_panel(tmp_path: Path) -> None:
    path = tmp_path / "events.mcap"
    with Recorder(path, epoch_ns=0, clock=ManualClock()) as rec:
        with pytest.raises(ValueError, match="mode"):
            rec.event(EventKind.SEGMENT_START, "hover", name="hover")
        with pytest.raises(TypeError):
            rec.event("note", "unserialisable", value=object())
        rec.event(EventKind.ARMED, "before any step")  # no vehicle time yet: null in JSON, NaN when read
        rec.step(RigidBodyState(2.25))
        rec.event(EventKind.FAILSAFE, "offboard link lost", reason="link_lost")
        rec.event(EventKind.STATUSTEXT, "Preflight Fail: EKF", severity=2)
        rec.event(EventKind.STATUSTEXT, "Takeoff detected", severity=6)
        rec.event(EventKind.STATUSTEXT, "odd", severity=99)
        rec.event("note", "a free-form event", t=3.5, detail=1.5, where=(1.0, math.nan))
    logged = [m for _, m in _decoded(path, schema.LOG)]
    assert [m.level for m in logged] == [2, 4, 5, 2, 0, 2]
    assert {m.name for m in logged} == {"offboard"}
    assert logged[1].message == "failsafe: offboard link lost reason=link_lost"
    assert logged[0].message == "armed: before any step"
    events = list(open_log(path).records(schema.EVENTS))
    assert math.isnan(events[0].t) and events[1].t == 2.25
    assert (events[1].kind, events[1].text, events[1].fields) == ("failsafe", "offboard link lost",
                                                                  {"reason": "link_lost"})  # fmt: skip
    note = events[-1]
    assert (note.kind, note.t, note.fields) == ("note", 3.5, {"detail": 1.5, "where": [1.0, None]})
    for _, body in _decoded(path, schema.EVENTS):  # the JSON carries what its JSON Schema requires
        assert set(schema.EVENT_SCHEMA["required"]) <= set(body) <= set(schema.EVENT_SCHEMA["properties"])


def test_attachments_can_be_added_during_the_flight(tmp_path: Path) -> None:
    path = tmp_path / "attach.mcap"
    with Recorder(path) as rec:
        rec.step(RigidBodyState(1.0))
        rec.attach("params.txt", b"MPC_XY_P 0.95\n", "text/plain")
    attachment = open_log(path).attachments["params.txt"]
    assert (attachment.data, attachment.media_type) == (b"MPC_XY_P 0.95\n", "text/plain")


# --- lifecycle -------------------------------------------------------------------------------------------------------


def test_leaving_the_with_block_by_an_exception_still_finishes_the_file(tmp_path: Path) -> None:
    path = tmp_path / "raise.mcap"
    with pytest.raises(RuntimeError), Recorder(path) as rec:
        rec.step(RigidBodyState(1.0))
        raise RuntimeError("controller blew up")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        log = open_log(path)
    assert log.complete and [r.state.t for r in log.records(schema.STATE)] == [1.0]


def test_recording_after_close_is_an_error_and_close_is_idempotent(tmp_path: Path) -> None:
    path = tmp_path / "closed.mcap"
    rec = Recorder(path)
    rec.step(RigidBodyState(1.0))
    rec.close()
    rec.close()
    for record in (
        lambda: rec.step(RigidBodyState()),
        lambda: rec.mavlink_in(1.0, b"x"),
        lambda: rec.mavlink_out(1.0, b"x"),
        lambda: rec.event("note"),
        lambda: rec.plan_path("hover", [(0.0, 0.0, 0.0)]),
        lambda: rec.attach("a.txt", b""),
        rec.flush,
    ):
        with pytest.raises(ValueError, match="closed"):
            record()
    assert [r.state.t for r in open_log(path).records(schema.STATE)] == [1.0]


def test_flush_puts_everything_recorded_so_far_on_disk(tmp_path: Path) -> None:
    flight, rec = fly_synthetic(tmp_path / "open.mcap", steps=60, close=False)
    rec.flush()
    with pytest.warns(TruncatedLogWarning, match=r"recovered \d+ messages"):
        partial = open_log(flight.path)
    assert not partial.complete
    assert [r.state for r in partial.records(schema.STATE)] == flight.states
    assert [(e.kind, e.text, e.fields) for e in partial.records(schema.EVENTS)] == flight.events
    assert partial.metadata["offboard"]["plan"] == "synthetic"
    rec.close()
    assert open_log(flight.path).complete


def test_the_periodic_flush_runs_on_the_recorder_clock(tmp_path: Path) -> None:
    """Without any flush() call, a step past ``flush_interval_s`` on the recorder's clock writes out what was
    recorded; steps before it do not."""
    clock = ManualClock(0.0)
    path = tmp_path / "periodic.mcap"
    rec = Recorder(path, clock=clock, flush_interval_s=1.0, fsync=False)
    try:
        for n in range(10):
            clock.t = 0.05 * n
            rec.step(RigidBodyState(float(n)))
        assert _state_times(path) == []  # still in the open chunk
        clock.t = 1.0
        rec.step(RigidBodyState(10.0))
        assert _state_times(path) == [float(n) for n in range(11)]
    finally:
        rec.close()


def test_a_malformed_record_is_left_out_and_reported_at_close(tmp_path: Path) -> None:
    path = tmp_path / "malformed.mcap"
    rec = Recorder(path)
    rec.step(RigidBodyState(1.0))
    rec.step(RigidBodyState(1.5, x=(1.0, 2.0)))  # type: ignore[arg-type]  # a 2-vector: fails only when encoded
    rec.mavlink_in(1.6, None)  # type: ignore[arg-type]
    rec.step(RigidBodyState(2.0))
    with pytest.warns(RuntimeWarning, match=r"malformed\.mcap: 2 record\(s\) could not be encoded.*values to unpack"):
        rec.close()
    log = open_log(path)
    assert [r.state.t for r in log.records(schema.STATE)] == [1.0, 2.0]
    assert list(log.records(schema.MAVLINK_IN)) == []


def test_a_log_that_cannot_be_created_is_one_line_naming_it(tmp_path: Path) -> None:
    target = tmp_path / "no-such-dir" / "flight.mcap"
    with pytest.raises(LogError) as err:
        Recorder(target)
    assert str(err.value) == f"{target}: cannot create the flight log: No such file or directory"
    with pytest.raises(LogError, match=r"missing\.toml: cannot attach the plan") as err:
        Recorder(tmp_path / "ok.mcap", plan_file=tmp_path / "missing.toml")
    assert "\n" not in str(err.value)


@pytest.mark.skipif(not Path("/dev/full").exists(), reason="needs /dev/full")
def test_a_full_disk_at_open_is_one_line() -> None:
    with pytest.raises(LogError) as err:
        Recorder("/dev/full")
    assert str(err.value).startswith("/dev/full: cannot write the flight log: ") and "\n" not in str(err.value)


OPEN_FULL = r"""
from offboard.log.recorder import Recorder
from offboard.log.schema import LogError
try:
    Recorder("/dev/full")
except LogError as exc:
    print(exc)
"""


@pytest.mark.skipif(not Path("/dev/full").exists(), reason="needs /dev/full")
def test_a_full_disk_at_open_says_so_and_nothing_else() -> None:
    done = subprocess.run([sys.executable, "-c", OPEN_FULL], capture_output=True, text=True, timeout=60, check=True)
    assert done.stdout == "/dev/full: cannot write the flight log: No space left on device\n"
    assert done.stderr == ""


# --- the process: a full disk, signals, kill -9, no close() ---------------------------------------------------------

CHILD = r"""
import resource, signal, sys
from offboard.control.setpoint import AttitudeSetpoint
from offboard.log.recorder import Recorder
from offboard.log.schema import LogError
from offboard.state import RigidBodyState

how, path, interval = sys.argv[1], sys.argv[2], float(sys.argv[3])
# Ctrl-C in a terminal raises KeyboardInterrupt; a program started from a background job (as CI may run the suite)
# inherits SIGINT ignored, and would never see it.
signal.signal(signal.SIGINT, signal.default_int_handler)
if how == "sigterm":
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))  # what the runner does: SIGTERM ends the flight
now = [0.0]
rec = Recorder(path, clock=lambda: now[0], flush_interval_s=interval)
setpoint = AttitudeSetpoint((1.0, 0.0, 0.0, 0.0), 0.5)
n = 0

def step():
    global n
    now[0] = (n + 1) * 0.004  # 250 Hz on the recorder's clock
    rec.step(RigidBodyState(float(n)), setpoint=setpoint, latency_s=0.001)
    n += 1

if how == "batches":  # record 100 steps per line on stdin; never flush explicitly
    for line in sys.stdin:
        for _ in range(100):
            step()
        print(n, flush=True)
elif how == "no-close":  # end the program with the recorder still open
    for _ in range(1000):
        step()
elif how == "disk-full":  # the file may grow by little once open: every write past that fails (EFBIG)
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    resource.setrlimit(resource.RLIMIT_FSIZE, (200_000, resource.RLIM_INFINITY))
    for _ in range(5000):
        step()  # must never raise
        if n % 500 == 0:
            rec.mavlink_in(now[0], b"\xfd" * 40)
            rec.event("note", "still flying", n=n)
            rec.plan_path("hover", [(0.0, 0.0, float(n))])
            rec.attach(f"{n}.txt", b"x" * 1000)
    print("steps", n, flush=True)
    try:
        rec.flush()
    except LogError as exc:
        print("flush:", exc, flush=True)
    try:
        rec.close()
    except LogError as exc:
        print("close:", exc, flush=True)
else:
    with rec:
        for _ in range(500):
            step()
        rec.flush()
        print("flushed", flush=True)
        while True:  # flat out, telling the parent how far it got now and then
            step()
            if n % 2000 == 0:
                print(n, flush=True)
"""


@pytest.fixture
def spawn() -> Iterator[Callable[..., subprocess.Popen[str]]]:
    """Starts the recording child program; kills each one by its PID when the test ends, passed or not."""
    started: list[subprocess.Popen[str]] = []

    def start(how: str, path: Path, flush_interval_s: float = 0.2) -> subprocess.Popen[str]:
        started.append(subprocess.Popen(
            [sys.executable, "-c", CHILD, how, str(path), str(flush_interval_s)],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        ))  # fmt: skip
        return started[-1]

    yield start
    for process in started:
        if process.poll() is None:
            process.kill()
        process.communicate()


def _state_times(path: Path) -> list[float]:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", TruncatedLogWarning)
        return [r.state.t for r in open_log(path).records(schema.STATE)]


def _wait_flushed(child: subprocess.Popen[str]) -> None:
    assert child.stdout is not None
    assert child.stdout.readline().strip() == "flushed", child.stderr.read() if child.stderr else ""


def test_a_write_failure_mid_flight_never_reaches_the_control_loop(tmp_path: Path, spawn) -> None:
    """A real failed write: the child may not grow the file past 200 kB (RLIMIT_FSIZE, as a full disk would stop
    it). Every recording call goes on without an exception; flush() and close() raise one LogError line naming the
    file; what was written before is readable."""
    path = tmp_path / "failing.mcap"
    child = spawn("disk-full", path, 0.04)
    out, err = child.communicate(timeout=60)
    assert child.returncode == 0, err
    lines = out.splitlines()
    assert lines[0] == "steps 5000", out + err  # no call of the control loop raised
    assert lines[1].startswith(f"flush: {path}: writing the flight log failed: "), out
    assert lines[2].startswith(f"close: {path}: writing the flight log failed: "), out
    assert len(lines) == 3 and "Traceback" not in err
    assert path.stat().st_size <= 200_000
    times = _state_times(path)
    assert 0 < len(times) < 5000 and times == [float(i) for i in range(len(times))]


def test_kill_9_while_writing_flat_out_leaves_a_readable_prefix(tmp_path: Path, spawn) -> None:
    path = tmp_path / "killed.mcap"
    child = spawn("flat-out", path)
    _wait_flushed(child)
    assert child.stdout is not None
    while int(child.stdout.readline()) < 20_000:  # many more chunks written while it runs flat out
        pass
    child.kill()
    child.wait()
    with pytest.warns(TruncatedLogWarning, match=r"recovered \d+ messages up to t=\d+\.\d s \(log was not closed"):
        log = open_log(path)
    times = [r.state.t for r in log.records(schema.STATE)]
    assert len(times) > 10_000 and times == [float(i) for i in range(len(times))]
    assert sum(1 for _ in log.records(schema.SETPOINT)) in (len(times) - 1, len(times))


def test_the_periodic_flush_bounds_what_a_kill_9_loses(tmp_path: Path, spawn) -> None:
    """Without any explicit flush, a step that finds the flush interval passed on the recorder's clock (0.04 s: 10
    steps here, far fewer than a chunk holds) writes out what was recorded, so a kill -9 loses at most the last
    interval's steps."""
    path = tmp_path / "batches.mcap"
    child = spawn("batches", path, 0.04)
    assert child.stdin is not None and child.stdout is not None
    for batch in range(1, 4):
        child.stdin.write("go\n")
        child.stdin.flush()
        recorded = int(child.stdout.readline())  # the child now waits for the next line: the file holds still
        assert recorded == 100 * batch
        times = _state_times(path)
        assert times == [float(i) for i in range(len(times))]
        assert recorded - 10 <= len(times) <= recorded
    child.kill()
    child.wait()
    times = _state_times(path)
    assert 290 <= len(times) <= 300 and times == [float(i) for i in range(len(times))]


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["ctrl-c", "sigterm"])
def test_ctrl_c_and_sigterm_finish_the_file(tmp_path: Path, sig: signal.Signals, spawn) -> None:
    path = tmp_path / "signalled.mcap"
    child = spawn("sigterm" if sig == signal.SIGTERM else "run", path)
    _wait_flushed(child)
    child.send_signal(sig)
    _, err = child.communicate(timeout=30)
    assert child.returncode == (143 if sig == signal.SIGTERM else -signal.SIGINT), err  # Python re-raises SIGINT
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        log = open_log(path)
    assert log.complete
    times = [r.state.t for r in log.records(schema.STATE)]
    assert len(times) >= 500 and times == [float(i) for i in range(len(times))]
    assert sum(1 for _ in log.records(schema.SETPOINT)) in (len(times) - 1, len(times))


def test_a_program_that_ends_without_close_still_finishes_the_file(tmp_path: Path, spawn) -> None:
    path = tmp_path / "no-close.mcap"
    child = spawn("no-close", path)
    _, err = child.communicate(timeout=30)
    assert child.returncode == 0, err
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        log = open_log(path)
    assert log.complete and [r.state.t for r in log.records(schema.STATE)] == [float(i) for i in range(1000)]


def test_view_decimation_keeps_the_data_channels_whole(tmp_path: Path) -> None:
    """The 3-D view channels are thinned to 50 Hz; the state channel that plots and replays read is not."""
    flight = fly_synthetic(tmp_path / "decimated.mcap", steps=50)[0]
    log = open_log(flight.path)
    assert log.channels[schema.STATE].message_count == 50
    expected = 50 * STEP_S * 1e9 / VIEW_PERIOD_NS
    assert log.channels[schema.TF].message_count == pytest.approx(expected, abs=1)
    assert log.channels[schema.VEHICLE_POSE].message_count == log.channels[schema.TF].message_count
    assert log.channels[schema.REFERENCE_POSE].message_count == pytest.approx(expected, abs=1)
