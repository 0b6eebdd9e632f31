"""The flight log's format: channels, their JSON Schemas, the JSON encoding of each record, and typed records back.

Every channel is JSON (message encoding ``json``, schema encoding ``jsonschema``), so one decoder reads the whole
log and Foxglove's Plot and Raw Messages panels work on every field. Channels meant for Foxglove's 3-D and Log panels
use Foxglove's well-known schema names and their published JSON Schemas (``foxglove.FrameTransform``,
``foxglove.PoseInFrame``, ``foxglove.SceneUpdate``, ``foxglove.Log``: same titles, fields, types, enums and required
sets; the optional ``message_id``/``lineage`` fields the SDK added lately are left out because no message here has
them). The project's own channels use ``offboard.*`` schemas written for Foxglove's JSON Schema parser: every
property has one type, objects list their properties, and matrices are flat row-major 9-arrays (the parser has no
nested arrays).

Frames: the world is NED and the body FRD. Foxglove's 3-D panel is z-up, so the log has a root frame ``world``
(ENU) and a static transform ``world -> ned`` (a half-turn about (1, 1, 0)/sqrt(2), which swaps x/y and flips z);
``ned -> body`` moves with the vehicle. Everything is recorded in ``ned`` with the project's own numbers; only the
3-D view goes through the static transform.

Numbers are written with ``repr``, so floats read back bit for bit. JSON has no NaN or infinity: a non-finite
number is written as ``null`` (what JavaScript's JSON.stringify does) and read back as NaN.

The encoders are pure functions of plain floats and tuples; the recorder runs them on its writer thread.
"""

from __future__ import annotations

import base64
import enum
import json
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20.common import mavlink_map

from offboard.errors import OffboardError
from offboard.geometry import Mat3, Quat, Vec3, rot_to_quat
from offboard.reference import AttitudePoint, TrajectoryPoint
from offboard.state import RigidBodyState

JsonSchema = dict[str, Any]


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

# --- frames ----------------------------------------------------------------------------------------------------------

WORLD_FRAME = "world"
NED_FRAME = "ned"
BODY_FRAME = "body"
_H = math.sqrt(0.5)
NED_IN_WORLD: Quat = (0.0, _H, _H, 0.0)
"""Rotation (w, x, y, z) of the ``ned`` frame in the ENU ``world`` frame: [[0,1,0],[1,0,0],[0,0,-1]]."""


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
    PLAN_STARTED = "plan_started"  # fields: origin (local NED of the plan's zero, m), output (the --output override)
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
    EventKind.PLAN_STARTED: ("origin", "output"),
    EventKind.COUNTERS: ("link", "telemetry"),
}

POSITION_MODE = "position"

# foxglove.LogLevel
_UNKNOWN, _DEBUG, _INFO, _WARNING, _ERROR, _FATAL = range(6)
_EVENT_LEVEL = {EventKind.FAILSAFE: _ERROR, EventKind.PLAN_ABORTED: _ERROR}
# MAV_SEVERITY 0..7 (EMERGENCY, ALERT, CRITICAL, ERROR, WARNING, NOTICE, INFO, DEBUG)
_SEVERITY_LEVEL = (_FATAL, _FATAL, _FATAL, _ERROR, _WARNING, _INFO, _INFO, _DEBUG)


def event_level(kind: str, fields: Mapping[str, object]) -> int:
    """The foxglove.LogLevel an event is shown with: STATUSTEXT by its MAVLink severity, failsafes as errors."""
    if kind == EventKind.STATUSTEXT:
        severity = fields.get("severity")
        if isinstance(severity, int) and 0 <= severity < len(_SEVERITY_LEVEL):
            return _SEVERITY_LEVEL[severity]
        return _UNKNOWN
    return _EVENT_LEVEL.get(kind, _INFO)


# --- JSON Schema builders --------------------------------------------------------------------------------------------


def _object(
    properties: Mapping[str, JsonSchema], description: str = "", title: str | None = None, **extra: Any
) -> JsonSchema:
    schema: JsonSchema = {"type": "object"}
    if title is not None:
        schema["title"] = title
    if description:
        schema["description"] = description
    schema["properties"] = dict(properties)
    schema.update(extra)
    return schema


def _strict(properties: Mapping[str, JsonSchema], description: str = "", title: str | None = None) -> JsonSchema:
    return _object(properties, description, title, required=list(properties))


def _number(description: str) -> JsonSchema:
    return {"type": "number", "description": description}


def _integer(description: str, minimum: int | None = 0) -> JsonSchema:
    schema: JsonSchema = {"type": "integer", "description": description}
    if minimum is not None:
        schema["minimum"] = minimum
    return schema


def _string(description: str) -> JsonSchema:
    return {"type": "string", "description": description}


def _boolean(description: str) -> JsonSchema:
    return {"type": "boolean", "description": description}


def _array(items: JsonSchema, description: str, **extra: Any) -> JsonSchema:
    return {"type": "array", "items": items, "description": description, **extra}


