"""Telemetry records decoded from MAVLink, and the rule that pairs attitude with position into control samples.

Every record keeps the vehicle's own timestamp (``t``, seconds since the autopilot booted, from time_boot_ms or
time_usec) for control, and the link's receive time (``rx_time``, the link clock) for ages and latency.

Pairing rule (:func:`pair_attitude`): a control sample is emitted on each new ATTITUDE_QUATERNION, with the newest
LOCAL_POSITION_NED whose vehicle time is within ``max_skew`` of it. Attitude is the fast stream (PX4 publishes
it at the estimator rate, up to 250 Hz, position often slower: 30 Hz by default on the onboard link), and the
attitude loop is the part of the geometric controller that needs fresh data most, so stepping on attitude gives the
highest control rate without ever pairing data further apart than ``max_skew``. A sample carries the position's
own time, so the skew is visible in logs. Samples are strictly increasing in vehicle time: an attitude that is not
newer than the newest one seen, or a position older than the one held, is old data and is dropped. Non-finite
values are rejected at decoding and never reach a sample.

The vehicle applies the rule per datagram (:class:`offboard.vehicle.telemetry.Telemetry`): it takes a datagram's
positions first and pairs its newest attitude after, so a simulator that sends one tick's attitude and position
together gets them paired together whatever their order. PX4 sends one message per datagram, where this is the
plain rule.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

from pymavlink.dialects.v20.common import MAVLink_message

from offboard.geometry import Quat, Vec3, quat_to_rot
from offboard.link import px4
from offboard.state import RigidBodyState

DEFAULT_MAX_SKEW_S = 0.05
"""Largest |attitude time - position time| paired, s: PX4's slowest default LOCAL_POSITION_NED period (30 Hz) plus
jitter, so pairing still works when the autopilot refuses faster position streams."""


@dataclass(frozen=True, slots=True)
class Heartbeat:
    type: int
    autopilot: int
    base_mode: int
    custom_mode: int
    system_status: int
    mode: str
    armed: bool
    rx_time: float


@dataclass(frozen=True, slots=True)
class Attitude:
    """ATTITUDE_QUATERNION: ``q`` (w, x, y, z) body FRD -> NED, body rates ``Omega`` (rad/s)."""

    t: float
    q: Quat
    Omega: Vec3
    rx_time: float


@dataclass(frozen=True, slots=True)
class LocalPosition:
    """LOCAL_POSITION_NED: position ``x`` (m) and velocity ``v`` (m/s) in NED."""

    t: float
    x: Vec3
    v: Vec3
    rx_time: float


@dataclass(frozen=True, slots=True)
class SysStatus:
    present: int
    enabled: int
    health: int
    battery_remaining: int
    rx_time: float

    @property
    def arming_problems(self) -> tuple[str, ...]:
        return px4.arming_problems(self.health)


@dataclass(frozen=True, slots=True)
class ExtendedSysState:
    landed_state: int
    vtol_state: int
    rx_time: float

    @property
    def landed(self) -> str:
        return px4.landed_state_name(self.landed_state)


@dataclass(frozen=True, slots=True)
class HomePosition:
    """HOME_POSITION: geodetic (degrees, m AMSL) and local NED ``x`` (m); ``t`` is None when PX4 sends no time."""

    latitude_deg: float
    longitude_deg: float
    altitude_m: float
    x: Vec3
    t: float | None
    rx_time: float


@dataclass(frozen=True, slots=True)
class StatusText:
    severity: int
    text: str
    rx_time: float

    @property
    def severity_name(self) -> str:
        return _SEVERITY[self.severity] if 0 <= self.severity < len(_SEVERITY) else str(self.severity)


_SEVERITY = ("EMERGENCY", "ALERT", "CRITICAL", "ERROR", "WARNING", "NOTICE", "INFO", "DEBUG")


@dataclass(frozen=True, slots=True)
class ControlSample:
    """One fresh attitude + position pair: ``state.t`` is the attitude's vehicle time, ``position_t`` the
    position's, ``rx_time`` when the attitude arrived (link clock, s) for latency measurement."""

    state: RigidBodyState
    position_t: float
    rx_time: float


