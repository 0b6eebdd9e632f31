"""Minimum-snap trajectories: waypoints, continuity at knots, rest ends, start states, optimality, limits."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from offboard.reference import TrajectoryPoint
from offboard.trajectory import blend_from, line, minimum_snap, profile

relaxed = settings(max_examples=40, deadline=None)

coord = st.floats(-10.0, 10.0, allow_nan=False)
vec3 = st.tuples(coord, coord, coord)
waypoints = st.lists(vec3, min_size=2, max_size=6).filter(
    lambda ps: all(np.linalg.norm(np.subtract(p, q)) > 0.5 for p, q in itertools.pairwise(ps))
)
gentle = st.floats(-1.0, 1.0, allow_nan=False)
gentle3 = st.tuples(gentle, gentle, gentle)
FIELDS = ("x", "v", "a", "j", "s")


def derivatives(p: TrajectoryPoint) -> np.ndarray:
    return np.array([getattr(p, f) for f in FIELDS])


def dense_peaks(traj) -> tuple[float, float]:
    prof = profile(traj, traj.duration / 5000)
    return prof.peak_speed, prof.peak_accel


@relaxed
@given(waypoints, st.floats(0.5, 8.0), st.floats(0.5, 8.0))
def test_passes_waypoints_at_knots_and_is_continuous_to_snap(points, vmax, amax):
    traj = minimum_snap(points, max_speed=vmax, max_accel=amax)
    assert len(traj.knots) == len(points)
    scale = 1.0 + np.max(np.abs([derivatives(traj.sample(t)) for t in np.linspace(0, traj.duration, 200)]), axis=0)
    for point, knot in zip(points, traj.knots, strict=True):
        assert np.allclose(traj.sample(knot).x, point, atol=1e-6)
    for knot in traj.knots[1:-1]:
        left, right = derivatives(traj.sample(knot - 1e-9)), derivatives(traj.sample(knot + 1e-9))
        assert np.all(np.abs(left - right) <= 1e-6 * scale), (left, right)


@relaxed
@given(waypoints, st.floats(0.5, 8.0), st.floats(0.5, 8.0))
def test_starts_and_ends_at_rest(points, vmax, amax):
    traj = minimum_snap(points, max_speed=vmax, max_accel=amax)
    for t in (0.0, traj.duration):
        d = derivatives(traj.sample(t))
        assert np.allclose(d[1:], 0.0, atol=1e-7)
    assert traj.sample(0.0).x == pytest.approx(points[0], abs=1e-9)
    assert traj.sample(traj.duration + 5.0).x == pytest.approx(points[-1], abs=1e-12)
    assert traj.sample(-1.0) == traj.sample(0.0)


@relaxed
@given(waypoints, st.floats(0.5, 8.0), st.floats(0.5, 8.0))
@pytest.mark.slow
def test_time_allocation_meets_the_tighter_limit(points, vmax, amax):
    traj = minimum_snap(points, max_speed=vmax, max_accel=amax)
    speed, accel = dense_peaks(traj)
    assert speed <= vmax * 1.0005
    assert accel <= amax * 1.0005
    # Not needlessly slow: one of the two limits is (nearly) reached.
    assert max(speed / vmax, accel / amax) >= 0.98


@relaxed
@given(waypoints, gentle3, gentle3)
# found by hypothesis: a start moving away from the first waypoint, which needs the first segment stretched alone
@example(
    points=[(0.0, 0.0, 0.0), (0.0, 0.0, 7.0), (0.0, 0.0, 0.0), (0.0, 4.0, 0.0)], v0=(1.0, -1.0, 1.0), a0=(0.0, 0.0, 1.0)
)
@pytest.mark.slow
def test_moving_start_state_is_matched_and_limits_hold(points, v0, a0):
    start = TrajectoryPoint(x=(0.5, -0.5, 0.0), v=v0, a=a0, j=(1.0, 0.0, 0.0))
    traj = minimum_snap(points, max_speed=6.0, max_accel=5.0, start=start)
    assert np.allclose(derivatives(traj.sample(0.0))[:3], derivatives(start)[:3], atol=1e-7)
    assert traj.sample(traj.knots[-1]).x == pytest.approx(points[-1], abs=1e-6)
    speed, accel = dense_peaks(traj)
    assert speed <= 6.0 * 1.0005
    assert accel <= 5.0 * 1.0005
    # The documented way to match the start's jerk and snap too.
    joined = blend_from(start, traj, 0.3)
    assert np.allclose(derivatives(joined.sample(0.0)), derivatives(start), atol=1e-7)
    assert joined.sample(0.3) == traj.sample(0.3)


@relaxed
@given(waypoints, gentle3, gentle3, st.floats(0.5, 5.0))
def test_start_state_with_given_durations(points, v0, a0, duration):
    start = TrajectoryPoint(x=(0.5, -0.5, 0.0), v=v0, a=a0)
    traj = minimum_snap(points, durations=[duration] * len(points), start=start)
    assert np.allclose(derivatives(traj.sample(0.0))[:3], derivatives(start)[:3], atol=1e-6)
    assert traj.knots[-1] == pytest.approx(duration * len(points))


def test_start_on_the_first_waypoint_merges_with_it():
    start = TrajectoryPoint(x=(1.0, 1.0, -1.0), v=(0.5, 0.0, 0.0))
    traj = minimum_snap([(1.0, 1.0, -1.0004), (5.0, 1.0, -1.0)], max_speed=3.0, max_accel=2.0, start=start)
    assert traj.points == ((1.0, 1.0, -1.0), (5.0, 1.0, -1.0))


def test_two_points_with_a_duration_is_the_smoothstep_line():
    # Position and four derivatives at both ends fix the single 9th-order polynomial.
    a, b = (1.0, -2.0, -3.0), (4.0, 2.0, -1.0)
    snap, straight = minimum_snap([a, b], durations=[3.0]), line(a, b, duration=3.0)
    for t in np.linspace(0.0, 3.0, 31):
        assert np.allclose(derivatives(snap.sample(t)), derivatives(straight.sample(t)), atol=1e-8)


def snap_cost(traj) -> float:
    t = np.linspace(0.0, traj.duration, 40001)
    s2 = np.array([np.dot(traj.sample(x).s, traj.sample(x).s) for x in t])
    return float(np.trapezoid(s2, t))


@pytest.mark.slow
def test_cost_is_below_stopping_at_every_waypoint():
    points = [(0.0, 0.0, 0.0), (4.0, 0.0, -1.0), (4.0, 4.0, -2.0), (0.0, 3.0, -1.0)]
    durations = [2.5, 3.0, 2.0]
    snap = minimum_snap(points, durations=durations)
    assert snap.knots == pytest.approx((0.0, 2.5, 5.5, 7.5))
    # Rest-to-rest smoothstep lines with the same knot times are feasible for the same QP (C4 at their stops).
    stops = [line(p, q, duration=d) for p, q, d in zip(points, points[1:], durations, strict=False)]
    stop_cost = sum(snap_cost(seg) for seg in stops)
    assert snap_cost(snap) < 0.9 * stop_cost


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"waypoints": [(0.0, 0.0, 0.0)], "max_speed": 1.0, "max_accel": 1.0}, "at least two"),
        ({"waypoints": [(0, 0, 0), (1, 0, 0), (1, 0, 0)], "max_speed": 1.0, "max_accel": 1.0}, "waypoint 2 repeats"),
        ({"waypoints": [(0, 0, 0), (1, 0, 0)], "durations": [1.0, 2.0]}, "2 entries for 1 segments"),
        ({"waypoints": [(0, 0, 0), (1, 0, 0)], "durations": [-1.0]}, "positive"),
        ({"waypoints": [(0, 0, 0), (1, 0, 0)], "max_speed": 1.0}, "max_accel"),
        ({"waypoints": [(0, 0, 0), (1, 0, 0)], "max_speed": 0.0, "max_accel": 1.0}, "max_speed must be positive"),
        (
            {
                "waypoints": [(5, 0, 0)],
                "max_speed": 2.0,
                "max_accel": 1.0,
                "start": TrajectoryPoint(v=(2.5, 0.0, 0.0)),
            },
            "start speed",
        ),
        (
            {
                "waypoints": [(-0.1, 0.0, 0.0)],
                "max_speed": 2.0,
                "max_accel": 1.0,
                "start": TrajectoryPoint(v=(1.8, 0.0, 0.0), a=(0.9, 0.0, 0.0)),
            },
            "no time allocation",
        ),
    ],
)
def test_bad_input_is_refused_with_a_reason(kwargs, message):
    waypoints = kwargs.pop("waypoints")
    with pytest.raises(ValueError, match=message):
        minimum_snap(waypoints, **kwargs)


def test_sampling_returns_plain_floats():
    traj = minimum_snap([(0.0, 0.0, 0.0), (3.0, 1.0, -2.0), (0.0, 4.0, -2.0)], max_speed=2.0, max_accel=1.0)
    p = traj.sample(0.37 * traj.duration)
    assert all(type(c) is float for f in FIELDS for c in getattr(p, f))
    assert all(type(c) is float for axis in traj.coeffs[0] for c in axis)
    assert math.isfinite(traj.duration)
