"""``offboard log merge``: PX4's ULog beside the flight log, and ``offboard replay`` of the merged log against ground
truth.

The ULog is written here byte by byte by a minimal ULog writer (PX4's ULog file format: header, FLAG_BITS, FORMAT,
INFO, ADD_LOGGED, DATA) with known SIH topics: the vehicle climbs at 0.2 m/s in SIH's frame while the estimate says
it holds still, and the estimator's origin is 10 m north of and 0.5 m above SIH's. The flight log is recorded by the
real Recorder with real MAVLink bytes (ATTITUDE_QUATERNION), on a host clock that runs twice as fast as PX4's. Both
are merged by the real CLI and read back with the plain ``mcap`` reader.
"""

from __future__ import annotations

import json
import math
import struct
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest
from fake_autopilot import ManualClock
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory as ProtobufDecoderFactory
from mcap_ros1.decoder import DecoderFactory as Ros1DecoderFactory
from pymavlink.dialects.v20 import common as mavlink

from offboard.cli import main
from offboard.control.setpoint import AttitudeSetpoint
from offboard.log.recorder import Recorder
from offboard.log.schema import EventKind
from offboard.log.ulog import (
    ClockMap,
    Topic,
    attitude_time,
    project,
    reproject,
    topic_encoder,
    topic_schema,
    ulog_problem,
)
from offboard.reference import TrajectoryPoint
from offboard.state import RigidBodyState

EARTH_RADIUS_M = 6_371_000.0

# --- a minimal ULog writer --------------------------------------------------------------------------------------


class ULogWriter:
    """Writes a ULog file as PX4's logger lays it out: the 16-byte header (magic, version 1, start time), FLAG_BITS
    first, then INFO and FORMAT definitions, then ADD_LOGGED subscriptions and DATA."""

    def __init__(self, start_us: int) -> None:
        self.data = bytearray(b"ULog\x01\x12\x35\x01" + struct.pack("<Q", start_us))
        self.message(b"B", bytes(8) + bytes(8) + struct.pack("<3Q", 0, 0, 0))  # no flags, no appended data

    def message(self, kind: bytes, payload: bytes) -> None:
        self.data += struct.pack("<HB", len(payload), kind[0]) + payload

    def info(self, key: str, value: str) -> None:
        k = f"char[{len(value)}] {key}".encode()
        self.message(b"I", bytes([len(k)]) + k + value.encode())

    def format(self, name: str, fields: str) -> None:
        self.message(b"F", f"{name}:{fields}".encode())

    def add_logged(self, name: str, msg_id: int, multi_id: int = 0) -> None:
        self.message(b"A", struct.pack("<BH", multi_id, msg_id) + name.encode())

    def record(self, msg_id: int, layout: str, *values: object) -> None:
        self.message(b"D", struct.pack("<H", msg_id) + struct.pack("<" + layout, *values))


LPOS_FORMAT = (
    "uint64_t timestamp;float x;float y;float z;float vx;float vy;float vz;double ref_lat;double ref_lon;"
    "float ref_alt;bool xy_global;bool z_global;uint8_t[2] _padding0;float dist_bottom;"
)  # padding inside a message is logged (PX4 leaves off only trailing padding)
LPOS_LAYOUT = "Qffffffddf??2xf"
ATT_FORMAT = "uint64_t timestamp;float[4] q;"
OUT_FORMAT = "uint64_t timestamp;uint32_t noutputs;float[4] output;"

SIH_ORIGIN = (45.0, 8.0, 100.0)  # lat, lon (deg), alt (m)
EKF_ORIGIN = (45.0 + math.degrees(10.0 / EARTH_RADIUS_M), 8.0, 100.5)  # 10 m north along the meridian, 0.5 m up
YAW = math.radians(30.0)
TRUTH_Q = (math.cos(YAW / 2), 0.0, 0.0, math.sin(YAW / 2))


def truth_sih(t: float) -> tuple[float, float, float]:
    """SIH's ground-truth position at vehicle time t (s), in SIH's frame: 10.1 m north, climbing at 0.2 m/s."""
    return (10.1, 0.0, -1.5 - 0.2 * (t - 20.0))


