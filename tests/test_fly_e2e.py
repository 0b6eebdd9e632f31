"""End to end: every sample plan flown by the real ``offboard fly`` against the built-in simulator in lockstep, over
loopback UDP on ephemeral ports, with both outputs; the summary (computed from the MCAP log) is what is judged.

These measure the controller alone, so the simulator reports its true state (``--perfect-state``); its ground
truth (HIL_STATE_QUATERNION, in the log) must then give the same errors as the state the app flew on, which checks
the truth's frame and timing. tests/test_fly_twin.py flies with the simulator's estimator, as against PX4."""

from __future__ import annotations

from collections.abc import Hashable, Iterator
from pathlib import Path

import pytest
from flight_helpers import PLANS, FlightPool

# RMS over all position-mode segments (takeoff and landing included) and the largest error of any segment, each
# about twice what was measured with the default gains (RMS / worst segment, cm, attitude | rates): hover 0.18 / 0.61
# | 0.18 / 0.61, circle 0.90 / 3.86 | 0.97 / 4.30, figure-8 0.47 / 1.84 | 0.45 / 1.84, helix 1.61 / 3.89 | 1.63 / 3.90,
# waypoints 0.35 / 1.84 | 0.35 / 1.84, flips 1.04 / 2.91 | 4.24 / 15.6 (the catch after a flip in rates), survey
# 0.08 / 0.55.
RMS_LIMIT_M = {"hover": 0.004, "circle": 0.02, "figure8": 0.01, "helix": 0.035, "waypoints": 0.008, "flips": 0.09}
SEGMENT_MAX_M = {"hover": 0.013, "circle": 0.09, "figure8": 0.04, "helix": 0.08, "waypoints": 0.04, "flips": 0.32}
SURVEY_RMS_M, SURVEY_SEGMENT_MAX_M = 0.008, 0.03  # small_survey measured 0.38 cm RMS; about twice each
SURVEY = Path(__file__).parent / "plans" / "small_survey.plan"


def _flights_of(test: pytest.Function) -> list[tuple[Hashable, Path, tuple[str, ...]]]:
    if test.originalname == "test_qgc_mission_flies_to_completion":
        return [("survey", SURVEY, ("--speed", "max", "--perfect-state"))]
    plan, output = test.callspec.params["plan"], test.callspec.params["output"]
    return [((plan, output), PLANS / f"{plan}.toml", ("--speed", "max", "--output", output, "--perfect-state"))]


@pytest.fixture(scope="module")
def flights(request, tmp_path_factory) -> Iterator[FlightPool]:
    """The flights of every test of this module the session runs, flown side by side from the first one's start
    (strict lockstep: the same flights at any load), the longest (the survey's, its test first) first."""
    with FlightPool.of_module(request, tmp_path_factory, _flights_of) as pool:
        yield pool


def test_qgc_mission_flies_to_completion(flights):
    """A QGroundControl survey: flightplans/survey.plan with its legs shrunk to 0.3 (tests/plans/small_survey.plan,
    every item type kept: 105 s of flight instead of 289). The full survey is flown on real PX4 (tests/px4/)."""
    flown = flights.result("survey")
    assert flown.returncode == 0, flown.stderr[-2000:]
    assert flown.summary is not None and flown.summary["completed"] is True
    assert flown.summary["rms_position_error_m"] < SURVEY_RMS_M
    for seg in flown.summary["segments"]:
        if seg["max_position_error_m"] is not None:
            assert seg["max_position_error_m"] < SURVEY_SEGMENT_MAX_M, seg


@pytest.mark.parametrize("output", ["attitude", "rates"])
@pytest.mark.parametrize("plan", sorted(RMS_LIMIT_M))
def test_sample_plan_flies_within_its_error_budget(flights, plan, output):
    flown = flights.result((plan, output))
    assert flown.returncode == 0, flown.stderr[-2000:]
    s = flown.summary
    assert s is not None and s["completed"] is True
    assert s["failsafes"] == []
    assert s["rms_position_error_m"] < RMS_LIMIT_M[plan], s["segments"]
    # the truth is the state here, up to its encoding: 1e-7 degrees truncated as PX4 truncates (up to 1.1 cm north
    # and 0.8 cm east, biased half that)
    assert s["rms_position_error_truth_m"] == pytest.approx(s["rms_position_error_m"], abs=0.015)
    for seg in s["segments"]:
        if seg["max_position_error_m"] is not None:
            assert seg["max_position_error_m"] < SEGMENT_MAX_M[plan], seg
    assert s["setpoint_rate_hz"] > 200  # one setpoint per 250 Hz telemetry sample, none re-sent
    assert flown.log.exists()
