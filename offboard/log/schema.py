"""The flight log's channels: each declared once (topic, schema, fields with kinds, units and descriptions), and the
typed records they read back as.

The flight's own data are binary (ROS 1 encoding, ``ros1msg`` schemas, derived from the declarations by
:mod:`offboard.log.codec`): floats go through bit for bit, NaN included, and MAVLink datagrams are stored as their
exact bytes. The channels for Foxglove's 3-D and Log panels use Foxglove's schemas (:mod:`offboard.log.views`).
The events are JSON (their fields differ by kind), with a JSON Schema. Logs of the earlier all-JSON format are read
too (:mod:`offboard.log.legacy`).

Frames: the world is NED and the body FRD; quaternions are w-x-y-z; everything is SI.
"""

from __future__ import annotations

import enum
import json
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20.common import mavlink_map

from offboard.control.lee import ControlOutput
from offboard.errors import OffboardError
from offboard.geometry import Mat3, Quat, Vec3, rot_to_euler, rot_to_quat
from offboard.link.framing import frame_ids
from offboard.log import views
from offboard.log.codec import Channel, Field, Kind
from offboard.reference import AttitudePoint, TrajectoryPoint
from offboard.state import RigidBodyState


class LogError(OffboardError):
    """A flight log cannot be written or read; the message is one line that names the file."""


# --- topics ----------------------------------------------------------------------------------------------------------

MAVLINK_IN = "/mavlink/in"
MAVLINK_OUT = "/mavlink/out"
STATE = "/vehicle/state"
VEHICLE_POSE = "/vehicle/pose"
TF = "/tf"
TF_STATIC = "/tf_static"
REFERENCE_TRAJECTORY = "/reference/trajectory"
REFERENCE_ATTITUDE = "/reference/attitude"
REFERENCE_POSE = "/reference/pose"
PLAN_PATH = "/plan/path"
CONTROL = "/control"
SETPOINT = "/setpoint"
HOVER_THRUST = "/estimator/hover_thrust"
EVENTS = "/events"
LOG = "/log"


# --- events ----------------------------------------------------------------------------------------------------------


class EventKind(enum.StrEnum):
    """Every event kind the app records, each with its meaning for the summary and the replay. A log may hold
    kinds this version does not know (a newer app's, or ``LEGACY_PLAN_STARTED``): they are read and displayed."""

    SEGMENT_START = "segment_start"  # fields: name, mode ("position" segments count for the position errors)
    SEGMENT_END = "segment_end"  # fields: name (optional: the next segment_start also ends a segment)
    PLAN_COMPLETED = "plan_completed"  # the plan ran to its end: summary "completed" is true
    PLAN_ABORTED = "plan_aborted"  # fields: reason
    FAILSAFE = "failsafe"  # fields: reason; listed in the summary's "failsafes"
    MODE = "mode"  # fields: mode (the autopilot's flight mode changed)
    ARMED = "armed"
    DISARMED = "disarmed"
    STATUSTEXT = "statustext"  # fields: severity (MAV_SEVERITY); text is the autopilot's STATUSTEXT
    ESTIMATE_RESET = "estimate_reset"  # fields: delta (NED m): the reference moved with the estimate's reset
    HANDED_OVER = "handed_over"  # fields: mode, armed: someone else took the vehicle; the app sends nothing more
    ESTIMATE_SETTLED = "estimate_settled"  # the estimate held still for a whole window before arming
    # fields: origin (local NED of the plan's zero, m), output (the --output override), frame (the plan's: "relative"
    # plans start where the vehicle stands, so the summary places them at the truth's start; older logs lack it)
    PLAN_STARTED = "plan_started"
    LINK = "link"  # the link to the autopilot was lost (text: for how long, on which URL)
    COUNTERS = "counters"  # fields: link, telemetry: what the link and the vehicle counted, at the end of the flight


LEGACY_PLAN_STARTED = "takeoff"
"""What logs before ``EventKind.PLAN_STARTED`` recorded for it (the same fields); the replay reads both."""


REQUIRED_EVENT_FIELDS: Mapping[str, tuple[str, ...]] = {
    EventKind.SEGMENT_START: ("name", "mode"),
    EventKind.SEGMENT_END: ("name",),
    EventKind.PLAN_ABORTED: ("reason",),
    EventKind.FAILSAFE: ("reason",),
    EventKind.MODE: ("mode",),
    EventKind.STATUSTEXT: ("severity",),
    EventKind.PLAN_STARTED: ("origin", "output", "frame"),
    EventKind.COUNTERS: ("link", "telemetry"),
}

POSITION_MODE = "position"

