"""The flight recorder: every channel with its schema, exact MAVLink bytes, values back bit for bit, frames for
Foxglove, and a file that survives Ctrl-C, SIGTERM, a normal exit without close(), and kill -9.

Logs are written from a synthetic closed loop (a vehicle that lags a hover-then-circle reference, made-up controller
outputs, real MAVLink bytes packed with pymavlink) and read back with the plain ``mcap`` reader.
"""

from __future__ import annotations

import base64
import itertools
import json
import math
import signal
import subprocess
import sys
import time
import warnings
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import pytest
from mcap.reader import make_reader
from pymavlink.dialects.v20 import common as mavlink

from offboard import __version__
from offboard.control.lee import ControlOutput
from offboard.control.thrust import HoverThrustTracker, track
from offboard.geometry import Mat3, Quat, Vec3, matvec, quat_to_rot, rot_to_quat, so3_exp
from offboard.link.transport import Frame
from offboard.log import schema
from offboard.log.reader import TruncatedLogWarning, open_log
from offboard.log.recorder import Recorder
from offboard.log.schema import EventKind, LogError
from offboard.reference import AttitudePoint, TrajectoryPoint
from offboard.state import RigidBodyState

STEP_S = 0.004  # 250 Hz control
VIEW_PERIOD_NS = 20_000_000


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
    references: list[tuple[str, TrajectoryPoint | AttitudePoint]] = field(default_factory=list)
    controls: list[ControlOutput] = field(default_factory=list)
    setpoints: list[tuple[int, Quat, Vec3, float, float]] = field(default_factory=list)
    hover: list[HoverThrustTracker] = field(default_factory=list)
    events: list[tuple[str, str, dict]] = field(default_factory=list)
    paths: dict[str, list[Vec3]] = field(default_factory=dict)


SEGMENTS = (("hover", "position"), ("circle", "position"), ("tilt", "attitude"))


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
    return AttitudePoint(R=so3_exp((0.1, 0.0, 0.0)), Omega=(0.2, 0.0, 0.0), dOmega=(0.0, 0.0, 0.0))


def fly_synthetic(
    path: Path, steps: int = 200, *, flush_every: int | None = None, close: bool = True, **recorder_kwargs
) -> tuple[Flight, Recorder]:
    """A vehicle at 250 Hz that follows its reference with a first-order lag, recorded as the runner will."""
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
        R = so3_exp((0.01 * math.sin(k), -0.02 * math.cos(k), 0.003 * k))
        Omega = (0.01 * k, -0.02, 0.3)
        state = RigidBodyState(t_vehicle, x, v, R, Omega)  # type: ignore[arg-type]
        q = rot_to_quat(R)
        boot_ms = round(t_vehicle * 1e3)
        att = _pack(vehicle, mavlink.MAVLink_attitude_quaternion_message(boot_ms, *q, *Omega, [0.0, 0.0, 0.0, 0.0]))
        pos = _pack(vehicle, mavlink.MAVLink_local_position_ned_message(boot_ms, *x, *v))
        t_recv = clock.t - 0.0007
        for data in (att, pos):
            rec.mavlink_in(t_recv, data)
            flight.datagrams_in.append((t_recv, data))
        rec.state(state)
        flight.states.append(state)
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
        rec.reference(ref, name)
        flight.references.append((name, ref))
        e_x = tuple(xi - ti for xi, ti in zip(x, target, strict=True))
        M = (0.01, -0.02, 0.001 * k)
        out = ControlOutput(9.81 + k * 1e-3, M, R, Omega, (0.0, 0.1, 0.0), e_x, v, (0.01, 0.0, -0.01), (0.0, 0.02, 0.0),
                         1e-4 * k)  # type: ignore[arg-type]  # fmt: skip
        rec.control(out)
        flight.controls.append(out)
        type_mask, thrust, latency = 7, 0.49 + 1e-4 * k, 0.0007 + 1e-6 * k
        tracker = HoverThrustTracker.start(state) if tracker is None else track(tracker, state, thrust)
        rec.hover_thrust(tracker)
        flight.hover.append(tracker)
        t_send = clock.t
        sent = _pack(app, mavlink.MAVLink_set_attitude_target_message(boot_ms, 1, 1, type_mask, q, 0, 0, 0, thrust))
        rec.mavlink_out(t_send, sent)
        flight.datagrams_out.append((t_send, sent))
        rec.setpoint(type_mask, q, (0.0, 0.0, 0.0), thrust, latency)
        flight.setpoints.append((type_mask, q, (0.0, 0.0, 0.0), thrust, latency))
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


