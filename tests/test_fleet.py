"""Several vehicles at once (issue 12): one ``offboard fly`` per vehicle, with no crosstalk in any log.

Three sitl_stub processes as PX4 SITL instances 0, 1 and 2 (system ids 1, 2, 3), each sending to its own app port
from a free port (a real PX4 may hold the default ones), and three ``offboard fly --sysid N+1`` flying them at
once. Each MCAP log is read back and every MAVLink frame in it decoded: what came in is from its own vehicle only,
what went out is from that vehicle's companion (N+1/191) and addressed to that vehicle only. Then two vehicles
sending to one app port, where ``--sysid 2`` flies the second and never the first; and the built-in simulator
started as a chosen instance (``--instance``). Every process is stopped by its PID in a finaliser.
"""

from __future__ import annotations

import contextlib
import json
import os
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest
from flight_helpers import FLIGHT_TIMEOUT_S, PLANS, fly, free_port, offboard_command, sent_messages
from pymavlink.dialects.v20 import common as mavlink
from test_cli_bad_input import test_bad_input_is_one_line_and_exit_2 as _is_bad_input

from offboard.log.reader import open_log
from offboard.log.schema import MAVLINK_IN, STATE

HOVER = PLANS / "hover.toml"
COMPANION = 191  # MAV_COMP_ID_ONBOARD_COMPUTER: the app's component id
TARGETED = ("SET_ATTITUDE_TARGET", "COMMAND_LONG")


def _received_messages(log: Path) -> list[mavlink.MAVLink_message]:
    """Every MAVLink message the app received, bad data included, decoded from the exact bytes the log recorded."""
    parser = mavlink.MAVLink(None)
    parser.robust_parsing = True
    return [m for record in open_log(log).records(MAVLINK_IN) for m in parser.parse_buffer(record.data) or []]


def _assert_only_system(log: Path, sysid: int) -> None:
    """Everything in ``log`` is between system ``sysid``'s autopilot and its companion, nothing from or for others."""
    heard = _received_messages(log)
    assert heard and {(m.get_type() == "BAD_DATA", m.get_srcSystem(), m.get_srcComponent()) for m in heard} == {
        (False, sysid, 1)
    }
    sent = sent_messages(log)
    assert sent and {(m.get_srcSystem(), m.get_srcComponent()) for m in sent} == {(sysid, COMPANION)}
    targeted = [m for m in sent if m.get_type() in TARGETED]
    assert {m.get_type() for m in targeted} == set(TARGETED)
    assert {(m.target_system, m.target_component) for m in targeted} == {(sysid, 1)}


def _stub(instance: int, app_port: int, stderr: Path, speed: str = "max") -> subprocess.Popen:
    # the truth: a vehicle left on the ground then reads exactly zero, whoever's traffic the app took
    command = [sys.executable, "-m", "sitl_stub", "--speed", speed, "--instance", str(instance), "--perfect-state"]
    command += ["--local-port", "0", "--port", str(app_port)]
    with stderr.open("w") as err:
        return subprocess.Popen(command, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=err)


def _app(folder: Path, app_port: int, sysid: int, *extra: str) -> subprocess.Popen:
    """``offboard fly hover.toml`` on ``udpin://127.0.0.1:APP_PORT --sysid SYSID``, its log and output in ``folder``."""
    folder.mkdir()
    command = offboard_command("fly", str(HOVER), "--connect", f"udpin://127.0.0.1:{app_port}", "--sysid", str(sysid))
    command += extra
    command += ["--log", str(folder / "flight.mcap"), "--summary", str(folder / "summary.json")]
    with (folder / "stdout.txt").open("w") as out, (folder / "stderr.txt").open("w") as err:
        env = {**os.environ, "PYTHONUNBUFFERED": "1"}
        return subprocess.Popen(command, stdin=subprocess.DEVNULL, stdout=out, stderr=err, cwd=folder, env=env)


@contextlib.contextmanager
def _stopped_at_exit() -> Iterator[list[subprocess.Popen]]:
    """Whatever happens, every process collected here is stopped by its PID: SIGTERM, then SIGKILL after 5 s."""
    processes: list[subprocess.Popen] = []
    try:
        yield processes
    finally:
        for process in processes:
            if process.poll() is None:
                process.terminate()
        for process in processes:
            try:
                process.wait(5)
            except subprocess.TimeoutExpired:
                process.kill()
                process.wait()


def _failure(folder: Path) -> str:
    return (folder / "stderr.txt").read_text()[-3000:]