_EVENT_LEVEL = {EventKind.FAILSAFE: views.ERROR, EventKind.PLAN_ABORTED: views.ERROR}
# MAV_SEVERITY 0..7 (EMERGENCY, ALERT, CRITICAL, ERROR, WARNING, NOTICE, INFO, DEBUG)
_SEVERITY_LEVEL = (views.FATAL, views.FATAL, views.FATAL, views.ERROR, views.WARNING, views.INFO, views.INFO,
                   views.DEBUG)  # fmt: skip


def event_level(kind: str, fields: Mapping[str, object]) -> int:
    """The foxglove.LogLevel an event is shown with: STATUSTEXT by its MAVLink severity, failsafes as errors."""
    if kind == EventKind.STATUSTEXT:
        severity = fields.get("severity")
        if isinstance(severity, int) and 0 <= severity < len(_SEVERITY_LEVEL):
            return _SEVERITY_LEVEL[severity]
        return views.UNKNOWN
    return _EVENT_LEVEL.get(kind, views.INFO)


EVENT_SCHEMA_NAME = "offboard.Event"
EVENT_SCHEMA: dict[str, Any] = {
    "title": EVENT_SCHEMA_NAME,
    "description": "A flight event: segment switch, mode change, arming, failsafe, STATUSTEXT",
    "type": "object",
    "properties": {
        "t": {"type": "number", "description": "Vehicle time of the latest state when the event happened, s"},
        "kind": {"type": "string", "description": "Event kind (segment_start, plan_completed, failsafe, ...)"},
        "text": {"type": "string", "description": "Human-readable text"},
        "fields": {
            "type": "object",
            "description": "Kind-specific values (see docs/logs.md)",
            "properties": {},
            "additionalProperties": True,
        },
    },
    "required": ["t", "kind", "text", "fields"],
}


def _json_value(value: object) -> object:
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, enum.Enum):
        return value.value
    if isinstance(value, (tuple, list)):
        return [_json_value(v) for v in value]
    return value


def encode_event(t: float, kind: str, text: str, fields: Mapping[str, object]) -> bytes:
    """``/events`` (JSON); raises TypeError for a field value JSON cannot hold (so the caller learns at once). JSON
    has no NaN: a non-finite number is written as ``null`` and read back as NaN."""
    values = {k: _json_value(v) for k, v in fields.items()}
    body = {"t": _json_value(t), "kind": str(kind), "text": text, "fields": values}
    return json.dumps(body, allow_nan=False, separators=(",", ":")).encode()


# --- typed records ---------------------------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class MavlinkRecord:
    """A datagram's exact bytes; ``log_time_ns`` is its receive (``in``) or send (``out``) time."""

    log_time_ns: int
    direction: str
    data: bytes


@dataclass(frozen=True, slots=True)
class StateRecord:
    log_time_ns: int
    state: RigidBodyState


@dataclass(frozen=True, slots=True)
class ReferenceRecord:
    log_time_ns: int
    t: float
    segment: str
    point: TrajectoryPoint | AttitudePoint


@dataclass(frozen=True, slots=True)
class ControlRecord:
    """The controller's output at vehicle time ``t``."""

    log_time_ns: int
    t: float
    control: ControlOutput


@dataclass(frozen=True, slots=True)
class SetpointRecord:
    log_time_ns: int
    t: float
    type_mask: int
    q: Quat
    body_rates: Vec3
    thrust: float
    latency_s: float


@dataclass(frozen=True, slots=True)
class HoverThrustRecord:
    """The hover-thrust estimator after the control step at vehicle time ``t`` (``/estimator/hover_thrust``)."""

    log_time_ns: int
    t: float
    hover_thrust: float
    variance: float
    valid: bool
    in_air: bool
    accel_z: float
    thrust_z: float
    innovation: float
    innovation_variance: float
    test_ratio: float
    accel_noise_var: float


@dataclass(frozen=True, slots=True)
class EventRecord:
    log_time_ns: int
    t: float
    kind: str
    text: str
    fields: Mapping[str, Any]


Record = (
    MavlinkRecord | StateRecord | ReferenceRecord | ControlRecord | SetpointRecord | HoverThrustRecord | EventRecord
)


# --- the channels ----------------------------------------------------------------------------------------------------


def quat_of(R: Mat3) -> Quat:
    """``rot_to_quat``, but a degenerate matrix (a controller gone wrong is worth logging) gives NaNs, not an error."""
    try:
        return rot_to_quat(R)
    except (ZeroDivisionError, ValueError):
        return (math.nan, math.nan, math.nan, math.nan)


_MESSAGE_NAMES = {i: cls.msgname for i, cls in mavlink_map.items()}


