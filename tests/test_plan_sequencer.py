"""The sequencer the flight runner steps: switching conditions on the vehicle's clock, continuity at every switch,
and the actions that end a plan."""

import math
import textwrap

import pytest

from offboard.geometry import norm, so3_exp, sub
from offboard.plan import Sequencer, check_plan, load_plan, parse_toml, plan_origin
from offboard.reference import AttitudePoint, TrajectoryPoint
from offboard.state import RigidBodyState

DT = 0.02


def plan_of(text):
    return parse_toml(textwrap.dedent(text), "test.toml")


def follow(seq, state, steps, dt=DT, lag=None):
    """Step ``seq`` from ``state``; the next state is the reference just given (a perfect follower), or what
    ``lag(out, state)`` makes of it. Returns every output."""
    outs = []
    for _ in range(steps):
        out = seq.step(state)
        outs.append(out)
        if out.action is not None:
            break
        ref = out.reference
        if lag is not None:
            x, v, R = lag(out, state)
        elif isinstance(ref, TrajectoryPoint):
            x, v, R = ref.x, ref.v, state.R
        else:
            x, v, R = state.x, state.v, ref.R
        state = RigidBodyState(t=state.t + dt, x=x, v=v, R=R)
    return outs


def max_diff(A, B):
    return max(abs(a - b) for ra, rb in zip(A, B, strict=True) for a, b in zip(ra, rb, strict=True))


def stuck(out, state):
    """A vehicle that never moves."""
    return state.x, state.v, state.R


def events(outs):
    return [(e.kind, e.name, e.reason) for o in outs for e in o.events]


HOVERS = """
    name = "hovers"
    frame = "local"
    [[segment]]
    name = "first"
    mode = "hover"
    until = { after = 2 }
    [[segment]]
    name = "second"
    mode = "hover"
    until = { after = 1 }
"""


def test_duration_ends_a_segment_on_the_vehicle_clock():
    seq = Sequencer(plan_of(HOVERS), (0.0, 0.0, 0.0))
    outs = follow(seq, RigidBodyState(t=100.0, x=(0.0, 0.0, -2.0)), 1000)
    assert events(outs) == [
        ("started", "first", None),
        ("ended", "first", "duration"),
        ("started", "second", None),
        ("ended", "second", "duration"),
    ]
    switch = next(e for o in outs for e in o.events if e.kind == "ended")
    assert 2.0 <= switch.t - 100.0 < 2.0 + 1.5 * DT
    assert outs[-1].action == "done" and seq.finished


LINE = """
    name = "line"
    frame = "local"
    [[segment]]
    name = "move"
    mode = "position"
    trajectory = "line"
    to = [2.0, 0.0, -2.0]
    speed = 1.0
    accel = 1.0
    until = { reached = { position = 0.1, velocity = 0.2 }, timeout = 30 }
    [[segment]]
    mode = "hover"
    until = { after = 1 }
"""


def test_reached_needs_the_settled_reference_and_every_tolerance():
    seq = Sequencer(plan_of(LINE), (0.0, 0.0, 0.0))
    seq.step(RigidBodyState(t=0.0, x=(0.0, 0.0, -2.0)))
    settle = seq.active.settle_time
    target = (2.0, 0.0, -2.0)

    def at(t, dx=0.0, v=0.0):
        return seq.step(RigidBodyState(t=t, x=(target[0] + dx, 0.0, -2.0), v=(v, 0.0, 0.0)))

    assert at(settle - 0.1).events == ()  # on target, but the reference is still moving
    assert at(settle + 0.1, dx=0.15).events == ()  # 0.15 m away
    assert at(settle + 0.2, dx=0.05, v=0.5).events == ()  # close, too fast
    out = at(settle + 0.3, dx=0.05, v=0.1)
    assert [(e.kind, e.reason) for e in out.events] == [("ended", "reached"), ("started", None)]
    assert out.name == "hover"


def test_first_of_several_conditions():
    text = LINE.replace("{ reached = { position = 0.1, velocity = 0.2 }, timeout = 30 }", "{ after = 6, reached = {} }")
    # A vehicle that follows: the 2 m line settles after about 4.6 s and "reached" comes first.
    outs = follow(Sequencer(plan_of(text), (0.0, 0.0, 0.0)), RigidBodyState(x=(0.0, 0.0, -2.0)), 1000)
    assert events(outs)[1] == ("ended", "move", "reached")
    # A vehicle that stays put: "after" comes first.
    outs = follow(Sequencer(plan_of(text), (0.0, 0.0, 0.0)), RigidBodyState(x=(0.0, 0.0, -2.0)), 1000, lag=stuck)
    ended = [e for o in outs for e in o.events if e.kind == "ended"]
    assert ended[0].reason == "duration" and 6.0 <= ended[0].t < 6.0 + 1.5 * DT


