"""What the app makes of the autopilot's state estimate: has it settled before flight, has it reset during it.

The app flies on PX4's estimate, not on the truth, and PX4's EKF2 is not always fit to fly on. Measured on PX4 v1.15
SITL (SIH quadrotor) standing still: until GPS is fused the estimate dead-reckons tens of metres away (y = 85 m at
30 s after boot), then resets to within half a metre, and PX4's pre-arm checks can pass (PREARM_CHECK, "Ready for
takeoff") while it is still converging: a plan whose origin is taken then starts metres from where the vehicle is.
A disarmed vehicle on the ground does not move, so an estimate that still moves is not ready: :func:`unsettled`
says why, or None once the estimate has held still for a whole window.

PX4's velocity estimate can also disagree with its own position estimate: on v1.15 SIH, by 0.6-0.8 m/s for
seconds while the position (and the truth) stood still, which a controller trusting the velocity turns into a
standing position error of ``k_v / k_x`` times the bias (0.35 m measured). :class:`VelocityBias` estimates that
disagreement from the position estimate itself (complementary filtering: the position's derivative at low
frequency, the estimator's velocity at high frequency) and :func:`correct_velocity` removes it.

In flight EKF2 resets its position when it re-fuses an aiding source; PX4's own position controller then moves its
setpoints by the reset's delta (``vehicle_local_position.delta_xy`` / ``delta_z``) so a reset never becomes a
step. MAVLink's LOCAL_POSITION_NED carries no reset delta, but a reset shows as a jump between consecutive samples
that no flying vehicle can make: :func:`position_jump` finds it against the kinematics of the previous sample, and
:func:`heading_jump` a heading reset against the yaw rate.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from offboard.geometry import Vec3, rot_to_yaw
from offboard.state import RigidBodyState


@dataclass(frozen=True, slots=True)
class SettleCriteria:
    """An estimate is settled when, over the last ``window_s`` seconds of vehicle time, each horizontal coordinate
    stayed within ``horizontal_m``, the vertical within ``vertical_m``, and the speed below ``speed_m_s``.

    The defaults sit above the wander of PX4 SIH's converged estimate at rest (x, y within 0.5 m and z within 0.7 m
    over 3 s, estimated speeds up to 0.4 m/s, measured on PX4 v1.15 SITL) and far below its drift before GPS fusion
    (tens of metres in 3 s)."""

    window_s: float = 3.0
    horizontal_m: float = 0.6
    vertical_m: float = 0.6
    speed_m_s: float = 0.6


@dataclass(frozen=True, slots=True)
class PositionSample:
    """A position estimate at vehicle time ``t`` (s): NED position ``x`` (m) and velocity ``v`` (m/s)."""

    t: float
    x: Vec3
    v: Vec3


def unsettled(samples: Sequence[PositionSample], criteria: SettleCriteria = SettleCriteria()) -> str | None:
    """Why the estimate in ``samples`` (oldest first) has not settled, as a phrase; None when it has.

    Only the samples within ``criteria.window_s`` of the newest count; fewer than a full window is not settled."""
    if not samples:
        return "no position estimate yet"
    newest = samples[-1].t
    if newest - samples[0].t < criteria.window_s:
        return f"{newest - samples[0].t:.1f} s of position estimate so far"
    window = [s for s in samples if newest - s.t <= criteria.window_s]
    speed = max(math.sqrt(s.v[0] ** 2 + s.v[1] ** 2 + s.v[2] ** 2) for s in window)
    spans = [max(s.x[i] for s in window) - min(s.x[i] for s in window) for i in range(3)]
    w = f"{criteria.window_s:g} s"
    if max(spans[0], spans[1]) > criteria.horizontal_m:
        return f"the estimate moved {max(spans[0], spans[1]):.2f} m horizontally in the last {w}"
    if spans[2] > criteria.vertical_m:
        return f"the estimate moved {spans[2]:.2f} m vertically in the last {w}"
    if speed > criteria.speed_m_s:
        return f"the estimated speed is {speed:.2f} m/s"
    return None


JUMP_FLOOR_M = 0.25
"""The smallest jump taken for a reset: above the noise of any estimate worth flying on (PX4 SIH's moves by mm
between samples), below the jumps that matter (0.74 m measured after a PX4 SITL takeoff)."""
MAX_ACCEL = 30.0
"""m/s²: more than any multirotor this app flies can do (SIH's quad: 2 g of thrust); bounds the honest motion."""
PAIRING_SKEW_S = 0.05
"""A state's position can be this much older than its attitude time (the pairing rule's skew); the velocity times
that is motion the jump test must allow."""


def position_jump(previous: RigidBodyState, state: RigidBodyState) -> Vec3 | None:
    """The reset delta if ``state``'s position cannot have followed from ``previous``'s by flying, else None.

    The vehicle moves ``(v0 + v1)/2 dt`` plus at most ``MAX_ACCEL dt²/2``; on top of that the states' positions may
    be up to ``PAIRING_SKEW_S`` older than their times. What is left beyond that and ``JUMP_FLOOR_M`` is a reset,
    and the whole unexplained displacement is its delta."""
    dt = state.t - previous.t
    if not dt > 0.0:
        return None
    x0, x1, v0, v1 = previous.x, state.x, previous.v, state.v
    d = tuple(x1[i] - x0[i] - 0.5 * (v0[i] + v1[i]) * dt for i in range(3))
    speed = max(math.sqrt(sum(c * c for c in v)) for v in (v0, v1))
    bound = JUMP_FLOOR_M + 0.5 * MAX_ACCEL * dt * dt + speed * PAIRING_SKEW_S
    if math.sqrt(d[0] ** 2 + d[1] ** 2 + d[2] ** 2) <= bound:
        return None
    return d  # type: ignore[return-value]


HEADING_JUMP_FLOOR_RAD = 0.1
"""The smallest heading jump taken for a reset (5.7°): EKF2's heading resets on a magnetometer or GPS-yaw re-fusion
are degrees; the estimate's heading noise between samples is hundredths of one."""
MAX_YAW_ACCEL = 20.0  # rad/s²: beyond any multirotor's yaw authority (SIH's quad: a few rad/s²)
_HEADING_TILT_MAX = math.radians(45.0)  # the heading of a steeper body is ill-conditioned (and flips pass through)


def heading_jump(previous: RigidBodyState, state: RigidBodyState) -> float | None:
    """The heading reset (rad, about NED z) if ``state``'s heading cannot have followed from ``previous``'s by
    turning, else None: the turn is the trapezoid of the yaw rate about the world's vertical, ``(R Omega)_z``, plus at
    most ``MAX_YAW_ACCEL dt²/2``; beyond that and ``HEADING_JUMP_FLOOR_RAD`` is a reset. Bodies tilted more than 45°
    are not judged."""
    dt = state.t - previous.t
    R0, R1 = previous.R, state.R
    if not dt > 0.0 or min(R0[2][2], R1[2][2]) < math.cos(_HEADING_TILT_MAX):
        return None
    w0 = R0[2][0] * previous.Omega[0] + R0[2][1] * previous.Omega[1] + R0[2][2] * previous.Omega[2]
    w1 = R1[2][0] * state.Omega[0] + R1[2][1] * state.Omega[1] + R1[2][2] * state.Omega[2]
    d = rot_to_yaw(R1) - rot_to_yaw(R0) - 0.5 * (w0 + w1) * dt
    d = math.atan2(math.sin(d), math.cos(d))
    if abs(d) <= HEADING_JUMP_FLOOR_RAD + 0.5 * MAX_YAW_ACCEL * dt * dt:
        return None
    return d


VELOCITY_BIAS_TIME_S = 1.0
"""Time constant of the velocity-bias filter: long enough to average the position derivative's noise (positions
arrive at 30-100 Hz, paired with attitudes a few ms apart), short enough to follow a bias that drifts over
seconds."""
_MAX_BIAS_GAP_S = 0.5  # positions further apart than this restart the derivative instead of updating the bias


@dataclass(frozen=True, slots=True)
class VelocityBias:
    """How far the autopilot's velocity estimate sits from the derivative of its position estimate: ``bias`` (NED
    m/s, to be added to the velocity), from the states up to ``previous`` (the last state with a new position)."""

    bias: Vec3 = (0.0, 0.0, 0.0)
    previous: RigidBodyState | None = None


def track_velocity_bias(
    vb: VelocityBias, state: RigidBodyState, time_constant: float = VELOCITY_BIAS_TIME_S
) -> VelocityBias:
    """One step of the filter: on each new position, ``bias += a ((x - x0)/dt - (v0 + v)/2 - bias)`` with
    ``a = dt / time_constant`` (at most 1). The trapezoid ``(v0 + v)/2`` is the exact mean velocity under constant
    acceleration, so a true velocity estimate leaves the bias at zero. A position that repeats (paired with a newer
    attitude), a gap, or a reset (:func:`position_jump`) does not update it."""
    previous = vb.previous
    if previous is not None and previous.x == state.x:
        return vb
    if previous is None:
        return VelocityBias(vb.bias, state)
    dt = state.t - previous.t
    if not 0.0 < dt <= _MAX_BIAS_GAP_S or position_jump(previous, state) is not None:
        return VelocityBias(vb.bias, state)
    a = min(dt / time_constant, 1.0)
    x0, x1, v0, v1, b = previous.x, state.x, previous.v, state.v, vb.bias
    bias = tuple(b[i] + a * ((x1[i] - x0[i]) / dt - 0.5 * (v0[i] + v1[i]) - b[i]) for i in range(3))
    return VelocityBias(bias, state)  # type: ignore[arg-type]


def correct_velocity(state: RigidBodyState, vb: VelocityBias) -> RigidBodyState:
    """``state`` with the velocity bias removed."""
    b = vb.bias
    v = state.v
    return RigidBodyState(state.t, state.x, (v[0] + b[0], v[1] + b[1], v[2] + b[2]), state.R, state.Omega)


__all__ = [
    "PositionSample",
    "SettleCriteria",
    "VelocityBias",
    "correct_velocity",
    "heading_jump",
    "position_jump",
    "track_velocity_bias",
    "unsettled",
]
