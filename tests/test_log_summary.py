"""The flight summary against numbers worked out by hand, from logs recorded the way the runner records."""

from __future__ import annotations

import json
import math
import shutil
import warnings
from pathlib import Path

import numpy as np
import pytest
from fake_autopilot import ManualClock

from offboard.control.setpoint import AttitudeSetpoint
from offboard.log.reader import TruncatedLogWarning, open_log
from offboard.log.recorder import Recorder
from offboard.log.schema import EventKind, EventRecord, ReferenceRecord, StateRecord
from offboard.log.summary import SUMMARY_KEYS, summarize, summarize_records
from offboard.log.ulog import TruthTrack
from offboard.reference import TrajectoryPoint
from offboard.state import RigidBodyState

DESIGN_KEYS = ["completed", "plan", "vehicle_time_s", "wall_time_s", "rms_position_error_m", "max_position_error_m",
               "segments", "setpoints_sent", "setpoint_rate_hz", "loop_latency_ms", "failsafes", "counters",
               "log"]  # fmt: skip
SEGMENT_KEYS = ["name", "mode", "duration_s", "rms_position_error_m", "max_position_error_m", "mean_thrust"]


def _step(rec: Recorder, clock: ManualClock, k: int, x: tuple, x_d: tuple, segment: tuple | None = None) -> None:
    """One control step as the runner records it: the segment switch if there is one, then the step (state,
    reference, setpoint)."""
    clock.t += 0.001  # wall clock: the flight runs 4x faster than real time (a lockstep simulation)
    state = RigidBodyState(10.0 + 0.004 * k, x)
    if segment is not None:
        name, mode = segment
        rec.event(EventKind.SEGMENT_START, name, t=state.t, name=name, mode=mode)
    setpoint = AttitudeSetpoint((1.0, 0.0, 0.0, 0.0), 0.3 + 0.001 * k)
    rec.step(state, setpoint=setpoint, latency_s=(k + 1) * 1e-4, segment="any", reference=TrajectoryPoint(x=x_d))


SEGMENT_STARTS = {0: ("takeoff", "velocity"), 50: ("hover", "position"), 150: ("line", "position")}


def _handmade_flight(path: Path, steps: int = 250, finish: bool = True) -> Recorder:
    """takeoff (velocity, 50 steps), hover (position, 100 steps: error 0.1 / 0.3 m alternately), line (position,
    100 steps: error 0.2 m), a failsafe at step 200, then plan_completed."""
    clock = ManualClock(100.0)
    rec = Recorder(path, plan="handmade", clock=clock, epoch_ns=0)
    for k in range(steps):
        if k < 50:
            x, x_d = (0.0, 0.0, -0.5), (1.0, 1.0, 1.0)  # far off, but not a position segment
        elif k < 150:
            x, x_d = (0.0, 0.0, -1.0), (0.1 if k % 2 == 0 else 0.3, 0.0, -1.0)
        else:
            x, x_d = (1.0, 2.0, -1.0), (1.12, 2.16, -1.0)
        _step(rec, clock, k, x, x_d, SEGMENT_STARTS.get(k))
        if k == 200:
            rec.event(EventKind.FAILSAFE, "position estimate lost", reason="ekf")
    if finish:
        rec.event(EventKind.PLAN_COMPLETED, "plan completed")
    return rec


@pytest.fixture(scope="module")
def summary(tmp_path_factory: pytest.TempPathFactory) -> dict:
    path = tmp_path_factory.mktemp("summary") / "handmade.mcap"
    _handmade_flight(path).close()
    return summarize(open_log(path))


def test_the_keys_are_design_mds(summary: dict) -> None:
    assert list(summary) == DESIGN_KEYS == list(SUMMARY_KEYS)
    assert all(list(s) == SEGMENT_KEYS for s in summary["segments"])
    assert list(summary["loop_latency_ms"]) == ["p50", "p99", "max"]
    json.dumps(summary, allow_nan=False)


def test_segments_durations_and_position_errors(summary: dict) -> None:
    takeoff, hover, line = summary["segments"]
    assert takeoff == {"name": "takeoff", "mode": "velocity", "duration_s": pytest.approx(0.2),
                       "rms_position_error_m": None, "max_position_error_m": None,
                       "mean_thrust": pytest.approx(0.3 + 0.001 * 24.5)}  # fmt: skip
    assert hover["mean_thrust"] == pytest.approx(0.3 + 0.001 * 99.5)  # steps 50..149
    assert (hover["name"], hover["mode"], hover["duration_s"]) == ("hover", "position", pytest.approx(0.4))
    assert hover["rms_position_error_m"] == pytest.approx(math.sqrt((0.1**2 + 0.3**2) / 2))
    assert hover["max_position_error_m"] == pytest.approx(0.3)
    assert (line["name"], line["duration_s"]) == ("line", pytest.approx(0.396))
    assert line["rms_position_error_m"] == pytest.approx(0.2) == line["max_position_error_m"]
    # over both position segments: (50 * 0.1^2 + 50 * 0.3^2 + 100 * 0.2^2) / 200
    assert summary["rms_position_error_m"] == pytest.approx(math.sqrt(0.045))
    assert summary["max_position_error_m"] == pytest.approx(0.3)


