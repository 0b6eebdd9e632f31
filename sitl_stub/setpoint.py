"""What a SET_ATTITUDE_TARGET or SET_POSITION_TARGET_LOCAL_NED asks for, read as PX4's ``mavlink_receiver`` reads
them (v1.15 ``handle_message_set_attitude_target`` with ``fill_thrust``, for a multicopter, and
``handle_message_set_position_target_local_ned``).

type_mask bits mark fields to ignore: 1, 2, 4 the roll, pitch, yaw rates; 32 use ``thrust_body``; 64 the thrust;
128 the attitude. The message is *proof of life* for offboard mode when it carries an attitude (bit 128 clear) or
body rates (bits 1 and 2 clear; the yaw-rate bit does not count). With an attitude, the yaw rate is a world-z
feed-forward; without one, the rates are a rate setpoint, NaN on an ignored axis. Bit 64 means zero thrust, not
"keep the last one"; bit 32 copies ``thrust_body`` (its z is the multicopter's collective, negated) in the attitude
branch only. Mask 0 sets both; PX4's attitude controller then wins, so attitude takes precedence here.

A position target's type_mask bits 1-4, 8-32, 64-256 ignore the position, velocity and acceleration axes, 512 says the
acceleration is a force (refused), 1024 ignores the yaw and 2048 the yaw rate. In MAV_FRAME_LOCAL_NED every field is
taken as it is; in MAV_FRAME_BODY_NED the position is ignored, the velocity turned by the heading alone (its z stays
down) and the acceleration by the whole attitude, an ignored axis there counting as 0; any other frame is refused.
It is proof of life with the position, velocity or acceleration flag for each kind it has a finite axis of.

SET_POSITION_TARGET_GLOBAL_INT (``handle_message_set_position_target_global_int``) is the same in NED but for its
position, taken only with all three axes (projected about the EKF origin; its altitude AMSL, above home as PX4
computes it, or above the ground) and its frame checked only then; a message with nothing set is dropped without a
word. PX4 drops it silently while its EKF has no origin, the first seconds of boot; the stub's origin is there
from the start.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from sitl_stub import quat
from sitl_stub.geo import GeoOrigin
from sitl_stub.plant import AttitudeCommand, PositionCommand, RateCommand

IGNORE_ROLL_RATE = 1
IGNORE_PITCH_RATE = 2
IGNORE_YAW_RATE = 4
THRUST_BODY_SET = 32
IGNORE_THRUST = 64
IGNORE_ATTITUDE = 128

POSITION_IGNORE = (1, 2, 4)
VELOCITY_IGNORE = (8, 16, 32)
ACCELERATION_IGNORE = (64, 128, 256)
FORCE_SET = 512
IGNORE_YAW = 1024
IGNORE_YAW_RATE_TARGET = 2048
FRAME_LOCAL_NED, FRAME_BODY_NED = 1, 8
FRAME_GLOBAL, FRAME_GLOBAL_RELATIVE_ALT, FRAME_GLOBAL_TERRAIN_ALT = 5, 6, 11

_NAN = math.nan
Vec3 = tuple[float, float, float]


@dataclass(frozen=True, slots=True)
class OffboardSetpoint:
    """A decoded setpoint message: the plant command it asks for (``None`` when unusable), the flags PX4 publishes
    for it in ``offboard_control_mode`` (any of them makes it offboard proof of life), and, when PX4 refuses it, the
    text PX4 logs as critical."""

    command: AttitudeCommand | RateCommand | PositionCommand | None
    attitude: bool
    body_rate: bool
    position: bool = False
    velocity: bool = False
    acceleration: bool = False
    refusal: str | None = None

    @property
    def proof_of_life(self) -> bool:
        return self.attitude or self.body_rate or self.position or self.velocity or self.acceleration


def decode(
    type_mask: int,
    q: tuple[float, float, float, float],
    rates: tuple[float, float, float],
    thrust: float,
    thrust_body: tuple[float, float, float] = (0.0, 0.0, 0.0),
) -> OffboardSetpoint:
    """The setpoint of one SET_ATTITUDE_TARGET. A non-finite or zero quaternion, or non-finite thrust or rates, make
    the command unusable (PX4 would feed NaN to its controllers); it still counts as proof of life as in PX4."""
    attitude = not type_mask & IGNORE_ATTITUDE
    body_rate = not type_mask & (IGNORE_ROLL_RATE | IGNORE_PITCH_RATE)
    command: AttitudeCommand | RateCommand | None = None
    if attitude:
        collective = 0.0 if type_mask & IGNORE_THRUST else -thrust_body[2] if type_mask & THRUST_BODY_SET else thrust
        yaw_ff = _NAN if type_mask & IGNORE_YAW_RATE else rates[2]
        norm = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
        if math.isfinite(norm) and norm > 1e-6 and math.isfinite(collective) and not math.isinf(yaw_ff):
            command = AttitudeCommand(q, collective, yaw_ff)
    elif body_rate:
        collective = 0.0 if type_mask & IGNORE_THRUST else thrust
        r = (rates[0], rates[1], _NAN if type_mask & IGNORE_YAW_RATE else rates[2])
        if math.isfinite(collective) and math.isfinite(r[0]) and math.isfinite(r[1]) and not math.isinf(r[2]):
            command = RateCommand(r, collective)
    return OffboardSetpoint(command, attitude, body_rate)


def _finite_or_nan(v: Vec3) -> Vec3:
    return (
        v[0] if math.isfinite(v[0]) else _NAN,
        v[1] if math.isfinite(v[1]) else _NAN,
        v[2] if math.isfinite(v[2]) else _NAN,
    )


def _masked(type_mask: int, bits: tuple[int, int, int], values: Vec3, ignored: float) -> Vec3:
    return (
        ignored if type_mask & bits[0] else values[0],
        ignored if type_mask & bits[1] else values[1],
        ignored if type_mask & bits[2] else values[2],
    )


def _nan_if_all_ignored(type_mask: int, bits: tuple[int, int, int], v: Vec3) -> Vec3:
    return (_NAN, _NAN, _NAN) if type_mask & (bits[0] | bits[1] | bits[2]) == bits[0] | bits[1] | bits[2] else v


def decode_position_target(
    frame: int,
    type_mask: int,
    position: Vec3,
    velocity: Vec3,
    acceleration: Vec3,
    yaw: float,
    yaw_rate: float,
    attitude: tuple[float, float, float, float],
) -> OffboardSetpoint:
    """The setpoint of one SET_POSITION_TARGET_LOCAL_NED, ``attitude`` the vehicle's (w, x, y, z) for the body frame.
    An ignored field is NaN (not controlled); a non-finite value sent in a field not ignored is NaN too, as PX4's
    ``PX4_ISFINITE`` flags read it."""
    if frame == FRAME_LOCAL_NED:
        p = _masked(type_mask, POSITION_IGNORE, position, _NAN)
        v = _masked(type_mask, VELOCITY_IGNORE, velocity, _NAN)
        a = _masked(type_mask, ACCELERATION_IGNORE, acceleration, _NAN)
    elif frame == FRAME_BODY_NED:
        p = (_NAN, _NAN, _NAN)
        bx, by, bz = _masked(type_mask, VELOCITY_IGNORE, velocity, 0.0)
        heading = quat.yaw_of(attitude)
        c, s = math.cos(heading), math.sin(heading)
        v = _nan_if_all_ignored(type_mask, VELOCITY_IGNORE, (c * bx - s * by, s * bx + c * by, bz))
        a = _nan_if_all_ignored(
            type_mask,
            ACCELERATION_IGNORE,
            quat.rotate(attitude, _masked(type_mask, ACCELERATION_IGNORE, acceleration, 0.0)),
        )
    else:
        return OffboardSetpoint(
            None, False, False, refusal=f"SET_POSITION_TARGET_LOCAL_NED coordinate frame {frame} unsupported"
        )
    return _position_setpoint("SET_POSITION_TARGET_LOCAL_NED", type_mask, p, v, a, yaw, yaw_rate)


def decode_position_target_global(
    frame: int,
    type_mask: int,
    lat_lon_int: tuple[int, int],
    alt: float,
    velocity: Vec3,
    acceleration: Vec3,
    yaw: float,
    yaw_rate: float,
    origin: GeoOrigin,
    home_alt: float,
) -> OffboardSetpoint:
    """The setpoint of one SET_POSITION_TARGET_GLOBAL_INT: ``origin`` the EKF origin, ``home_alt`` home's altitude
    AMSL. Above home PX4 v1.15 computes down as ``home_alt - alt -
    origin.alt`` (the origin's and home's altitudes the other way round from the NED they mean), as here."""
    p: Vec3 = (_NAN, _NAN, _NAN)
    if not type_mask & (POSITION_IGNORE[0] | POSITION_IGNORE[1] | POSITION_IGNORE[2]):
        north, east, _ = origin.to_local(lat_lon_int[0] * 1e-7, lat_lon_int[1] * 1e-7, 0.0)
        if frame == FRAME_GLOBAL:
            down = origin.alt - alt
        elif frame == FRAME_GLOBAL_RELATIVE_ALT:
            down = home_alt - alt - origin.alt
        elif frame == FRAME_GLOBAL_TERRAIN_ALT:
            down = -alt  # SIH's flat ground at the origin's altitude
        else:
            return OffboardSetpoint(
                None, False, False, refusal=f"SET_POSITION_TARGET_GLOBAL_INT invalid coordinate frame {frame}"
            )
        p = (north, east, down)
    v = _masked(type_mask, VELOCITY_IGNORE, velocity, _NAN)
    a = _masked(type_mask, ACCELERATION_IGNORE, acceleration, _NAN)
    return _position_setpoint("SET_POSITION_TARGET_GLOBAL_INT", type_mask, p, v, a, yaw, yaw_rate, say_empty=False)


def _position_setpoint(
    message: str, type_mask: int, p: Vec3, v: Vec3, a: Vec3, yaw: float, yaw_rate: float, say_empty: bool = True
) -> OffboardSetpoint:
    """The trajectory setpoint PX4 publishes from a position target's fields, or its refusal (one with nothing set
    is refused as invalid if ``say_empty``, else dropped without a word)."""
    has_p, has_v, has_a = (any(math.isfinite(x) for x in axes) for axes in (p, v, a))
    if has_a and type_mask & FORCE_SET:
        return OffboardSetpoint(None, False, False, refusal=f"{message} force not supported")
    if not (has_p or has_v or has_a):
        return OffboardSetpoint(None, False, False, refusal=f"{message} invalid" if say_empty else None)
    command = PositionCommand(
        _finite_or_nan(p),
        _finite_or_nan(v),
        _NAN if type_mask & IGNORE_YAW or not math.isfinite(yaw) else yaw,
        _finite_or_nan(a),
        yaw_rate=_NAN if type_mask & IGNORE_YAW_RATE_TARGET or not math.isfinite(yaw_rate) else yaw_rate,
    )
    return OffboardSetpoint(command, False, False, position=has_p, velocity=has_v, acceleration=has_a)