def truth_estimator_frame(t: float) -> tuple[float, float, float]:
    """The same in the estimator's frame: 10 m further south, 0.5 m lower altitude origin (z + 0.5)."""
    x, y, z = (float(np.float32(v)) for v in truth_sih(t))
    return (x - 10.0, y, z + 0.5)


def write_ulog(path: Path, t0_us: int = 19_900_000, t1_us: int = 20_500_000) -> bytes:
    """A SIH flight's ULog from t0 to t1 (µs): truth at 100 Hz, estimate at 125 Hz, attitude truth at 100 Hz,
    actuator outputs of two instances at 50 Hz."""
    w = ULogWriter(t0_us)
    w.info("sys_name", "PX4")
    w.info("ver_hw", "PX4_SITL")
    for name in ("vehicle_local_position", "vehicle_local_position_groundtruth"):
        w.format(name, LPOS_FORMAT)
    w.format("vehicle_attitude_groundtruth", ATT_FORMAT)
    w.format("actuator_outputs", OUT_FORMAT)
    w.add_logged("vehicle_local_position_groundtruth", 0)
    w.add_logged("vehicle_local_position", 1)
    w.add_logged("vehicle_attitude_groundtruth", 2)
    w.add_logged("actuator_outputs", 3, multi_id=0)
    w.add_logged("actuator_outputs", 4, multi_id=1)
    for t_us in range(t0_us, t1_us + 1, 2_000):  # every 2 ms, in time order as the logger writes
        t = t_us * 1e-6
        if t_us % 10_000 == 0:
            w.record(0, LPOS_LAYOUT, t_us, *truth_sih(t), 0.0, 0.0, -0.2, *SIH_ORIGIN, True, True, 1.5)
            w.record(2, "Q4f", t_us, *TRUTH_Q)
        if t_us % 8_000 == 0:
            w.record(1, LPOS_LAYOUT, t_us, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, *EKF_ORIGIN, True, True, 1.0)
        if t_us % 20_000 == 0:
            w.record(3, "QI4f", t_us, 4, 1500.0, 1500.0, 1500.0, 1500.0)
            w.record(4, "QI4f", t_us, 4, 1000.0, 1000.0, 1000.0, math.nan)
    path.write_bytes(w.data)
    return bytes(w.data)


# --- a flight log from the real Recorder ------------------------------------------------------------------------

STEPS = 150
CLIMB_STEPS = 100  # steps 0..99: the position segment "climb"; then "drift" in velocity mode


def host_time(k: int) -> float:
    return 100.0 + 0.004 * k


def vehicle_time(k: int) -> float:
    return 20.0 + 0.002 * k  # PX4's clock at half the host's rate: a SITL that cannot keep up


@dataclass
class FlightFiles:
    flight: Path
    ulog: Path
    merged: Path
    state_times: list[float] = field(default_factory=list)


def record_flight(path: Path) -> list[float]:
    """The app hovering at x_d = (0, 0, -1) with the estimate at x_d exactly, ATTITUDE_QUATERNION received at each
    step's host time; returns the states' vehicle times."""
    clock = ManualClock(99.899)  # the recorder opens (and the log's span starts) just before vehicle time 19.95 s
    vehicle = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    times = []
    with Recorder(path, plan="climb", clock=clock, epoch_ns=0) as rec:
        for k in range(STEPS):
            clock.t = host_time(k)
            t = vehicle_time(k)
            att = mavlink.MAVLink_attitude_quaternion_message(round(t * 1000), 1.0, 0, 0, 0, 0, 0, 0, [0.0] * 4)
            rec.mavlink_in(clock.t, att.pack(vehicle))
            if k == 0:
                rec.event(EventKind.SEGMENT_START, "climb", t=t, name="climb", mode="position")
            if k == CLIMB_STEPS:
                rec.event(EventKind.SEGMENT_START, "drift", t=t, name="drift", mode="velocity")
            rec.step(
                RigidBodyState(t, (0.0, 0.0, -1.0)),
                setpoint=AttitudeSetpoint((1.0, 0.0, 0.0, 0.0), 0.5),
                latency_s=1e-3,
                segment="climb" if k < CLIMB_STEPS else "drift",
                reference=TrajectoryPoint(x=(0.0, 0.0, -1.0)),
            )
            times.append(t)
        clock.t = 100.601  # the log's span ends just after vehicle time 20.30 s
        rec.event(EventKind.PLAN_COMPLETED, "plan completed")
    return times


