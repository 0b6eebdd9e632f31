"""The app's failsafes end to end: lost telemetry, Ctrl-C, and a plan refused before anything flies.

The app, the simulator and (for lost telemetry) a cutting proxy are separate parts talking real MAVLink over
loopback UDP; what the app did is read back from the exact bytes in its MCAP log.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading

from flight_helpers import (
    FLIGHT_TIMEOUT_S,
    PLANS,
    UdpProxy,
    fly,
    free_port,
    hold_commands,
    offboard_command,
    sent_messages,
    stop_process,
)
from pymavlink.dialects.v20 import common as mavlink

from offboard.log.reader import open_log

TELEMETRY_IDS = {mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED}


class TelemetryCutter(UdpProxy):
    """Once ``cut_after`` SET_ATTITUDE_TARGETs have gone up, stops passing attitude and position telemetry down
    (heartbeats, acks and everything else still pass)."""

    def __init__(self, app_port: int, cut_after: int) -> None:
        super().__init__(app_port)
        self.cut_after = cut_after
        self.setpoints = 0
        self.setpoints_after_cut = 0
        self.hold_after_cut = 0
        self.cut = threading.Event()

    def down(self, data: bytes) -> bytes:
        if not self.cut.is_set():
            return data
        messages = self.down_parser.parse_buffer(data) or []
        return b"".join(m.get_msgbuf() for m in messages if m.get_msgId() not in TELEMETRY_IDS)

    def up(self, data: bytes) -> None:
        for m in self.up_parser.parse_buffer(data) or []:
            if m.get_type() == "SET_ATTITUDE_TARGET":
                self.setpoints += 1
                if self.cut.is_set():
                    self.setpoints_after_cut += 1
                elif self.setpoints >= self.cut_after:
                    self.cut.set()
            elif self.cut.is_set() and hold_commands([m]):
                self.hold_after_cut += 1


def test_lost_telemetry_stops_setpoints_and_commands_hold(tmp_path, started):
    app_port = free_port()
    cutter = TelemetryCutter(app_port, cut_after=2000)  # about 8 s of vehicle time: hovering after takeoff
    cutter.start()
    args = ["--port", str(cutter.vehicle_port), "--local-port", "0", "--speed", "max"]
    stub = started(
        subprocess.Popen([sys.executable, "-m", "sitl_stub", *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    )
    try:
        log, summary = tmp_path / "f.mcap", tmp_path / "s.json"
        cmd = offboard_command("fly", str(PLANS / "hover.toml"), "--connect", f"udpin://127.0.0.1:{app_port}")
        # subprocess.run kills the app itself if it times out or the test is interrupted
        out = subprocess.run(
            [*cmd, "--log", str(log), "--summary", str(summary)],
            capture_output=True,
            text=True,
            timeout=FLIGHT_TIMEOUT_S,
        )
    finally:
        stop_process(stub)  # SIGTERM, SIGKILL if it lingers; `started` does it again should this raise
        cutter.stop.set()
        cutter.join(5)
    assert cutter.cut.is_set(), out.stderr
    assert out.returncode == 1, out.stderr
    # Setpoints stop with the telemetry: at most the ones already on their way when the cut happened.
    assert cutter.setpoints_after_cut <= 2
    assert cutter.hold_after_cut >= 1
    s = json.loads(summary.read_text())
    assert s["completed"] is False
    assert [f["reason"] for f in s["failsafes"]] == ["stale telemetry: no attitude and position sample for 0.5 s"]
    assert open_log(log).complete


def test_ctrl_c_mid_flight_holds_and_leaves_a_readable_log(tmp_path, started):
    log = tmp_path / "f.mcap"
    proc = started(
        subprocess.Popen(
            offboard_command("fly", str(PLANS / "hover.toml"), "--speed", "max", "--log", str(log)),
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            cwd=tmp_path,
            env={**os.environ, "PYTHONUNBUFFERED": "1"},
        )
    )
    assert proc.stderr is not None
    for line in proc.stderr:
        if "segment 2/3 'hold'" in line:
            proc.send_signal(signal.SIGINT)
            break
    stdout, stderr = proc.communicate(timeout=FLIGHT_TIMEOUT_S)
    assert proc.returncode == 1, stderr
    assert "Traceback" not in stderr
    assert "NOT completed: interrupted by the user" in stdout
    flight = open_log(log)
    assert flight.complete
    assert len(hold_commands(sent_messages(log))) >= 1


def test_plan_leaving_the_geofence_is_refused_before_flight(tmp_path):
    plan = tmp_path / "fenced.toml"
    plan.write_text(
        'name = "fenced"\n[limits]\ngeofence = { radius = 2.0 }\n'
        '[[segment]]\nmode = "takeoff"\naltitude = 1.5\n'
        '[[segment]]\nmode = "position"\ntrajectory = "line"\nto = [5.0, 0.0, -1.5]\n'
        '[[segment]]\nmode = "land"\n'
    )
    flown = fly(tmp_path, plan, "--speed", "max")
    assert flown.returncode == 2
    lines = flown.stderr.strip().splitlines()
    assert len(lines) == 1 and "geofence" in lines[0] and "fenced.toml" in lines[0], flown.stderr
    assert not flown.log.exists()