def _enumeration(title: str, description: str, values: Sequence[tuple[str, str]]) -> JsonSchema:
    return {
        "title": title,
        "description": description,
        "oneOf": [{"title": name, "const": i, "description": text} for i, (name, text) in enumerate(values)],
    }


# Foxglove's building blocks, as its published JSON Schemas define them.


def _fg_time(description: str) -> JsonSchema:
    sec = {"type": "integer", "minimum": 0}
    nsec = {"type": "integer", "minimum": 0, "maximum": 999_999_999}
    return {"type": "object", "title": "time", "properties": {"sec": sec, "nsec": nsec}, "description": description}


def _fg_duration(description: str) -> JsonSchema:
    nsec = {"type": "integer", "minimum": 0, "maximum": 999_999_999}
    return {
        "type": "object",
        "title": "duration",
        "properties": {"sec": {"type": "integer"}, "nsec": nsec},
        "description": description,
    }


def _fg_vector3(description: str) -> JsonSchema:
    return _strict({k: _number(f"{k} coordinate length") for k in "xyz"}, description, "foxglove.Vector3")


def _fg_point3(description: str) -> JsonSchema:
    return _strict({k: _number(f"{k} coordinate position") for k in "xyz"}, description, "foxglove.Point3")


def _fg_quaternion(description: str) -> JsonSchema:
    return _strict({k: _number(f"{k} value") for k in "xyzw"}, description, "foxglove.Quaternion")


def _fg_pose(description: str) -> JsonSchema:
    return _strict(
        {
            "position": _fg_vector3("Point denoting position in 3D space"),
            "orientation": _fg_quaternion("Quaternion denoting orientation in 3D space"),
        },
        description,
        "foxglove.Pose",
    )


def _fg_color(description: str) -> JsonSchema:
    names = {"r": "Red", "g": "Green", "b": "Blue", "a": "Alpha"}
    return _strict({k: _number(f"{v} value between 0 and 1") for k, v in names.items()}, description, "foxglove.Color")


def _fg_primitive(title: str, description: str, properties: Mapping[str, JsonSchema]) -> JsonSchema:
    return _strict({"pose": _fg_pose("Pose of the primitive"), **properties}, description, title)


def _fg_indices() -> JsonSchema:
    return _array({"type": "integer", "minimum": 0}, "Indices into `points` and `colors`; empty means 0..N-1")


FRAME_TRANSFORM: JsonSchema = _strict(
    {
        "timestamp": _fg_time("Timestamp of transform"),
        "parent_frame_id": _string("Name of the parent frame"),
        "child_frame_id": _string("Name of the child frame"),
        "translation": _fg_vector3("Position of the child frame's origin in the parent frame"),
        "rotation": _fg_quaternion("Orientation of the child frame in the parent frame"),
    },
    "A transform between two reference frames in 3D space",
    "foxglove.FrameTransform",
)

POSE_IN_FRAME: JsonSchema = _strict(
    {
        "timestamp": _fg_time("Timestamp of pose"),
        "frame_id": _string("Frame of reference for pose position and orientation"),
        "pose": _fg_pose("Pose in 3D space"),
    },
    "A timestamped pose for an object or reference frame in 3D space",
    "foxglove.PoseInFrame",
)

LOG_MESSAGE: JsonSchema = _strict(
    {
        "timestamp": _fg_time("Timestamp of log message"),
        "level": _enumeration(
            "foxglove.LogLevel",
            "Log level",
            [(n, f"{n.capitalize()} log level") for n in ("UNKNOWN", "DEBUG", "INFO", "WARNING", "ERROR", "FATAL")],
        ),
        "message": _string("Log message"),
        "name": _string("Process or node name"),
        "file": _string("Filename"),
        "line": _integer("Line number in the file"),
    },
    "A log message",
    "foxglove.Log",
)

