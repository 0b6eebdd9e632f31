"""Reading flight logs back: complete logs through their summary, logs cut off anywhere (kill -9, power loss)
recovered up to their last complete chunk, with a warning, never an exception, and typed records chosen by each
channel's schema and encoding, whichever MCAP writer wrote the file."""

from __future__ import annotations

import math
import random
import re
import shutil
import struct
import warnings
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from mcap.writer import CompressionType, Writer
from test_log_recorder import fly_synthetic

from offboard.log import schema
from offboard.log.reader import FlightLog, LogError, TruncatedLogWarning, open_log
from offboard.log.schema import StateRecord
from offboard.log.summary import summarize
from offboard.state import RigidBodyState

WARNING = re.compile(r"recovered (\d+) messages up to t=\d+\.\d s \(log was not closed cleanly\)")


@pytest.fixture(scope="module")
def chunked(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A finished log of many chunks (a flush every 10 steps)."""
    return fly_synthetic(tmp_path_factory.mktemp("reader") / "chunked.mcap", steps=150, flush_every=10)[0].path


@pytest.fixture(scope="module")
def everything(chunked: Path) -> list[tuple[str, int, bytes]]:
    return [(m.topic, m.log_time_ns, m.data) for m in open_log(chunked).messages()]


def _cut(source: Path, target: Path, size: int, tail: bytes = b"") -> Path:
    target.write_bytes(source.read_bytes()[:size] + tail)
    return target


def _recover(path: Path) -> tuple[FlightLog, int]:
    with pytest.warns(TruncatedLogWarning) as caught:
        log = open_log(path)
    (warning,) = caught
    match = WARNING.search(str(warning.message))
    assert match and str(warning.message).startswith(str(path)), warning.message
    return log, int(match.group(1))


def test_a_complete_log_opens_from_its_summary(chunked: Path, everything: list) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        log = open_log(chunked)
    assert log.complete and log.plan == "synthetic"
    assert log.message_count == len(everything) == sum(c.message_count for c in log.channels.values())
    assert (log.channels[schema.STATE].schema_name, log.channels[schema.STATE].message_encoding) == (
        "offboard/VehicleState",
        "ros1",
    )
    assert (log.channels[schema.TF].schema_name, log.channels[schema.TF].message_encoding) == (
        "foxglove.FrameTransform",
        "protobuf",
    )
    assert (log.channels[schema.EVENTS].schema_name, log.channels[schema.EVENTS].message_encoding) == (
        "offboard.Event",
        "json",
    )
    assert (log.start_ns, log.end_ns) == (min(t for _, t, _ in everything), max(t for _, t, _ in everything))
    assert log.duration_s == pytest.approx((log.end_ns - log.start_ns) * 1e-9)


def test_messages_come_in_the_order_they_were_recorded(chunked: Path) -> None:
    log = open_log(chunked)
    kinds = [type(r).__name__ for r in log.records(schema.STATE, schema.CONTROL, schema.SETPOINT)]
    assert kinds == ["StateRecord", "ControlRecord", "SetpointRecord"] * 150  # one step after the other
    step = [type(r).__name__ for r in log.records()][:12]
    assert step[step.index("StateRecord") :][:6] == [
        "StateRecord",
        "ReferenceRecord",
        "ControlRecord",
        "HoverThrustRecord",
        "SetpointRecord",
        "MavlinkRecord",
    ]
    topics = {m.topic for m in log.messages(schema.TF, schema.LOG)}
    assert topics == {schema.TF, schema.LOG}


def test_typed_records_are_for_the_flight_data_channels(chunked: Path) -> None:
    with pytest.raises(ValueError, match="/tf"):
        next(open_log(chunked).records(schema.TF))


@pytest.mark.parametrize(
    ("content", "complaint"),
    [(None, "no such file"), (b"", "empty file"), (b"plan = 'hover'\n", "not an MCAP file"), ("dir", "directory")],
)
def test_what_is_not_a_flight_log_is_one_line_naming_the_file(tmp_path: Path, content, complaint: str) -> None:
    path = tmp_path / "flight.mcap"
    if content == "dir":
        path.mkdir()
    elif content is not None:
        path.write_bytes(content)
    with pytest.raises(LogError) as err:
        open_log(path)
    message = str(err.value)
    assert message.startswith(str(path)) and complaint in message and "\n" not in message


@pytest.mark.slow
def test_recovery_from_cuts_at_random_points_is_monotone_and_never_raises(
    chunked: Path, everything: list, tmp_path: Path
) -> None:
    size = chunked.stat().st_size
    rng = random.Random(20240613)
    cuts = sorted({rng.randrange(9, size) for _ in range(60)})
    previous = 0
    for cut in cuts:
        log, reported = _recover(_cut(chunked, tmp_path / "cut.mcap", cut))
        recovered = [(m.topic, m.log_time_ns, m.data) for m in log.messages()]
        assert reported == len(recovered) == log.message_count
        assert recovered == everything[: len(recovered)]  # a prefix: nothing invented, nothing skipped
        assert len(recovered) >= previous
        previous = len(recovered)
        summarize(log)  # a recovered log summarises like any other
    assert previous > 0.9 * len(everything)  # late cuts keep all but the last chunk or two


def test_recovered_metadata_and_time_span(chunked: Path, tmp_path: Path) -> None:
    log, _ = _recover(_cut(chunked, tmp_path / "cut.mcap", chunked.stat().st_size // 2))
    assert log.plan == "synthetic" and not log.complete
    times = [m.log_time_ns for m in log.messages()]
    assert (log.start_ns, log.end_ns) == (min(times), max(times))


def test_a_log_cut_inside_its_header_recovers_zero_messages(chunked: Path, tmp_path: Path) -> None:
    log, reported = _recover(_cut(chunked, tmp_path / "cut.mcap", 20))
    assert reported == 0 and list(log.messages()) == [] and log.duration_s == 0.0


@pytest.mark.parametrize("tail", [b"\x00" * 4096, bytes(random.Random(1).randrange(256) for _ in range(4096))])
def test_zeros_or_garbage_after_a_power_loss_are_ignored(chunked: Path, tmp_path: Path, tail: bytes) -> None:
    cut = chunked.stat().st_size * 2 // 3
    _, clean = _recover(_cut(chunked, tmp_path / "clean.mcap", cut))
    _, dirty = _recover(_cut(chunked, tmp_path / "dirty.mcap", cut, tail))
    assert dirty == clean


def _flip_byte_in_a_chunk(source: Path, target: Path, chunk_number: int) -> None:
    data = bytearray(source.read_bytes())
    pos, found = 8, 0
    while True:
        opcode, length = data[pos], int.from_bytes(data[pos + 1 : pos + 9], "little")
        if opcode == 0x06:
            found += 1
            if found == chunk_number:
                data[pos + 9 + length - 5] ^= 0xFF  # inside the compressed records
                break
        pos += 9 + length
    target.write_bytes(bytes(data))


def test_a_damaged_chunk_ends_recovery_there(chunked: Path, everything: list, tmp_path: Path) -> None:
    damaged = tmp_path / "damaged.mcap"
    _flip_byte_in_a_chunk(chunked, damaged, 5)
    with open(damaged, "r+b") as f:  # and cut off the summary, as a crash would
        f.truncate(chunked.stat().st_size - 200)
    log, reported = _recover(damaged)
    recovered = [(m.topic, m.log_time_ns, m.data) for m in log.messages()]
    assert 0 < reported == len(recovered) < len(everything)
    assert recovered == everything[: len(recovered)]


def test_a_damaged_chunk_in_a_complete_log_is_an_error(chunked: Path, tmp_path: Path) -> None:
    damaged = tmp_path / "damaged.mcap"
    _flip_byte_in_a_chunk(chunked, damaged, 5)
    log = open_log(damaged)
    with pytest.raises(LogError, match="damaged"):
        list(log.messages())


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(fraction=st.floats(0.0, 1.0))
@pytest.mark.slow
def test_any_cut_is_either_rejected_cleanly_or_recovered(chunked: Path, everything: list, tmp_path: Path, fraction):
    size = chunked.stat().st_size
    cut = round(fraction * size)
    path = _cut(chunked, tmp_path / "any.mcap", cut)
    if cut < 8:
        with pytest.raises(LogError):
            open_log(path)
        return
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        log = open_log(path)
    assert log.complete == (cut == size) and bool(caught) == (cut < size)
    recovered = [(m.topic, m.log_time_ns, m.data) for m in log.messages()]
    assert recovered == everything[: len(recovered)]


def test_a_log_copied_while_recording_reads_like_a_crashed_one(tmp_path: Path) -> None:
    flight, rec = fly_synthetic(tmp_path / "live.mcap", steps=40, close=False)
    rec.flush()
    shutil.copy(flight.path, tmp_path / "copy.mcap")
    rec.close()
    log, _ = _recover(tmp_path / "copy.mcap")
    assert [r.state for r in log.records(schema.STATE)] == flight.states


# --- typed records: decoders by schema and encoding, whoever wrote the file -------------------------------------------


def test_recovered_records_are_the_complete_logs_first_records(chunked: Path, tmp_path: Path) -> None:
    complete = list(open_log(chunked).records())
    size = chunked.stat().st_size
    counts = []
    for fraction in (0.3, 0.6, 0.9):
        log, _ = _recover(_cut(chunked, tmp_path / "cut.mcap", round(fraction * size)))
        recovered = list(log.records())
        assert recovered == complete[: len(recovered)]  # typed, value for value
        counts.append(len(recovered))
    assert 0 < counts[0] < counts[1] <= counts[2] <= len(complete)


def test_decoders_are_chosen_by_schema_name_and_encoding() -> None:
    assert schema.decoder("/px4/truth", "offboard/VehicleState", "ros1") is schema.VEHICLE_STATE.record
    assert schema.decoder("/mavlink/out", "offboard/MavlinkDatagram", "ros1") is schema.DATAGRAM_OUT.record
    assert schema.decoder("/mavlink/in", "offboard/MavlinkDatagram", "ros1") is schema.DATAGRAM_IN.record
    assert schema.decoder("/vehicle/state", "offboard/VehicleState", "json") is None  # no such JSON schema
    assert schema.decoder("/vehicle/state", "offboard.VehicleState", "json") is not None  # the earlier JSON format
    assert schema.decoder("/vehicle/state", "offboard.VehicleState", "ros1") is None
    assert schema.decoder("/tf", "foxglove.FrameTransform", "protobuf") is None
    assert schema.decoder("/events", schema.EVENT_SCHEMA_NAME, "json") is not None


@pytest.mark.parametrize("compression", [CompressionType.NONE, CompressionType.LZ4, CompressionType.ZSTD])
def test_a_log_written_by_another_mcap_writer_reads_by_its_schemas(tmp_path: Path, compression) -> None:
    """The reader walks the chunks itself: an MCAP from the reference ``mcap`` writer (any compression, a channel
    under another topic with the VehicleState schema, as ``offboard log merge`` writes ``/px4/truth``) reads back as
    typed records, and a channel of an unknown schema is skipped by ``records()`` and refused by name."""
    path = tmp_path / "other.mcap"
    states = [RigidBodyState(0.1 * i, (1.0, 2.0, float(i)), (0.0, math.nan, -math.inf)) for i in range(50)]
    with open(path, "wb") as f:
        writer = Writer(f, chunk_size=512, compression=compression)
        writer.start()
        c = schema.VEHICLE_STATE
        sid = writer.register_schema(c.schema_name, "ros1msg", c.schema_text.encode())
        truth = writer.register_channel("/px4/truth", "ros1", sid)
        other = writer.register_channel("/other", "cdr", writer.register_schema("pkg/Other", "ros2msg", b"int8 a"))
        for i, s in enumerate(states):
            data = c.encode(s.t, s.x, s.v, s.R, s.Omega)
            writer.add_message(truth, log_time=i, data=data, publish_time=i)
            writer.add_message(other, log_time=i, data=b"\x00\x01\x00\x00\x07", publish_time=i)
        writer.finish()
    log = open_log(path)
    assert log.complete and log.channels["/px4/truth"].message_count == 50
    records = list(log.records())
    assert all(isinstance(r, StateRecord) for r in records)
    assert [r.log_time_ns for r in records] == list(range(50))
    for got, want in zip((r.state for r in records), states, strict=True):
        assert [struct.pack("<d", a) for a in (*got.x, *got.v)] == [struct.pack("<d", a) for a in (*want.x, *want.v)]
        assert (got.t, got.R, got.Omega) == (want.t, want.R, want.Omega)
    with pytest.raises(ValueError, match="/other"):
        next(log.records("/other"))
    assert len(list(log.messages("/other"))) == 50
