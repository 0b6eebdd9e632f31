"""The sample plans users copy: every one passes `offboard plan check`, and each flies what its comment says."""

import math
from pathlib import Path

import numpy as np
import pytest

from offboard.cli import main
from offboard.geometry import norm, so3_exp, sub
from offboard.plan import check_plan, load_plan
from offboard.plan.build import build_segment
from offboard.plan.model import AttitudeHoldRef, FlipRef, HelixRef, WaypointsRef
from offboard.state import RigidBodyState

SAMPLES = Path(__file__).parent.parent / "flightplans"
ALL = sorted(p.name for p in SAMPLES.iterdir() if p.suffix in (".toml", ".plan"))


def test_the_samples_the_issue_asks_for_are_there():
    expected = {"hover", "circle", "helix", "figure8", "flips", "waypoints"}
    assert {n.removesuffix(".toml") for n in ALL if n.endswith(".toml")} >= expected
    assert "survey.plan" in ALL


@pytest.mark.parametrize("name", ALL)
@pytest.mark.slow
def test_sample_passes_plan_check(name, capsys):
    path = SAMPLES / name
    assert main(["plan", "check", str(path)]) == 0
    out = capsys.readouterr()
    assert out.err == ""
    table = out.out.splitlines()
    assert "feasible" in table[0] and "NOT" not in table[0]
    plan = load_plan(path)
    # One row per segment, numbered from 1, with the segment's name.
    for i, segment in enumerate(plan.segments, start=1):
        assert table[1 + i].split()[0] == str(i)
        assert segment.name[:20] in table[1 + i]


def _segment(result, name):
    return next(s for s in result.segments if s.name == name)


def test_hover_takes_off_holds_ten_seconds_and_lands():
    result = check_plan(load_plan(SAMPLES / "hover.toml"))
    assert [s.mode for s in result.segments] == ["takeoff", "hover", "land"]
    hold = _segment(result, "hold")
    assert hold.duration == 10.0 and hold.ends_by == "duration"
    assert hold.track.x[0][2] == pytest.approx(-1.5, abs=1e-6)


def test_circle_is_one_metre_at_one_radian_per_second():
    result = check_plan(load_plan(SAMPLES / "circle.toml"))
    circle = _segment(result, "circle")
    # After the ramp, every point is 1 m from the centre and the speed is 1 m/s (1 rad/s at 1 m).
    t0 = circle.start_time
    steady = [(x, v) for t, x, v in zip(circle.track.t, circle.track.x, circle.track.speed, strict=True) if t > t0 + 3]
    start = circle.track.x[0]
    centre = (start[0] - 1.0, start[1], start[2])
    assert max(abs(norm(sub(x, centre)) - 1.0) for x, _ in steady) < 1e-6
    assert max(abs(v - 1.0) for _, v in steady) < 1e-6
    # Two full laps: 4 pi s of the formula's time after the ramp's half-delay.
    assert circle.duration == pytest.approx(4 * math.pi + 1.23, abs=0.02)


def test_helix_is_the_cdc_shape_and_heading_at_half_pace_once_joined():
    plan = load_plan(SAMPLES / "helix.toml")
    index = next(i for i, s in enumerate(plan.segments) if isinstance(s.reference, HelixRef))
    start = RigidBodyState(x=(0.0, 0.0, -3.0))
    built = build_segment(plan, index, start, (0.0, 0.0, 0.0))
    ease = built.reference.target.ease_time  # the ramp: afterwards the helix runs T/2 late
    for t in (8.0, 13.3, 19.9):
        tp = (t - 0.5 * ease) / 2.0  # the paper's time: the sample flies the paper's curve at half its pace
        p = built.sample(t)
        centre = (0.0, 0.0, -3.0 - 0.6)  # the helix starts where the vehicle is, at 0.6 m below its centre
        paper = (0.4 * tp, 0.4 * math.sin(math.pi * tp), 0.6 * math.cos(math.pi * tp))
        assert p.x == pytest.approx(tuple(c + q for c, q in zip(centre, paper, strict=True)), abs=1e-9)
        assert p.b1 == pytest.approx((math.cos(math.pi * tp), math.sin(math.pi * tp), 0.0), abs=1e-9)


def test_figure8_peaks_at_one_and_a_half_metres_per_second():
    result = check_plan(load_plan(SAMPLES / "figure8.toml"))
    loop = _segment(result, "figure 8")
    assert loop.peak_speed == pytest.approx(1.5, abs=0.01)
    steady = [v for t, v in zip(loop.track.t, loop.track.speed, strict=True) if t > loop.start_time + 4]
    assert sum(steady) / len(steady) == pytest.approx(1.03, abs=0.02)