def test_times_setpoints_latency_and_failsafes(summary: dict, tmp_path_factory: pytest.TempPathFactory) -> None:
    assert summary["completed"] is True and summary["plan"] == "handmade"
    assert summary["vehicle_time_s"] == pytest.approx(249 * 0.004)
    assert summary["wall_time_s"] == pytest.approx(0.250)  # open at 100.000 s, plan_completed at 100.250 s
    assert summary["setpoints_sent"] == 250
    assert summary["setpoint_rate_hz"] == pytest.approx(250.0)  # 249 intervals over 0.996 s of vehicle time
    # latencies 0.1, 0.2, ..., 25.0 ms; linear interpolation at ranks 0.5 * 249 and 0.99 * 249
    assert summary["loop_latency_ms"] == {"p50": pytest.approx(12.55), "p99": pytest.approx(24.751),
                                          "max": pytest.approx(25.0)}  # fmt: skip
    assert summary["failsafes"] == [{"vehicle_time_s": pytest.approx(10.8), "reason": "ekf",
                                     "text": "position estimate lost"}]  # fmt: skip
    assert summary["log"].endswith("handmade.mcap")


def test_an_aborted_plan_is_not_completed_and_ends_its_segment(tmp_path: Path) -> None:
    path = tmp_path / "aborted.mcap"
    clock = ManualClock()
    with Recorder(path, plan="aborted", clock=clock) as rec:
        _step(rec, clock, 0, (0.0, 0.0, -1.0), (0.0, 0.0, -1.0), ("hover", "position"))
        for k in range(1, 10):
            _step(rec, clock, k, (0.0, 0.0, -1.0), (0.0, 0.0, -1.5))
        rec.event(EventKind.PLAN_ABORTED, "link lost", reason="link_lost")
        for k in range(10, 20):  # the runner holds position after the abort: no segment, no error counted
            _step(rec, clock, k, (0.0, 0.0, -1.0), (0.0, 0.0, -9.0))
        rec.event(EventKind.PLAN_COMPLETED, "landed")
    s = summarize(open_log(path))
    assert s["completed"] is False
    (hover,) = s["segments"]
    assert hover["duration_s"] == pytest.approx(9 * 0.004)
    assert s["max_position_error_m"] == pytest.approx(0.5)
    assert s["vehicle_time_s"] == pytest.approx(19 * 0.004)


def test_a_recovered_log_summarises_what_survived(tmp_path: Path) -> None:
    rec = _handmade_flight(tmp_path / "live.mcap", steps=120, finish=False)
    rec.flush()
    shutil.copy(tmp_path / "live.mcap", tmp_path / "crashed.mcap")
    rec.close()
    with pytest.warns(TruncatedLogWarning):
        log = open_log(tmp_path / "crashed.mcap")
    s = summarize(log)
    assert s["completed"] is False and s["setpoints_sent"] == 120
    _, hover = s["segments"]
    assert hover["duration_s"] == pytest.approx((119 - 50) * 0.004)  # still open: ends at the last state
    assert hover["rms_position_error_m"] == pytest.approx(math.sqrt((0.1**2 + 0.3**2) / 2))


def test_an_empty_log_summarises_to_zeros_and_nulls(tmp_path: Path) -> None:
    path = tmp_path / "empty.mcap"
    Recorder(path).close()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        s = summarize(open_log(path))
    assert s["completed"] is False and s["segments"] == [] and s["failsafes"] == []
    assert (s["vehicle_time_s"], s["setpoints_sent"], s["setpoint_rate_hz"]) == (0.0, 0, None)
    assert s["rms_position_error_m"] is None and s["loop_latency_ms"] == {"p50": None, "p99": None, "max": None}
    json.dumps(s, allow_nan=False)


def _event(t: float, kind: str, **fields: object) -> EventRecord:
    return EventRecord(0, t, kind, "", fields)


def _state(t: float, x: tuple) -> StateRecord:
    return StateRecord(0, RigidBodyState(t, x))


def _reference(x_d: tuple) -> ReferenceRecord:
    return ReferenceRecord(0, math.nan, "", TrajectoryPoint(x=x_d))


