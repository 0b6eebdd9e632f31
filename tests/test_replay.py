"""``offboard replay``: the summary fly wrote, the re-run of the controller on the recorded telemetry (exactly the
recorded setpoints, or measurably different ones with changed gains), plots, the re-stream of the vehicle's MAVLink
over loopback UDP, and bad input.

Two short flights (take off, side-step while turning) are flown once per module by the real CLI against the
built-in simulator in lockstep, one with attitude and one with rate setpoints.
"""

from __future__ import annotations

import asyncio
import json
import math
import socket
import sys
import threading
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import common as mavlink

from offboard.cli import main
from offboard.control.lee import ControlOutput
from offboard.control.setpoint import AttitudeSetpoint
from offboard.geometry import IDENTITY, quat_angle
from offboard.link.url import parse_url
from offboard.log.reader import Attachment, open_log
from offboard.log.recorder import Recorder
from offboard.log.schema import (
    EVENTS,
    MAVLINK_IN,
    REFERENCE_TRAJECTORY,
    SETPOINT,
    STATE,
    ControlRecord,
    EventRecord,
    MavlinkRecord,
    ReferenceRecord,
    SetpointRecord,
    StateRecord,
)
from offboard.plan.load import load_plan
from offboard.plan.toml_loader import parse_toml
from offboard.replay import (
    RecordedFlight,
    RecordedStep,
    ReplayError,
    flight_origin,
    flight_output,
    parse_gain,
    recorded_flight,
    recorded_plan,
    replay_plan,
    restream,
    restream_schedule,
)
from offboard.state import RigidBodyState

ROOT = Path(__file__).resolve().parent.parent
PLAN = """\
name = "sidestep"

[[segment]]
mode = "takeoff"
altitude = 1.0
speed = 1.0

[[segment]]
name = "sidestep"
mode = "hover"
at = [1.0, 0.5, -1.0]
speed = 1.0
heading = 30.0
until = { after = 3 }
"""

RERUN_DEVIATIONS = (
    "max_thrust_deviation",
    "max_attitude_deviation_rad",
    "max_body_rate_deviation_rad_s",
    "max_moment_deviation_nm",
)


def _fly(folder: Path, *extra: str) -> tuple[Path, dict]:
    plan, log, summary = folder / "sidestep.toml", folder / "flight.mcap", folder / "fly.json"
    plan.write_text(PLAN)
    code = main(["fly", str(plan), "--speed", "max", "--log", str(log), "--summary", str(summary), *extra])
    assert code == 0
    written = json.loads(summary.read_text())
    # Everything but what only the live link knows, the bytes it forwarded to ground stations (none here), is what
    # a replay of the log must reproduce.
    assert written.pop("forwarded") == {}
    return log, written


@pytest.fixture(scope="module")
def flown(tmp_path_factory) -> tuple[Path, dict]:
    return _fly(tmp_path_factory.mktemp("attitude"))


@pytest.fixture(scope="module")
def flown_rates(tmp_path_factory) -> tuple[Path, dict]:
    return _fly(tmp_path_factory.mktemp("rates"), "--output", "rates")


def _replay(capsys, *args: str) -> tuple[int, str, str]:
    capsys.readouterr()
    code = main(["replay", *args])
    out, err = capsys.readouterr()
    return code, out, err


def _replay_summary(capsys, tmp_path, log: Path, *args: str) -> dict:
    out_json = tmp_path / "replay.json"
    code, _, err = _replay(capsys, str(log), "--summary", str(out_json), *args)
    assert code == 0, err
    return json.loads(out_json.read_text())


# --- summary ----------------------------------------------------------------------------------------------------