def run(args: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    try:
        code = main(args)
    except SystemExit as exc:
        code = int(exc.code or 0)
    out = capsys.readouterr()
    return code, out.out, out.err


@pytest.fixture(scope="module")
def files(tmp_path_factory: pytest.TempPathFactory) -> FlightFiles:
    folder = tmp_path_factory.mktemp("merge")
    f = FlightFiles(folder / "flight.mcap", folder / "px4.ulg", folder / "merged.mcap")
    f.state_times = record_flight(f.flight)
    write_ulog(f.ulog)
    assert main(["log", "merge", str(f.flight), str(f.ulog), "-o", str(f.merged)]) == 0
    return f


def read_all(path: Path) -> tuple[dict, list, dict, list]:
    """(topic -> (schema name, schema, messages [(log_time, data)])), file-order (topic, log_time, data),
    metadata, attachments (name, media type, data), with the plain mcap reader."""
    channels: dict[str, tuple[str, bytes, list]] = {}
    order = []
    with open(path, "rb") as f:
        reader = make_reader(f)
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            entry = channels.setdefault(channel.topic, (schema.name, schema.data, []))
            entry[2].append((message.log_time, message.data))
            order.append((channel.topic, message.log_time, message.data))
        metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        attachments = [(a.name, a.media_type, a.data) for a in reader.iter_attachments()]
    return channels, order, metadata, attachments


def _channels(path: Path) -> set[tuple[str, str, str, bytes]]:
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    return {
        (c.topic, c.message_encoding, summary.schemas[c.schema_id].name, summary.schemas[c.schema_id].data)
        for c in summary.channels.values()
    }


def expected_log_ns(t_us: int) -> int:
    """Host log time of vehicle time t: the flight's clocks are host = 100 + 2 (t - 20) s (epoch 0)."""
    return 100_000_000_000 + 2 * (t_us * 1000 - 20_000_000_000)


# --- the merged log ---------------------------------------------------------------------------------------------


def test_the_merged_log_keeps_everything_of_the_flight_log(files: FlightFiles) -> None:
    flight, flight_order, flight_meta, flight_attachments = read_all(files.flight)
    merged, merged_order, merged_meta, merged_attachments = read_all(files.merged)
    for topic, (schema_name, schema, messages) in flight.items():
        assert merged[topic][0] == schema_name and merged[topic][1] == schema
        assert merged[topic][2] == messages
    assert [m for m in merged_order if not m[0].startswith("/px4/")] == flight_order  # file order kept
    assert {k: v for k, v in merged_meta.items() if k != "px4"} == flight_meta
    assert merged_attachments == flight_attachments
    assert _channels(files.flight) <= _channels(files.merged)  # also the channels that have no messages
    px4 = merged_meta["px4"]
    assert px4["ulog"] == str(files.ulog) and px4["sys_name"] == "PX4" and px4["ver_hw"] == "PX4_SITL"
    assert float(px4["clock_rate"]) == pytest.approx(2.0)
    assert "estimator's local frame" in px4["truth_frame"]
    assert float(px4["estimate_match_m"]) == 0.0


def test_px4_topics_are_on_the_flight_timeline_inside_its_span(files: FlightFiles) -> None:
    merged, *_ = read_all(files.merged)
    px4 = sorted(t for t in merged if t.startswith("/px4/"))
    assert px4 == [
        "/px4/actuator_outputs",
        "/px4/actuator_outputs_1",
        "/px4/truth",
        "/px4/truth/pose",
        "/px4/vehicle_attitude_groundtruth",
        "/px4/vehicle_local_position",
        "/px4/vehicle_local_position_groundtruth",
    ]
    # The flight log spans host 99.9 .. 100.6 s: vehicle time 19.95 .. 20.30 s on the flight's clocks.
    gt = merged["/px4/vehicle_local_position_groundtruth"][2]
    stamps = [json.loads(d)["timestamp"] for _, d in gt]
    assert stamps == list(range(19_950_000, 20_300_001, 10_000))
    for log_time, data in gt:
        assert log_time == expected_log_ns(json.loads(data)["timestamp"])
    for topic, (_, _, messages) in merged.items():
        if topic.startswith("/px4/"):
            times = [t for t, _ in messages]
            assert times == sorted(times) and times[0] >= 99_900_000_000 and times[-1] <= 100_600_000_000


def test_px4_messages_carry_the_ulog_values_under_a_schema_of_its_fields(files: FlightFiles) -> None:
    merged, *_ = read_all(files.merged)
    name, schema_data, messages = merged["/px4/vehicle_local_position_groundtruth"]
    schema = json.loads(schema_data)
    assert name == schema["title"] == "px4.vehicle_local_position_groundtruth"
    assert list(schema["properties"]) == [
        "timestamp", "x", "y", "z", "vx", "vy", "vz", "ref_lat", "ref_lon", "ref_alt", "xy_global", "z_global",
        "dist_bottom",
    ]  # fmt: skip
    assert schema["properties"]["x"] == {"type": "number", "description": "float"}
    assert schema["properties"]["xy_global"]["type"] == "boolean"
    assert schema["properties"]["timestamp"]["type"] == "integer"
    first = json.loads(messages[0][1])
    assert first["x"] == float(np.float32(10.1)) and first["z"] == float(np.float32(-1.5 - 0.2 * -0.05))
    assert (first["ref_lat"], first["ref_lon"], first["ref_alt"]) == SIH_ORIGIN and first["xy_global"] is True
    _, att_schema_data, att = merged["/px4/vehicle_attitude_groundtruth"]
    assert json.loads(att_schema_data)["properties"]["q"] == {
        "type": "array", "items": {"type": "number", "description": "float"}, "minItems": 4, "maxItems": 4,
    }  # fmt: skip
    assert json.loads(att[0][1])["q"] == [float(np.float32(v)) for v in TRUTH_Q]
    out0 = [json.loads(d) for _, d in merged["/px4/actuator_outputs"][2]]
    out1 = [json.loads(d) for _, d in merged["/px4/actuator_outputs_1"][2]]
    assert out0[0]["output"] == [1500.0] * 4 and out0[0]["noutputs"] == 4
    assert out1[0]["output"] == [1000.0, 1000.0, 1000.0, None]  # NaN is JSON null


def decoded(path: Path, *topics: str) -> dict[str, list]:
    """topic -> [(log time, decoded message)], by the mcap project's own ROS 1 and protobuf decoders."""
    out: dict[str, list] = {t: [] for t in topics}
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[Ros1DecoderFactory(), ProtobufDecoderFactory()])
        for _, channel, message, value in reader.iter_decoded_messages(topics=list(topics), log_time_order=False):
            out[channel.topic].append((message.log_time, value))
    return out