def test_segment_end_closes_and_repeated_names_stay_separate() -> None:
    records = [
        _state(1.0, (0.0, 0.0, 0.0)),
        _event(1.0, EventKind.SEGMENT_START, name="hover", mode="position"),
        _reference((0.0, 0.0, 1.0)),
        _state(2.0, (0.0, 0.0, 0.0)),
        _event(2.0, EventKind.SEGMENT_END, name="hover"),
        _reference((0.0, 0.0, 7.0)),  # between segments: not counted
        _event(3.0, EventKind.SEGMENT_START, name="hover", mode="position"),
        _reference((0.0, 2.0, 0.0)),
        _state(4.0, (0.0, 0.0, 0.0)),
        _event(math.nan, EventKind.SEGMENT_END, name="hover"),  # no vehicle time: the latest state's
    ]
    s = summarize_records(records, plan="p", log="l", wall_time_s=0.0)
    first, second = s["segments"]
    assert (first["duration_s"], first["max_position_error_m"]) == (1.0, 1.0)
    assert (second["duration_s"], second["max_position_error_m"]) == (1.0, 2.0)
    assert s["max_position_error_m"] == 2.0 and s["vehicle_time_s"] == 3.0


def _offset_flight(frame: str | None) -> list:
    """A plan started at the estimate's (1, 2, -0.1) while the truth stood at (1, 2, 0.6): PX4's origin altitude
    0.7 m off, as on SIH. The vehicle then climbs by 1 m, the estimate and the truth alike, 0.05 m short of x_d."""
    fields = {"origin": (1.0, 2.0, -0.1), "output": None} | ({"frame": frame} if frame else {})
    records = [_state(1.0, (1.0, 2.0, -0.1)), _event(1.0, EventKind.PLAN_STARTED, **fields)]
    records.append(_event(1.0, EventKind.SEGMENT_START, name="climb", mode="position"))
    for k in range(1, 11):
        records += [_state(1.0 + k, (1.0, 2.0, -1.05)), _reference((1.0, 2.0, -1.1))]
    return records


TRUTH = TruthTrack(np.array([0.0, 1.5, 20.0]), np.array([[1.0, 2.0, 0.6], [1.0, 2.0, 0.6], [1.0, 2.0, -0.35]]))
"""Still until 1.5 s, then up at 0.05 m/s: at 2..11 s, 0.05..0.5 m above where the estimate's climb puts it."""


def test_a_relative_plan_is_placed_against_the_truth_where_the_vehicle_really_started() -> None:
    s = summarize_records(_offset_flight("relative"), plan="p", log="l", wall_time_s=0.0, truth=TRUTH)
    assert s["estimate_error_vs_truth_at_start_m"] == pytest.approx([0.0, 0.0, -0.7])
    # truth - (x_d + 0.7 m down) at t = 2..11: 1 m below the start is where x_d puts it; the truth climbed less
    z_truth = [0.6 - 0.95 * (t - 1.5) / 18.5 for t in range(2, 12)]
    e = [z - (-1.1 + 0.7) for z in z_truth]
    assert s["rms_position_error_truth_m"] == pytest.approx(math.sqrt(sum(v * v for v in e) / len(e)))
    assert s["max_position_error_truth_m"] == pytest.approx(max(map(abs, e)))
    assert s["rms_position_error_m"] == pytest.approx(0.05)


@pytest.mark.parametrize("frame", ["local", None])
def test_a_local_plan_and_an_older_log_are_compared_in_the_estimators_frame_as_they_are(frame: str | None) -> None:
    s = summarize_records(_offset_flight(frame), plan="p", log="l", wall_time_s=0.0, truth=TRUTH)
    assert s["estimate_error_vs_truth_at_start_m"] == pytest.approx([0.0, 0.0, -0.7])
    z_truth = [0.6 - 0.95 * (t - 1.5) / 18.5 for t in range(2, 12)]
    assert s["max_position_error_truth_m"] == pytest.approx(max(abs(z + 1.1) for z in z_truth))


def test_a_plan_started_outside_the_truth_has_no_start_error_and_no_shift() -> None:
    late = TruthTrack(TRUTH.t + 1.2, TRUTH.x)  # starts at 1.2 s, after the plan
    s = summarize_records(_offset_flight("relative"), plan="p", log="l", wall_time_s=0.0, truth=late)
    assert s["estimate_error_vs_truth_at_start_m"] is None
    x, _ = late.at(np.arange(2.0, 12.0))
    assert s["max_position_error_truth_m"] == pytest.approx(max(abs(x[:, 2] + 1.1)))