_SCENE_ENTITY: JsonSchema = _strict(
    {
        "timestamp": _fg_time("Timestamp of the entity"),
        "frame_id": _string("Frame of reference"),
        "id": _string("Identifier for the entity; replaces any prior entity on the same topic with the same id"),
        "lifetime": _fg_duration("Time after `timestamp` the entity is removed; zero keeps it until replaced"),
        "frame_locked": _boolean("Whether the entity follows `frame_id` as it moves relative to the fixed frame"),
        "metadata": _array(
            _strict({"key": _string("Key"), "value": _string("Value")}, "A key and its value", "foxglove.KeyValuePair"),
            "Additional user-provided metadata associated with the entity",
        ),
        "arrows": _array(
            _fg_primitive(
                "foxglove.ArrowPrimitive",
                "A primitive representing an arrow",
                {
                    "shaft_length": _number("Length of the arrow shaft"),
                    "shaft_diameter": _number("Diameter of the arrow shaft"),
                    "head_length": _number("Length of the arrow head"),
                    "head_diameter": _number("Diameter of the arrow head"),
                    "color": _fg_color("Color of the arrow"),
                },
            ),
            "Arrow primitives",
        ),
        "cubes": _array(
            _fg_primitive(
                "foxglove.CubePrimitive",
                "A primitive representing a cube or rectangular prism",
                {"size": _fg_vector3("Size of the cube along each axis"), "color": _fg_color("Color of the cube")},
            ),
            "Cube primitives",
        ),
        "spheres": _array(
            _fg_primitive(
                "foxglove.SpherePrimitive",
                "A primitive representing a sphere or ellipsoid",
                {"size": _fg_vector3("Size (diameter) along each axis"), "color": _fg_color("Color of the sphere")},
            ),
            "Sphere primitives",
        ),
        "cylinders": _array(
            _fg_primitive(
                "foxglove.CylinderPrimitive",
                "A primitive representing a cylinder, elliptic cylinder, or truncated cone",
                {
                    "size": _fg_vector3("Size of the cylinder's bounding box"),
                    "bottom_scale": _number("0-1, ratio of the bottom face diameter to the bounding box"),
                    "top_scale": _number("0-1, ratio of the top face diameter to the bounding box"),
                    "color": _fg_color("Color of the cylinder"),
                },
            ),
            "Cylinder primitives",
        ),
        "lines": _array(
            _fg_primitive(
                "foxglove.LinePrimitive",
                "A primitive representing a series of points connected by lines",
                {
                    "type": _enumeration(
                        "foxglove.LineType",
                        "Drawing primitive to use for lines",
                        [
                            ("LINE_STRIP", "Connected line segments: 0-1, 1-2, ..., (n-1)-n"),
                            ("LINE_LOOP", "Closed polygon: 0-1, 1-2, ..., (n-1)-n, n-0"),
                            ("LINE_LIST", "Individual line segments: 0-1, 2-3, 4-5, ..."),
                        ],
                    ),
                    "thickness": _number("Line thickness"),
                    "scale_invariant": _boolean("Whether `thickness` is in screen pixels (true) or world units"),
                    "points": _array(_fg_point3("A point in 3D space"), "Points along the line"),
                    "color": _fg_color("Solid color for the whole line; ignored if `colors` is non-empty"),
                    "colors": _array(_fg_color("A color in RGBA format"), "Per-point colors"),
                    "indices": _fg_indices(),
                },
            ),
            "Line primitives",
        ),
        "triangles": _array(
            _fg_primitive(
                "foxglove.TriangleListPrimitive",
                "A primitive representing a set of triangles or a surface tiled by triangles",
                {
                    "points": _array(_fg_point3("A point in 3D space"), "Vertices, as triples"),
                    "color": _fg_color("Solid color for the whole shape; ignored if `colors` is non-empty"),
                    "colors": _array(_fg_color("A color in RGBA format"), "Per-vertex colors"),
                    "indices": _fg_indices(),
                },
            ),
            "Triangle list primitives",
        ),
        "texts": _array(
            _fg_primitive(
                "foxglove.TextPrimitive",
                "A primitive representing a text label",
                {
                    "billboard": _boolean("Whether the text always faces the camera"),
                    "font_size": _number("Font size (height of one line of text)"),
                    "scale_invariant": _boolean("Whether `font_size` is in screen pixels (true) or world units"),
                    "color": _fg_color("Color of the text"),
                    "text": _string("Text"),
                },
            ),
            "Text primitives",
        ),
        "models": _array(
            _fg_primitive(
                "foxglove.ModelPrimitive",
                "A primitive representing a 3D model file loaded from an external URL or embedded data",
                {
                    "scale": _fg_vector3("Scale factor to apply to the model along each axis"),
                    "color": _fg_color("Solid color for the whole model if `override_color` is true"),
                    "override_color": _boolean("Whether to use `color` instead of the model's materials"),
                    "url": _string("URL pointing to model file"),
                    "media_type": _string("Media type of embedded model (e.g. `model/gltf-binary`)"),
                    "data": {"type": "string", "contentEncoding": "base64", "description": "Embedded model"},
                },
            ),
            "Model primitives",
        ),
    },
    "A visual element in a 3D scene",
    "foxglove.SceneEntity",
)

SCENE_UPDATE: JsonSchema = _strict(
    {
        "deletions": _array(
            _strict(
                {
                    "timestamp": _fg_time("Only matching entities earlier than this timestamp are deleted"),
                    "type": _enumeration(
                        "foxglove.SceneEntityDeletionType",
                        "Type of deletion action to perform",
                        [
                            ("MATCHING_ID", "Delete the existing entity on the same topic that has the provided `id`"),
                            ("ALL", "Delete all existing entities on the same topic"),
                        ],
                    ),
                    "id": _string("Identifier which must match if `type` is `MATCHING_ID`"),
                },
                "Command to remove previously published entities",
                "foxglove.SceneEntityDeletion",
            ),
            "Scene entities to delete",
        ),
        "entities": _array(_SCENE_ENTITY, "Scene entities to add or replace"),
    },
    "An update to the entities displayed in a 3D scene",
    "foxglove.SceneUpdate",
)

