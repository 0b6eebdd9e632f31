"""Shared helpers for the end-to-end flight tests: run the real ``offboard`` CLI, read what it left behind."""

from __future__ import annotations

import contextlib
import json
import os
import selectors
import socket
import subprocess
import sys
import threading
from collections.abc import Callable, Hashable, Iterable
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest
from pymavlink.dialects.v20 import common as mavlink

from offboard.link.lockstep import NOOP_TYPE_MASK
from offboard.log.reader import open_log
from offboard.log.schema import MAVLINK_OUT, EventKind, EventRecord

ROOT = Path(__file__).resolve().parent.parent
PLANS = ROOT / "flightplans"
FLIGHT_TIMEOUT_S = 240
GCS_SYSTEM, GCS_COMPONENT = 255, 190  # QGroundControl's ids


@dataclass(frozen=True)
class Flown:
    returncode: int
    stdout: str
    stderr: str
    log: Path
    summary: dict[str, Any] | None


def offboard_command(*args: str) -> list[str]:
    return [sys.executable, "-m", "offboard", *args]


def fly(
    tmp_path: Path, plan: Path | str, *extra: str, on_start: Callable[[subprocess.Popen], object] | None = None
) -> Flown:
    """``offboard fly PLAN --speed max`` (built-in simulator, lockstep) with a log and a summary in ``tmp_path``;
    ``on_start`` is handed the app's process as soon as it runs."""
    log, summary = tmp_path / "flight.mcap", tmp_path / "summary.json"
    with subprocess.Popen(
        offboard_command("fly", str(plan), "--log", str(log), "--summary", str(summary), *extra),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=tmp_path,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    ) as app:
        if on_start is not None:
            on_start(app)
        try:
            stdout, stderr = app.communicate(timeout=FLIGHT_TIMEOUT_S)
        except BaseException:
            app.kill()
            raise
    data = json.loads(summary.read_text()) if summary.exists() else None
    return Flown(app.returncode, stdout, stderr, log, data)


def fly_connected(
    tmp_path: Path,
    plan: Path | str,
    url: str,
    *extra: str,
    started: Callable[[subprocess.Popen], subprocess.Popen],
    then: Callable[[], object],
) -> Flown:
    """``offboard fly PLAN --connect URL`` with a log and a summary in ``tmp_path``, handed to ``started`` (stopped
    by its PID when the test ends); once the app says its link is open, ``then()`` starts the simulator (one in
    strict lockstep holds its first tick for the app from then on)."""
    log, summary = tmp_path / "flight.mcap", tmp_path / "summary.json"
    cmd = offboard_command("fly", str(plan), "--connect", url, "--log", str(log), "--summary", str(summary), *extra)
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    app = started(
        subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=tmp_path, env=env)
    )
    lines = wait_for_line(app.stderr, "link open on")
    then()
    stdout, stderr = app.communicate(timeout=FLIGHT_TIMEOUT_S)
    data = json.loads(summary.read_text()) if summary.exists() else None
    return Flown(app.returncode, stdout, "".join(lines) + stderr, log, data)