def test_the_truth_is_a_vehicle_state_in_the_estimator_frame_and_a_pose_for_the_3d_panel(files: FlightFiles) -> None:
    merged, *_ = read_all(files.merged)
    assert merged["/px4/truth"][0] == "offboard/VehicleState" == merged["/vehicle/state"][0]
    assert merged["/px4/truth/pose"][0] == "foxglove.PoseInFrame" == merged["/vehicle/pose"][0]
    d = decoded(files.merged, "/px4/truth", "/px4/truth/pose", "/vehicle/pose")
    truth, poses = d["/px4/truth"], d["/px4/truth/pose"]
    assert truth
    for log_time, s in truth:
        t_us = round(s.t * 1e6)
        assert log_time == expected_log_ns(t_us)
        assert (s.x.x, s.x.y, s.x.z) == pytest.approx(truth_estimator_frame(t_us * 1e-6), abs=1e-6)
        assert (s.v.x, s.v.y, s.v.z) == (0.0, 0.0, pytest.approx(-0.2))
        assert (s.q.w, s.q.z) == pytest.approx((TRUTH_Q[0], TRUTH_Q[3]))
        assert s.euler.yaw == pytest.approx(YAW)
    assert len(poses) == len(truth)
    for (log_time, pose), (_, s) in zip(poses, truth, strict=True):
        assert pose.frame_id == d["/vehicle/pose"][0][1].frame_id == "ned"
        assert pose.timestamp.seconds * 1_000_000_000 + pose.timestamp.nanos == log_time
        p, o = pose.pose.position, pose.pose.orientation
        assert (p.x, p.y, p.z) == (s.x.x, s.x.y, s.x.z)
        # PX4's float32 quaternion, and the state's derived from the matrix made of it
        assert (o.x, o.y, o.z, o.w) == pytest.approx((s.q.x, s.q.y, s.q.z, s.q.w), abs=1e-7)


