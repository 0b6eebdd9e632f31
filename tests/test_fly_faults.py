"""Flying through faults, end to end: a bad link, the app killed mid-flight, the autopilot restarted mid-flight.

``offboard fly --connect`` runs against sitl_stub in its own process; the stub's link faults (``--loss``,
``--latency``, ``--jitter``, per datagram, seeded) make the link bad. A tap between them (a UDP proxy that passes
everything) notes, on the vehicle's clock, the last setpoint that went up and what the vehicle said afterwards, so
the stub's reaction to a dead app is measured from the vehicle side.

The bad-link flights run the stub on a real-time clock, not in lockstep: lockstep paces the simulation on the app's
answers, and with jitter on the downlink that pacing lets the vehicle drift away (a 20 m error in hover, measured),
while on a real-time clock the latency is what the options say, in simulated milliseconds. Hover runs at twice real
time; the circle at real time, because the app's own delay counts double at twice real time and the stop after the
circle is what a longer delay upsets first (on a loaded machine, two runs in seven tipped past the tilt limit there
at twice real time, with the controller of the time).
"""

from __future__ import annotations

import os
import subprocess
import sys
import threading
import warnings
from collections.abc import Callable
from pathlib import Path

import pytest
from fake_autopilot import FakeAutopilot, FrameWaiter
from flight_helpers import (
    PLANS,
    UdpProxy,
    fly_connected,
    free_port,
    gcs_heartbeat,
    offboard_command,
    stop_process,
)
from pymavlink.dialects.v20 import common as mavlink
from vehicle_waits import wait_heartbeat

from offboard.link.commands import CommandTimeout
from offboard.link.transport import MavlinkLink
from offboard.log.reader import TruncatedLogWarning, open_log
from offboard.log.schema import STATE
from offboard.vehicle import Vehicle
from sitl_stub.commander import FAILSAFE_TEXT

BAD_LINK = ("--loss", "0.2", "--latency", "50", "--jitter", "10")  # each way
BAD_LINK_SPEED = {"hover": "2", "circle": "lockstep"}
"""The hover on the wall clock (the app's timers in real time, twice as fast), the circle in strict lockstep (the
link's latency and jitter are the simulator's, in vehicle time, so the flight is the one it is at any load)."""
# Measured with the default gains (k_x 9, k_v 4.2), rms and worst segment max: hover 0.25 cm, 0.76 cm (twice real
# time); circle 3.8 cm, 13.3 cm in lockstep (the stop after the circle; 5.9 cm, 21 cm in real time, when the app's
# own delays came on top). Without faults, in lockstep: hover 0.1 cm, 0.3 cm; circle 2.2 cm, 8.8 cm. The delay
# costs the circle, not the loss (with the gains before, 15.5 cm rms with latency and jitter alone, 15.3-15.9 cm with
# the loss too). The circle's bounds are about twice its figures; the hover's leave room for a loaded machine's delays.
BAD_LINK_RMS_M = {"hover": 0.015, "circle": 0.08}
BAD_LINK_SEGMENT_MAX_M = {"hover": 0.03, "circle": 0.27}
OFFBOARD_LOSS_S = 1.5  # PX4's COM_OF_LOSS_T (1 s) plus the 0.5 s PX4 v1.15 SITL took to leave OFFBOARD (measured)
FALLBACK_TEXT = FAILSAFE_TEXT


