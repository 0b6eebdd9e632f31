"""``offboard bench --quick``: every figure of issues #8 and #14 is measured and written as a finite number with its
target (the numbers are not judged: speed is the benchmark's business, not the tests'); the pure parts the figures
rest on; and the plan the full run flies, found as package data."""

from __future__ import annotations

import importlib.util
import json
import math
import subprocess
import sys
from collections import Counter
from pathlib import Path

import pytest

from offboard.log import schema
from offboard.log.reader import open_log
from offboard.log.schema import EventKind, EventRecord, SetpointRecord
from offboard_bench import FULL
from offboard_bench.flights import helix_plan
from offboard_bench.measure import logged_steps, recorder_runs
from offboard_bench.report import (
    Figure,
    cpu_model,
    cpu_pressure_some_avg60,
    flying_part,
    format_table,
    product,
    result_document,
)

FIGURES = (
    "controller_step_us",
    "reference_step_us",
    "stub_physics_steps_per_s",
    "fast_flight_realtime_factor",
    "whole_flight_realtime_factor",
    "campaign_flight_realtime_factor",
    "mcap_write_msgs_per_s",
    "recorder_us_per_step",
    "mcap_write_msgs_per_controller_step",
    "replay_msgs_per_s",
    "peak_rss_mb",
)
RECORDER_TARGETS = {  # the bounds: reported, never enforced
    "mcap_write_msgs_per_s": (150_000.0, False),
    "recorder_us_per_step": (40.0, True),
    "mcap_write_msgs_per_controller_step": (1.7, False),
    "replay_msgs_per_s": (150_000.0, False),
}
ROTORPY_FIGURES = (
    "rotorpy_se3_update_us",
    "rotorpy_sim_realtime_factor",
    "controller_speedup_vs_rotorpy",
    "fast_flight_speedup_vs_rotorpy",
    "whole_flight_speedup_vs_rotorpy",
    "campaign_flight_speedup_vs_rotorpy",
)
HAVE_ROTORPY = importlib.util.find_spec("rotorpy") is not None


def _positive(value: object) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value) and value > 0


def test_quick_bench_writes_every_figure(tmp_path: Path) -> None:
    out = tmp_path / "bench.json"
    run = subprocess.run(
        [sys.executable, "-m", "offboard", "bench", "--quick", "--json", str(out)],
        capture_output=True,
        text=True,
        timeout=240,
    )
    assert run.returncode == 0, run.stderr
    doc = json.loads(out.read_text())
    for key in FIGURES:
        assert _positive(doc[key]), (key, doc[key])
        assert _positive(doc["best"][key]), (key, doc["best"][key])
    latency = doc["loop_latency_ms"]
    assert set(latency) == {"p50", "p99", "max"}
    assert all(_positive(latency[k]) for k in latency), latency
    assert latency["p50"] <= latency["p99"] <= latency["max"]
    for key in ROTORPY_FIGURES:
        if HAVE_ROTORPY:
            assert _positive(doc[key]), (key, doc[key])
        else:
            assert doc[key] is None
    ratio = doc["mcap_write_msgs_per_s"] * doc["controller_step_us"] / 1e6  # both of this run
    assert doc["mcap_write_msgs_per_controller_step"] == pytest.approx(ratio)
    for key, (bound, at_most) in RECORDER_TARGETS.items():
        target = doc["targets"][key]
        assert (target["bound"], target["at_most"]) == (bound, at_most)
        assert target["met"] is (doc[key] <= bound if at_most else doc[key] >= bound)
    assert doc["run"]["quick"] is True
    assert doc["machine"]["nproc"] >= 1 and doc["machine"]["python"]
    assert "controller step" in run.stdout and "loop latency p99" in run.stdout
    assert "Recorder per control step" in run.stdout and "MCAP write per controller step" in run.stdout