@pytest.mark.timeout(FLIGHT_TIMEOUT_S + 30)
def test_three_vehicles_fly_at_once_and_no_log_holds_another_s_traffic(tmp_path):
    ports = [free_port() for _ in range(3)]
    folders = [tmp_path / f"vehicle{n + 1}" for n in range(3)]
    with _stopped_at_exit() as processes:
        # each pair in strict lockstep: a simulator that starts before its app sends its HEARTBEAT again each second
        for n, port in enumerate(ports):
            processes.append(_stub(n, port, tmp_path / f"stub{n}.txt", "lockstep"))
        apps = [
            _app(folder, port, n + 1, "--lockstep") for n, (folder, port) in enumerate(zip(folders, ports, strict=True))
        ]
        processes.extend(apps)
        codes = [app.wait(FLIGHT_TIMEOUT_S) for app in apps]
    for n, (code, folder) in enumerate(zip(codes, folders, strict=True)):
        assert code == 0, _failure(folder)
        assert "real time" not in (tmp_path / f"stub{n}.txt").read_text()  # stepped by its app throughout
        assert json.loads((folder / "summary.json").read_text())["completed"] is True
        _assert_only_system(folder / "flight.mcap", n + 1)


@pytest.mark.timeout(FLIGHT_TIMEOUT_S + 30)
def test_two_vehicles_on_one_link_and_sysid_2_flies_the_second(tmp_path):
    app_port = free_port()
    with _stopped_at_exit() as processes:
        # the second in strict lockstep, stepped by the app; the first, never answered, keeps to real time
        processes += [
            _stub(n, app_port, tmp_path / f"stub{n}.txt", speed) for n, speed in enumerate(("max", "lockstep"))
        ]
        flown = fly(tmp_path, HOVER, "--connect", f"udpin://127.0.0.1:{app_port}", "--sysid", "2", "--lockstep")
    assert flown.returncode == 0, flown.stderr[-3000:]
    assert flown.summary is not None and flown.summary["completed"] is True
    assert "real time" not in (tmp_path / "stub1.txt").read_text()  # vehicle 2 was stepped by its app throughout
    sent = sent_messages(flown.log)
    assert {(m.get_srcSystem(), m.get_srcComponent()) for m in sent} == {(2, COMPANION)}
    assert {m.target_system for m in sent if m.get_type() in TARGETED} == {2}
    # Both vehicles were heard; the state the app flew on is vehicle 2's: each recorded position is one that
    # system 2 sent at that vehicle time, and vehicle 1, never armed, stayed on the ground meanwhile.
    heard = _received_messages(flown.log)
    assert {m.get_srcSystem() for m in heard} == {1, 2}
    positions: dict[int, set[tuple[float, float, float]]] = {1: set(), 2: set()}
    for m in heard:
        if m.get_type() == "LOCAL_POSITION_NED":
            positions[m.get_srcSystem()].add((m.x, m.y, m.z))
    states = [r.state for r in open_log(flown.log).records(STATE)]
    assert states and all(s.x in positions[2] for s in states)
    assert min(s.x[2] for s in states) < -1.0  # the hover at 1.5 m (NED: up is negative)
    assert max(abs(z) for _, _, z in positions[1]) < 0.1


@pytest.mark.timeout(FLIGHT_TIMEOUT_S + 30)
def test_the_builtin_simulator_starts_as_the_instance_asked_for_and_is_flown_as_its_system(tmp_path):
    flown = fly(tmp_path, HOVER, "--speed", "max", "--instance", "2")
    assert flown.returncode == 0, flown.stderr[-3000:]
    assert flown.summary is not None and flown.summary["completed"] is True
    _assert_only_system(flown.log, 3)


@pytest.mark.parametrize(
    ("args", "says"),
    [
        (["--instance", "255"], "--instance '255': expected a PX4 SITL instance number, 0-254"),
        (["--instance", "one"], "--instance 'one': expected a PX4 SITL instance number"),
        (["--instance", "1", "--connect", "udpin://0.0.0.0:14540"], "--instance sets up the built-in simulator"),
        (["--instance", "1", "--sysid", "2"], "--instance 1 flies system 2 already: drop --sysid"),
    ],
)
def test_a_bad_instance_is_one_line_and_exit_2(tmp_path, monkeypatch, capsys, args, says):
    _is_bad_input(tmp_path, monkeypatch, capsys, ["fly", str(HOVER), *args], says)