class Tap(UdpProxy):
    """Passes every datagram both ways and notes, in vehicle seconds: the sample time of the last
    SET_ATTITUDE_TARGET that went up, and each STATUSTEXT that came down with the time of the newest attitude the
    vehicle had sent by then."""

    def __init__(self, app_port: int) -> None:
        super().__init__(app_port)
        self.last_setpoint_t: float | None = None
        self.setpoints = 0
        self.texts: list[tuple[float, str]] = []
        self.vehicle_t = 0.0
        self.fallback = threading.Event()
        self.greeted = False

    def down(self, data: bytes) -> bytes:
        if not self.greeted:
            # A ground station on this link (as QGroundControl behind a router): PX4 then sends it its STATUSTEXTs.
            self.greeted = True
            self.vehicle_side.sendto(gcs_heartbeat(), self._vehicle)
        messages = self.down_parser.parse_buffer(data) or []
        for m in messages:
            if m.get_type() == "ATTITUDE_QUATERNION":
                self.vehicle_t = max(self.vehicle_t, m.time_boot_ms / 1000)
        for m in messages:
            if m.get_type() == "STATUSTEXT":
                self.texts.append((self.vehicle_t, m.text))
                if m.text == FALLBACK_TEXT:
                    self.fallback.set()
        return data

    def up(self, data: bytes) -> None:
        for m in self.up_parser.parse_buffer(data) or []:
            if m.get_type() == "SET_ATTITUDE_TARGET":
                self.setpoints += 1
                self.last_setpoint_t = m.time_boot_ms / 1000


def _stub(port: int, *extra: str) -> subprocess.Popen[bytes]:
    return subprocess.Popen(
        [sys.executable, "-m", "sitl_stub", "--port", str(port), "--local-port", "0", *extra],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )


def _app_until(
    started: Callable[[subprocess.Popen], subprocess.Popen], tmp_path: Path, app_port: int, line: str
) -> tuple[subprocess.Popen[str], Path]:
    """``offboard fly hover.toml --connect``, running until its progress shows ``line``; the app is handed to
    ``started`` first, so it is stopped at the end of the test whatever happens here or later."""
    log = tmp_path / "f.mcap"
    cmd = offboard_command("fly", str(PLANS / "hover.toml"), "--connect", f"udpin://127.0.0.1:{app_port}")
    proc = started(
        subprocess.Popen(
            [*cmd, "--log", str(log)],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env={**os.environ, "PYTHONUNBUFFERED": "1"},
        )
    )
    assert proc.stderr is not None
    for progress in proc.stderr:
        if line in progress:
            return proc, log
    proc.wait(10)
    pytest.fail(f"the app ended before {line!r}: exit {proc.returncode}")


# -- a bad link ----------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("plan", ["hover", "circle"])
def test_a_plan_flies_through_loss_latency_and_jitter_within_its_bound(tmp_path, plan, started):
    app_port = free_port()
    speed = BAD_LINK_SPEED[plan]
    stubs: list[subprocess.Popen[bytes]] = []
    # the truth, so the bound measures what the bad link costs the controller
    sim = ("--speed", speed, "--seed", "1", "--perfect-state", *BAD_LINK)
    url, lockstep = f"udpin://127.0.0.1:{app_port}", ("--lockstep",) if speed == "lockstep" else ()
    flown = fly_connected(
        tmp_path,
        PLANS / f"{plan}.toml",
        url,
        *lockstep,
        started=started,
        then=lambda: stubs.append(started(_stub(app_port, *sim))),
    )
    assert stubs, f"the app ended before its link was open: {flown.stderr[-2000:]}"
    stop_process(stubs[0])
    report = stubs[0].stdout.read().decode() if stubs[0].stdout else ""
    assert flown.returncode == 0, flown.stderr[-2000:]
    s = flown.summary
    assert s is not None and s["completed"] is True and s["failsafes"] == []
    assert s["rms_position_error_m"] < BAD_LINK_RMS_M[plan], s["segments"]
    for seg in s["segments"]:
        if seg["max_position_error_m"] is not None:
            assert seg["max_position_error_m"] < BAD_LINK_SEGMENT_MAX_M[plan], seg
    # The faults were real: about a fifth of each direction's datagrams went missing.
    stats = {
        line.split()[1]: dict(kv.split("=") for kv in line.split()[2:])
        for line in report.splitlines()
        if line.startswith(("sitl-stub: uplink", "sitl-stub: downlink"))
    }
    for direction in ("uplink", "downlink"):
        lost = int(stats[direction]["dropped"]) / int(stats[direction]["submitted"])
        assert 0.15 < lost < 0.25, stats