def test_bench_refuses_a_json_file_in_a_missing_folder(tmp_path: Path) -> None:
    run = subprocess.run(
        [sys.executable, "-m", "offboard", "bench", "--quick", "--json", str(tmp_path / "no" / "bench.json")],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert run.returncode == 2
    assert "does not exist" in run.stderr and "Traceback" not in run.stderr


def test_the_full_run_flies_the_sample_helix_from_package_data() -> None:
    assert helix_plan() == (Path(__file__).parent.parent / "flightplans" / "helix.toml").read_text()


def _event(t_ns: int, t: float, kind: str) -> EventRecord:
    return EventRecord(t_ns, t, kind, "", {"name": "takeoff", "mode": "position"})


def _setpoint(t_ns: int, t: float) -> SetpointRecord:
    return SetpointRecord(t_ns, t, 7, (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0, 2e-4)


def test_flying_part_runs_from_the_first_segment_to_the_last_setpoint() -> None:
    records = [
        _setpoint(0, 0.9),  # pre-stream of idle setpoints: before the plan flies
        _event(1_000_000_000, 1.0, EventKind.MODE),
        _event(2_000_000_000, 1.1, EventKind.SEGMENT_START),
        _setpoint(2_000_000_000, 1.1),
        _event(3_000_000_000, 6.1, EventKind.SEGMENT_START),
        _setpoint(4_000_000_000, 11.1),
        _event(9_000_000_000, 12.0, EventKind.PLAN_COMPLETED),  # after the hand-over: the simulator's real time
    ]
    part = flying_part(records)
    assert part.vehicle_s == pytest.approx(10.0)
    assert part.wall_s == pytest.approx(2.0)
    assert part.realtime_factor == pytest.approx(5.0)


def test_flying_part_of_a_plan_that_never_flew_is_an_error() -> None:
    with pytest.raises(ValueError, match="never flew"):
        flying_part([_setpoint(0, 0.5), _event(1, 1.0, EventKind.SEGMENT_START)])


def test_the_recorder_gets_each_step_as_the_runner_records_it(tmp_path: Path) -> None:
    steps = logged_steps(25, 250.0)
    runs = recorder_runs(tmp_path / "steps.mcap", steps, repeats=1)
    log = open_log(tmp_path / "steps.mcap")
    topics = (schema.STATE, schema.REFERENCE_TRAJECTORY, schema.CONTROL, schema.HOVER_THRUST, schema.SETPOINT)
    per_kind = Counter(type(record) for record in log.records(*topics))
    assert len(per_kind) == len(topics) and set(per_kind.values()) == {len(steps)}
    assert sum(1 for m in log.messages() if m.topic == schema.MAVLINK_IN) == 2 * len(steps)
    [run] = runs
    assert run.steps == len(steps) and run.messages == log.message_count
    assert run.us_per_step == pytest.approx(run.seconds / len(steps) * 1e6)


def test_messages_per_controller_step_is_the_product_of_the_two_figures() -> None:
    write, step_us = Figure(40_000.0, 50_000.0), Figure(25.0, 20.0)
    assert product(write, step_us, 1e-6) == Figure(pytest.approx(1.0), pytest.approx(1.0))


def test_figure_best_is_the_lowest_time_or_the_highest_rate() -> None:
    assert Figure.of([3.0, 1.0, 2.0], higher_is_better=False) == Figure(2.0, 1.0)
    assert Figure.of([3.0, 1.0, 2.0], higher_is_better=True) == Figure(2.0, 3.0)


def test_table_without_rotorpy_says_how_to_enable_it_and_marks_targets() -> None:
    figures = {key: Figure(1.0, 1.0) for key in FIGURES}
    figures["controller_step_us"] = Figure(12.0, 11.0)
    figures["fast_flight_realtime_factor"] = Figure(4.0, 5.0)
    run = {"quick": False, "wall_time_s": 90.0, "fast_flight_plan": "helix", "fast_flights": FULL.fast_flights}
    run["latency_flight_s"] = 12.0
    machine = {"nproc": 2, "cpu": "CPU", "python": "3.11", "loadavg_start": [1.0], "loadavg_end": [1.0]}
    doc = result_document(figures, {"p50": 0.3, "p99": 1.5, "max": 4.0}, run, machine)
    assert all(doc[key] is None for key in ROTORPY_FIGURES)
    assert doc["targets"]["controller_step_us"]["met"] is True
    assert doc["targets"]["fast_flight_realtime_factor"]["met"] is False
    assert doc["targets"]["controller_speedup_vs_rotorpy"]["met"] is None
    table = format_table(doc)
    assert "pip install" in table and "rotorpy" in table
    lines = {line.split("  ")[0]: line for line in table.splitlines()}
    assert lines["controller step (position mode + setpoint)"].endswith("met")
    assert lines["fast flight, lockstep (flying part)"].endswith("MISSED")


def test_machine_description_from_proc_texts() -> None:
    cpuinfo = "processor\t: 0\nvendor_id\t: GenuineIntel\nmodel name\t: Intel(R) Xeon(R) Processor\n\nprocessor\t: 1\n"
    assert cpu_model(cpuinfo) == "Intel(R) Xeon(R) Processor"
    assert cpu_model("") == "unknown"
    pressure = "some avg10=42.81 avg60=38.71 avg300=29.37 total=406934688\nfull avg10=0.00 avg60=0.00 total=0\n"
    assert cpu_pressure_some_avg60(pressure) == 38.71
    assert cpu_pressure_some_avg60("") is None