# The project's own schemas.


def _vec3(description: str) -> JsonSchema:
    return _strict({k: _number(k) for k in "xyz"}, description)


def _quat(description: str) -> JsonSchema:
    return _strict({k: _number(k) for k in "wxyz"}, description + " (unit quaternion, w first)")


def _mat3(description: str) -> JsonSchema:
    return _array({"type": "number"}, description + " (row-major)", minItems=9, maxItems=9)


def _euler(description: str) -> JsonSchema:
    return _strict({k: _number(f"{k}, rad") for k in ("roll", "pitch", "yaw")}, description + " (ZYX Euler angles)")


_T_VEHICLE = _number("Vehicle time of the control step, s (autopilot boot time)")

MAVLINK_DATAGRAM: JsonSchema = _strict(
    {
        "data": {
            "type": "string",
            "contentEncoding": "base64",
            "description": "The datagram's exact bytes: one or more MAVLink frames",
        },
        "frames": _array(
            _strict(
                {
                    "msgid": _integer("Message id"),
                    "name": _string("Message name in common.xml, or UNKNOWN_<id>"),
                    "sysid": _integer("Sender system id"),
                    "compid": _integer("Sender component id"),
                    "seq": _integer("Packet sequence number"),
                },
                "Header of one frame in the datagram",
            ),
            "Headers of the complete frames in `data`, in order",
        ),
    },
    "One UDP datagram as it crossed the socket; the message's log time is its receive or send time",
    "offboard.MavlinkDatagram",
)

VEHICLE_STATE: JsonSchema = _strict(
    {
        "t": _number("Vehicle time, s (autopilot boot time)"),
        "x": _vec3("Position, NED, m"),
        "v": _vec3("Velocity, NED, m/s"),
        "q": _quat("Attitude, body FRD -> NED"),
        "R": _mat3("Attitude matrix, body FRD -> NED"),
        "Omega": _vec3("Body angular velocity, FRD, rad/s"),
        "euler": _euler("Attitude"),
    },
    "The vehicle state the controller saw",
    "offboard.VehicleState",
)

TRAJECTORY_REFERENCE: JsonSchema = _strict(
    {
        "t": _T_VEHICLE,
        "segment": _string("Plan segment"),
        "x": _vec3("Desired position x_d, NED, m"),
        "v": _vec3("x_d', m/s"),
        "a": _vec3("x_d'', m/s^2"),
        "j": _vec3("x_d''', m/s^3"),
        "s": _vec3("x_d'''', m/s^4"),
        "b1": _vec3("Desired heading direction b1d"),
        "b1_dot": _vec3("b1d'"),
        "b1_ddot": _vec3("b1d''"),
    },
    "The translation reference of one control step",
    "offboard.TrajectoryReference",
)

ATTITUDE_REFERENCE: JsonSchema = _strict(
    {
        "t": _T_VEHICLE,
        "segment": _string("Plan segment"),
        "R": _mat3("Desired attitude R_d, body FRD -> NED"),
        "q": _quat("Desired attitude"),
        "euler": _euler("Desired attitude"),
        "Omega": _vec3("Desired body angular velocity, rad/s"),
        "dOmega": _vec3("Desired body angular acceleration, rad/s^2"),
    },
    "The attitude reference of one control step",
    "offboard.AttitudeReference",
)

CONTROL_OUTPUT: JsonSchema = _strict(
    {
        "t": _T_VEHICLE,
        "f": _number("Total thrust f, N"),
        "M": _vec3("Moment M, body FRD, N m"),
        "R_c": _mat3("Computed attitude R_c, body FRD -> NED"),
        "q_c": _quat("Computed attitude"),
        "euler_c": _euler("Computed attitude"),
        "Omega_c": _vec3("Computed body angular velocity, rad/s"),
        "dOmega_c": _vec3("Computed body angular acceleration, rad/s^2"),
        "e_x": _vec3("Position error, m"),
        "e_v": _vec3("Velocity error, m/s"),
        "e_R": _vec3("Attitude error"),
        "e_Omega": _vec3("Angular velocity error, rad/s"),
        "Psi": _number("Attitude error function Psi"),
    },
    "What the geometric controller computed in one control step",
    "offboard.ControlOutput",
)

SETPOINT_SENT: JsonSchema = _strict(
    {
        "t": _T_VEHICLE,
        "type_mask": _integer("SET_ATTITUDE_TARGET type_mask"),
        "q": _quat("Attitude setpoint, body FRD -> NED"),
        "body_rates": _vec3("Body rate setpoint, FRD, rad/s"),
        "thrust": _number("Normalised thrust, 0..1"),
        "latency_s": _number("Receive of the telemetry sample -> send of this setpoint, s (host clock)"),
    },
    "The SET_ATTITUDE_TARGET sent in one control step",
    "offboard.AttitudeSetpoint",
)

