"""Logs of the earlier all-JSON format still read: ``tests/data/legacy_json_v1.mcap`` is a real flight (plan
``legacy_json_v1.toml``, the stub simulator) recorded by the JSON-format recorder, and ``legacy_json_v1.summary.json``
the summary that version computed from it (``offboard replay --summary``)."""

from __future__ import annotations

import base64
import json
import math
import warnings
from pathlib import Path

import pytest
from mcap.reader import make_reader
from pymavlink.dialects.v20 import common as mavlink

from offboard.log import schema
from offboard.log.reader import open_log
from offboard.log.schema import (
    ControlRecord,
    EventRecord,
    HoverThrustRecord,
    MavlinkRecord,
    ReferenceRecord,
    SetpointRecord,
    StateRecord,
)
from offboard.log.summary import summarize

DATA = Path(__file__).parent / "data"
LOG = DATA / "legacy_json_v1.mcap"

RECORD_TYPES = {
    schema.MAVLINK_IN: MavlinkRecord,
    schema.MAVLINK_OUT: MavlinkRecord,
    schema.STATE: StateRecord,
    schema.REFERENCE_TRAJECTORY: ReferenceRecord,
    schema.REFERENCE_ATTITUDE: ReferenceRecord,
    schema.CONTROL: ControlRecord,
    schema.SETPOINT: SetpointRecord,
    schema.HOVER_THRUST: HoverThrustRecord,
    schema.EVENTS: EventRecord,
}


def _n(x: float | None) -> float:
    return math.nan if x is None else x


def _same(a: float, b: float) -> bool:
    return a == b or (math.isnan(a) and math.isnan(b))


def test_the_legacy_log_is_what_it_claims() -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        log = open_log(LOG)
    assert log.complete and log.plan == "tiny"
    assert {c.message_encoding for c in log.channels.values()} == {"json"}
    assert log.channels[schema.STATE].schema_name == "offboard.VehicleState"  # the old names: dots, not slashes
    assert log.attachments["tiny.toml"].data == (DATA / "legacy_json_v1.toml").read_bytes()


def test_every_data_channel_reads_back_as_typed_records_with_the_summarys_counts() -> None:
    log = open_log(LOG)
    for topic, kind in RECORD_TYPES.items():
        records = list(log.records(topic))
        assert len(records) == log.channels[topic].message_count, topic
        assert all(type(r) is kind for r in records), topic
    assert log.channels[schema.STATE].message_count > 4000  # a real flight, not an empty file
    directions = {r.direction for r in log.records(schema.MAVLINK_IN)} | {
        r.direction for r in log.records(schema.MAVLINK_OUT)
    }
    assert directions == {"in", "out"}
    with pytest.raises(ValueError, match="/tf"):
        next(log.records(schema.TF))


def test_legacy_records_carry_the_json_values() -> None:
    """Each typed record against the JSON the old recorder wrote, read with the plain mcap reader."""
    log = open_log(LOG)
    with open(LOG, "rb") as f:
        raw = {}
        for _, channel, message in make_reader(f).iter_messages():
            raw.setdefault(channel.topic, []).append((message.log_time, json.loads(message.data)))
    for record, (t_ns, d) in zip(log.records(schema.STATE), raw[schema.STATE], strict=True):
        s = record.state
        assert record.log_time_ns == t_ns and _same(s.t, _n(d["t"]))
        assert all(_same(a, _n(d["x"][k])) for a, k in zip(s.x, "xyz", strict=True))
        assert all(_same(a, _n(b)) for a, b in zip((x for row in s.R for x in row), d["R"], strict=True))
    parser = mavlink.MAVLink(None)
    for record, (t_ns, d) in zip(log.records(schema.MAVLINK_IN), raw[schema.MAVLINK_IN], strict=True):
        assert record.log_time_ns == t_ns and record.data == base64.b64decode(d["data"])
    msgs = [m for r in log.records(schema.MAVLINK_OUT) for m in parser.parse_buffer(r.data) or ()]
    assert {m.get_type() for m in msgs} >= {"SET_ATTITUDE_TARGET"}
    for record, (_, d) in zip(log.records(schema.SETPOINT), raw[schema.SETPOINT], strict=True):
        assert (record.type_mask, record.thrust) == (d["type_mask"], _n(d["thrust"]))
        assert record.q == tuple(_n(d["q"][k]) for k in "wxyz")
    for record, (_, d) in zip(log.records(schema.CONTROL), raw[schema.CONTROL], strict=True):
        assert _same(record.control.f, _n(d["f"])) and _same(record.control.Psi, _n(d["Psi"]))
        assert record.control.e_x == tuple(_n(d["e_x"][k]) for k in "xyz")
    events = [(e.kind, e.text, e.fields) for e in log.records(schema.EVENTS)]
    assert events == [(d["kind"], d["text"], d["fields"]) for _, d in raw[schema.EVENTS]]


def _truth_keys(summary: dict) -> list[float]:
    """Take the errors against the truth out of ``summary`` (top level and per segment), in order."""
    keys = ("rms_position_error_truth_m", "max_position_error_truth_m")
    return [part.pop(k) for part in (summary, *summary["segments"]) for k in keys if k in part]


def test_the_summary_of_the_legacy_log_is_the_one_the_old_version_computed() -> None:
    """Every key, wall_time_s included (it comes from the log times in the file, so it is reproducible). Only
    ``log``, the path the summary was asked for, is set to the path this test opened. The errors against the truth
    are now timed by the tick the truth came with rather than by its arrival on the log clock: within 0.5 mm."""
    expected = json.loads((DATA / "legacy_json_v1.summary.json").read_text())
    summary = json.loads(json.dumps(summarize(open_log(LOG))))
    assert summary["log"] == str(LOG)
    assert expected["log"] == "tests/data/legacy_json_v1.mcap"
    expected["log"] = str(LOG)
    truth, expected_truth = _truth_keys(summary), _truth_keys(expected)
    # new since that version: the stub's estimate against its truth as the plan started, centimetres
    start_error = summary.pop("estimate_error_vs_truth_at_start_m")
    assert len(start_error) == 3 and 0.0 < math.dist(start_error, (0.0, 0.0, 0.0)) < 0.5
    assert summary == expected
    assert len(truth) == len(expected_truth) == 8  # found in the simulator's datagrams: top level, 3 segments
    assert truth == pytest.approx(expected_truth, abs=5e-4)