def _figures_from_records(log: Path) -> dict:
    """The summary's figures recomputed from the log's records by their definitions (docs/logs.md), with no code of
    ``offboard.log.summary``: fly and replay both call ``summarize``, so only this says the figures are right."""
    state_times: list[float] = []
    setpoint_times: list[float] = []
    squared: list[float] = []
    names: list[str] = []
    kinds: list[str] = []
    failsafes: list[str] = []
    x = None
    in_position = False  # inside a segment_start whose mode is "position", not yet closed
    for record in open_log(log).records(STATE, REFERENCE_TRAJECTORY, SETPOINT, EVENTS):
        if isinstance(record, StateRecord):
            state_times.append(record.state.t)
            x = record.state.x
        elif isinstance(record, ReferenceRecord):
            if in_position and x is not None:  # against the state recorded just before (the same control step)
                squared.append(sum((a - b) ** 2 for a, b in zip(x, record.point.x, strict=True)))
        elif isinstance(record, SetpointRecord):
            setpoint_times.append(record.t)
        elif isinstance(record, EventRecord):
            kinds.append(record.kind)
            if record.kind in ("segment_start", "segment_end", "plan_completed", "plan_aborted"):
                in_position = False
            if record.kind == "segment_start":
                names.append(record.fields["name"])
                in_position = record.fields["mode"] == "position"
            elif record.kind == "failsafe":
                failsafes.append(record.fields["reason"])
    return {
        "completed": "plan_completed" in kinds and "plan_aborted" not in kinds,
        "vehicle_time_s": state_times[-1] - state_times[0],
        "error_samples": len(squared),
        "rms_position_error_m": math.sqrt(sum(squared) / len(squared)),
        "max_position_error_m": math.sqrt(max(squared)),
        "segments": names,
        "setpoints_sent": len(setpoint_times),
        "setpoint_rate_hz": (len(setpoint_times) - 1) / (setpoint_times[-1] - setpoint_times[0]),
        "failsafes": failsafes,
    }


def test_summary_fly_wrote_holds_the_figures_of_the_logged_records(flown):
    log, fly_summary = flown
    figures = _figures_from_records(log)
    assert figures["error_samples"] > 1000  # the errors are taken over the whole flight, not a few steps
    assert fly_summary["plan"] == "sidestep" and fly_summary["log"] == str(log)
    assert fly_summary["completed"] is figures["completed"] is True
    assert [f["reason"] for f in fly_summary["failsafes"]] == figures["failsafes"] == []
    assert [s["name"] for s in fly_summary["segments"]] == figures["segments"]
    assert figures["segments"][-1] == "sidestep" and len(figures["segments"]) == 2
    assert fly_summary["setpoints_sent"] == figures["setpoints_sent"]
    for key in ("vehicle_time_s", "rms_position_error_m", "max_position_error_m", "setpoint_rate_hz"):
        assert fly_summary[key] == pytest.approx(figures[key], rel=1e-9), key
    # at least the take-off (1 m at 1 m/s) and the 3 s side-step, on the vehicle's clock
    assert figures["vehicle_time_s"] > 4.0


def test_replay_prints_the_summary_fly_wrote(flown, tmp_path, capsys):
    log, fly_summary = flown
    out_json = tmp_path / "replay.json"
    code, out, err = _replay(capsys, str(log), "--summary", str(out_json))
    assert code == 0 and err == ""
    # fly wrote its summary at the end of the live flight; replay reads the file afresh, through its own command
    assert json.loads(out_json.read_text()) == fly_summary
    assert "sidestep" in out and "setpoints:" in out


# --- re-run -----------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("which", ["flown", "flown_rates"])
def test_rerun_of_the_unchanged_controller_reproduces_every_setpoint(which, request, tmp_path, capsys):
    log, fly_summary = request.getfixturevalue(which)
    summary = _replay_summary(capsys, tmp_path, log, "--rerun")
    rerun = summary.pop("rerun")
    assert summary == fly_summary
    assert rerun["setpoints_compared"] > 1000
    for key in RERUN_DEVIATIONS:
        assert rerun[key] == 0.0, key
    assert rerun["type_mask_mismatches"] == 0
    assert rerun["first_deviation_t"] is None and rerun["stopped"] is None
    # every setpoint sent while flying the plan (the idle ones before take-off are not the controller's)
    flying = sum(1 for s in recorded_flight(open_log(log).records()).steps)
    assert rerun["setpoints_compared"] == flying


