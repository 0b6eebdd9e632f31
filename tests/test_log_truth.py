"""The ground truth in a log's MAVLink datagrams (offboard.log.truth): HIL_STATE_QUATERNION carried into the EKF
origin's frame (GPS_GLOBAL_ORIGIN), timed by the recorded states, one system's only."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from offboard.log.truth import truth_track
from offboard.log.ulog import project

LAT, LON, ALT = 45.4671160, -73.7578370, 32.34
MS = 1_000_000  # ns


def frame(msg: mavlink.MAVLink_message, system: int = 1) -> bytes:
    return msg.pack(mavlink.MAVLink(None, srcSystem=system, srcComponent=1))


def origin(lat: float = LAT, lon: float = LON, alt: float = ALT) -> mavlink.MAVLink_message:
    return mavlink.MAVLink_gps_global_origin_message(round(lat * 1e7), round(lon * 1e7), round(alt * 1e3), 0)


def hil(lat: float, lon: float, alt: float) -> mavlink.MAVLink_message:
    return mavlink.MAVLink_hil_state_quaternion_message(
        0, [1.0, 0.0, 0.0, 0.0], 0, 0, 0, round(lat * 1e7), round(lon * 1e7), round(alt * 1e3), 0, 0, 0, 0, 0, 0, 0, 0
    )


STATES = [(k * 4 * MS, 10.0 + k * 0.004) for k in range(100)]  # log ns -> vehicle s, 250 Hz


def test_the_truth_is_projected_about_the_ekf_origin_and_timed_by_the_states():
    north_lat = LAT + 1e-5  # 1.11 m north
    datagrams = [
        (0, frame(hil(LAT, LON, ALT))),  # before any origin: no frame to put it in
        (1 * MS, frame(origin())),
        (40 * MS, frame(hil(north_lat, LON, ALT + 2.0))),  # 2 m up: down = -2
        (42 * MS, frame(hil(LAT, LON + 1e-5, ALT))),
    ]
    track = truth_track(datagrams, STATES)
    assert track is not None
    assert track.t.tolist() == pytest.approx([10.04, 10.042])  # between the states around each arrival
    north, _ = project(np.float64(LAT), np.float64(LON), north_lat, LON)
    assert track.x[0].tolist() == pytest.approx([float(north), 0.0, -2.0], abs=1e-6)
    assert 1.10 < north < 1.12
    east = math.radians(1e-5) * 6371000 * math.cos(math.radians(LAT))  # PX4's spherical earth
    assert track.x[1].tolist() == pytest.approx([0.0, east, 0.0], abs=1e-6)


def test_another_systems_truth_and_samples_outside_the_flight_are_left_out():
    datagrams = [
        (1 * MS, frame(origin())),
        (2 * MS, frame(origin(LAT + 1.0), system=2)),  # another vehicle's origin, on a shared link
        (8 * MS, frame(hil(LAT, LON, ALT), system=2)),
        (12 * MS, frame(hil(LAT, LON, ALT + 1.0))),
        (500 * MS, frame(hil(LAT, LON, ALT - 3.0))),  # after the last state
    ]
    track = truth_track(datagrams, STATES)
    assert track is not None and track.x.shape == (1, 3)
    assert track.x[0].tolist() == pytest.approx([0.0, 0.0, -1.0])


def test_no_origin_or_no_truth_is_no_track():
    assert truth_track([(4 * MS, frame(hil(LAT, LON, ALT)))], STATES) is None
    assert truth_track([(4 * MS, frame(origin()))], STATES) is None
    assert truth_track([(4 * MS, b"\xfd\x09garbage")], STATES) is None
