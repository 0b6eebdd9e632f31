"""A ground station takes the vehicle from the app on real PX4: QGroundControl's side of PX4's ground-station link
(18570+N) commands POSCTL mid-circle. The app must stop at once, command nothing more, say so and exit 1, and PX4
must be left flying POSCTL."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
from pathlib import Path

import pytest
from flight_helpers import GCS_COMPONENT, GCS_SYSTEM, PLANS, after_take_over, command_mode, wait_for_line
from px4_sitl import Px4
from pymavlink.dialects.v20 import common as mavlink

TIMEOUT_S = 400


def _heartbeats_until(gcs: socket.socket, mode_main: int) -> None:
    """Read PX4's ground-station link until its heartbeat shows main mode ``mode_main``."""
    parser = mavlink.MAVLink(None)
    while True:
        data, _ = gcs.recvfrom(65535)
        for m in parser.parse_buffer(data) or []:
            px4_heartbeat = m.get_type() == "HEARTBEAT" and m.autopilot == mavlink.MAV_AUTOPILOT_PX4
            if px4_heartbeat and (m.custom_mode >> 16) & 0xFF == mode_main:
                return


@pytest.mark.timeout(TIMEOUT_S + 60)
def test_a_ground_station_switching_px4_to_posctl_mid_circle_ends_the_flight_for_good(
    px4: Px4, tmp_path: Path, report
) -> None:
    gcs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    gcs.bind(("127.0.0.1", 0))
    gcs.settimeout(30.0)
    to_px4 = ("127.0.0.1", px4.gcs_port)
    hello = mavlink.MAVLink(None, srcSystem=GCS_SYSTEM, srcComponent=GCS_COMPONENT)
    gcs.sendto(hello.heartbeat_encode(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0).pack(hello), to_px4)
    command = [sys.executable, "-m", "offboard", "fly", str(PLANS / "circle.toml"), "--connect", px4.url]
    command += ["--armable-timeout", "150", "--log", str(tmp_path / "flight.mcap")]
    command += ["--summary", str(tmp_path / "summary.json")]
    app = subprocess.Popen(
        command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=tmp_path,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )  # fmt: skip
    try:
        wait_for_line(app.stderr, "'circle' (position)")
        command_mode(gcs, to_px4, 3, 0)
        out, err = app.communicate(timeout=TIMEOUT_S)
        _heartbeats_until(gcs, 3)  # PX4 flies POSCTL, the pilot's mode, after the app has gone
    finally:
        if app.poll() is None:
            app.kill()
            app.wait()
        gcs.close()
    text = out + err
    assert app.returncode == 1, text
    assert "the autopilot left OFFBOARD for POSCTL: control stays with the pilot" in text
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["completed"] is False
    event, sent = after_take_over(tmp_path / "flight.mcap")
    assert event.fields["mode"] == "POSCTL"
    assert [m.get_type() for m in sent] == []
    report("take-over", f"POSCTL from the ground station obeyed; the app sent nothing after it ({event.text})")