def test_rerun_rates_flight_is_compared_as_rate_setpoints(flown_rates, tmp_path, capsys):
    log, _ = flown_rates
    steps = recorded_flight(open_log(log).records()).steps
    assert {s.setpoint.type_mask for s in steps} == {128}
    rerun = _replay_summary(capsys, tmp_path, log, "--gain", "k_x=3")["rerun"]
    assert rerun["max_body_rate_deviation_rad_s"] > 0.0
    assert rerun["max_attitude_deviation_rad"] > 0.0  # R_c, for setpoints that carry no attitude
    assert rerun["type_mask_mismatches"] == 0


def test_changed_position_gain_changes_the_setpoints(flown, tmp_path, capsys):
    log, _ = flown
    summary = _replay_summary(capsys, tmp_path, log, "--gain", "k_x=3", "--gain", "k_v=2,2,2.5")
    rerun = summary["rerun"]
    assert rerun["max_thrust_deviation"] > 0.0
    assert rerun["max_attitude_deviation_rad"] > 0.0
    assert rerun["first_deviation_t"] is not None
    assert rerun["gains"] == {"k_x": [3.0, 3.0, 3.0], "k_v": [2.0, 2.0, 2.5]}


def test_attitude_gain_changes_the_moment_but_no_setpoint(flown, tmp_path, capsys):
    # k_R and k_Omega shape only M, which neither attitude nor rate setpoints carry (PX4's attitude loop makes it)
    log, _ = flown
    rerun = _replay_summary(capsys, tmp_path, log, "--gain", "k_R=0.3")["rerun"]
    assert rerun["max_moment_deviation_nm"] > 0.0
    assert rerun["max_thrust_deviation"] == 0.0 and rerun["max_attitude_deviation_rad"] == 0.0


def test_rerun_with_another_plan(flown, tmp_path, capsys):
    log, _ = flown
    other = tmp_path / "stiffer.toml"
    other.write_text(PLAN.replace('name = "sidestep"\n', 'name = "sidestep"\n\n[controller]\nk_x = 6.0\n', 1))
    code, out, err = _replay(capsys, str(log), "--plan", str(other))
    assert code == 0, err
    line = out.splitlines()[-1]
    assert line.startswith(f"rerun (plan {other})") and "max deviation thrust" in line


def test_rerun_without_an_attached_plan_asks_for_one(tmp_path, capsys):
    log = tmp_path / "bare.mcap"
    with Recorder(log, fsync=False) as rec:
        rec.step(RigidBodyState())
    code, _, err = _replay(capsys, str(log), "--rerun")
    assert code == 2
    assert err.count("\n") == 1 and "no flight plan attached" in err and "--plan" in err
    with pytest.raises(ReplayError, match="no flight plan"):
        recorded_plan(open_log(log).attachments, str(log))


def test_recorded_plan_parses_the_attached_toml_or_qgc_file():
    survey = ROOT / "flightplans" / "survey.plan"
    attached = {"vehicle.json": Attachment("vehicle.json", "application/json", b"{}"),
                "survey.plan": Attachment("survey.plan", "application/json", survey.read_bytes())}  # fmt: skip
    assert recorded_plan(attached, "f.mcap").segments == load_plan(survey).segments
    broken = {"p.toml": Attachment("p.toml", "application/toml", b"name = \n")}
    with pytest.raises(ReplayError, match=r"^f\.mcap: attached p\.toml"):
        recorded_plan(broken, "f.mcap")