HOVER_THRUST_ESTIMATE: JsonSchema = _strict(
    {
        "t": _T_VEHICLE,
        "hover_thrust": _number("Estimated hover thrust: the relative collective (F / F_max) that holds the vehicle"),
        "variance": _number("Variance of the estimate"),
        "valid": _boolean("PX4's validity test: variance below 0.001"),
        "in_air": _boolean("Airborne (more than 0.1 m above the take-off point): the filter takes measurements"),
        "accel_z": _number("Low-passed vertical acceleration fed to the filter, NED, m/s^2 (0 at hover, drag removed)"),
        "thrust_z": _number("Low-passed vertical relative thrust fed to the filter (collective times R33)"),
        "innovation": _number("Innovation of the last measurement (fused or gated out), m/s^2"),
        "innovation_variance": _number("Its variance, (m/s^2)^2"),
        "test_ratio": _number("Innovation test ratio (fused below 1)"),
        "accel_noise_var": _number("Adaptive acceleration noise variance, (m/s^2)^2"),
    },
    "The hover-thrust estimator (PX4's mc_hover_thrust_estimator) after one control step",
    "offboard.HoverThrustEstimate",
)

EVENT: JsonSchema = _strict(
    {
        "t": _number("Vehicle time of the latest state when the event happened, s"),
        "kind": _string("Event kind (segment_start, plan_completed, failsafe, mode, statustext, ...)"),
        "text": _string("Human-readable text"),
        "fields": _object({}, "Kind-specific values (see docs/logs.md)", additionalProperties=True),
    },
    "A flight event: segment switch, mode change, arming, failsafe, STATUSTEXT",
    "offboard.Event",
)


@dataclass(frozen=True, slots=True)
class ChannelSpec:
    topic: str
    schema: JsonSchema

    @property
    def schema_name(self) -> str:
        return self.schema["title"]


CHANNELS: tuple[ChannelSpec, ...] = (
    ChannelSpec(MAVLINK_IN, MAVLINK_DATAGRAM),
    ChannelSpec(MAVLINK_OUT, MAVLINK_DATAGRAM),
    ChannelSpec(STATE, VEHICLE_STATE),
    ChannelSpec(VEHICLE_POSE, POSE_IN_FRAME),
    ChannelSpec(TF, FRAME_TRANSFORM),
    ChannelSpec(TF_STATIC, FRAME_TRANSFORM),
    ChannelSpec(REFERENCE_TRAJECTORY, TRAJECTORY_REFERENCE),
    ChannelSpec(REFERENCE_ATTITUDE, ATTITUDE_REFERENCE),
    ChannelSpec(REFERENCE_POSE, POSE_IN_FRAME),
    ChannelSpec(PLAN_PATH, SCENE_UPDATE),
    ChannelSpec(CONTROL, CONTROL_OUTPUT),
    ChannelSpec(SETPOINT, SETPOINT_SENT),
    ChannelSpec(HOVER_THRUST, HOVER_THRUST_ESTIMATE),
    ChannelSpec(EVENTS, EVENT),
    ChannelSpec(LOG, LOG_MESSAGE),
)
SCHEMA_ENCODING = "jsonschema"
MESSAGE_ENCODING = "json"


# --- encoding --------------------------------------------------------------------------------------------------------

_XYZ = '{"x":%s,"y":%s,"z":%s}'
_XYZW = '{"x":%s,"y":%s,"z":%s,"w":%s}'
_WXYZ = '{"w":%s,"x":%s,"y":%s,"z":%s}'
_M9 = "[%s,%s,%s,%s,%s,%s,%s,%s,%s]"
_RPY = '{"roll":%s,"pitch":%s,"yaw":%s}'
_TIME = '{"sec":%s,"nsec":%s}'
_POSE = '{"position":' + _XYZ + ',"orientation":' + _XYZW + "}"