def test_replay_adds_the_error_against_truth(files: FlightFiles, tmp_path: Path, capsys) -> None:
    out = tmp_path / "merged.json"
    code, stdout, _ = run(["replay", str(files.merged), "--summary", str(out)], capsys)
    assert code == 0
    s = json.loads(out.read_text())
    # at each climb step the truth is 0.1 m north and 0.2 m/s * (t - 20) above x_d = (0, 0, -1)
    e2 = [sum((a - b) ** 2 for a, b in zip(truth_estimator_frame(t), (0.0, 0.0, -1.0), strict=True))
          for t in files.state_times[:CLIMB_STEPS]]  # fmt: skip
    assert math.sqrt(max(e2)) == pytest.approx(math.hypot(0.1, 0.2 * 0.198), rel=1e-5)
    assert s["rms_position_error_truth_m"] == pytest.approx(math.sqrt(sum(e2) / len(e2)), rel=1e-5)
    assert s["max_position_error_truth_m"] == pytest.approx(math.sqrt(max(e2)), rel=1e-5)
    assert s["rms_position_error_m"] == 0.0  # the estimate says it is exactly there
    climb, drift = s["segments"]
    assert climb["rms_position_error_truth_m"] == s["rms_position_error_truth_m"]
    assert climb["max_position_error_truth_m"] == s["max_position_error_truth_m"]
    assert drift["rms_position_error_truth_m"] is None and drift["max_position_error_truth_m"] is None
    assert "against the simulator's ground truth" in stdout
    # the same summary as the flight log's otherwise
    flight_json = tmp_path / "flight.json"
    assert run(["replay", str(files.flight), "--summary", str(flight_json)], capsys)[0] == 0
    plain = json.loads(flight_json.read_text())
    assert not any("truth" in k for k in plain) and not any("truth" in k for k in plain["segments"][0])

    def without_truth(d: dict) -> dict:
        return {k: v for k, v in d.items() if "truth" not in k and k != "log"}

    assert without_truth(s) | {"segments": [without_truth(g) for g in s["segments"]]} == without_truth(plain)


def test_the_merge_says_what_it_did(files: FlightFiles, tmp_path: Path, capsys) -> None:
    args = ["log", "merge", str(files.flight), str(files.ulog), "-o", str(tmp_path / "m.mcap")]
    code, stdout, stderr = run(args, capsys)
    assert code == 0 and stderr == ""
    assert "px4: 5 topics" in stdout and "truth: 36 samples in the estimator's local frame" in stdout
    assert "0.0 mm median" in stdout


# --- bad input --------------------------------------------------------------------------------------------------


def _one_line_error(capsys, args: list[str], says: str) -> None:
    code, _, stderr = run(args, capsys)
    assert code == 2, stderr
    lines = stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("offboard: error: ") and says in lines[0], stderr