def test_waypoints_is_minimum_snap_through_five_or_more_3d_points():
    plan = load_plan(SAMPLES / "waypoints.toml")
    index, tour = next((i, s) for i, s in enumerate(plan.segments) if isinstance(s.reference, WaypointsRef))
    points = tour.reference.points
    assert len(points) >= 5
    assert len({p[2] for p in points}) >= 3  # really three-dimensional
    # Flown from where the take-off ends (2 m above the plan origin), sampled every millisecond to its end.
    built = build_segment(plan, index, RigidBodyState(x=(0.0, 0.0, -2.0)), (0.0, 0.0, 0.0))
    samples = [built.sample(t) for t in np.arange(0.0, built.settle_time, 1e-3)]
    x = np.array([p.x for p in samples])
    speed = np.linalg.norm([p.v for p in samples], axis=1)
    accel = np.linalg.norm([p.a for p in samples], axis=1)
    # One path through every point in the plan's order (at 2 m/s a millisecond is 2 mm), without stopping on the
    # way: the points are passed, not visited.
    passed = 0
    for point in points[:-1]:
        distance = np.linalg.norm(x[passed + 1 :] - point, axis=1)
        passed += 1 + int(distance.argmin())
        assert distance.min() < 2e-3, point
        assert speed[passed] > 0.2, point
    # It comes to rest on the last point, and its peaks meet the segment's speed and accel (speed is the one met).
    end = built.sample(built.settle_time)
    assert end.x == pytest.approx(points[-1], abs=1e-9) and norm(end.v) < 1e-9 and norm(end.a) < 1e-9
    assert built.sample(built.settle_time + 5.0).x == pytest.approx(points[-1], abs=1e-9)
    assert 0.95 * 2.0 < speed.max() <= 2.0 + 1e-9 and accel.max() <= 2.0 + 1e-9


def test_flips_are_positive_thrust_rates_segments_between_position_segments():
    plan = load_plan(SAMPLES / "flips.toml")
    modes = [s.mode for s in plan.segments]
    attitude = [i for i, m in enumerate(modes) if m == "attitude"]
    assert len(attitude) >= 2
    for i in attitude:
        s = plan.segments[i]
        assert isinstance(s.reference, FlipRef | AttitudeHoldRef)
        assert s.thrust is not None and s.thrust > 0.0
        assert plan.output_of(s) == "rates"
        assert modes[i - 1] != "attitude" and modes[i + 1] != "attitude"
    assert not plan.vehicle.reversible_thrust
    result = check_plan(plan)
    assert result.ok
    # The vehicle stays well above the plan's 3 m floor throughout.
    assert all(-x[2] > 3.0 for s in result.segments if s.mode != "takeoff" for x in s.track.x)


@pytest.mark.parametrize(("name", "axis"), [("pitch flip", (0.0, 1.0, 0.0)), ("roll flip", (1.0, 0.0, 0.0))])
def test_every_flip_is_one_full_turn_about_its_body_axis(name, axis):
    """From any attitude (a 0.5 rad yaw here), the flip's body rate adds up to 2 pi about its axis; halfway it is
    upside down with the axis where it was; it ends at the attitude it started from, at rest."""
    plan = load_plan(SAMPLES / "flips.toml")
    index = next(i for i, s in enumerate(plan.segments) if s.name == name)
    assert isinstance(plan.segments[index].reference, FlipRef)
    R0 = np.array(so3_exp((0.0, 0.0, 0.5)))
    built = build_segment(plan, index, RigidBodyState(x=(0.0, 0.0, -10.0), R=tuple(map(tuple, R0))), (0.0, 0.0, 0.0))
    duration, n = built.settle_time, 2000
    assert duration == pytest.approx(1.0)  # the comment's 1 s
    rates = np.array([built.sample(t).Omega for t in np.linspace(0.0, duration, n + 1)])
    # Simpson's rule over the rate: the angle turned, about each body axis
    odd, even = rates[1:-1:2].sum(axis=0), rates[2:-1:2].sum(axis=0)
    turned = duration / n / 3.0 * (rates[0] + rates[-1] + 4.0 * odd + 2.0 * even)
    assert turned == pytest.approx(2.0 * math.pi * np.array(axis), abs=1e-9)
    assert (np.abs(rates).max(axis=0) <= np.array(plan.limits.max_rate)).all()  # within the plan's max_rate
    half, end = (np.array(built.sample(t).R) for t in (duration / 2.0, duration))
    assert half @ np.array(axis) == pytest.approx(R0 @ np.array(axis), abs=1e-12)
    assert half[:, 2] == pytest.approx(-R0[:, 2], abs=1e-12)  # body down points up
    assert end == pytest.approx(R0, abs=1e-12)
    assert built.sample(duration).Omega == pytest.approx((0.0, 0.0, 0.0), abs=1e-12)


@pytest.mark.slow
def test_plan_show_writes_a_png(tmp_path, capsys):
    out = tmp_path / "circle.png"
    assert main(["plan", "show", str(SAMPLES / "circle.toml"), "--plot", str(out)]) == 0
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert out.stat().st_size > 20_000
    assert f"plot: {out}" in capsys.readouterr().out


def test_plan_show_refuses_a_plot_it_cannot_write(tmp_path, capsys):
    out = tmp_path / "no-such-dir" / "x.png"
    assert main(["plan", "show", str(SAMPLES / "hover.toml"), "--plot", str(out)]) == 2
    assert capsys.readouterr().err.startswith(f"offboard: error: {out}: cannot write the plot: ")