_STATE_JSON = (
    '{"t":%s,"x":' + _XYZ + ',"v":' + _XYZ + ',"q":' + _WXYZ + ',"R":' + _M9 + ',"Omega":' + _XYZ + ',"euler":'
    + _RPY + "}"
)  # fmt: skip
_TRAJECTORY_JSON = (
    '{"segment":%s,"t":%s,"x":' + _XYZ + ',"v":' + _XYZ + ',"a":' + _XYZ + ',"j":' + _XYZ + ',"s":' + _XYZ
    + ',"b1":' + _XYZ + ',"b1_dot":' + _XYZ + ',"b1_ddot":' + _XYZ + "}"
)  # fmt: skip
_ATTITUDE_JSON = (
    '{"segment":%s,"t":%s,"R":' + _M9 + ',"q":' + _WXYZ + ',"euler":' + _RPY + ',"Omega":' + _XYZ + ',"dOmega":'
    + _XYZ + "}"
)  # fmt: skip
_CONTROL_JSON = (
    '{"t":%s,"f":%s,"M":' + _XYZ + ',"R_c":' + _M9 + ',"q_c":' + _WXYZ + ',"euler_c":' + _RPY + ',"Omega_c":' + _XYZ
    + ',"dOmega_c":' + _XYZ + ',"e_x":' + _XYZ + ',"e_v":' + _XYZ + ',"e_R":' + _XYZ + ',"e_Omega":' + _XYZ
    + ',"Psi":%s}'
)  # fmt: skip
_SETPOINT_JSON = '{"t":%s,"type_mask":%s,"q":' + _WXYZ + ',"body_rates":' + _XYZ + ',"thrust":%s,"latency_s":%s}'
_HOVER_THRUST_JSON = (
    '{"t":%s,"hover_thrust":%s,"variance":%s,"valid":%s,"in_air":%s,"accel_z":%s,"thrust_z":%s,"innovation":%s,'
    '"innovation_variance":%s,"test_ratio":%s,"accel_noise_var":%s}'
)
_BOOL = {False: "false", True: "true"}
_TRANSFORM_JSON = (
    '{"timestamp":' + _TIME + ',"parent_frame_id":%s,"child_frame_id":%s,"translation":' + _XYZ + ',"rotation":'
    + _XYZW + "}"
)  # fmt: skip
_POSE_JSON = '{"timestamp":' + _TIME + ',"frame_id":%s,"pose":' + _POSE + "}"
_FRAME_JSON = '{"msgid":%d,"name":"%s","sysid":%d,"compid":%d,"seq":%d}'

_NED_JSON = json.dumps(NED_FRAME)


def _finite(values: tuple) -> tuple:
    """``values`` with every non-finite number as ``null`` (the sum is finite only if every term is, so the common
    case costs one pass in C)."""
    if math.isfinite(sum(values)):
        return values
    return tuple(v if math.isfinite(v) else "null" for v in values)


def _stamp(t_ns: int) -> tuple[int, int]:
    return divmod(t_ns, 1_000_000_000)


def _quat_of(R: Mat3) -> Quat:
    """``rot_to_quat``, but a degenerate matrix (a controller gone wrong is worth logging) gives NaNs, not an error."""
    try:
        return rot_to_quat(R)
    except ZeroDivisionError:
        return (math.nan, math.nan, math.nan, math.nan)


def euler_zyx(R: Mat3) -> Vec3:
    """Roll, pitch, yaw (ZYX Tait-Bryan angles, rad) of ``R`` (body FRD -> NED): the angles a pilot reads."""
    s = R[2][0]
    # Clamp rounding past +-1 without turning NaN into a number (comparisons with NaN are false).
    s = 1.0 if s > 1.0 else -1.0 if s < -1.0 else s
    return (math.atan2(R[2][1], R[2][2]), -math.asin(s), math.atan2(R[1][0], R[0][0]))


def _wxyz_to_xyzw(q: Quat) -> tuple[float, float, float, float]:
    return (q[1], q[2], q[3], q[0])


def encode_state(s: RigidBodyState, q: Quat) -> bytes:
    """``/vehicle/state``; ``q`` is ``s.R`` as a quaternion (the caller computes it once for three channels)."""
    R = s.R
    return (_STATE_JSON % _finite((s.t, *s.x, *s.v, *q, *R[0], *R[1], *R[2], *s.Omega, *euler_zyx(R)))).encode()


def encode_frame_transform(t_ns: int, parent: str, child: str, translation: Vec3, q: Quat) -> bytes:
    """foxglove.FrameTransform: ``q`` (w, x, y, z) is the child frame's orientation in the parent frame."""
    sec, nsec = _stamp(t_ns)
    numbers = _finite((*translation, *_wxyz_to_xyzw(q)))
    return (_TRANSFORM_JSON % (sec, nsec, json.dumps(parent), json.dumps(child), *numbers)).encode()


def encode_pose_in_frame(t_ns: int, position: Vec3, q: Quat) -> bytes:
    """foxglove.PoseInFrame in the ``ned`` frame."""
    sec, nsec = _stamp(t_ns)
    return (_POSE_JSON % (sec, nsec, _NED_JSON, *_finite((*position, *_wxyz_to_xyzw(q))))).encode()


def heading_quat(b1: Vec3) -> Quat:
    """The yaw-only attitude whose forward axis points along the horizontal projection of ``b1``."""
    yaw = math.atan2(b1[1], b1[0])
    return (math.cos(0.5 * yaw), 0.0, 0.0, math.sin(0.5 * yaw))


def encode_trajectory_reference(t: float, segment: str, p: TrajectoryPoint) -> bytes:
    numbers = _finite((t, *p.x, *p.v, *p.a, *p.j, *p.s, *p.b1, *p.b1_dot, *p.b1_ddot))
    return (_TRAJECTORY_JSON % (json.dumps(segment), *numbers)).encode()


def encode_attitude_reference(t: float, segment: str, p: AttitudePoint) -> bytes:
    R = p.R
    numbers = _finite((t, *R[0], *R[1], *R[2], *_quat_of(R), *euler_zyx(R), *p.Omega, *p.dOmega))
    return (_ATTITUDE_JSON % (json.dumps(segment), *numbers)).encode()