@pytest.mark.parametrize(("on_timeout", "after_timeout"), [("next", "started"), ("abort", None)])
def test_timeout_goes_on_or_aborts(on_timeout, after_timeout):
    text = LINE.replace("timeout = 30 }", f'timeout = 8 }}\n    on_timeout = "{on_timeout}"')
    seq = Sequencer(plan_of(text), (0.0, 0.0, 0.0))
    outs = follow(seq, RigidBodyState(x=(0.0, 0.0, -2.0)), 1000, lag=stuck)
    timeout = next(o for o in outs if any(e.reason == "timeout" for e in o.events))
    assert 8.0 <= timeout.t < 8.0 + 1.5 * DT
    kinds = [e.kind for e in timeout.events]
    if after_timeout is None:
        assert kinds == ["ended"] and timeout.action == "abort"
        assert timeout.why == "segment 'move' timed out after 8 s (on_timeout = abort)"
        # From then on: the same action, no events, a hold where the vehicle is.
        later = seq.step(RigidBodyState(t=20.0, x=(0.0, 0.0, -2.0)))
        assert later.action == "abort" and later.events == () and later.mode == "position"
        assert norm(sub(later.reference.x, (0.0, 0.0, -2.0))) < 1e-9
    else:
        assert kinds == ["ended", "started"] and timeout.action is None


EVERYTHING = """
    name = "everything"
    [[segment]]
    mode = "takeoff"
    altitude = 3.0
    [[segment]]
    mode = "hover"
    until = { after = 1 }
    [[segment]]
    mode = "position"
    trajectory = "circle"
    radius = 1.0
    speed = 1.0
    heading = "velocity"
    until = { after = 4 }
    [[segment]]
    mode = "velocity"
    velocity = [0.5, 0.0, -0.5]
    amplitude = [0.0, 0.3, 0.0]
    rate = [0.0, 180.0, 0.0]
    until = { after = 2 }
    [[segment]]
    mode = "attitude"
    attitude = "flip"
    axis = "roll"
    duration = 1.2
    thrust = 9.0
    output = "rates"
    [[segment]]
    mode = "hover"
    accel = 4.0
    until = { after = 3 }
    [[segment]]
    mode = "position"
    trajectory = "helix"
    velocity = [0.3, 0.0, 0.0]
    cos_axis = [0.0, 0.0, 0.3]
    sin_axis = [0.0, 0.3, 0.0]
    rate = 90
    heading = { rate = 45 }
    until = { after = 3 }
    [[segment]]
    mode = "position"
    trajectory = "waypoints"
    points = [[1.0, 1.0, -3.0], [0.0, 2.0, -2.5], [-1.0, 0.0, -3.0]]
    until = { reached = {}, timeout = 60 }
    [[segment]]
    mode = "land"
    method = "descend"
"""


def test_every_segment_continues_the_reference_and_only_the_first_and_those_after_flips_start_at_the_vehicle():
    """With a vehicle that lags its reference and drifts, the reference stays continuous across switches: a new
    segment after a position segment starts at the previous reference's position and velocity (the vehicle's
    tracking error is not carried into it), after a velocity segment at the vehicle's position with the
    reference's velocity; the first segment, and those after an attitude segment (flips), start where the vehicle
    is, at its attitude."""

    def sloppy(out, state):
        ref = out.reference
        if isinstance(ref, AttitudePoint):
            return state.x, state.v, ref.R
        x = tuple(0.8 * a + 0.2 * b + 0.01 for a, b in zip(ref.x, state.x, strict=True))
        v = tuple(0.9 * a - 0.02 for a in ref.v)
        return x, v, so3_exp((0.02, -0.01, 0.0))

    origin = (3.0, -2.0, 0.5)
    seq = Sequencer(plan_of(EVERYTHING), origin)
    state = RigidBodyState(t=50.0, x=origin)
    switches = kinds = 0
    previous = None  # (mode, reference) of the step before
    for _ in range(4000):
        out = seq.step(state)
        if any(e.kind == "started" for e in out.events):
            switches += 1
            ref = out.reference
            assert out.segment_time == 0.0
            if isinstance(ref, AttitudePoint):
                assert max_diff(ref.R, state.R) < 1e-12
            elif previous is None or previous[0] == "attitude":
                assert ref.x == pytest.approx(state.x, abs=1e-9)
                assert ref.v == pytest.approx(state.v, abs=1e-9)
            else:
                kinds |= 1 if previous[0] == "position" else 2
                expected_x = previous[1].x if previous[0] == "position" else state.x
                assert ref.x == pytest.approx(expected_x, abs=1e-9)
                assert ref.v == pytest.approx(previous[1].v, abs=1e-9)
                assert ref.x != pytest.approx(state.x, abs=1e-3) or previous[0] == "velocity"
        if out.action is not None:
            break
        previous = (out.mode, out.reference)
        x, v, R = sloppy(out, state)
        state = RigidBodyState(t=state.t + DT, x=x, v=v, R=R)
    assert switches == 9 and out.action == "done"
    assert kinds & 1  # segments after a position segment were seen (the test plan has none after a velocity one)
    # The descent ends on the ground under the vehicle: the plan origin's altitude.
    assert state.x[2] == pytest.approx(origin[2], abs=0.2)


