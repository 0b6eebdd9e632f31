"""End to end: a vehicle 30 % heavier than the plan thinks flies the plain hover plan (no thrust settings) on the
built-in simulator; the hover-thrust estimator learns its real hover thrust and the vehicle holds its altitude; the
logged estimate is reproduced exactly by the pipeline re-run on the recorded states."""

from __future__ import annotations

from dataclasses import dataclass

import pytest
from flight_helpers import PLANS, Flown, fly

from offboard.log.reader import FlightLog, open_log
from offboard.log.schema import CONTROL, EVENTS, HOVER_THRUST, STATE, HoverThrustRecord
from offboard.pipeline import ControlPipeline
from offboard.plan.load import load_plan
from offboard.plan.model import VehicleSettings
from offboard.replay import flight_origin, recorded_flight, recorded_plan, replay_plan, rerun
from sitl_stub.vehicle import load_vehicle

HEAVY_VEHICLE = """\
name = "heavy_quadx"

[airframe]
mass = 1.3  # SIH's 1 kg airframe with a 0.3 kg payload: same 4 x 5 N rotors
"""


@dataclass(frozen=True)
class HeavyFlight:
    flown: Flown
    log: FlightLog
    true_hover: float
    hold_end: float  # vehicle time the hold ended


@pytest.fixture(scope="module")
def heavy(tmp_path_factory: pytest.TempPathFactory) -> HeavyFlight:
    tmp = tmp_path_factory.mktemp("heavy")
    vehicle = tmp / "heavy.toml"
    vehicle.write_text(HEAVY_VEHICLE)
    # the truth, so the hover-thrust estimate is judged against the vehicle's, not against the estimate's noise
    flown = fly(tmp, PLANS / "hover.toml", "--speed", "max", "--vehicle", str(vehicle), "--perfect-state")
    assert flown.returncode == 0, flown.stderr[-2000:]
    log = open_log(flown.log)
    ends = [e.t for e in log.records(EVENTS) if e.kind == "segment_end" and e.fields["name"] == "hold"]
    assert len(ends) == 1
    return HeavyFlight(flown, log, load_vehicle(vehicle).hover_thrust, ends[0])


def test_the_plan_gives_no_thrust_so_the_estimate_is_applied() -> None:
    vehicle = load_plan(PLANS / "hover.toml").vehicle
    assert vehicle == VehicleSettings()  # SIH's 1 kg and 0.49
    assert vehicle.estimate_hover_thrust


def test_the_heavier_vehicle_completes_the_plan_and_holds_altitude(heavy: HeavyFlight) -> None:
    s = heavy.flown.summary
    assert s is not None and s["completed"] is True and s["failsafes"] == []
    (hold,) = [seg for seg in s["segments"] if seg["name"] == "hold"]
    assert hold["rms_position_error_m"] < 0.02
    last_second = [c for c in heavy.log.records(CONTROL) if heavy.hold_end - 1.0 <= c.t <= heavy.hold_end]
    assert len(last_second) > 200
    assert max(abs(c.control.e_x[2]) for c in last_second) < 0.02  # without the estimator it sags ~0.74 m


def test_the_logged_estimate_approaches_the_true_hover_thrust(heavy: HeavyFlight) -> None:
    assert heavy.true_hover == pytest.approx(1.3 * 9.81 / 20.0)
    records = [r for r in heavy.log.records(HOVER_THRUST) if isinstance(r, HoverThrustRecord)]
    assert records[0].hover_thrust == 0.49 and not records[0].in_air  # the plan's (SIH's) value, on the ground
    assert all(0.1 <= r.hover_thrust <= 0.9 for r in records)
    at_hold_end = [r for r in records if r.t <= heavy.hold_end][-1]
    assert at_hold_end.valid and at_hold_end.in_air
    assert at_hold_end.hover_thrust == pytest.approx(heavy.true_hover, rel=3e-3)


def test_a_rerun_on_the_recorded_states_reproduces_the_logged_estimate(heavy: HeavyFlight) -> None:
    log = heavy.log
    plan = recorded_plan(log.attachments, str(heavy.flown.log))
    flight = recorded_flight(log.records(STATE, CONTROL, "/setpoint", EVENTS))
    plan = replay_plan(plan, flight)
    origin = flight_origin(plan, flight)
    logged = list(log.records(HOVER_THRUST))
    assert len(logged) == len(flight.steps) > 1000
    pipeline = ControlPipeline(plan, origin)
    for step, record in zip(flight.steps, logged, strict=True):
        tracker = pipeline.step(step.state).hover_thrust
        e = tracker.estimate
        again = (e.hover_thrust, e.hover_thrust_var, e.valid, tracker.in_air, tracker.accel_z, tracker.thrust_z)
        assert again == (record.hover_thrust, record.variance, record.valid, record.in_air, record.accel_z,
                         record.thrust_z), record.t  # fmt: skip
    assert rerun(plan, origin, flight.steps).identical
