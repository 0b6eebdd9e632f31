"""The ground truth a flight log holds in its MAVLink datagrams: HIL_STATE_QUATERNION, which PX4 SITL sends on
request from its simulator's truth (its GROUND_TRUTH stream; ``sitl_stub`` does the same), carried into the
estimator's local frame through the EKF origin the autopilot gave in GPS_GLOBAL_ORIGIN.

The app asks for both (the stream with the telemetry, the origin once the estimate has settled) and the recorder
keeps every datagram, so the truth needs no channel of its own: :class:`TruthDatagrams` finds it in ``/mavlink/in``.
A real vehicle has no truth and sends neither; the log then has none and the summary no truth keys.

Frames: north and east are PX4's azimuthal equidistant projection of the truth's latitude and longitude about the
EKF origin; down is the origin's altitude minus the truth's (``offboard log merge`` does the same with the ULog's
origins), so the error against truth includes the estimator's own error, the height of its origin included.
HIL_STATE_QUATERNION carries no time (PX4 v1.15 leaves time_usec 0): a sample that came in one datagram with the
vehicle's ATTITUDE_QUATERNION or LOCAL_POSITION_NED (the stub sends each tick so) takes their time, so its error
is the same on any machine; any other takes the vehicle time of the states the app recorded around its arrival,
interpolated on the log clock. Samples outside the recorded states are left out.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Iterator

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from offboard.link.framing import frame_ids
from offboard.log.schema import MavlinkRecord, Record, StateRecord
from offboard.log.ulog import TruthTrack, project

_TICK_MESSAGES = frozenset({"ATTITUDE_QUATERNION", "LOCAL_POSITION_NED"})
_TRUTH_IDS = frozenset({mavlink.MAVLINK_MSG_ID_HIL_STATE_QUATERNION, mavlink.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN})


def _parse(data: bytes, parser: mavlink.MAVLink) -> list[mavlink.MAVLink_message]:
    try:
        return parser.parse_buffer(data) or []
    except mavlink.MAVError:
        return []


def truth_track(datagrams: Iterable[tuple[int, bytes]], states: Iterable[tuple[int, float]]) -> TruthTrack | None:
    """The truth in ``datagrams`` ((log time ns, bytes), in order) on the vehicle clock of ``states`` ((log time
    ns, vehicle time s) of the recorded states); None without truth or origin. The vehicle is the system that sent
    the first GPS_GLOBAL_ORIGIN (the app asks its own autopilot alone for it), so other systems' truth on a shared
    link is left out."""
    parser = mavlink.MAVLink(None)
    parser.robust_parsing = True
    system: int | None = None
    origin: tuple[float, float, float] | None = None
    rows: list[tuple[float, ...]] = []
    for t_ns, data in datagrams:
        messages = _parse(data, parser)
        # Sent with the vehicle's own telemetry (the stub sends a tick in one datagram): the truth is at its time.
        tick_ms = next((m.time_boot_ms for m in messages if m.get_type() in _TICK_MESSAGES), math.nan)
        for msg in messages:
            kind = msg.get_type()
            if kind == "GPS_GLOBAL_ORIGIN" and system in (None, msg.get_srcSystem()):
                system = msg.get_srcSystem()
                origin = (msg.latitude * 1e-7, msg.longitude * 1e-7, msg.altitude * 1e-3)
            elif kind == "HIL_STATE_QUATERNION" and origin is not None and msg.get_srcSystem() == system:
                north, east = project(np.float64(origin[0]), np.float64(origin[1]), msg.lat * 1e-7, msg.lon * 1e-7)
                rows.append((t_ns, tick_ms * 1e-3, float(north), float(east), origin[2] - msg.alt * 1e-3))
    clock = np.asarray(list(states), float).reshape(-1, 2)
    if not rows or len(clock) < 2:
        return None
    r = np.asarray(rows, float)
    r = r[(r[:, 0] >= clock[0, 0]) & (r[:, 0] <= clock[-1, 0])]
    if not len(r):
        return None
    t = np.where(np.isnan(r[:, 1]), np.interp(r[:, 0], clock[:, 0], clock[:, 1]), r[:, 1])
    order = np.argsort(t, kind="stable")  # a jittery link delivers ticks out of order
    return TruthTrack(t[order], r[order, 2:5])


class TruthDatagrams:
    """What :func:`truth_track` needs, picked out of a stream of records as it passes (:meth:`through`): the
    received datagrams that hold truth or the EKF origin, and the states' clocks. The summary reads a log once so."""

    def __init__(self) -> None:
        self.datagrams: list[tuple[int, bytes]] = []
        self.states: list[tuple[int, float]] = []

    def through(self, records: Iterable[Record]) -> Iterator[Record]:
        """``records`` without the received datagrams, noting what the truth needs on the way."""
        for record in records:
            if isinstance(record, MavlinkRecord):
                if record.direction == "in" and not _TRUTH_IDS.isdisjoint(frame_ids(record.data)):
                    self.datagrams.append((record.log_time_ns, record.data))
                continue
            if isinstance(record, StateRecord):
                self.states.append((record.log_time_ns, record.state.t))
            yield record

    def track(self) -> TruthTrack | None:
        return truth_track(self.datagrams, self.states) if self.datagrams else None