TelemetryRecord = Heartbeat | Attitude | LocalPosition | SysStatus | ExtendedSysState | HomePosition | StatusText


def _finite(*values: float) -> bool:
    return all(math.isfinite(v) for v in values)


def decode_heartbeat(msg: MAVLink_message, rx_time: float) -> Heartbeat:
    return Heartbeat(
        msg.type,
        msg.autopilot,
        msg.base_mode,
        msg.custom_mode,
        msg.system_status,
        px4.decode_mode(msg.base_mode, msg.custom_mode),
        px4.is_armed(msg.base_mode),
        rx_time,
    )


def decode_attitude(msg: MAVLink_message, rx_time: float) -> Attitude | None:
    """None when any value is non-finite or the quaternion is zero (no rotation can be made of it)."""
    q = (msg.q1, msg.q2, msg.q3, msg.q4)
    Omega = (msg.rollspeed, msg.pitchspeed, msg.yawspeed)
    if not _finite(*q, *Omega) or not any(q):
        return None
    return Attitude(msg.time_boot_ms / 1000.0, q, Omega, rx_time)


def decode_local_position(msg: MAVLink_message, rx_time: float) -> LocalPosition | None:
    """None when any value is non-finite."""
    x = (msg.x, msg.y, msg.z)
    v = (msg.vx, msg.vy, msg.vz)
    if not _finite(*x, *v):
        return None
    return LocalPosition(msg.time_boot_ms / 1000.0, x, v, rx_time)


def decode_sys_status(msg: MAVLink_message, rx_time: float) -> SysStatus:
    return SysStatus(
        msg.onboard_control_sensors_present,
        msg.onboard_control_sensors_enabled,
        msg.onboard_control_sensors_health,
        msg.battery_remaining,
        rx_time,
    )


def decode_extended_sys_state(msg: MAVLink_message, rx_time: float) -> ExtendedSysState:
    return ExtendedSysState(msg.landed_state, msg.vtol_state, rx_time)


def decode_home_position(msg: MAVLink_message, rx_time: float) -> HomePosition:
    return HomePosition(
        msg.latitude * 1e-7,
        msg.longitude * 1e-7,
        msg.altitude * 1e-3,
        (msg.x, msg.y, msg.z),
        msg.time_usec / 1e6 if msg.time_usec else None,
        rx_time,
    )


def decode_status_text(msg: MAVLink_message, rx_time: float, text: str | None = None) -> StatusText:
    """``text`` (default: the message's own) without the trailing whitespace PX4 ends its texts with (a tab)."""
    return StatusText(msg.severity, (msg.text if text is None else text).rstrip(), rx_time)


class Verdict(enum.Enum):
    """What pairing did with a record."""

    SAMPLE = "sample"  # an attitude that produced a sample
    STORED = "stored"  # a position kept for the next attitudes
    OLD = "old"  # not newer than data already seen: delayed or out of order
    UNPAIRED = "unpaired"  # an attitude with no position within max_skew


@dataclass(frozen=True, slots=True)
class Pairing:
    """Pairing state: the newest position held and the newest attitude time seen."""

    position: LocalPosition | None = None
    attitude_t: float = -math.inf


def pair_position(p: Pairing, pos: LocalPosition) -> tuple[Pairing, Verdict]:
    if p.position is not None and pos.t < p.position.t:
        return p, Verdict.OLD
    return Pairing(pos, p.attitude_t), Verdict.STORED


def pair_attitude(
    p: Pairing, att: Attitude, max_skew: float = DEFAULT_MAX_SKEW_S
) -> tuple[Pairing, ControlSample | None, Verdict]:
    if att.t <= p.attitude_t:
        return p, None, Verdict.OLD
    p = Pairing(p.position, att.t)
    pos = p.position
    if pos is None or abs(att.t - pos.t) > max_skew:
        return p, None, Verdict.UNPAIRED
    state = RigidBodyState(att.t, pos.x, pos.v, quat_to_rot(att.q), att.Omega)
    return p, ControlSample(state, pos.t, att.rx_time), Verdict.SAMPLE
