"""The app's own failsafes, as pure checks of one control step against the plan's limits.

The control loop (:mod:`offboard.flight.control_loop`) runs these checks after every controller step
(:func:`check_step`, all of them in order) and, on a
reason, stops streaming setpoints and commands Hold (PX4's AUTO.LOITER): a vehicle leaving its geofence, climbing
through its ceiling, tilting far beyond what the plan allows or demanding more thrust than it has for a sustained
time is not going to finish the plan safely, and PX4's own position controller is the better pilot from there.
Stale telemetry and exceptions are caught by the flight itself (they have no step to check).

Margins: the feasibility check already held the *reference* to the limits before flight; these checks are on the
*vehicle*, which deviates from the reference by its tracking error, so each limit has a margin that normal
tracking stays inside and a failing flight does not.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from offboard.geometry import Vec3
from offboard.pipeline import Step
from offboard.plan.model import Limits
from offboard.reference import TrajectoryPoint
from offboard.state import RigidBodyState

GEOFENCE_MARGIN_M = 1.0
ALTITUDE_MARGIN_M = 1.0
TILT_MARGIN_RAD = math.radians(20.0)
THRUST_SATURATION_S = 1.0  # vehicle seconds of demanded thrust above the maximum before giving up


@dataclass(frozen=True, slots=True)
class ThrustWatch:
    """Since when (vehicle time) the demanded thrust has been above the vehicle's maximum; None while it is not."""

    since: float | None = None


def tilt_of(state: RigidBodyState) -> float:
    """Angle (rad) between the body's thrust axis -b3 and straight up."""
    return math.acos(max(-1.0, min(1.0, state.R[2][2])))


def check_position(state: RigidBodyState, origin: Vec3, limits: Limits) -> str | None:
    """The geofence and altitude limits (plan coordinates: relative to ``origin``, altitude up-positive)."""
    north, east = state.x[0] - origin[0], state.x[1] - origin[1]
    altitude = -(state.x[2] - origin[2])
    if altitude > limits.max_altitude + ALTITUDE_MARGIN_M:
        return f"altitude {altitude:.1f} m above the {limits.max_altitude:g} m ceiling"
    fence = limits.geofence
    if fence is not None and fence.excess(north, east) > GEOFENCE_MARGIN_M:
        return f"position ({north:.1f}, {east:.1f}) m is {fence.excess(north, east):.1f} m outside {fence.describe()}"
    return None


def check_attitude(state: RigidBodyState, mode: str, limits: Limits) -> str | None:
    """Tilt far beyond the plan's limit in a translational mode (attitude segments tilt as they are told)."""
    if mode == "attitude":
        return None
    tilt = tilt_of(state)
    if tilt > limits.max_tilt + TILT_MARGIN_RAD:
        return f"tilt {math.degrees(tilt):.0f}° beyond the {math.degrees(limits.max_tilt):.0f}° limit"
    return None


def check_thrust(watch: ThrustWatch, t: float, f: float, max_thrust: float) -> tuple[ThrustWatch, str | None]:
    """Demanded thrust ``f`` (N) above ``max_thrust`` for longer than THRUST_SATURATION_S."""
    if f <= max_thrust:
        return ThrustWatch(), None
    since = watch.since if watch.since is not None else t
    if t - since > THRUST_SATURATION_S:
        excess = f"thrust demand {f:.1f} N above the vehicle's {max_thrust:.1f} N for {t - since:.1f} s"
        return ThrustWatch(since), excess
    return ThrustWatch(since), None


HOVER_BAND = (0.6, 1.5)
"""The hover-thrust estimate's range, as a fraction of the plan's hover thrust, inside which the vehicle responds
as modelled: the filter is meant to learn a payload or a weaker battery (a 1.3 kg vehicle on the 1 kg plan learns
1.3 times it), not to follow a vehicle that sits on the ground under an estimate that says it is up, where the
measured acceleration stays zero for any thrust and the filter walks down to whatever is commanded."""
ON_GROUND_S = 2.0  # vehicle seconds of "ON_GROUND" from the autopilot while the plan flies, before giving up
ON_GROUND_HEIGHT_M = 0.5  # reference height above the origin from which the plan is flying, not taking off