def encode_control(t: float, f: float, M: Vec3, R_c: Mat3, Omega_c: Vec3, dOmega_c: Vec3, e_x: Vec3, e_v: Vec3,
                   e_R: Vec3, e_Omega: Vec3, Psi: float) -> bytes:  # fmt: skip
    numbers = (
        t, f, *M, *R_c[0], *R_c[1], *R_c[2], *_quat_of(R_c), *euler_zyx(R_c), *Omega_c, *dOmega_c, *e_x, *e_v,
        *e_R, *e_Omega, Psi,
    )  # fmt: skip
    return (_CONTROL_JSON % _finite(numbers)).encode()


def encode_setpoint(t: float, type_mask: int, q: Quat, rates: Vec3, thrust: float, latency_s: float) -> bytes:
    return (_SETPOINT_JSON % _finite((t, int(type_mask), *q, *rates, thrust, latency_s))).encode()


def encode_hover_thrust(t: float, hover_thrust: float, variance: float, valid: bool, in_air: bool, accel_z: float,
                        thrust_z: float, innovation: float, innovation_variance: float, test_ratio: float,
                        accel_noise_var: float) -> bytes:  # fmt: skip
    a = _finite((t, hover_thrust, variance))
    b = _finite((accel_z, thrust_z, innovation, innovation_variance, test_ratio, accel_noise_var))
    return (_HOVER_THRUST_JSON % (*a, _BOOL[valid], _BOOL[in_air], *b)).encode()


def frame_headers(data: bytes) -> list[tuple[int, int, int, int]]:
    """(msgid, sysid, compid, seq) of each complete MAVLink 1 or 2 frame in a datagram, in order; stops at the
    first byte that does not start a frame or at a truncated frame."""
    headers = []
    i, n = 0, len(data)
    while i < n:
        stx = data[i]
        if stx == 0xFD and i + 10 <= n:
            header = (data[i + 7] | data[i + 8] << 8 | data[i + 9] << 16, data[i + 5], data[i + 6], data[i + 4])
            size = 12 + data[i + 1] + (13 if data[i + 2] & 0x01 else 0)  # signed frames carry a 13-byte signature
        elif stx == 0xFE and i + 6 <= n:
            header = (data[i + 5], data[i + 3], data[i + 4], data[i + 2])
            size = 8 + data[i + 1]
        else:
            break
        if i + size > n:
            break
        headers.append(header)
        i += size
    return headers


def _message_name(msgid: int) -> str:
    cls = mavlink_map.get(msgid)
    return cls.msgname if cls is not None else f"UNKNOWN_{msgid}"


def encode_datagram(data: bytes) -> bytes:
    frames = ",".join(
        _FRAME_JSON % (msgid, _message_name(msgid), sysid, compid, seq)
        for msgid, sysid, compid, seq in frame_headers(data)
    )
    return f'{{"data":"{base64.b64encode(data).decode("ascii")}","frames":[{frames}]}}'.encode()


def _json_value(value: object) -> object:
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, enum.Enum):
        return value.value
    if isinstance(value, (tuple, list)):
        return [_json_value(v) for v in value]
    return value


def encode_event(t: float, kind: str, text: str, fields: Mapping[str, object]) -> bytes:
    """``/events``; raises TypeError for a field value JSON cannot hold (so the caller learns at once)."""
    values = {k: _json_value(v) for k, v in fields.items()}
    body = {"t": _json_value(t), "kind": str(kind), "text": text, "fields": values}
    return json.dumps(body, allow_nan=False, separators=(",", ":")).encode()


def encode_log(t_ns: int, level: int, message: str) -> bytes:
    """foxglove.Log, so the Log panel lists the events."""
    sec, nsec = _stamp(t_ns)
    body = {
        "timestamp": {"sec": sec, "nsec": nsec},
        "level": level,
        "message": message,
        "name": "offboard",
        "file": "",
        "line": 0,
    }
    return json.dumps(body, separators=(",", ":")).encode()