def _mcap_messages(path: Path, topic: str) -> list:
    with open(path, "rb") as f:
        return [(m.log_time, json.loads(m.data)) for _, _, m in make_reader(f).iter_messages(topics=[topic])]


def _view_times_ok(view_ns: list[int], source_ns: list[int]) -> bool:
    """At most 50 Hz, never skipping more than one source step past the period."""
    gaps = [b - a for a, b in itertools.pairwise(view_ns)]
    step = max(b - a for a, b in itertools.pairwise(source_ns))
    return set(view_ns) <= set(source_ns) and all(VIEW_PERIOD_NS <= g < VIEW_PERIOD_NS + step for g in gaps)


def test_every_channel_has_its_schema_encoding_and_message_count(flight: Flight) -> None:
    with open(flight.path, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None and summary.statistics is not None
    channels = {ch.topic: ch for ch in summary.channels.values()}
    assert set(channels) == {spec.topic for spec in schema.CHANNELS}
    for spec in schema.CHANNELS:
        ch = channels[spec.topic]
        assert ch.message_encoding == "json"
        assert summary.schemas[ch.schema_id].name == spec.schema_name
        assert summary.schemas[ch.schema_id].encoding == "jsonschema"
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
    state_ns = [t for t, _ in _mcap_messages(flight.path, schema.STATE)]
    for topic in (schema.TF, schema.VEHICLE_POSE):
        assert _view_times_ok([t for t, _ in _mcap_messages(flight.path, topic)], state_ns)
    reference_ns = [t for t, _ in _mcap_messages(flight.path, schema.REFERENCE_TRAJECTORY)]
    assert _view_times_ok([t for t, _ in _mcap_messages(flight.path, schema.REFERENCE_POSE)], reference_ns)


def test_raw_mavlink_bytes_round_trip_exactly_and_reparse(flight: Flight) -> None:
    for topic, sent in ((schema.MAVLINK_IN, flight.datagrams_in), (schema.MAVLINK_OUT, flight.datagrams_out)):
        logged = _mcap_messages(flight.path, topic)
        assert len(logged) == len(sent)
        parser = mavlink.MAVLink(None)
        for (t_ns, body), (t, data) in zip(logged, sent, strict=True):
            raw = base64.b64decode(body["data"])
            assert raw == data
            assert t_ns == round(t * 1e9)
            (msg,) = parser.parse_buffer(raw)
            assert msg.get_msgbuf() == data
            frame = body["frames"][0]
            assert (frame["msgid"], frame["name"]) == (msg.get_msgId(), msg.get_type())
            assert (frame["sysid"], frame["compid"], frame["seq"]) == (msg.get_srcSystem(), msg.get_srcComponent(),
                                                                         msg.get_seq())  # fmt: skip


def test_frame_headers_walk_datagrams_of_several_and_signed_frames() -> None:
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
    assert schema.frame_headers(a + b + c) == [(0, 7, 8, 0), (2, 7, 8, 1), (0, 7, 8, 2)]
    assert schema.frame_headers(a + b[:-1]) == [(0, 7, 8, 0)]  # a torn frame is not a frame
    assert schema.frame_headers(b"\x00garbage" + a) == []
    body = json.loads(schema.encode_datagram(b"\x00garbage"))
    assert base64.b64decode(body["data"]) == b"\x00garbage" and body["frames"] == []


def test_values_read_back_bit_for_bit(flight: Flight) -> None:
    log = open_log(flight.path)
    states = [r.state for r in log.records(schema.STATE)]
    assert states == flight.states
    refs = list(log.records(schema.REFERENCE_TRAJECTORY, schema.REFERENCE_ATTITUDE))
    assert [(r.segment, r.point) for r in refs] == flight.references
    assert [r.t for r in refs] == [s.t for s in flight.states]
    controls = list(log.records(schema.CONTROL))
    assert [ControlOutput(*(getattr(c, f) for f in ControlOutput.__slots__)) for c in controls] == flight.controls
    setpoints = [(s.type_mask, s.q, s.body_rates, s.thrust, s.latency_s) for s in log.records(schema.SETPOINT)]
    assert setpoints == flight.setpoints
    fields = ("hover_thrust", "variance", "valid", "in_air", "accel_z", "thrust_z", "innovation",
              "innovation_variance", "test_ratio", "accel_noise_var")  # fmt: skip
    hover = [(h.t, *(getattr(h, f) for f in fields)) for h in log.records(schema.HOVER_THRUST)]
    assert hover == [(s.t, h.hover_thrust, h.estimate.hover_thrust_var, h.estimate.valid, h.in_air, h.accel_z,
                      h.thrust_z, h.estimate.innov, h.estimate.innov_var, h.estimate.test_ratio, h.estimate.accel_var)
                     for s, h in zip(flight.states, flight.hover, strict=True)]  # fmt: skip
    events = [(e.kind, e.text, e.fields) for e in log.records(schema.EVENTS)]
    assert events == flight.events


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
    state = _mcap_messages(flight.path, schema.STATE)[7][1]
    s = flight.states[7]
    q = rot_to_quat(s.R)
    assert (state["q"]["w"], state["q"]["x"], state["q"]["y"], state["q"]["z"]) == q
    assert state["R"] == [x for row in s.R for x in row]
    roll, pitch, yaw = (state["euler"][k] for k in ("roll", "pitch", "yaw"))
    R = quat_to_rot(_quat_from_euler(roll, pitch, yaw))
    assert [x for row in R for x in row] == pytest.approx(state["R"], abs=1e-12)


def _quat_from_euler(roll: float, pitch: float, yaw: float) -> Quat:
    cr, sr, cp, sp, cy, sy = (f(a / 2) for a in (roll, pitch, yaw) for f in (math.cos, math.sin))
    return (cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy)  # fmt: skip


def _rotate(q_xyzw: dict, v: Vec3) -> Vec3:
    return matvec(quat_to_rot((q_xyzw["w"], q_xyzw["x"], q_xyzw["y"], q_xyzw["z"])), v)


def test_ned_hangs_under_an_enu_world_and_the_body_moves_in_ned(flight: Flight) -> None:
    ((_, static),) = _mcap_messages(flight.path, schema.TF_STATIC)
    assert (static["parent_frame_id"], static["child_frame_id"]) == ("world", "ned")
    rotate = lambda v: _rotate(static["rotation"], v)  # noqa: E731
    assert rotate((1.0, 0.0, 0.0)) == pytest.approx((0.0, 1.0, 0.0))  # north is ENU y
    assert rotate((0.0, 1.0, 0.0)) == pytest.approx((1.0, 0.0, 0.0))  # east is ENU x
    assert rotate((0.0, 0.0, 1.0)) == pytest.approx((0.0, 0.0, -1.0))  # down is -z
    states = dict(_mcap_messages(flight.path, schema.STATE))
    for t_ns, tf in _mcap_messages(flight.path, schema.TF):
        state = states[t_ns]
        assert (tf["parent_frame_id"], tf["child_frame_id"]) == ("ned", "body")
        assert tf["timestamp"] == {"sec": t_ns // 10**9, "nsec": t_ns % 10**9}
        assert tf["translation"] == state["x"]
        assert _rotate(tf["rotation"], (1.0, 0.0, 0.0)) == pytest.approx(matvec(_matrix(state["R"]), (1, 0, 0)))


def _matrix(flat: list[float]) -> Mat3:
    return (tuple(flat[0:3]), tuple(flat[3:6]), tuple(flat[6:9]))  # type: ignore[return-value]


def test_planned_paths_accumulate_in_one_scene(flight: Flight) -> None:
    updates = _mcap_messages(flight.path, schema.PLAN_PATH)
    last = updates[-1][1]
    assert [e["id"] for e in last["entities"]] == list(flight.paths)
    for entity in last["entities"]:
        assert entity["frame_id"] == "ned"
        (line,) = entity["lines"]
        assert [(p["x"], p["y"], p["z"]) for p in line["points"]] == flight.paths[entity["id"]]


# --- schemas ---------------------------------------------------------------------------------------------------------


def _validate(sch: dict, value: object, where: str = "$") -> None:
    """A JSON Schema check for the subset the log uses; objects with listed properties must not carry others."""
    if "oneOf" in sch:
        assert any(value == alt["const"] for alt in sch["oneOf"]), where
        return
    kind = sch["type"]
    if kind == "object":
        assert isinstance(value, dict), where
        props = sch["properties"]
        assert set(sch.get("required", ())) <= set(value), where
        if props and not sch.get("additionalProperties"):
            assert set(value) <= set(props), f"{where}: {set(value) - set(props)}"
        for k, v in value.items():
            if k in props:
                _validate(props[k], v, f"{where}.{k}")
    elif kind == "array":
        assert isinstance(value, list), where
        assert sch.get("minItems", 0) <= len(value) <= sch.get("maxItems", len(value)), where
        for i, v in enumerate(value):
            _validate(sch["items"], v, f"{where}[{i}]")
    elif kind == "number":
        assert isinstance(value, int | float) and not isinstance(value, bool), where
    elif kind == "integer":
        assert isinstance(value, int) and not isinstance(value, bool), where
        assert sch.get("minimum", value) <= value <= sch.get("maximum", value), where
    elif kind == "string":
        assert isinstance(value, str), where
        if sch.get("contentEncoding") == "base64":
            base64.b64decode(value, validate=True)
    elif kind == "boolean":
        assert isinstance(value, bool), where
    else:
        raise AssertionError(f"{where}: unexpected schema type {kind!r}")


def _foxglove_parsable(sch: dict, where: str) -> None:
    """The rules of Foxglove's JSON Schema parser (mcap-support parseJsonSchema): objects list their properties,
    each property has one supported type or is an enum of numeric consts, arrays hold scalars or objects."""
    assert sch["type"] == "object" and isinstance(sch["properties"], dict), where
    for name, prop in sch["properties"].items():
        at = f"{where}.{name}"
        if "oneOf" in prop:
            assert all(isinstance(alt["const"], int) for alt in prop["oneOf"]), at
            continue
        assert prop["type"] in ("boolean", "string", "number", "integer", "object", "array"), at
        if prop["type"] == "string":
            assert prop.get("contentEncoding") in (None, "base64"), at
        elif prop["type"] == "object":
            _foxglove_parsable(prop, at)
        elif prop["type"] == "array":
            items = prop["items"]
            assert items["type"] in ("boolean", "string", "number", "integer", "object"), at
            if items["type"] == "object":
                _foxglove_parsable(items, at)
            assert "contentEncoding" not in items, at


def test_every_message_validates_against_the_schema_stored_with_it(flight: Flight) -> None:
    with open(flight.path, "rb") as f:
        seen = set()
        for sch, channel, message in make_reader(f).iter_messages():
            assert sch is not None
            _validate(json.loads(sch.data), json.loads(message.data), channel.topic)
            seen.add(channel.topic)
    assert seen == {spec.topic for spec in schema.CHANNELS}


@pytest.mark.parametrize("spec", schema.CHANNELS, ids=lambda spec: spec.topic)
def test_schemas_load_in_foxglove(spec: schema.ChannelSpec) -> None:
    _foxglove_parsable(spec.schema, spec.schema_name)


def _required(sch: dict, *path: str) -> list[str]:
    for key in path:
        sch = sch["properties"][key]
        if sch["type"] == "array":
            sch = sch["items"]
    return sch["required"]


def test_well_known_schemas_are_foxgloves() -> None:
    """Names, fields and enums as Foxglove publishes them, so its panels treat these channels as their own."""
    assert schema.FRAME_TRANSFORM["title"] == "foxglove.FrameTransform"
    assert _required(schema.FRAME_TRANSFORM) == ["timestamp", "parent_frame_id", "child_frame_id", "translation",
                                                 "rotation"]  # fmt: skip
    assert _required(schema.FRAME_TRANSFORM, "rotation") == ["x", "y", "z", "w"]
    assert schema.FRAME_TRANSFORM["properties"]["timestamp"]["properties"]["nsec"]["maximum"] == 999_999_999
    assert schema.POSE_IN_FRAME["title"] == "foxglove.PoseInFrame"
    assert _required(schema.POSE_IN_FRAME) == ["timestamp", "frame_id", "pose"]
    assert _required(schema.POSE_IN_FRAME, "pose") == ["position", "orientation"]
    assert schema.LOG_MESSAGE["title"] == "foxglove.Log"
    assert _required(schema.LOG_MESSAGE) == ["timestamp", "level", "message", "name", "file", "line"]
    levels = [(alt["title"], alt["const"]) for alt in schema.LOG_MESSAGE["properties"]["level"]["oneOf"]]
    assert levels == [("UNKNOWN", 0), ("DEBUG", 1), ("INFO", 2), ("WARNING", 3), ("ERROR", 4), ("FATAL", 5)]
    assert schema.SCENE_UPDATE["title"] == "foxglove.SceneUpdate"
    assert _required(schema.SCENE_UPDATE) == ["deletions", "entities"]
    assert _required(schema.SCENE_UPDATE, "entities") == ["timestamp", "frame_id", "id", "lifetime", "frame_locked",
        "metadata", "arrows", "cubes", "spheres", "cylinders", "lines", "triangles", "texts", "models"]  # fmt: skip
    assert _required(schema.SCENE_UPDATE, "entities", "lines") == ["pose", "type", "thickness", "scale_invariant",
        "points", "color", "colors", "indices"]  # fmt: skip
    line_types = schema.SCENE_UPDATE["properties"]["entities"]["items"]["properties"]["lines"]["items"]
    assert [alt["title"] for alt in line_types["properties"]["type"]["oneOf"]] == ["LINE_STRIP", "LINE_LOOP",
                                                                                     "LINE_LIST"]  # fmt: skip


# --- values JSON cannot hold, metadata, events ------------------------------------------------------------------------


def test_non_finite_numbers_are_null_in_json_and_nan_when_read(tmp_path: Path) -> None:
    path = tmp_path / "nan.mcap"
    with Recorder(path, epoch_ns=0, clock=ManualClock()) as rec:
        rec.state(RigidBodyState(1.0, (math.inf, 0.0, 0.0)))
        bad = ControlOutput(math.nan, (0.0, 0.0, 0.0), ((math.nan,) * 3,) * 3, (0.0,) * 3, (0.0,) * 3, (0.0,) * 3,
                         (0.0,) * 3, (0.0,) * 3, (0.0,) * 3, 0.0)  # type: ignore[arg-type]  # fmt: skip
        rec.control(bad)
    ((_, state),) = _mcap_messages(path, schema.STATE)
    assert state["x"]["x"] is None
    ((_, control),) = _mcap_messages(path, schema.CONTROL)
    assert control["f"] is None and control["R_c"] == [None] * 9 and control["q_c"]["w"] is None
    (c,) = open_log(path).records(schema.CONTROL)
    assert math.isnan(c.f) and all(math.isnan(v) for row in c.R_c for v in row)
    (s,) = open_log(path).records(schema.STATE)
    assert math.isnan(s.state.x[0])  # JSON has no infinity either: any non-finite number reads back as NaN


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
    assert log.metadata["offboard"]["version"] == __version__
    assert log.metadata["offboard"]["operator"] == "test"
    assert log.metadata["vehicle"] == {"mass": "1.0", "inertia": "[0.025, 0.025, 0.03]"}
    assert log.metadata["controller"] == {"k_x": "[4, 4, 6]"}
    assert log.attachments["hover.toml"].data == plan.read_bytes()
    assert log.attachments["hover.toml"].media_type == "application/toml"
    assert json.loads(log.attachments["vehicle.json"].data) == {"mass": 1.0, "inertia": [0.025, 0.025, 0.03]}


def test_events_need_their_fields_and_show_in_the_log_panel(tmp_path: Path) -> None:
    path = tmp_path / "events.mcap"
    with Recorder(path) as rec:
        with pytest.raises(ValueError, match="mode"):
            rec.event(EventKind.SEGMENT_START, "hover", name="hover")
        with pytest.raises(TypeError):
            rec.event("note", "unserialisable", value=object())
        rec.event(EventKind.FAILSAFE, "offboard link lost", reason="link_lost")
        rec.event(EventKind.STATUSTEXT, "Preflight Fail: EKF", severity=2)
        rec.event("note", "a free-form event", t=3.5, detail=1.5)
    logged = [m for _, m in _mcap_messages(path, schema.LOG)]
    assert [m["level"] for m in logged] == [4, 5, 2]
    assert logged[0]["message"] == "failsafe: offboard link lost reason=link_lost"
    note = [e for e in open_log(path).records(schema.EVENTS)][-1]
    assert (note.kind, note.t, note.fields) == ("note", 3.5, {"detail": 1.5})


def test_attachments_can_be_added_during_the_flight(tmp_path: Path) -> None:
    path = tmp_path / "attach.mcap"
    with Recorder(path) as rec:
        rec.state(RigidBodyState(1.0))
        rec.attach("params.txt", b"MPC_XY_P 0.95\n", "text/plain")
    assert open_log(path).attachments["params.txt"].data == b"MPC_XY_P 0.95\n"


# --- lifecycle -------------------------------------------------------------------------------------------------------


def test_leaving_the_with_block_by_an_exception_still_finishes_the_file(tmp_path: Path) -> None:
    path = tmp_path / "raise.mcap"
    with pytest.raises(RuntimeError), Recorder(path) as rec:
        rec.state(RigidBodyState(1.0))
        raise RuntimeError("controller blew up")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        log = open_log(path)
    assert log.complete and [r.state.t for r in log.records(schema.STATE)] == [1.0]


def test_recording_after_close_is_an_error_and_close_is_idempotent(tmp_path: Path) -> None:
    rec = Recorder(tmp_path / "closed.mcap")
    rec.close()
    rec.close()
    with pytest.raises(ValueError, match="closed"):
        rec.state(RigidBodyState())


def test_flush_puts_everything_recorded_so_far_on_disk(tmp_path: Path) -> None:
    flight, rec = fly_synthetic(tmp_path / "open.mcap", steps=60, close=False)
    rec.flush()
    with pytest.warns(TruncatedLogWarning, match=r"recovered \d+ messages"):
        partial = open_log(flight.path)
    assert not partial.complete
    assert [r.state for r in partial.records(schema.STATE)] == flight.states
    rec.close()
    assert open_log(flight.path).complete


def test_a_malformed_record_is_left_out_and_reported_at_close(tmp_path: Path) -> None:
    path = tmp_path / "malformed.mcap"
    rec = Recorder(path)
    rec.state(RigidBodyState(1.0))
    rec.state(RigidBodyState(1.5, x=(1.0, 2.0)))  # type: ignore[arg-type]  # a 2-vector: fails only when encoded
    rec.state(RigidBodyState(2.0))
    with pytest.warns(RuntimeWarning, match="1 record"):
        rec.close()
    assert [r.state.t for r in open_log(path).records(schema.STATE)] == [1.0, 2.0]


def test_a_log_that_cannot_be_created_is_one_line_naming_it(tmp_path: Path) -> None:
    target = tmp_path / "no-such-dir" / "flight.mcap"
    with pytest.raises(LogError) as err:
        Recorder(target)
    assert str(err.value).startswith(str(target)) and "\n" not in str(err.value)
    with pytest.raises(LogError, match=r"missing\.toml"):
        Recorder(tmp_path / "ok.mcap", plan_file=tmp_path / "missing.toml")


@pytest.mark.skipif(not Path("/dev/full").exists(), reason="needs /dev/full")
def test_a_full_disk_at_open_is_one_line() -> None:
    with pytest.raises(LogError, match=r"^/dev/full: cannot write the flight log: No space left on device$"):
        Recorder("/dev/full")


def test_a_write_failure_mid_flight_never_reaches_the_control_loop(tmp_path: Path, monkeypatch) -> None:
    rec = Recorder(tmp_path / "failing.mcap")

    def disk_full(fd: int) -> None:
        raise OSError(28, "No space left on device")

    monkeypatch.setattr("offboard.log.recorder.os.fsync", disk_full)
    rec.state(RigidBodyState(1.0))
    with pytest.raises(LogError, match="No space left on device"):
        rec.flush()
    rec.state(RigidBodyState(2.0))  # the flight goes on; the record goes nowhere
    with pytest.raises(LogError, match=r"failing\.mcap: writing the flight log failed"):
        rec.close()


# --- the process ends: signals, kill -9, no close() -----------------------------------------------------------------

CHILD = r"""
import signal, sys, time
from offboard.log.recorder import Recorder
from offboard.state import RigidBodyState

how, path = sys.argv[1], sys.argv[2]
# Ctrl-C in a terminal raises KeyboardInterrupt; a program started from a background job (as CI may run the suite)
# inherits SIGINT ignored, and would never see it.
signal.signal(signal.SIGINT, signal.default_int_handler)
if how == "sigterm":
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))  # what the runner does: SIGTERM ends the flight
rec = Recorder(path, flush_interval_s=0.2)
n = 0

def step():
    global n
    rec.state(RigidBodyState(float(n)))
    rec.setpoint(7, (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.5, 0.001)
    n += 1

if how == "batches":  # record 100 steps per line on stdin; never flush explicitly
    for line in sys.stdin:
        for _ in range(100):
            step()
        print(n, flush=True)
elif how == "no-close":  # end the program with the recorder still open
    for _ in range(1000):
        step()
else:
    with rec:
        for _ in range(500):
            step()
        rec.flush()
        print("flushed", flush=True)
        next_flush = time.monotonic()
        while True:  # flat out, flushing a few times a second as the runner does, which bounds the queue
            step()
            if how != "flat-out" and time.monotonic() >= next_flush:
                rec.flush()
                next_flush = time.monotonic() + 0.25
"""


@pytest.fixture
def spawn() -> Iterator[Callable[[str, Path], subprocess.Popen[str]]]:
    """Starts the recording child program; kills each one by its PID when the test ends, passed or not."""
    started: list[subprocess.Popen[str]] = []

    def start(how: str, path: Path) -> subprocess.Popen[str]:
        started.append(subprocess.Popen(
            [sys.executable, "-c", CHILD, how, str(path)],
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


def _eventually(condition: Callable[[], bool], timeout_s: float = 20.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not condition():
        assert time.monotonic() < deadline, "condition not met in time"
        time.sleep(0.02)


def _state_times(path: Path) -> list[float]:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", TruncatedLogWarning)
        return [r.state.t for r in open_log(path).records(schema.STATE)]


def _wait_flushed(child: subprocess.Popen[str]) -> None:
    assert child.stdout is not None
    assert child.stdout.readline().strip() == "flushed", child.stderr.read() if child.stderr else ""


def test_kill_9_while_writing_flat_out_leaves_a_readable_prefix(tmp_path: Path, spawn) -> None:
    path = tmp_path / "killed.mcap"
    child = spawn("flat-out", path)
    _wait_flushed(child)
    size = path.stat().st_size
    _eventually(lambda: path.stat().st_size > size + 50_000)  # more chunks written while it runs flat out
    child.kill()
    child.wait()
    with pytest.warns(TruncatedLogWarning, match=r"recovered \d+ messages up to t=\d+\.\d s \(log was not closed"):
        log = open_log(path)
    times = [r.state.t for r in log.records(schema.STATE)]
    assert len(times) > 500 and times == [float(i) for i in range(len(times))]
    assert sum(1 for _ in log.records(schema.SETPOINT)) in (len(times) - 1, len(times))


def test_the_periodic_flush_bounds_what_a_kill_9_loses(tmp_path: Path, spawn) -> None:
    """Without any explicit flush, what was recorded reaches the file within the flush interval (0.2 s here, the
    deadline is generous for a loaded machine), so kill -9 loses nothing that was recorded before it."""
    path = tmp_path / "batches.mcap"
    child = spawn("batches", path)
    assert child.stdin is not None and child.stdout is not None
    for _ in range(3):
        child.stdin.write("go\n")
        child.stdin.flush()
        recorded = int(child.stdout.readline())
        _eventually(lambda n=recorded: len(_state_times(path)) == n)
    child.kill()
    child.wait()
    assert _state_times(path) == [float(i) for i in range(300)]


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["ctrl-c", "sigterm"])
def test_ctrl_c_and_sigterm_finish_the_file(tmp_path: Path, sig: signal.Signals, spawn) -> None:
    path = tmp_path / "signalled.mcap"
    child = spawn("sigterm" if sig == signal.SIGTERM else "run", path)
    _wait_flushed(child)
    child.send_signal(sig)
    child.communicate(timeout=30)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        log = open_log(path)
    assert log.complete
    times = [r.state.t for r in log.records(schema.STATE)]
    assert len(times) >= 500 and times == [float(i) for i in range(len(times))]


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
    assert log.channels[schema.TF].message_count == pytest.approx(50 * STEP_S * 1e9 / VIEW_PERIOD_NS, abs=1)