def message_names(data: bytes) -> str:
    """The names of the MAVLink messages in a datagram, comma-separated (``UNKNOWN_<id>`` for ids not in common)."""
    ids = frame_ids(data)
    if len(ids) == 1:  # PX4 sends one message a datagram
        return _MESSAGE_NAMES.get(ids[0]) or f"UNKNOWN_{ids[0]}"
    return ",".join(_MESSAGE_NAMES.get(i) or f"UNKNOWN_{i}" for i in ids)


T_VEHICLE = Field("t", Kind.SCALAR, "s", "Vehicle time of the control step (autopilot boot time)")
_SEGMENT = Field("segment", Kind.STRING, "", "Plan segment")


def _datagram(topic: str, direction: str, what: str) -> Channel:
    return Channel(
        topic,
        "offboard/MavlinkDatagram",
        f"One datagram {what}, exactly as it crossed the link; the message's log time is its {direction} time",
        (
            Field("data", Kind.BYTES, "", "The datagram's bytes: one or more MAVLink frames"),
            Field("messages", Kind.STRING, "", "Names of the frames' messages, in order", "data", message_names),
        ),
        lambda t_ns, data: MavlinkRecord(t_ns, "in" if direction == "receive" else "out", data),
    )


DATAGRAM_IN = _datagram(MAVLINK_IN, "receive", "received")
DATAGRAM_OUT = _datagram(MAVLINK_OUT, "send", "sent")

VEHICLE_STATE = Channel(
    STATE,
    "offboard/VehicleState",
    "The vehicle state the controller saw",
    (
        Field("t", Kind.SCALAR, "s", "Vehicle time (autopilot boot time)"),
        Field("x", Kind.VEC3, "m", "Position, NED"),
        Field("v", Kind.VEC3, "m/s", "Velocity, NED"),
        Field("R", Kind.MAT3, "", "Attitude matrix, body FRD -> NED, row-major"),
        Field("Omega", Kind.VEC3, "rad/s", "Body angular velocity, FRD"),
        Field("q", Kind.QUAT, "", "Attitude, body FRD -> NED", "R", quat_of),
        Field("euler", Kind.EULER, "rad", "Attitude as roll, pitch, yaw", "R", rot_to_euler),
    ),
    lambda t_ns, t, x, v, R, Omega: StateRecord(t_ns, RigidBodyState(t, x, v, R, Omega)),
)

TRAJECTORY_REFERENCE = Channel(
    REFERENCE_TRAJECTORY,
    "offboard/TrajectoryReference",
    "The translation reference of one control step",
    (
        T_VEHICLE,
        _SEGMENT,
        Field("x", Kind.VEC3, "m", "Desired position x_d, NED"),
        Field("v", Kind.VEC3, "m/s", "x_d'"),
        Field("a", Kind.VEC3, "m/s^2", "x_d''"),
        Field("j", Kind.VEC3, "m/s^3", "x_d'''"),
        Field("s", Kind.VEC3, "m/s^4", "x_d''''"),
        Field("b1", Kind.VEC3, "", "Desired heading direction b1d"),
        Field("b1_dot", Kind.VEC3, "1/s", "b1d'"),
        Field("b1_ddot", Kind.VEC3, "1/s^2", "b1d''"),
    ),
    lambda t_ns, t, segment, *p: ReferenceRecord(t_ns, t, segment, TrajectoryPoint(*p)),
)

ATTITUDE_REFERENCE = Channel(
    REFERENCE_ATTITUDE,
    "offboard/AttitudeReference",
    "The attitude reference of one control step",
    (
        T_VEHICLE,
        _SEGMENT,
        Field("R", Kind.MAT3, "", "Desired attitude R_d, body FRD -> NED, row-major"),
        Field("Omega", Kind.VEC3, "rad/s", "Desired body angular velocity"),
        Field("dOmega", Kind.VEC3, "rad/s^2", "Desired body angular acceleration"),
        Field("q", Kind.QUAT, "", "Desired attitude", "R", quat_of),
        Field("euler", Kind.EULER, "rad", "Desired attitude as roll, pitch, yaw", "R", rot_to_euler),
    ),
    lambda t_ns, t, segment, *p: ReferenceRecord(t_ns, t, segment, AttitudePoint(*p)),
)