async def test_a_command_gets_through_a_link_that_loses_its_first_tries():
    """Four tries lost while telemetry keeps coming: the link is lossy, not the autopilot deaf, so it tries on."""
    fake = await FakeAutopilot().start()
    frames = FrameWaiter()
    async with MavlinkLink("udpin://127.0.0.1:0", on_frame=frames) as link:
        vehicle = Vehicle(link, command_timeout=0.05)
        fake.heartbeat(link.local_address)
        await wait_heartbeat(vehicle, 2)
        lost = 0

        def lossy(cmd: mavlink.MAVLink_message) -> int | None:
            nonlocal lost
            fake.attitude(1000 + lost)  # the autopilot is heard meanwhile
            if lost < 6:
                lost += 1
                return None
            return mavlink.MAV_RESULT_ACCEPTED

        fake.responder = lossy
        ack = await vehicle.commands.arm()
        assert ack.result_name == "ACCEPTED" and lost == 6
        assert len(fake.received("COMMAND_LONG")) == 7

        def heard_but_unanswered(cmd: mavlink.MAVLink_message) -> None:
            fake.attitude(2000)

        fake.responder = heard_but_unanswered
        with pytest.raises(CommandTimeout, match=r"^arm: no COMMAND_ACK from the autopilot after 12 tries of 0.05 s"):
            await vehicle.commands.arm()
        vehicle.close()
    fake.close()


# -- the app killed ------------------------------------------------------------------------------------------------


def test_a_killed_app_leaves_px4s_failsafe_to_act_and_a_readable_log(tmp_path, started):
    app_port = free_port()
    tap = Tap(app_port)
    tap.start()
    stub = started(_stub(tap.vehicle_port, "--speed", "max"))
    try:
        app, log = _app_until(started, tmp_path, app_port, "segment 2/3 'hold'")
        app.kill()  # SIGKILL: no handler, no flush, no goodbye
        app.wait(10)
        assert tap.fallback.wait(15), tap.texts
        killed_at = tap.last_setpoint_t  # read after the fallback: by then the tap has passed all the app sent
    finally:
        stop_process(stub)
        tap.stop.set()
        tap.join(5)
    assert killed_at is not None
    fallback_at = next(t for t, text in tap.texts if text == FALLBACK_TEXT)
    # The vehicle leaves OFFBOARD on its own clock, as PX4 does: nothing re-sent the last setpoint for the app.
    assert fallback_at - killed_at == pytest.approx(OFFBOARD_LOSS_S, abs=0.05)

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        flight = open_log(log)
        states = [r.state.t for r in flight.records(STATE)]
    assert not flight.complete and any(issubclass(w.category, TruncatedLogWarning) for w in caught)
    assert states == sorted(states) and len(states) > 1000
    assert 0 <= killed_at - states[-1] < 1.2  # the log keeps all but the last flush period (1 s of vehicle time)


# -- the autopilot restarted ---------------------------------------------------------------------------------------


def test_an_autopilot_restarted_mid_flight_ends_the_flight_in_one_line_and_is_not_flown(tmp_path, started):
    app_port = free_port()
    tap = Tap(app_port)
    tap.start()
    stub = started(_stub(tap.vehicle_port, "--speed", "max"))
    restarted = None
    try:
        app, log = _app_until(started, tmp_path, app_port, "segment 2/3 'hold'")
        stub.kill()
        stub.wait(10)
        setpoints_before = tap.setpoints
        # a new boot: disarmed, on the ground, clock at 0
        restarted = started(_stub(tap.vehicle_port, "--speed", "max"))
        stdout, stderr = app.communicate(timeout=60)
    finally:
        stop_process(stub)
        if restarted is not None:
            stop_process(restarted)
        tap.stop.set()
        tap.join(5)
    assert app.returncode == 1, stderr
    assert "Traceback" not in stderr
    outcome = [line for line in stdout.splitlines() if line.startswith("NOT completed: ")]
    assert outcome == ["NOT completed: failsafe: stale telemetry: no attitude and position sample for 0.5 s"], stdout
    # The rebooted vehicle's samples are older than the flight's, so none is taken and no setpoint goes to it.
    assert tap.setpoints - setpoints_before <= 2
    assert open_log(log).complete