def test_recorded_flight_pairs_only_the_steps_that_ran_the_controller():
    s0, s1, s2 = (RigidBodyState(t=t) for t in (0.0, 0.004, 0.008))
    control = ControlRecord(0, 0.004, ControlOutput(9.81, (0.0, 0.0, 0.0), IDENTITY, *([(0.0, 0.0, 0.0)] * 6), 0.0))
    idle = SetpointRecord(0, 0.0, 7, (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0, 1e-4)
    flying = SetpointRecord(0, 0.004, 7, (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.49, 1e-4)
    started = EventRecord(0, 0.004, "takeoff", "plan started", {})
    records = [StateRecord(0, s0), idle, StateRecord(0, s1), started, control, flying, StateRecord(0, s2)]
    flight = recorded_flight(records)
    assert flight.first_state == s0 and flight.plan_started == started
    assert [(s.state, s.setpoint) for s in flight.steps] == [(s1, flying)]


def test_origin_and_output_come_from_the_plan_started_event_when_it_records_them():
    plan = parse_toml(PLAN, "sidestep.toml")
    first = RigidBodyState(x=(0.25, -0.5, -0.125))
    rates = SetpointRecord(0, 1.0, 128, (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.5, 1e-4)
    step = RecordedStep(first, ControlOutput(9.81, (0.0,) * 3, IDENTITY, *([(0.0,) * 3] * 6), 0.0), rates)
    # without the fields: the runner's rule (its first sample) and the override the setpoints give away
    inferred = RecordedFlight(first, EventRecord(0, 1.0, "takeoff", "plan started", {}), (step,))
    assert flight_origin(plan, inferred) == first.x
    assert flight_output(plan, inferred) == "rates"
    # with them, as the runner's event can record them (JSON lists and null)
    fields = {"origin": [1.0, 2.0, -0.5], "output": None}
    recorded = RecordedFlight(first, EventRecord(0, 1.0, "takeoff", "plan started", fields), (step,))
    assert flight_origin(plan, recorded) == (1.0, 2.0, -0.5)
    assert flight_output(plan, recorded) is None and replay_plan(plan, recorded) is plan
    local = parse_toml('frame = "local"\n' + PLAN, "local.toml")
    assert flight_origin(local, inferred) == (0.0, 0.0, 0.0)


def test_gain_option_syntax():
    assert parse_gain("k_x=5") == ("k_x", (5.0, 5.0, 5.0))
    assert parse_gain("k_R=0.3,0.3,0.2") == ("k_R", (0.3, 0.3, 0.2))
    for bad, cause in (
        ("k_y=5", "unknown gain 'k_y'"),
        ("k_x", "expected NAME=VALUE"),
        ("k_x=fast", "not a number"),
        ("k_x=1,2", "one value or three"),
        ("k_x=-1", "positive"),
        ("k_x=nan", "positive"),
    ):
        with pytest.raises(ValueError, match=cause):
            parse_gain(bad)


def test_quat_angle_is_exact_at_zero_and_right_elsewhere():
    q = (0.9, 0.1, -0.3, 0.2)
    n = math.sqrt(sum(c * c for c in q))
    q = tuple(c / n for c in q)
    assert quat_angle(q, q) == 0.0
    assert quat_angle(q, tuple(-c for c in q)) == 0.0  # the same attitude
    turn = (math.cos(0.25), 0.0, 0.0, math.sin(0.25))  # 0.5 rad about z
    assert quat_angle((1.0, 0.0, 0.0, 0.0), turn) == pytest.approx(0.5, abs=1e-15)
    assert AttitudeSetpoint.TYPE_MASK == 7


# --- plot ----------------------------------------------------------------------------------------------------------


def test_plot_writes_a_png(flown_rates, tmp_path, capsys):
    log, _ = flown_rates
    png = tmp_path / "flight.png"
    code, out, err = _replay(capsys, str(log), "--plot", str(png))
    assert code == 0, err
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 50_000
    assert f"plot: {png}" in out


def test_plot_refusals_are_one_line(flown, tmp_path, capsys, monkeypatch):
    log, _ = flown
    refusals = ((tmp_path / "x.docx", "unsupported image format 'docx'"), (tmp_path / "no" / "x.png", "does not exist"))
    for target, cause in refusals:
        code, out, err = _replay(capsys, str(log), "--plot", str(target))
        assert code == 2 and out == "" and err.count("\n") == 1 and cause in err
    monkeypatch.setitem(sys.modules, "matplotlib.figure", None)  # as if the plot extra were not installed
    code, out, err = _replay(capsys, str(log), "--plot", str(tmp_path / "x.png"))
    assert code == 2 and out == ""
    assert err == "offboard: error: --plot needs matplotlib: pip install 'offboard[plot]'\n"


# --- re-stream -----------------------------------------------------------------------------------------------------


def _parse(datagrams: list[bytes]) -> list[mavlink.MAVLink_message]:
    parser = mavlink.MAVLink(None)
    parser.robust_parsing = True
    return [m for d in datagrams for m in parser.parse_buffer(d) or [] if m.get_type() != "BAD_DATA"]


class _Receiver(asyncio.DatagramProtocol):
    def __init__(self, expected: int) -> None:
        self.datagrams: list[bytes] = []
        self.peer: tuple[str, int] | None = None
        self.expected = expected
        self.done = asyncio.get_running_loop().create_future()

    def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
        self.datagrams.append(data)
        self.peer = addr
        if len(self.datagrams) == self.expected and not self.done.done():
            self.done.set_result(None)


def test_restream_schedule_scales_the_log_clock():
    records = [MavlinkRecord(t, "in", bytes([i])) for i, t in enumerate((5_000_000_000, 5_250_000_000, 7_000_000_000))]
    assert list(restream_schedule(records, 50.0)) == [(0.0, b"\x00"), (0.005, b"\x01"), (0.04, b"\x02")]
    assert [due for due, _ in restream_schedule(records, math.inf)] == [0.0, 0.0, 0.0]


async def test_restream_sends_the_recorded_bytes_to_a_udpout_receiver(flown):
    log, _ = flown
    recorded = [r.data for r in open_log(log).records(MAVLINK_IN)]
    loop = asyncio.get_running_loop()
    transport, receiver = await loop.create_datagram_endpoint(
        lambda: _Receiver(len(recorded)), local_addr=("127.0.0.1", 0)
    )
    try:
        port = transport.get_extra_info("sockname")[1]
        schedule = restream_schedule(open_log(log).records(MAVLINK_IN), 50.0)
        result = await restream(schedule, parse_url(f"udpout://127.0.0.1:{port}"))
        await asyncio.wait_for(receiver.done, 10.0)
    finally:
        transport.close()
    assert result.datagrams == len(recorded) and result.destination == ("127.0.0.1", port)
    assert receiver.datagrams == recorded
    heartbeats = [m for m in _parse(receiver.datagrams) if m.get_type() == "HEARTBEAT"]
    assert len(heartbeats) >= 5 and {m.get_srcSystem() for m in heartbeats} == {1}
    # The last datagram is due (its log time - the first's) / 50 after the first: the stream cannot end sooner.
    times = [r.log_time_ns for r in open_log(log).records(MAVLINK_IN)]
    assert result.duration_s >= (times[-1] - times[0]) * 1e-9 / 50.0 > 0.0


async def test_restream_udpin_waits_for_the_ground_station(flown):
    log, _ = flown
    recorded = [r.data for r in open_log(log).records(MAVLINK_IN)][:200]
    loop = asyncio.get_running_loop()
    transport, receiver = await loop.create_datagram_endpoint(lambda: _Receiver(len(recorded)),
                                                              local_addr=("127.0.0.1", 0))  # fmt: skip
    listening: asyncio.Future[tuple[str, int]] = loop.create_future()
    gcs = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    hello = gcs.heartbeat_encode(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0).pack(gcs)
    try:
        task = asyncio.ensure_future(
            restream(((0.0, d) for d in recorded), parse_url("udpin://127.0.0.1:0"), on_listening=listening.set_result)
        )
        address = await asyncio.wait_for(listening, 5.0)
        assert not task.done()  # nothing is sent before the ground station speaks
        transport.sendto(hello, address)
        result = await asyncio.wait_for(task, 10.0)
        await asyncio.wait_for(receiver.done, 10.0)
    finally:
        transport.close()
    assert receiver.datagrams == recorded
    assert result.destination == transport.get_extra_info("sockname")[:2]


SO_RXQ_OVFL = getattr(socket, "SO_RXQ_OVFL", 40)  # Linux: each datagram says how many the kernel dropped before it


def _is_subsequence(part: list[bytes], whole: list[bytes]) -> bool:
    rest = iter(whole)
    return all(any(d == w for w in rest) for d in part)


def test_cli_restream_to_a_pymavlink_socket(flown, capsys):
    """Every datagram is sent, in order and unchanged. Loopback UDP may still drop some when the receiving thread
    is starved of the CPU (a loaded 2-core machine): the kernel counts those (SO_RXQ_OVFL), and the test accounts
    for each one, so a datagram the replay failed to send cannot pass for one the kernel dropped."""
    log, _ = flown
    recorded = [r.data for r in open_log(log).records(MAVLINK_IN)]
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
    sock.setsockopt(socket.SOL_SOCKET, SO_RXQ_OVFL, 1)
    sock.settimeout(30.0)
    end = b"end of the test"
    received: list[bytes] = []
    dropped = [0]

    def receive() -> None:
        while True:
            data, ancillary, _, _ = sock.recvmsg(65536, socket.CMSG_SPACE(4))
            for level, kind, value in ancillary:
                if (level, kind) == (socket.SOL_SOCKET, SO_RXQ_OVFL):
                    dropped[0] = int.from_bytes(value[:4], sys.byteorder)
            if data == end:
                return
            received.append(data)

    reader = threading.Thread(target=receive)
    reader.start()
    try:
        code, out, err = _replay(capsys, str(log), "--to", f"udpout://127.0.0.1:{sock.getsockname()[1]}",
                                 "--speed", "50")  # fmt: skip
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sender:
            sender.sendto(end, sock.getsockname())
        reader.join(30.0)
    finally:
        sock.close()
    assert code == 0, err
    assert not reader.is_alive()
    assert len(received) + dropped[0] == len(recorded) and len(received) > len(recorded) // 2
    assert _is_subsequence(received, recorded)
    assert f"re-streamed {len(recorded)} datagrams" in out
    assert "at 50x" in err


# --- bad input -----------------------------------------------------------------------------------------------------


def test_truncated_log_warns_and_still_summarises(flown, tmp_path, capsys):
    log, _ = flown
    cut = tmp_path / "cut.mcap"
    data = log.read_bytes()
    cut.write_bytes(data[: len(data) * 2 // 3])
    out_json = tmp_path / "cut.json"
    code, out, err = _replay(capsys, str(cut), "--rerun", "--summary", str(out_json))
    assert code == 0
    assert err.count("\n") == 1 and err.startswith(f"offboard: warning: {cut}: recovered ")
    assert "(log was not closed cleanly)" in err
    summary = json.loads(out_json.read_text())
    assert summary["setpoints_sent"] > 0 and "segment" in out
    # the recovered steps re-run exactly
    assert summary["rerun"]["setpoints_compared"] > 0 and summary["rerun"]["first_deviation_t"] is None


@pytest.mark.parametrize(
    ("content", "cause"),
    [(None, "no such file"), (b"", "empty file"), (b"this is not a flight log at all\n", "not an MCAP file")],
)
def test_unreadable_log_is_one_line_exit_2(tmp_path, capsys, content, cause):
    path = tmp_path / "flight.mcap"
    if content is not None:
        path.write_bytes(content)
    code, out, err = _replay(capsys, str(path))
    assert code == 2 and out == ""
    assert err.count("\n") == 1 and err.startswith("offboard: error: ") and cause in err


@pytest.mark.parametrize(
    ("args", "cause"),
    [
        (["--to", "tcp://127.0.0.1:5760"], "tcp is not supported"),
        (["--to", "udpout://0.0.0.0:14550"], "not a destination"),
        (["--to", "udpout://127.0.0.1:14550", "--speed", "0"], "--speed '0'"),
        (["--to", "udpout://127.0.0.1:14550", "--speed", "fast"], "positive number or max"),
        (["--speed", "10"], "give --to URL"),
        (["--gain", "k_q=1"], "unknown gain"),
        (["--plan", "nowhere.toml"], "nowhere.toml"),
        (["--summary", "no/such/folder/s.json"], "does not exist"),
    ],
)
def test_bad_options_are_one_line_exit_2(flown, capsys, args, cause):
    log, _ = flown
    code, out, err = _replay(capsys, str(log), *args)
    assert code == 2 and out == ""
    assert err.count("\n") == 1 and cause in err


def test_address_that_cannot_be_bound_is_one_line_exit_2(flown, capsys):
    log, _ = flown
    code, _, err = _replay(capsys, str(log), "--to", "udpin://192.0.2.1:14550")  # TEST-NET-1: not this host's
    assert code == 2
    assert err.splitlines()[-1].startswith("offboard: error: udpin://192.0.2.1:14550: cannot open: ")