class FlightPool:
    """Flights of :func:`fly` flown side by side, as many at once as the machine has cores, each known by a key;
    :meth:`result` waits for one. A flight in strict lockstep is the same flight, bit for bit, at any load
    (tests/test_lockstep.py), and its two processes take turns, so one flight keeps about one core busy: side by side
    they take the time the machine has, not more. Leaving the ``with`` block stops every app still flying, by its
    PID (its simulator follows its parent)."""

    def __init__(self, workers: int | None = None) -> None:
        self._pool = ThreadPoolExecutor(max_workers=workers or os.cpu_count() or 2)
        self._flights: dict[Hashable, Future[Flown]] = {}
        self._apps: list[subprocess.Popen] = []

    @classmethod
    def of_module(
        cls,
        request: pytest.FixtureRequest,
        tmp_path_factory: pytest.TempPathFactory,
        flights_of: Callable[[pytest.Function], Iterable[tuple[Hashable, Path | str, tuple[str, ...]]]],
    ) -> FlightPool:
        """A pool flying, from now on, the flights ``flights_of`` names as ``(key, plan, extra)`` for each test of
        the requesting module that the session runs, in the tests' order (``pytest -k`` flies only what it picks)."""
        pool = cls()
        for item in request.session.items:
            if isinstance(item, pytest.Function) and item.module is request.module:
                for key, plan, extra in flights_of(item):
                    pool.submit(key, tmp_path_factory.mktemp("flight"), plan, *extra)
        return pool

    def submit(self, key: Hashable, tmp_path: Path, plan: Path | str, *extra: str) -> None:
        self._flights[key] = self._pool.submit(fly, tmp_path, plan, *extra, on_start=self._apps.append)

    def result(self, key: Hashable) -> Flown:
        return self._flights[key].result()

    def __enter__(self) -> FlightPool:
        return self

    def __exit__(self, *_exc: object) -> None:
        for future in self._flights.values():
            future.cancel()
        for app in list(self._apps):
            stop_process(app)
        self._pool.shutdown(wait=True)


def sent_messages(log: Path) -> list[mavlink.MAVLink_message]:
    """Every MAVLink message the app sent, decoded from the exact bytes the log recorded."""
    parser = mavlink.MAVLink(None)
    parser.robust_parsing = True
    messages = []
    for record in open_log(log).records(MAVLINK_OUT):
        messages.extend(m for m in parser.parse_buffer(record.data) or [] if m.get_type() != "BAD_DATA")
    return messages


def hold_commands(messages: list[mavlink.MAVLink_message]) -> list[mavlink.MAVLink_message]:
    """DO_SET_MODE to PX4's AUTO.LOITER (main 4, sub 3)."""
    return [
        m
        for m in messages
        if m.get_type() == "COMMAND_LONG"
        and m.command == mavlink.MAV_CMD_DO_SET_MODE
        and (int(m.param2), int(m.param3)) == (4, 3)
    ]


def stop_process(process: subprocess.Popen, timeout: float = 10.0) -> None:
    """Stop a process the test started, by its PID: SIGTERM, then SIGKILL if it is not gone within ``timeout``."""
    if process.poll() is None:
        process.terminate()
        try:
            process.wait(timeout)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()


def udp_socket() -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    return s


def free_port() -> int:
    with udp_socket() as s:
        return s.getsockname()[1]


class UdpProxy(threading.Thread):
    """A UDP proxy between a vehicle (sending to :attr:`vehicle_port`) and an app listening on ``app_port``.

    Subclasses look at what passes: :meth:`down` (vehicle -> app) returns the bytes to forward (empty to drop);
    :meth:`up` sees app -> vehicle datagrams. ``up_parser`` and ``down_parser`` are robust pymavlink parsers.
    """

    def __init__(self, app_port: int) -> None:
        super().__init__(daemon=True)
        self.vehicle_side = udp_socket()
        self.app_side = udp_socket()
        self.app = ("127.0.0.1", app_port)
        self.up_parser, self.down_parser = mavlink.MAVLink(None), mavlink.MAVLink(None)
        self.up_parser.robust_parsing = self.down_parser.robust_parsing = True
        self.stop = threading.Event()
        self._vehicle: tuple[str, int] | None = None

    @property
    def vehicle_port(self) -> int:
        return self.vehicle_side.getsockname()[1]

    def down(self, data: bytes) -> bytes:
        return data

    def up(self, data: bytes) -> None:
        return None

    def run(self) -> None:
        sel = selectors.DefaultSelector()
        sel.register(self.vehicle_side, selectors.EVENT_READ)
        sel.register(self.app_side, selectors.EVENT_READ)
        while not self.stop.is_set():
            for key, _ in sel.select(0.1):
                try:
                    data, addr = key.fileobj.recvfrom(65535)
                except ConnectionRefusedError:  # the other side was down a moment ago (ICMP): keep going
                    continue
                if key.fileobj is self.vehicle_side:
                    self._vehicle = addr
                    forward = self.down(data)
                    if forward:
                        _send(self.app_side, forward, self.app)
                elif self._vehicle is not None:
                    self.up(data)
                    _send(self.vehicle_side, data, self._vehicle)


