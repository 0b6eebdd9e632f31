"""The channels made for Foxglove's 3-D and Log panels, in Foxglove's own schemas from ``foxglove-sdk``.

``foxglove.messages`` builds and encodes them (protobuf, with the schema Foxglove publishes), so no schema is
retyped here. Foxglove's 3-D panel is z-up: the log's root frame ``world`` is ENU and a static transform
``world -> ned`` hangs the project's NED frame under it (a half-turn about (1, 1, 0)/sqrt(2)); ``ned -> body``
moves with the vehicle. Foxglove's quaternions are x-y-z-w: the functions here take the project's w-x-y-z.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

from foxglove import Schema
from foxglove import messages as fg

from offboard.geometry import Quat, Vec3

WORLD_FRAME = "world"
NED_FRAME = "ned"
BODY_FRAME = "body"
_H = math.sqrt(0.5)
NED_IN_WORLD: Quat = (0.0, _H, _H, 0.0)
"""Rotation (w, x, y, z) of the ``ned`` frame in the ENU ``world`` frame: [[0,1,0],[1,0,0],[0,0,-1]]."""

FRAME_TRANSFORM: Schema = fg.FrameTransform.get_schema()
POSE_IN_FRAME: Schema = fg.PoseInFrame.get_schema()
SCENE_UPDATE: Schema = fg.SceneUpdate.get_schema()
LOG: Schema = fg.Log.get_schema()

# foxglove.LogLevel
UNKNOWN, DEBUG, INFO, WARNING, ERROR, FATAL = range(6)
_LEVELS = (fg.LogLevel.Unknown, fg.LogLevel.Debug, fg.LogLevel.Info, fg.LogLevel.Warning, fg.LogLevel.Error,
           fg.LogLevel.Fatal)  # fmt: skip
_PATH_COLOR = fg.Color(r=0.1, g=0.8, b=0.3, a=1.0)


def _stamp(t_ns: int) -> fg.Timestamp:
    sec, nsec = divmod(t_ns, 1_000_000_000)
    return fg.Timestamp(sec=sec, nsec=nsec)


def _quaternion(q: Quat) -> fg.Quaternion:
    return fg.Quaternion(x=q[1], y=q[2], z=q[3], w=q[0])


def _vector(v: Vec3) -> fg.Vector3:
    return fg.Vector3(x=v[0], y=v[1], z=v[2])


def frame_transform(t_ns: int, parent: str, child: str, translation: Vec3, q: Quat) -> bytes:
    """foxglove.FrameTransform: ``q`` (w, x, y, z) is the child frame's orientation in the parent frame."""
    return fg.FrameTransform(
        timestamp=_stamp(t_ns),
        parent_frame_id=parent,
        child_frame_id=child,
        translation=_vector(translation),
        rotation=_quaternion(q),
    ).encode()


def pose_in_frame(t_ns: int, position: Vec3, q: Quat) -> bytes:
    """foxglove.PoseInFrame in the ``ned`` frame."""
    pose = fg.Pose(position=_vector(position), orientation=_quaternion(q))
    return fg.PoseInFrame(timestamp=_stamp(t_ns), frame_id=NED_FRAME, pose=pose).encode()


def scene_of_paths(t_ns: int, paths: Mapping[str, Sequence[Vec3]]) -> bytes:
    """foxglove.SceneUpdate with one line-strip entity per planned segment path (NED points), id = segment name."""
    stamp = _stamp(t_ns)
    origin = fg.Pose(position=fg.Vector3(x=0.0, y=0.0, z=0.0), orientation=fg.Quaternion(x=0.0, y=0.0, z=0.0, w=1.0))
    entities = [
        fg.SceneEntity(
            timestamp=stamp,
            frame_id=NED_FRAME,
            id=name,
            lifetime=fg.Duration(sec=0, nsec=0),
            frame_locked=False,
            lines=[
                fg.LinePrimitive(
                    type=fg.LinePrimitiveLineType.LineStrip,
                    pose=origin,
                    thickness=2.0,
                    scale_invariant=True,
                    points=[fg.Point3(x=float(p[0]), y=float(p[1]), z=float(p[2])) for p in points],
                    color=_PATH_COLOR,
                )
            ],
        )
        for name, points in paths.items()
    ]
    return fg.SceneUpdate(entities=entities).encode()


def log_line(t_ns: int, level: int, message: str) -> bytes:
    """foxglove.Log, so the Log panel lists the events."""
    return fg.Log(timestamp=_stamp(t_ns), level=_LEVELS[level], message=message, name="offboard").encode()


__all__ = [
    "BODY_FRAME",
    "FRAME_TRANSFORM",
    "LOG",
    "NED_FRAME",
    "NED_IN_WORLD",
    "POSE_IN_FRAME",
    "SCENE_UPDATE",
    "WORLD_FRAME",
    "frame_transform",
    "log_line",
    "pose_in_frame",
    "scene_of_paths",
]
