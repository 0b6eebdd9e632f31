"""Someone else takes the vehicle mid-plan: a ground station on the simulator's ground-station link commands POSCTL,
RTL or LAND, or PX4's own failsafe switches to Hold. The app must stop its setpoints at once, never command
anything again in that flight, say who took over in one line, leave a readable log, and exit 1."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest
from flight_helpers import (
    PLANS,
    after_take_over,
    command_mode,
    free_port,
    joystick,
    offboard_command,
    stop_process,
    vehicle_address,
    wait_for_line,
)
from pymavlink.dialects.v20 import common as mavlink

from offboard.link.forward import command_source

TIMEOUT_S = 120


@pytest.fixture
def gcs() -> Iterator[socket.socket]:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    s.settimeout(10.0)
    yield s
    s.close()


def _start_stub(app_port: int, gcs_port: int, *extra: str) -> subprocess.Popen:
    command = [sys.executable, "-m", "sitl_stub", "--speed", "max", "--local-port", "0", "--port", str(app_port)]
    command += ["--gcs-port", str(gcs_port), "--gcs-local-port", "0", *extra]
    return subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _start_app(tmp_path: Path, app_port: int, plan: str) -> subprocess.Popen:
    command = offboard_command("fly", str(PLANS / plan), "--connect", f"udpin://127.0.0.1:{app_port}")
    command += ["--log", str(tmp_path / "flight.mcap"), "--summary", str(tmp_path / "summary.json")]
    return subprocess.Popen(
        command,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=tmp_path,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )


def _finish(app: subprocess.Popen, stub: subprocess.Popen, tmp_path: Path) -> tuple[int, str, dict]:
    out, err = app.communicate(timeout=TIMEOUT_S)
    summary = json.loads((tmp_path / "summary.json").read_text())
    return app.returncode, out + err, summary


@pytest.mark.parametrize(("mode", "main", "sub"), [("POSCTL", 3, 0), ("AUTO.RTL", 4, 5), ("AUTO.LAND", 4, 6)])
def test_a_ground_station_taking_the_vehicle_ends_the_flight_for_good(
    tmp_path: Path, gcs: socket.socket, mode: str, main: int, sub: int
) -> None:
    app_port = free_port()
    stub = _start_stub(app_port, gcs.getsockname()[1])
    app = _start_app(tmp_path, app_port, "circle.toml")
    try:
        vehicle = vehicle_address(gcs)
        wait_for_line(app.stderr, "'circle' (position)")
        if mode == "POSCTL":  # a manual mode: PX4 takes it only with a joystick (MANUAL_CONTROL) on the link
            joystick(gcs, vehicle)
        command_mode(gcs, vehicle, main, sub)
        code, text, summary = _finish(app, stub, tmp_path)
    finally:
        stop_process(app)
        stop_process(stub)
    assert code == 1, text
    line = f"the autopilot left OFFBOARD for {mode}: control stays with the pilot"
    assert line in text
    assert summary["completed"] is False
    event, sent = after_take_over(tmp_path / "flight.mcap")
    assert event.fields["mode"] == mode
    # Not one setpoint or command after the take-over: the heartbeat (a companion's presence) is all.
    assert [m.get_type() for m in sent] == []


def test_a_px4_failsafe_taking_the_vehicle_is_named_and_obeyed(tmp_path: Path, gcs: socket.socket) -> None:
    app_port = free_port()
    # 25 s of simulated time: the 2 s warm-up, the settle window and the circle's take-off are behind by then.
    stub = _start_stub(app_port, gcs.getsockname()[1], "--failsafe-at", "25:hold")
    app = _start_app(tmp_path, app_port, "circle.toml")
    try:
        code, text, summary = _finish(app, stub, tmp_path)
    finally:
        stop_process(app)
        stop_process(stub)
    assert code == 1, text
    assert "the autopilot left OFFBOARD for AUTO.LOITER: control stays with the pilot" in text
    event, sent = after_take_over(tmp_path / "flight.mcap")
    # PX4's "Failsafe activated" goes only to links a ground station has been heard on; the app's is not one.
    assert "Failsafe activated" not in text and event.fields["statustexts"] == []
    assert [m.get_type() for m in sent] == []
    assert summary["completed"] is False and summary["failsafes"] == []  # not the app's own failsafe


def test_a_ground_station_forwarded_through_the_app_is_named_when_it_takes_the_vehicle(
    tmp_path: Path, gcs: socket.socket
) -> None:
    """QGroundControl on the app's --forward endpoint (the vehicle's only link is the app's): its command goes to
    the autopilot through the app, and the take-over line names the system that sent it."""
    forward_port = free_port()
    command = offboard_command("fly", str(PLANS / "circle.toml"), "--speed", "max")
    command += ["--forward", f"udpin://127.0.0.1:{forward_port}", "--summary", str(tmp_path / "summary.json")]
    command += ["--log", str(tmp_path / "flight.mcap")]
    app = subprocess.Popen(
        command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=tmp_path,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )  # fmt: skip
    to_app = ("127.0.0.1", forward_port)
    hello = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    try:
        wait_for_line(app.stderr, "'circle' (position)")
        gcs.sendto(
            hello.heartbeat_encode(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0).pack(hello), to_app
        )
        command_mode(gcs, to_app, 4, 3)
        out, err = app.communicate(timeout=TIMEOUT_S)
    finally:
        stop_process(app)
    assert app.returncode == 1, out + err
    line = "the autopilot left OFFBOARD for AUTO.LOITER: control stays with the pilot"
    assert line in out + err
    assert f"COMMAND_LONG from system 255 component 190 through udpin://127.0.0.1:{forward_port}" in err
    event, sent = after_take_over(tmp_path / "flight.mcap")
    assert event.fields["commands_seen"] == [
        f"COMMAND_LONG from system 255 component 190 through udpin://127.0.0.1:{forward_port}"
    ]
    assert [m.get_type() for m in sent] == []


def test_a_command_frame_is_known_by_its_header_alone() -> None:
    link = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    long = link.command_long_encode(1, 1, mavlink.MAV_CMD_DO_SET_MODE, 0, 1, 4, 3, 0, 0, 0, 0).pack(link)
    assert command_source(long) == (255, 190, "COMMAND_LONG")
    hb = link.heartbeat_encode(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0).pack(link)
    assert command_source(hb) is None
    v1 = mavlink.MAVLink(None, srcSystem=7, srcComponent=8)
    v1.WIRE_PROTOCOL_VERSION = "1.0"
    assert command_source(v1.set_mode_encode(1, 1, 0).pack(v1, force_mavlink1=True)) == (7, 8, "SET_MODE")