def _send(sock: socket.socket, data: bytes, to: tuple[str, int]) -> None:
    with contextlib.suppress(ConnectionRefusedError):  # nobody listens there (any more): UDP loses it, as here
        sock.sendto(data, to)


def wait_for_line(stream, needle: str) -> list[str]:
    lines = []
    for line in stream:
        lines.append(line)
        if needle in line:
            return lines
    raise AssertionError(f"the app ended without printing {needle!r}:\n{''.join(lines)}")


def vehicle_address(gcs: socket.socket) -> tuple[str, int]:
    """The simulator's ground-station link: where its heartbeats come from."""
    parser = mavlink.MAVLink(None)
    while True:
        data, address = gcs.recvfrom(65535)
        if any(m.get_type() == "HEARTBEAT" for m in parser.parse_buffer(data) or []):
            return address


def gcs_heartbeat() -> bytes:
    """A ground station's HEARTBEAT (QGroundControl's ids): PX4 sends STATUSTEXT only to links that heard one."""
    codec = mavlink.MAVLink(None, srcSystem=GCS_SYSTEM, srcComponent=GCS_COMPONENT)
    return codec.heartbeat_encode(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 4).pack(codec)


def joystick(gcs: socket.socket, to: tuple[str, int], target_system: int = 1) -> None:
    """A ground station's centred virtual joystick (MANUAL_CONTROL, throttle mid), which PX4 SITL's manual modes
    need."""
    codec = mavlink.MAVLink(None, srcSystem=GCS_SYSTEM, srcComponent=GCS_COMPONENT)
    gcs.sendto(codec.manual_control_encode(target_system, 0, 0, 500, 0, 0).pack(codec), to)


def command_mode(gcs: socket.socket, to: tuple[str, int], main: int, sub: int, target_system: int = 1) -> None:
    """DO_SET_MODE (custom mode ``main``.``sub``) from a ground station to ``target_system``'s autopilot."""
    link = mavlink.MAVLink(None, srcSystem=GCS_SYSTEM, srcComponent=GCS_COMPONENT)
    msg = link.command_long_encode(target_system, 1, mavlink.MAV_CMD_DO_SET_MODE, 0, 1, main, sub, 0, 0, 0, 0)
    gcs.sendto(msg.pack(link), to)


def is_lockstep_answer(msg: mavlink.MAVLink_message) -> bool:
    """A SET_ATTITUDE_TARGET with every field ignored: how the app steps its built-in simulator at ``--speed max``
    when it has no setpoint to send (offboard/link/lockstep.py); neither PX4 nor the stub takes anything from it."""
    return msg.get_type() == "SET_ATTITUDE_TARGET" and msg.type_mask == NOOP_TYPE_MASK


def after_take_over(log: Path) -> tuple[EventRecord, list[mavlink.MAVLink_message]]:
    """The take-over event and every message the app sent after it (from the exact bytes logged), but its
    heartbeats and its lockstep answers."""
    flight = open_log(log)
    event = next(r for r in flight.records() if isinstance(r, EventRecord) and r.kind == EventKind.HANDED_OVER)
    parser = mavlink.MAVLink(None)
    sent = []
    for record in flight.records(MAVLINK_OUT):
        if record.log_time_ns > event.log_time_ns:
            messages = parser.parse_buffer(record.data) or []
            sent.extend(m for m in messages if m.get_type() != "HEARTBEAT" and not is_lockstep_answer(m))
    return event, sent
