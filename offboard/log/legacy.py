"""Reading logs of the earlier all-JSON format (offboard before the binary channels): every channel JSON with a
JSON Schema titled ``offboard.<Name>``, MAVLink datagrams base64 inside JSON, a non-finite number as ``null``.
Their records come back as the same typed records as today's logs."""

from __future__ import annotations

import base64
import json
import math
from collections.abc import Callable

from offboard.control.lee import ControlOutput
from offboard.geometry import Mat3, Quat, Vec3
from offboard.log.schema import (
    ControlRecord,
    HoverThrustRecord,
    MavlinkRecord,
    Record,
    ReferenceRecord,
    SetpointRecord,
    StateRecord,
)
from offboard.reference import AttitudePoint, TrajectoryPoint
from offboard.state import RigidBodyState

_NAN = math.nan


def _n(x: float | None) -> float:
    return _NAN if x is None else x


def _v(d: dict) -> Vec3:
    return (_n(d["x"]), _n(d["y"]), _n(d["z"]))


def _q(d: dict) -> Quat:
    return (_n(d["w"]), _n(d["x"]), _n(d["y"]), _n(d["z"]))


def _m(a: list) -> Mat3:
    a = [_n(x) for x in a]
    return ((a[0], a[1], a[2]), (a[3], a[4], a[5]), (a[6], a[7], a[8]))


def _datagram(direction: str) -> Callable[[int, dict], MavlinkRecord]:
    return lambda t_ns, d: MavlinkRecord(t_ns, direction, base64.b64decode(d["data"]))


def _state(t_ns: int, d: dict) -> StateRecord:
    return StateRecord(t_ns, RigidBodyState(_n(d["t"]), _v(d["x"]), _v(d["v"]), _m(d["R"]), _v(d["Omega"])))


def _trajectory(t_ns: int, d: dict) -> ReferenceRecord:
    point = TrajectoryPoint(*(_v(d[k]) for k in ("x", "v", "a", "j", "s", "b1", "b1_dot", "b1_ddot")))
    return ReferenceRecord(t_ns, _n(d["t"]), d["segment"], point)


def _attitude(t_ns: int, d: dict) -> ReferenceRecord:
    return ReferenceRecord(t_ns, _n(d["t"]), d["segment"], AttitudePoint(_m(d["R"]), _v(d["Omega"]), _v(d["dOmega"])))


def _control(t_ns: int, d: dict) -> ControlRecord:
    vectors = (_v(d[k]) for k in ("Omega_c", "dOmega_c", "e_x", "e_v", "e_R", "e_Omega"))
    return ControlRecord(t_ns, _n(d["t"]), ControlOutput(_n(d["f"]), _v(d["M"]), _m(d["R_c"]), *vectors, _n(d["Psi"])))


def _setpoint(t_ns: int, d: dict) -> SetpointRecord:
    return SetpointRecord(
        t_ns, _n(d["t"]), d["type_mask"], _q(d["q"]), _v(d["body_rates"]), _n(d["thrust"]), _n(d["latency_s"])
    )


def _hover_thrust(t_ns: int, d: dict) -> HoverThrustRecord:
    numbers = ("accel_z", "thrust_z", "innovation", "innovation_variance", "test_ratio", "accel_noise_var")
    head = (_n(d["t"]), _n(d["hover_thrust"]), _n(d["variance"]), d["valid"], d["in_air"])
    return HoverThrustRecord(t_ns, *head, *(_n(d[k]) for k in numbers))


_BY_SCHEMA: dict[str, Callable[[int, dict], Record]] = {
    "offboard.VehicleState": _state,
    "offboard.TrajectoryReference": _trajectory,
    "offboard.AttitudeReference": _attitude,
    "offboard.ControlOutput": _control,
    "offboard.AttitudeSetpoint": _setpoint,
    "offboard.HoverThrustEstimate": _hover_thrust,
}


def decoder(topic: str, schema_name: str, message_encoding: str) -> Callable[[int, bytes], Record] | None:
    """The typed-record decoder of a channel of the JSON format, or None if it is not one."""
    if message_encoding != "json":
        return None
    if schema_name == "offboard.MavlinkDatagram":
        read = _datagram("in" if topic.endswith("/in") else "out")
    elif (found := _BY_SCHEMA.get(schema_name)) is not None:
        read = found
    else:
        return None
    return lambda t_ns, data: read(t_ns, json.loads(data))


__all__ = ["decoder"]