def test_modes_references_and_thrust_per_segment():
    seq = Sequencer(plan_of(EVERYTHING), (0.0, 0.0, 0.0))
    outs = follow(seq, RigidBodyState(), 4000)
    by_name = {}
    for o in outs:
        by_name.setdefault(o.name, o)
    assert by_name["takeoff"].mode == "position" and by_name["velocity"].mode == "velocity"
    flip = by_name["attitude"]
    assert flip.mode == "attitude" and isinstance(flip.reference, AttitudePoint)
    assert flip.thrust == 9.0 and flip.output == "rates"
    assert by_name["takeoff"].thrust is None and by_name["takeoff"].output == "attitude"
    # The flip turns a full 360° about body x in 1.2 s: back at the start attitude, rate zero at both ends.
    flips = [o for o in outs if o.name == "attitude"]
    assert max(o.reference.Omega[0] for o in flips) == pytest.approx(2.46 * 2 * math.pi / 1.2, rel=0.01)
    assert max_diff(flips[-1].reference.R, flips[0].reference.R) < 1e-3


def test_land_auto_hands_over_to_px4():
    plan = load_plan("flightplans/hover.toml")
    seq = Sequencer(plan, plan_origin(plan, (1.0, 1.0, 0.2)))
    outs = follow(seq, RigidBodyState(x=(1.0, 1.0, 0.2)), 5000)
    last = outs[-1]
    assert last.action == "land" and [e.kind for e in last.events] == ["ended", "started"]
    assert last.events[1].name == "land" and seq.finished
    # The hold over the landing point: the hover altitude, 1.5 m above where the plan started.
    assert last.reference.x == pytest.approx((1.0, 1.0, 0.2 - 1.5), abs=0.05)


def test_plan_origin():
    relative = plan_of(HOVERS.replace('frame = "local"', ""))
    assert plan_origin(relative, (4.0, 5.0, -1.0)) == (4.0, 5.0, -1.0)
    assert plan_origin(plan_of(HOVERS), (4.0, 5.0, -1.0)) == (0.0, 0.0, 0.0)
    # A hover at a plan point is flown at that point offset by the origin.
    plan = plan_of(
        """
        name = "at"
        [[segment]]
        mode = "hover"
        at = [1.0, 2.0, -3.0]
        until = { after = 20 }
        """
    )
    outs = follow(Sequencer(plan, (5.0, -3.0, -1.0)), RigidBodyState(t=0.0, x=(5.0, -3.0, -1.0)), 2000)
    assert outs[-1].reference.x == pytest.approx((6.0, -1.0, -4.0), abs=1e-9)


def test_the_same_inputs_give_the_same_outputs():
    runs = [follow(Sequencer(plan_of(EVERYTHING), (0.0, 0.0, 0.0)), RigidBodyState(), 600) for _ in range(2)]
    assert runs[0] == runs[1]


def test_a_reference_that_cannot_be_built_aborts_the_plan():
    text = """
        name = "repeat"
        frame = "local"
        [[segment]]
        mode = "position"
        trajectory = "waypoints"
        points = [[1.0, 0.0, -2.0], [1.0, 0.0, -2.0]]
    """
    assert check_plan(plan_of(text)).violations == (
        "segment 'position' (#1): cannot build its reference: waypoint 2 repeats the one before it",
    )
    out = Sequencer(plan_of(text), (0.0, 0.0, 0.0)).step(RigidBodyState(x=(0.0, 0.0, -2.0)))
    assert out.action == "abort" and out.events == ()
    # what the user is told: a sentence with the segment and the cause, not the word "abort"
    assert out.why == (
        "segment 'position' cannot be flown from the vehicle's state: waypoint 2 repeats the one before it"
    )


def test_the_nominal_check_and_a_perfect_flight_agree():
    plan = load_plan("flightplans/circle.toml")
    result = check_plan(plan)
    outs = follow(Sequencer(plan, (0.0, 0.0, 0.0)), RigidBodyState(), 5000)
    started = [e.t for o in outs for e in o.events if e.kind == "started"]
    for seg, t in zip(result.segments, started, strict=True):
        assert t == pytest.approx(seg.start_time, abs=len(started) * DT)