@dataclass(frozen=True, slots=True)
class GroundWatch:
    """Since when (vehicle time) the autopilot has said ON_GROUND while the plan had the vehicle in the air."""

    since: float | None = None


def check_response(hover_thrust: float, plan_hover_thrust: float) -> str | None:
    """The vehicle does not respond as modelled: the hover-thrust estimate has left :data:`HOVER_BAND`."""
    ratio = hover_thrust / plan_hover_thrust
    if HOVER_BAND[0] <= ratio <= HOVER_BAND[1]:
        return None
    return (
        f"the vehicle does not respond as modelled: the hover-thrust estimate {hover_thrust:.2f} is {ratio:.2f} "
        f"times the plan's {plan_hover_thrust:.2f} (the thrust has no matching acceleration)"
    )


def check_ground(
    watch: GroundWatch, t: float, on_ground: bool, reference_height: float
) -> tuple[GroundWatch, str | None]:
    """The autopilot's land detector (EXTENDED_SYS_STATE) says ON_GROUND for ON_GROUND_S while the reference is
    more than ON_GROUND_HEIGHT_M above the origin: the estimate the plan flies on is not where the vehicle is."""
    if not (on_ground and reference_height > ON_GROUND_HEIGHT_M):
        return GroundWatch(), None
    since = watch.since if watch.since is not None else t
    if t - since > ON_GROUND_S:
        reason = (
            f"the autopilot says the vehicle is on the ground while the plan has it {reference_height:.1f} m up "
            f"(for {t - since:.1f} s): the estimate is not where the vehicle is"
        )
        return GroundWatch(since), reason
    return GroundWatch(since), None


def non_finite(values: dict[str, object]) -> str | None:
    """The name of the first field holding NaN or infinity (floats or nested tuples of floats), or None."""
    for name, value in values.items():
        if not _finite(value):
            return f"non-finite {name}"
    return None


def _finite(value: object) -> bool:
    if isinstance(value, float | int):
        return math.isfinite(value)
    if isinstance(value, tuple):
        return all(_finite(v) for v in value)
    return True


@dataclass(frozen=True, slots=True)
class Watches:
    """What the step checks carry from one control step to the next."""

    thrust: ThrustWatch = ThrustWatch()
    ground: GroundWatch = GroundWatch()


@dataclass(frozen=True, slots=True)
class StepContext:
    """What a step is checked against besides the step itself: the plan's origin (moved with the estimate's
    resets, as the reference is), its limits, the vehicle's maximum thrust (N) and the plan's hover thrust
    (normalised), and whether the autopilot's land detector says ON_GROUND."""

    origin: Vec3
    limits: Limits
    max_thrust: float
    plan_hover_thrust: float
    on_ground: bool


def check_step(watches: Watches, step: Step, state: RigidBodyState, ctx: StepContext) -> tuple[Watches, str | None]:
    """Every failsafe check of one control step, in order: a non-finite controller output, the geofence and the
    altitude, the tilt, sustained thrust saturation, the hover-thrust response (in the air), and a vehicle on the
    ground that a position reference has in the air. The first reason found (None: fly on), and the watches for
    the next step."""
    out, mode = step.control, step.sequence.mode
    bad = non_finite({"thrust f": out.f, "R_c": out.R_c, "Omega_c": out.Omega_c, "e_x": out.e_x})
    if bad is not None:
        return watches, bad
    reason = check_position(state, ctx.origin, ctx.limits) or check_attitude(state, mode, ctx.limits)
    if reason is not None:
        return watches, reason
    thrust, reason = check_thrust(watches.thrust, state.t, out.f, ctx.max_thrust)
    if reason is None and step.hover_thrust.in_air:
        reason = check_response(step.hover_thrust.hover_thrust, ctx.plan_hover_thrust)
    ground, ref = watches.ground, step.sequence.reference
    if reason is None and mode == "position" and isinstance(ref, TrajectoryPoint):
        ground, reason = check_ground(ground, state.t, ctx.on_ground, ctx.origin[2] - ref.x[2])
    return Watches(thrust, ground), reason


__all__ = [
    "HOVER_BAND",
    "GroundWatch",
    "StepContext",
    "ThrustWatch",
    "Watches",
    "check_attitude",
    "check_ground",
    "check_position",
    "check_response",
    "check_step",
    "check_thrust",
    "non_finite",
    "tilt_of",
]
