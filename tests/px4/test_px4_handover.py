"""A pilot takes the vehicle from the app on real PX4: QGroundControl's side of PX4's ground-station link
(18570+N), with its virtual joystick centred (MANUAL_CONTROL, which PX4 SITL's POSCTL needs: COM_RC_IN_MODE is
joystick there), commands POSCTL mid-circle. The app must stop at once, command nothing more, say so and exit 1,
and PX4 must be left flying POSCTL."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from flight_helpers import GCS_COMPONENT, GCS_SYSTEM, PLANS, after_take_over, command_mode, wait_for_line
from px4_sitl import Px4
from pymavlink.dialects.v20 import common as mavlink

TIMEOUT_S = 400
JOYSTICK_HZ = 20.0  # QGroundControl's virtual joystick rate order


class GroundStation(threading.Thread):
    """A ground station on PX4's GCS link: heartbeats at 1 Hz and centred sticks at JOYSTICK_HZ, and the last
    heartbeat PX4 sent back."""

    def __init__(self, px4: Px4) -> None:
        super().__init__(daemon=True)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(1.0 / JOYSTICK_HZ)
        self.to_px4 = ("127.0.0.1", px4.gcs_port)
        self.target = px4.system_id
        self.link = mavlink.MAVLink(None, srcSystem=GCS_SYSTEM, srcComponent=GCS_COMPONENT)
        self.stop = threading.Event()
        self.px4_main_mode: int | None = None
        self._beats = 0
        self._beat = threading.Condition()

    def main_mode_after_next_heartbeats(self, n: int = 2, timeout: float = 5.0) -> int | None:
        """PX4's main mode in the ``n``-th heartbeat from now: its 1 Hz heartbeat on this link can lag the app,
        which sees the mode change on its own link and may be gone before the next one arrives here."""
        with self._beat:
            target = self._beats + n
            self._beat.wait_for(lambda: self._beats >= target, timeout)
            return self.px4_main_mode

    def run(self) -> None:
        parser = mavlink.MAVLink(None)
        beat = 0.0
        while not self.stop.is_set():
            now = time.monotonic()
            if now - beat >= 1.0:
                beat = now
                hb = self.link.heartbeat_encode(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
                self.sock.sendto(hb.pack(self.link), self.to_px4)
            sticks = self.link.manual_control_encode(self.target, 0, 0, 500, 0, 0)  # centred, throttle mid
            self.sock.sendto(sticks.pack(self.link), self.to_px4)
            try:
                data, _ = self.sock.recvfrom(65535)
            except TimeoutError:
                continue
            for m in parser.parse_buffer(data) or []:
                if m.get_type() == "HEARTBEAT" and m.autopilot == mavlink.MAV_AUTOPILOT_PX4:
                    with self._beat:
                        self.px4_main_mode = (m.custom_mode >> 16) & 0xFF
                        self._beats += 1
                        self._beat.notify_all()


@pytest.mark.timeout(TIMEOUT_S + 60)
def test_a_ground_station_switching_px4_to_posctl_mid_circle_ends_the_flight_for_good(
    px4: Px4, tmp_path: Path, report
) -> None:
    gcs = GroundStation(px4)
    gcs.start()
    command = [sys.executable, "-m", "offboard", "fly", str(PLANS / "circle.toml"), "--connect", px4.url]
    command += ["--log", str(tmp_path / "flight.mcap"), "--summary", str(tmp_path / "summary.json")]
    app = subprocess.Popen(
        command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=tmp_path,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )  # fmt: skip
    try:
        wait_for_line(app.stderr, "'circle' (position)")
        command_mode(gcs.sock, gcs.to_px4, 3, 0, px4.system_id)
        out, err = app.communicate(timeout=TIMEOUT_S)
        mode_after = gcs.main_mode_after_next_heartbeats()
    finally:
        if app.poll() is None:
            app.kill()
            app.wait()
        gcs.stop.set()
        gcs.join()
        gcs.sock.close()
    text = out + err
    assert app.returncode == 1, text
    assert "the autopilot left OFFBOARD for POSCTL: control stays with the pilot" in text
    assert mode_after == 3  # PX4 flies POSCTL, the pilot's mode, when the app has gone
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["completed"] is False
    event, sent = after_take_over(tmp_path / "flight.mcap")
    assert event.fields["mode"] == "POSCTL"
    assert [m.get_type() for m in sent] == []
    report("take-over", f"POSCTL from the ground station obeyed; the app sent nothing after it ({event.text})")