_PATH_COLOR = {"r": 0.1, "g": 0.8, "b": 0.3, "a": 1.0}
_IDENTITY_POSE = {"position": {"x": 0.0, "y": 0.0, "z": 0.0}, "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}}


def encode_paths(t_ns: int, paths: Mapping[str, Sequence[Vec3]]) -> bytes:
    """foxglove.SceneUpdate with one line-strip entity per planned segment path (NED points), id = segment name."""
    sec, nsec = _stamp(t_ns)
    entities = [
        {
            "timestamp": {"sec": sec, "nsec": nsec},
            "frame_id": NED_FRAME,
            "id": name,
            "lifetime": {"sec": 0, "nsec": 0},
            "frame_locked": False,
            "metadata": [],
            "arrows": [],
            "cubes": [],
            "spheres": [],
            "cylinders": [],
            "lines": [
                {
                    "type": 0,
                    "pose": _IDENTITY_POSE,
                    "thickness": 2.0,
                    "scale_invariant": True,
                    "points": [{"x": float(p[0]), "y": float(p[1]), "z": float(p[2])} for p in points],
                    "color": _PATH_COLOR,
                    "colors": [],
                    "indices": [],
                }
            ],
            "triangles": [],
            "texts": [],
            "models": [],
        }
        for name, points in paths.items()
    ]
    return json.dumps({"deletions": [], "entities": entities}, allow_nan=False, separators=(",", ":")).encode()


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
    """The controller's output (the fields of ``offboard.control.lee.ControlOutput``) at vehicle time ``t``."""

    log_time_ns: int
    t: float
    f: float
    M: Vec3
    R_c: Mat3
    Omega_c: Vec3
    dOmega_c: Vec3
    e_x: Vec3
    e_v: Vec3
    e_R: Vec3
    e_Omega: Vec3
    Psi: float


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

_NAN = math.nan


def _n(x: float | None) -> float:
    return _NAN if x is None else x


def _v(d: dict) -> Vec3:
    x, y, z = d["x"], d["y"], d["z"]
    if x is None or y is None or z is None:
        return (_n(x), _n(y), _n(z))
    return (x, y, z)


def _q(d: dict) -> Quat:
    return (_n(d["w"]), _n(d["x"]), _n(d["y"]), _n(d["z"]))


def _m(a: list) -> Mat3:
    if None in a:
        a = [_n(x) for x in a]
    return ((a[0], a[1], a[2]), (a[3], a[4], a[5]), (a[6], a[7], a[8]))


def _decode_datagram(direction: str) -> Callable[[int, dict], MavlinkRecord]:
    def decode(t_ns: int, d: dict) -> MavlinkRecord:
        return MavlinkRecord(t_ns, direction, base64.b64decode(d["data"]))

    return decode


def _decode_state(t_ns: int, d: dict) -> StateRecord:
    return StateRecord(t_ns, RigidBodyState(_n(d["t"]), _v(d["x"]), _v(d["v"]), _m(d["R"]), _v(d["Omega"])))


def _decode_trajectory(t_ns: int, d: dict) -> ReferenceRecord:
    point = TrajectoryPoint(
        _v(d["x"]), _v(d["v"]), _v(d["a"]), _v(d["j"]), _v(d["s"]), _v(d["b1"]), _v(d["b1_dot"]), _v(d["b1_ddot"])
    )
    return ReferenceRecord(t_ns, _n(d["t"]), d["segment"], point)


def _decode_attitude(t_ns: int, d: dict) -> ReferenceRecord:
    return ReferenceRecord(t_ns, _n(d["t"]), d["segment"], AttitudePoint(_m(d["R"]), _v(d["Omega"]), _v(d["dOmega"])))


def _decode_control(t_ns: int, d: dict) -> ControlRecord:
    return ControlRecord(
        t_ns,
        _n(d["t"]),
        _n(d["f"]),
        _v(d["M"]),
        _m(d["R_c"]),
        _v(d["Omega_c"]),
        _v(d["dOmega_c"]),
        _v(d["e_x"]),
        _v(d["e_v"]),
        _v(d["e_R"]),
        _v(d["e_Omega"]),
        _n(d["Psi"]),
    )


def _decode_setpoint(t_ns: int, d: dict) -> SetpointRecord:
    return SetpointRecord(
        t_ns, _n(d["t"]), d["type_mask"], _q(d["q"]), _v(d["body_rates"]), _n(d["thrust"]), _n(d["latency_s"])
    )


def _decode_hover_thrust(t_ns: int, d: dict) -> HoverThrustRecord:
    return HoverThrustRecord(
        t_ns,
        _n(d["t"]),
        _n(d["hover_thrust"]),
        _n(d["variance"]),
        d["valid"],
        d["in_air"],
        _n(d["accel_z"]),
        _n(d["thrust_z"]),
        _n(d["innovation"]),
        _n(d["innovation_variance"]),
        _n(d["test_ratio"]),
        _n(d["accel_noise_var"]),
    )


def _decode_event(t_ns: int, d: dict) -> EventRecord:
    return EventRecord(t_ns, _n(d["t"]), d["kind"], d["text"], d["fields"])


DECODERS: Mapping[str, Callable[[int, dict], Record]] = {
    MAVLINK_IN: _decode_datagram("in"),
    MAVLINK_OUT: _decode_datagram("out"),
    STATE: _decode_state,
    REFERENCE_TRAJECTORY: _decode_trajectory,
    REFERENCE_ATTITUDE: _decode_attitude,
    CONTROL: _decode_control,
    SETPOINT: _decode_setpoint,
    HOVER_THRUST: _decode_hover_thrust,
    EVENTS: _decode_event,
}
"""Typed decoders (log time, decoded JSON) -> record, for the channels that carry the flight's own data; the
Foxglove channels are views of these and read back as plain JSON."""