@pytest.mark.parametrize(
    ("which", "says"),
    [
        ("missing ulog", "missing.ulg: no such file"),
        ("missing flight", "missing.mcap: no such file"),
        ("not a ulog", "flight.mcap: not a ULog file"),
        ("truncated ulog", "cut.ulg: truncated ULog: the message at byte"),
        ("damaged ulog", "damaged.ulg: damaged ULog data: unknown message type 0x00"),
        ("ulog header only", "header.ulg: truncated ULog: the file ends inside its 16-byte header"),
        ("flight not mcap", "px4.ulg: not an MCAP file"),
        ("another flight", "other.ulg: PX4's log covers vehicle time 50.0..51.0 s, the flight 20.0..20.3 s"),
        ("output is input", "is an input file"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(files: FlightFiles, tmp_path: Path, capsys, which: str, says: str) -> None:
    data = files.ulog.read_bytes()
    flight, ulog, out = str(files.flight), str(files.ulog), str(tmp_path / "out.mcap")
    if which == "missing ulog":
        ulog = str(tmp_path / "missing.ulg")
    elif which == "missing flight":
        flight = str(tmp_path / "missing.mcap")
    elif which == "not a ulog":
        ulog = str(files.flight)
    elif which == "truncated ulog":
        (tmp_path / "cut.ulg").write_bytes(data[: len(data) - 5])
        ulog = str(tmp_path / "cut.ulg")
    elif which == "damaged ulog":
        (tmp_path / "damaged.ulg").write_bytes(data + bytes(3))  # a message of type 0: not in the format
        ulog = str(tmp_path / "damaged.ulg")
    elif which == "ulog header only":
        (tmp_path / "header.ulg").write_bytes(data[:10])
        ulog = str(tmp_path / "header.ulg")
    elif which == "flight not mcap":
        flight = str(files.ulog)
    elif which == "another flight":
        write_ulog(tmp_path / "other.ulg", 50_000_000, 51_000_000)
        ulog = str(tmp_path / "other.ulg")
    elif which == "output is input":
        out = flight
    _one_line_error(capsys, ["log", "merge", flight, ulog, "-o", out], says)
    assert not (tmp_path / "out.mcap").exists() and not list(tmp_path.glob(".out.mcap.*"))


def test_without_pyulog_the_error_says_how_to_install_it(files: FlightFiles, tmp_path: Path, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "pyulog", None)  # import pyulog raises ImportError
    args = ["log", "merge", str(files.flight), str(files.ulog), "-o", str(tmp_path / "out.mcap")]
    _one_line_error(capsys, args, "pip install -e '.[px4]'")


def test_offboard_starts_without_importing_pyulog() -> None:
    code = "import sys; from offboard.cli import build_parser; build_parser(); print('pyulog' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, check=True)
    assert out.stdout.strip() == "False"


# --- the pure parts ---------------------------------------------------------------------------------------------


def test_the_ulog_check_walks_message_headers() -> None:
    w = ULogWriter(0)
    w.format("a", "uint64_t timestamp;")
    whole = bytes(w.data)
    assert ulog_problem(whole) is None
    assert ulog_problem(b"") == "empty file, not a ULog"
    assert ulog_problem(b"\x89MCAP0\r\n" + bytes(20)) == "not a ULog file (no ULog header)"
    assert ulog_problem(whole[:-1]).startswith("truncated ULog: the message at byte 59 needs")
    cut_header = ulog_problem(whole + b"\x01\x00")
    assert cut_header == f"truncated ULog: the file ends inside a message header at byte {len(whole)}"


def test_schema_and_json_of_nested_types_strings_and_padding() -> None:
    fields = (
        ("timestamp", "uint64_t"),
        ("name[0]", "char"), ("name[1]", "char"), ("name[2]", "char"),
        ("esc[0].rpm", "int32_t"), ("esc[0].ok", "bool"), ("esc[1].rpm", "int32_t"), ("esc[1].ok", "bool"),
        ("_padding0[0]", "uint8_t"),
        ("v[0]", "double"), ("v[1]", "double"),
    )  # fmt: skip
    columns = {
        "timestamp": np.array([5, 6], np.uint64),
        "name[0]": np.array([ord("a"), ord("x")], np.int8),
        "name[1]": np.array([ord("b"), 0], np.int8),
        "name[2]": np.array([0, 0], np.int8),
        "esc[0].rpm": np.array([100, -1], np.int32),
        "esc[0].ok": np.array([1, 0], np.int8),
        "esc[1].rpm": np.array([200, -2], np.int32),
        "esc[1].ok": np.array([0, 1], np.int8),
        "_padding0[0]": np.array([0, 0], np.uint8),
        "v[0]": np.array([0.5, math.inf]),
        "v[1]": np.array([math.nan, 1.0]),
    }
    schema = topic_schema("esc_status", fields)
    assert schema["title"] == "px4.esc_status" and list(schema["properties"]) == ["timestamp", "name", "esc", "v"]
    assert schema["properties"]["name"] == {"type": "string", "description": "char[3]"}
    esc = schema["properties"]["esc"]
    assert esc["type"] == "array" and esc["minItems"] == esc["maxItems"] == 2
    assert esc["items"]["properties"] == {
        "rpm": {"type": "integer", "description": "int32_t"}, "ok": {"type": "boolean", "description": "bool"},
    }  # fmt: skip
    encode = topic_encoder(Topic("esc_status", 0, fields, columns))
    assert json.loads(encode(0)) == {
        "timestamp": 5, "name": "ab", "esc": [{"rpm": 100, "ok": True}, {"rpm": 200, "ok": False}], "v": [0.5, None],
    }  # fmt: skip
    assert json.loads(encode(1))["name"] == "x" and json.loads(encode(1))["v"] == [None, 1.0]


def test_projection_is_pxs_azimuthal_equidistant() -> None:
    # along a meridian the projection keeps distances exactly: 10 m north is 10/R rad of latitude
    lat, lon = reproject(np.array(45.0), np.array(8.0), np.array(10.0), np.array(0.0))
    assert float(lat) == pytest.approx(45.0 + math.degrees(10.0 / EARTH_RADIUS_M), abs=1e-12) and float(lon) == 8.0
    # and back, for points all around
    x, y = np.array([0.0, 3.0, -250.0, 1000.0]), np.array([0.0, -4.0, 120.0, 1000.0])
    lat, lon = reproject(np.full(4, 47.4), np.full(4, 8.5), x, y)
    x2, y2 = project(np.full(4, 47.4), np.full(4, 8.5), lat, lon)
    assert np.allclose(x2, x, atol=1e-6) and np.allclose(y2, y, atol=1e-6)
    assert (float(x2[0]), float(y2[0])) == (0.0, 0.0)


def test_clock_map_interpolates_extrapolates_and_skips_repeats() -> None:
    clock = ClockMap.of([(1.0, 1_000), (2.0, 3_000), (2.0, 9_999), (1.5, 0), (4.0, 5_000)])
    assert clock.t_s.tolist() == [1.0, 2.0, 4.0] and clock.rate == pytest.approx(4_000 / 3.0)
    got = clock.log_time_ns(np.array([1_000_000, 1_500_000, 3_000_000, 4_000_000, 7_000_000, 0]))
    assert got.tolist() == [1_000, 2_000, 4_000, 5_000, 9_000, 0]  # before 1 s: 1000 - 1333 < 0, held at 0


def test_attitude_time_reads_time_boot_ms_from_the_frame() -> None:
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    att = mavlink.MAVLink_attitude_quaternion_message(123_456, 1.0, 0.0, 0.0, 0.0, 0.1, 0.2, 0.3, [0.0] * 4).pack(mav)
    assert attitude_time(att) == pytest.approx(123.456)
    trimmed = mavlink.MAVLink_attitude_quaternion_message(5, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, [0.0] * 4).pack(mav)
    assert trimmed[1] == 1 and attitude_time(trimmed) == pytest.approx(0.005)  # MAVLink 2 cut the zeros off
    assert attitude_time(mavlink.MAVLink_heartbeat_message(2, 12, 0, 0, 4, 3).pack(mav)) is None
    assert attitude_time(b"\x00garbage") is None
