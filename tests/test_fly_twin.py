"""The built-in simulator as a user gets it (its estimator on) flies the app as PX4 SITL does: hover, circle and
figure-8 track within 25 % of what the same app measured on PX4 v1.15 SIH (the PX4 tier's parameters, against
PX4's estimate), and the hover's mean thrust is PX4's within 2 %. The PX4 tier checks the same against a live PX4
in every CI run (tests/px4/test_px4_flights.py); this keeps the property checked where PX4 is not at hand."""

from __future__ import annotations

from collections.abc import Hashable, Iterator
from pathlib import Path

import pytest
from flight_helpers import PLANS, FlightPool

PX4_RMS_M = {"hover": 0.113, "circle": 0.110, "figure8": 0.122}
"""The app's RMS error against PX4's estimate, mean of the tier's runs on 2026-12-20 (hover 13.3, 12.6, 10.5, 8.8 and
11.5 cm; circle 14.0, 9.5, 10.8, 8.8 and 11.7 cm with rates output; figure-8 11.8, 12.9, 13.6 and 10.5 cm)."""
PX4_HOVER_THRUST = 0.4920  # the hover plan's hold on PX4 (mean of the setpoints sent; 0.4916 and 0.4923 measured)
OUTPUT = {"hover": "attitude", "circle": "rates", "figure8": "attitude"}


DESCENT = "test_a_descent_that_touches_down_before_its_estimate_says_so_completes_when_the_autopilot_disarms"


def _flights_of(test: pytest.Function) -> list[tuple[Hashable, Path, tuple[str, ...]]]:
    if test.originalname == DESCENT:
        return [("descent", PLANS / "waypoints.toml", ("--speed", "max", "--seed", "0"))]
    plan = test.callspec.params["plan"]
    return [(plan, PLANS / f"{plan}.toml", ("--speed", "max", "--output", OUTPUT[plan]))]


@pytest.fixture(scope="module")
def flights(request, tmp_path_factory) -> Iterator[FlightPool]:
    """This module's flights, side by side (strict lockstep: the same flights at any load)."""
    with FlightPool.of_module(request, tmp_path_factory, _flights_of) as pool:
        yield pool


@pytest.mark.parametrize("plan", sorted(PX4_RMS_M))
def test_the_stub_tracks_as_px4_does(flights, plan):
    flown = flights.result(plan)
    assert flown.returncode == 0, flown.stderr[-2000:]
    s = flown.summary
    assert s is not None and s["completed"] is True and s["failsafes"] == []
    assert s["rms_position_error_m"] == pytest.approx(PX4_RMS_M[plan], rel=0.25)
    if plan == "hover":
        hold = next(seg for seg in s["segments"] if seg["name"] == "hold")
        assert hold["mean_thrust"] == pytest.approx(PX4_HOVER_THRUST, rel=0.02)
    # the error against the simulator's truth is there, and it is not the estimate's
    assert s["rms_position_error_truth_m"] != pytest.approx(s["rms_position_error_m"], abs=0.005)


def test_a_descent_that_touches_down_before_its_estimate_says_so_completes_when_the_autopilot_disarms(flights):
    """The waypoints plan ends with the app's own descent to the take-off height by the estimate; with seed 0 the
    height estimate is low, the vehicle touches down first, and the autopilot's land detector disarms it in
    OFFBOARD (PX4 does that in any mode). That is the landing, not someone taking the vehicle."""
    flown = flights.result("descent")
    assert flown.returncode == 0, flown.stderr[-2000:]
    assert flown.summary is not None and flown.summary["completed"] is True
    assert "the descent touched down: the autopilot's land detector disarmed" in flown.stdout