CONTROL_OUTPUT = Channel(
    CONTROL,
    "offboard/ControlOutput",
    "What the geometric controller computed in one control step",
    (
        T_VEHICLE,
        Field("f", Kind.SCALAR, "N", "Total thrust f"),
        Field("M", Kind.VEC3, "N m", "Moment M, body FRD"),
        Field("R_c", Kind.MAT3, "", "Computed attitude R_c, body FRD -> NED, row-major"),
        Field("Omega_c", Kind.VEC3, "rad/s", "Computed body angular velocity"),
        Field("dOmega_c", Kind.VEC3, "rad/s^2", "Computed body angular acceleration"),
        Field("e_x", Kind.VEC3, "m", "Position error"),
        Field("e_v", Kind.VEC3, "m/s", "Velocity error"),
        Field("e_R", Kind.VEC3, "", "Attitude error"),
        Field("e_Omega", Kind.VEC3, "rad/s", "Angular velocity error"),
        Field("Psi", Kind.SCALAR, "", "Attitude error function Psi"),
        Field("q_c", Kind.QUAT, "", "Computed attitude", "R_c", quat_of),
        Field("euler_c", Kind.EULER, "rad", "Computed attitude as roll, pitch, yaw", "R_c", rot_to_euler),
    ),
    lambda t_ns, t, *c: ControlRecord(t_ns, t, ControlOutput(*c)),
)

SETPOINT_SENT = Channel(
    SETPOINT,
    "offboard/AttitudeSetpoint",
    "The SET_ATTITUDE_TARGET sent in one control step",
    (
        T_VEHICLE,
        Field("type_mask", Kind.UINT8, "", "SET_ATTITUDE_TARGET type_mask"),
        Field("q", Kind.QUAT, "", "Attitude setpoint, body FRD -> NED"),
        Field("body_rates", Kind.VEC3, "rad/s", "Body rate setpoint, FRD"),
        Field("thrust", Kind.SCALAR, "", "Normalised thrust, 0..1"),
        Field("latency_s", Kind.SCALAR, "s", "Receive of the telemetry sample -> send of this setpoint (host clock)"),
    ),
    SetpointRecord,
)

HOVER_THRUST_ESTIMATE = Channel(
    HOVER_THRUST,
    "offboard/HoverThrustEstimate",
    "The hover-thrust estimator (PX4's mc_hover_thrust_estimator) after one control step",
    (
        T_VEHICLE,
        Field("hover_thrust", Kind.SCALAR, "", "Estimated hover thrust: the relative collective that holds it up"),
        Field("variance", Kind.SCALAR, "", "Variance of the estimate"),
        Field("valid", Kind.BOOL, "", "PX4's validity test: variance below 0.001"),
        Field("in_air", Kind.BOOL, "", "Airborne (more than 0.1 m above the take-off point): the filter measures"),
        Field("accel_z", Kind.SCALAR, "m/s^2", "Low-passed vertical acceleration fed to the filter, NED, drag removed"),
        Field("thrust_z", Kind.SCALAR, "", "Low-passed vertical relative thrust fed to the filter (collective R33)"),
        Field("innovation", Kind.SCALAR, "m/s^2", "Innovation of the last measurement (fused or gated out)"),
        Field("innovation_variance", Kind.SCALAR, "(m/s^2)^2", "Its variance"),
        Field("test_ratio", Kind.SCALAR, "", "Innovation test ratio (fused below 1)"),
        Field("accel_noise_var", Kind.SCALAR, "(m/s^2)^2", "Adaptive acceleration noise variance"),
    ),
    HoverThrustRecord,
)

DATA_CHANNELS: tuple[Channel, ...] = (
    DATAGRAM_IN,
    DATAGRAM_OUT,
    VEHICLE_STATE,
    TRAJECTORY_REFERENCE,
    ATTITUDE_REFERENCE,
    CONTROL_OUTPUT,
    SETPOINT_SENT,
    HOVER_THRUST_ESTIMATE,
)
"""The flight's own data, binary, each read back as a typed record."""


def _decode_event(t_ns: int, data: bytes) -> EventRecord:
    d = json.loads(data)
    t = d["t"]
    return EventRecord(t_ns, math.nan if t is None else t, d["kind"], d["text"], d["fields"])


Decoder = Callable[[int, bytes], Record]


def decoder(topic: str, schema_name: str, message_encoding: str) -> Decoder | None:
    """How to read a channel's messages as typed records, from what the log says of it (a merged log's
    ``/px4/truth`` is a vehicle state too); None for channels with no typed record (Foxglove's views, PX4's topics).
    Logs of the earlier JSON format are read by :mod:`offboard.log.legacy`."""
    if schema_name == EVENT_SCHEMA_NAME and message_encoding == "json":
        return _decode_event
    for channel in DATA_CHANNELS:
        if channel.schema_name == schema_name and message_encoding == "ros1":
            if channel.schema_name == DATAGRAM_IN.schema_name:
                channel = DATAGRAM_IN if topic == MAVLINK_IN else DATAGRAM_OUT
            return channel.record
    from offboard.log import legacy

    return legacy.decoder(topic, schema_name, message_encoding)


TYPED_TOPICS = frozenset({*(c.topic for c in DATA_CHANNELS), EVENTS})
"""The topics the app records that read back as typed records."""
