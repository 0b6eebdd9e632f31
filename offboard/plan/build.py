"""Turn a plan segment into its reference generator, from the vehicle's state when the segment starts.

Both the sequencer (at every switch, from the measured state) and the feasibility check (from the nominal end of the
previous segment) build segments here, so what is checked is what is flown. The rules that make every switch
continuous in position and velocity:

- moves that end at rest (takeoff, hover, line, waypoints, land) are minimum-snap trajectories that *start* at the
  vehicle's position and velocity (``offboard.trajectory.minimum_snap`` with a start state);
- open references (circle, helix, figure 8, lissajous, velocity profiles) are placed through the vehicle's position
  when the plan gives no centre, started from rest on their own path by a time warp (``EaseIn``, over the segment's
  ``join`` time or one sized for the acceleration budget), and entered with ``blend_from`` over a join time long
  enough for what mismatch is left (see :func:`join_time`);
- the heading starts at the vehicle's yaw and turns to the segment's heading over the join time;
- attitude segments start from the vehicle's attitude (flips) or step to the held attitude.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from offboard.geometry import Vec3, add, euler_to_rot, norm, rot_to_yaw, scale, sub
from offboard.plan.joins import EaseIn, Stop, ease_time_for
from offboard.plan.model import (
    DEFAULT_SETTLE_TIMEOUT,
    AttitudeHoldRef,
    CircleRef,
    ControlMode,
    FigureEightRef,
    FlipRef,
    Heading,
    HelixRef,
    HoverRef,
    LandRef,
    LineRef,
    LissajousRef,
    Output,
    Plan,
    Segment,
    TakeoffRef,
    Until,
    VelocityRef,
    WaypointsRef,
)
from offboard.plan.velocity_profile import VelocityProfile
from offboard.reference import AttitudePoint, TrajectoryPoint
from offboard.state import RigidBodyState
from offboard.trajectory import (
    AttitudeHold,
    AttitudeTrajectory,
    Blend,
    FixedYaw,
    Flip,
    Helix,
    Hover,
    Lissajous,
    Trajectory,
    YawRate,
    blend_from,
    circle,
    face_velocity,
    figure_eight,
    minimum_snap,
    yaw_vectors,
)
from offboard.trajectory.heading import wrap_angle
from offboard.trajectory.min_snap import MERGE_DISTANCE
from offboard.trajectory.smoothstep import PEAK_ACCEL, PEAK_RATE

# max over tau of |tau s''(tau) + 2 s'(tau)| for the smoothstep s (at tau = 0.4): the peak acceleration per m/s of
# velocity mismatch, times the join time, of a blend (the second derivative of (1 - s(t/T)) dv t).
_BLEND_ACCEL_PER_SPEED = 6.9673
MIN_JOIN = 1.0  # s: the shortest join, so that even a small mismatch is taken out gently
JOIN_YAW_RATE = 1.5  # rad/s: the join is long enough to turn the heading at most this fast
EASE_ACCEL = 1.0  # m/s²: an open reference speeds up from rest with at most this much tangential acceleration
# Minimum snap needs its start speed and acceleration below its limits: a faster start gets limits this much above.
_START_MARGIN = 1.1


@dataclass(frozen=True, slots=True)
class BuiltSegment:
    """A segment ready to fly from ``start`` (the state at the switch).

    ``settle_time`` is the segment time after which ``reference`` is constant (``math.inf`` if never): the
    ``reached`` condition compares the vehicle with ``target``, the reference at that time. ``timeout`` is resolved
    (seconds from the segment start). ``thrust`` (N) is set for attitude segments; ``hands_over`` marks a land with
    method "auto": PX4 takes the vehicle and the plan ends.
    """

    index: int
    segment: Segment
    start: RigidBodyState
    control: ControlMode
    reference: Trajectory | AttitudeTrajectory
    settle_time: float
    target: TrajectoryPoint | AttitudePoint | None
    timeout: float
    output: Output
    thrust: float | None = None
    hands_over: bool = False

    def sample(self, segment_time: float) -> TrajectoryPoint | AttitudePoint:
        return self.reference.sample(segment_time)


def join_time(mismatch_x: float, mismatch_v: float, mismatch_yaw: float, accel: float, speed: float) -> float:
    """The shortest blend time that takes out a position mismatch (m), a velocity mismatch (m/s) and a yaw mismatch
    (rad) with at most ``accel`` m/s² and ``speed`` m/s of correction, and a yaw rate of at most JOIN_YAW_RATE.

    The correction is ``(1 - s(t/T)) (dx + dv t)``; its acceleration is at most
    ``PEAK_ACCEL dx / T² + 6.97 dv / T``, so T is the positive root of ``accel T² - 6.97 dv T - PEAK_ACCEL dx = 0``.
    """
    b = _BLEND_ACCEL_PER_SPEED * mismatch_v
    t_accel = (b + math.sqrt(b * b + 4.0 * accel * PEAK_ACCEL * mismatch_x)) / (2.0 * accel)
    return max(MIN_JOIN, t_accel, PEAK_RATE * mismatch_x / speed, PEAK_RATE * abs(mismatch_yaw) / JOIN_YAW_RATE)


def resolve_timeout(segment: Segment, settle_time: float) -> float:
    until = segment.until
    if until.timeout is not None:
        return until.timeout
    if until.after is not None:
        return until.after
    return settle_time + DEFAULT_SETTLE_TIMEOUT


def build_segment(
    plan: Plan, index: int, start: RigidBodyState, origin: Vec3, start_accel: Vec3 = (0.0, 0.0, 0.0)
) -> BuiltSegment:
    """The generator of ``plan.segments[index]`` flown from ``start``, with plan coordinates offset by ``origin``
    (the local NED position of the plan origin). ``start_accel`` is the acceleration the reference starts with (the
    previous reference's at the switch), so that the feed-forward is continuous too. Raises ValueError if the
    generator cannot be built (a minimum-snap allocation that fails, say); the feasibility check reports it, the
    sequencer aborts on it."""
    return _build(plan, plan.segments[index], index, start, origin, start_accel)


def build_hold(plan: Plan, start: RigidBodyState, start_accel: Vec3 = (0.0, 0.0, 0.0)) -> BuiltSegment:
    """A hover where the vehicle can stop from ``start``: the reference once the plan has ended or aborted. It
    cannot fail: if no smooth stop can be built, it holds the position at ``start`` as it is."""
    hold = Segment("hold", "hover", HoverRef(), Until(after=math.inf))
    index = len(plan.segments)
    try:
        return _build(plan, hold, index, start, (0.0, 0.0, 0.0), start_accel)
    except ValueError:
        ref = FixedYaw(Hover(start.x), rot_to_yaw(start.R))
        return BuiltSegment(index, hold, start, "position", ref, 0.0, ref.sample(0.0), math.inf, plan.controller.output)


def _build(
    plan: Plan, segment: Segment, index: int, start: RigidBodyState, origin: Vec3, start_accel: Vec3
) -> BuiltSegment:
    ref = segment.reference
    output = plan.output_of(segment)

    def built(
        reference: Trajectory | AttitudeTrajectory,
        settle: float,
        *,
        thrust: float | None = None,
        hands_over: bool = False,
    ) -> BuiltSegment:
        target = reference.sample(settle) if math.isfinite(settle) else None
        return BuiltSegment(
            index=index,
            segment=segment,
            start=start,
            control=segment.control,
            reference=reference,
            settle_time=settle,
            target=target,
            timeout=resolve_timeout(segment, settle),
            output=output,
            thrust=thrust,
            hands_over=hands_over,
        )

    yaw0 = rot_to_yaw(start.R)
    if isinstance(ref, FlipRef):
        return built(Flip(start.R, ref.axis, ref.angle, ref.duration, ref.shape), ref.duration, thrust=segment.thrust)
    if isinstance(ref, AttitudeHoldRef):
        R = euler_to_rot(ref.roll, ref.pitch, yaw0 if ref.yaw is None else ref.yaw)
        return built(AttitudeHold(R), 0.0, thrust=segment.thrust)
    if isinstance(ref, LandRef) and ref.method == "auto":
        return built(Hover(start.x), 0.0, hands_over=True)

    limits = plan.limits
    speed_default, accel_default = 0.5 * limits.max_speed, 0.5 * limits.max_accel
    here = TrajectoryPoint(x=start.x, v=start.v, a=start_accel, b1=yaw_vectors(yaw0)[0])

    def plan_point(p: Vec3) -> Vec3:
        return add(p, origin)

    def move(points: list[Vec3], speed: float, accel: float, heading: Heading, duration: float | None = None):
        traj = _headed(_move(here, points, speed, accel, duration), heading, yaw0)
        traj = _join(here, traj, accel, speed, segment.join)
        # Settled once both the move and the join (which may be longer, for a hover in place) are over.
        return built(traj, traj.duration if math.isfinite(traj.duration) else traj.blend_time)

    if isinstance(ref, TakeoffRef):
        return move([(start.x[0], start.x[1], origin[2] - ref.altitude)], ref.speed, ref.accel, ref.heading)
    if isinstance(ref, LandRef):
        return move([(start.x[0], start.x[1], origin[2])], ref.speed, ref.accel, Heading())
    if isinstance(ref, HoverRef):
        speed, accel = ref.speed or speed_default, ref.accel or accel_default
        if ref.at is not None:
            return move([plan_point(ref.at)], speed, accel, ref.heading)
        # Without a point, hold where the vehicle can stop, not where it was: no turning back.
        stop = _join(here, _headed(Stop.within(start.x, start.v, accel, MIN_JOIN), ref.heading, yaw0), accel, speed)
        return built(stop, max(stop.duration, stop.blend_time))
    if isinstance(ref, LineRef):
        speed, accel = ref.speed or speed_default, ref.accel or accel_default
        return move([plan_point(ref.to)], speed, accel, ref.heading, ref.duration)
    if isinstance(ref, WaypointsRef):
        speed, accel = ref.speed or speed_default, ref.accel or accel_default
        return move([plan_point(p) for p in ref.points], speed, accel, ref.heading)

    open_traj: Trajectory
    if isinstance(ref, CircleRef):
        if ref.center is not None:
            center = plan_point(ref.center)
        else:
            center = sub(start.x, (ref.radius * math.cos(ref.phase), ref.radius * math.sin(ref.phase), 0.0))
        open_traj = circle(center, ref.radius, ref.rate, phase=ref.phase)
    elif isinstance(ref, HelixRef):
        offset = add(scale(math.cos(ref.phase), ref.cos_axis), scale(math.sin(ref.phase), ref.sin_axis))
        center = plan_point(ref.center) if ref.center is not None else sub(start.x, offset)
        open_traj = Helix(center, ref.velocity, ref.cos_axis, ref.sin_axis, ref.rate, ref.phase)
    elif isinstance(ref, FigureEightRef):
        center = plan_point(ref.center) if ref.center is not None else start.x
        open_traj = figure_eight(center, ref.length, ref.width, ref.period)
    elif isinstance(ref, LissajousRef):
        offset = tuple(A * math.sin(ph) for A, ph in zip(ref.amplitude, ref.phase, strict=True))
        center = plan_point(ref.center) if ref.center is not None else sub(start.x, offset)  # type: ignore[arg-type]
        open_traj = Lissajous(center, ref.amplitude, ref.omega, ref.phase)
    elif isinstance(ref, VelocityRef):
        open_traj = VelocityProfile(start.x, ref.velocity, ref.ramp, ref.amplitude, ref.omega, ref.phase)
    else:  # pragma: no cover - the loaders produce no other reference
        raise TypeError(f"unknown reference {ref!r}")
    headed = _headed(open_traj, ref.heading, yaw0)
    ease = segment.join or ease_time_for(headed, min(EASE_ACCEL, accel_default), MIN_JOIN)
    joined = _join(here, EaseIn(headed, ease), accel_default, speed_default)
    settles = isinstance(ref, VelocityRef) and ref.constant
    return built(joined, max(ease, joined.blend_time) if settles else math.inf)


def _move(here: TrajectoryPoint, points: list[Vec3], speed: float, accel: float, duration: float | None) -> Trajectory:
    """Minimum snap from ``here`` through ``points`` to rest; a hover when there is nowhere to go."""
    if all(norm(sub(p, here.x)) < MERGE_DISTANCE for p in points):
        return Hover(points[-1])
    # Minimum snap needs limits above the start state: a vehicle already faster than the segment allows slows down.
    speed = max(speed, _START_MARGIN * norm(here.v))
    accel = max(accel, _START_MARGIN * norm(here.a))
    start = TrajectoryPoint(x=here.x, v=here.v, a=here.a)
    if duration is not None:
        return minimum_snap(points, durations=[duration], start=start)
    return minimum_snap(points, max_speed=speed, max_accel=accel, start=start)


def _headed(traj: Trajectory, heading: Heading, yaw0: float) -> Trajectory:
    if heading.kind == "velocity":
        return face_velocity(traj, rest_yaw=yaw0)
    if heading.kind == "rate":
        return YawRate(traj, yaw0 if heading.yaw is None else heading.yaw, heading.rate)
    return FixedYaw(traj, yaw0 if heading.kind == "hold" or heading.yaw is None else heading.yaw)


def _join(here: TrajectoryPoint, traj: Trajectory, accel: float, speed: float, join: float | None = None) -> Blend:
    """``traj`` entered from ``here`` (position, velocity, acceleration, heading) over ``join`` seconds, or a
    join time sized for the mismatch."""
    p0 = traj.sample(0.0)
    yaw_gap = wrap_angle(math.atan2(p0.b1[1], p0.b1[0]) - math.atan2(here.b1[1], here.b1[0]))
    T = join or join_time(norm(sub(here.x, p0.x)), norm(sub(here.v, p0.v)), yaw_gap, accel, speed)
    return blend_from(here, traj, min(T, traj.duration), match=2)


__all__ = [
    "JOIN_YAW_RATE",
    "MIN_JOIN",
    "BuiltSegment",
    "build_hold",
    "build_segment",
    "join_time",
]
