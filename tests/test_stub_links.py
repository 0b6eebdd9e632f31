"""PX4 SITL's instances and its ground-station link, on the wire: system id N + 1, a second socket with the GCS
streams that takes commands for the same vehicle (acknowledged there), and failsafes injected at a simulated time.

Fixed PX4 ports are never bound here (a real PX4 may run beside the tests): port arithmetic is checked as a pure
function, and the sockets are free ports. Times are the vehicle's; waits are on messages, bounded by timeouts.
"""

from __future__ import annotations

import asyncio
import collections
import contextlib
import re
import socket
import subprocess
import sys
from collections.abc import AsyncIterator

import pytest
from pymavlink.dialects.v20 import common as mavlink
from test_stub_pymavlink import TIMEOUT, Client, Pilot, is_type, until

from offboard.builtin_sim import BuiltinSimulator
from sitl_stub import cli
from sitl_stub.commander import FAILSAFE_TEXT, Mode
from sitl_stub.simulator import Simulator

LOITER, RTL, OFFBOARD = int(Mode.AUTO_LOITER), int(Mode.AUTO_RTL), int(Mode.OFFBOARD)
SET_MODE = mavlink.MAV_CMD_DO_SET_MODE


@contextlib.asynccontextmanager
async def two_links(speed: float | str = 10.0, **kwargs) -> AsyncIterator[tuple[Simulator, Client, Client]]:
    """A simulator with both links, an offboard client and a ground station, each once it has heard the vehicle."""
    onboard, gcs = await Client.open(), await Client.open()
    try:
        async with Simulator(port=onboard.port, local_port=0, gcs_port=gcs.port, speed=speed, **kwargs) as sim:
            await onboard.receive(is_type("HEARTBEAT"))
            await gcs.receive(is_type("HEARTBEAT"))
            yield sim, onboard, gcs
    finally:
        onboard.close()
        gcs.close()


def test_ports_follow_px4s_instances_and_free_ports_keep_off_px4s():
    assert cli.resolve_ports(0, None, None, None, None) == cli.Ports(14540, 14580, 14550, 18570)
    assert cli.resolve_ports(3, None, None, None, None) == cli.Ports(14543, 14583, 14550, 18573)
    assert cli.resolve_ports(3, 5000, 6000, None, None) == cli.Ports(5000, 6000, 14550, 18573)
    assert cli.resolve_ports(0, None, 0, None, None) == cli.Ports(14540, 0, None, 0)  # a launcher's free port
    assert cli.resolve_ports(2, None, 0, 7000, None) == cli.Ports(14542, 0, 7000, 0)
    assert cli.resolve_ports(2, None, None, 0, None).gcs is None  # --gcs-port 0: no such link


async def test_both_links_speak_for_one_vehicle_with_its_instance_id_and_their_own_streams():
    async with two_links(sysid=4) as (sim, onboard, gcs):
        assert onboard.vehicle == ("127.0.0.1", sim.local_port) and gcs.vehicle == ("127.0.0.1", sim.gcs_local_port)
        assert sim.local_port != sim.gcs_local_port and sim.gcs_port == gcs.port
        counts: dict[str, collections.Counter[str]] = {"onboard": collections.Counter(), "gcs": collections.Counter()}
        for name, client in (("onboard", onboard), ("gcs", gcs)):
            first, _ = await client.receive(is_type("ATTITUDE"))
            while True:
                msg, before = await client.receive(is_type("ATTITUDE"))
                counts[name].update(m.get_type() for m in [*before, msg])
                assert msg.get_srcSystem() == 4 and all(m.get_srcSystem() == 4 for m in before)
                if msg.time_boot_ms - first.time_boot_ms >= 2000:
                    break
        # two simulated seconds: PX4's onboard rates on one, its GCS rates on the other (±1 for the window's edges)
        expected = {
            "onboard": {"ATTITUDE": 200, "HIGHRES_IMU": 100, "LOCAL_POSITION_NED": 60, "ODOMETRY": 60, "TIMESYNC": 20},
            "gcs": {"ATTITUDE": 100, "LOCAL_POSITION_NED": 100, "ATTITUDE_TARGET": 100, "GPS_RAW_INT": 10},
        }
        for name, rates in expected.items():
            for kind, n in rates.items():
                assert abs(counts[name][kind] - n) <= 1, (name, kind, counts[name])
        assert not {"HIGHRES_IMU", "ODOMETRY", "TIMESYNC", "SYSTEM_TIME"} & set(counts["gcs"])
        assert 1 <= counts["gcs"]["SYS_STATUS"] <= 3 and 9 <= counts["onboard"]["SYS_STATUS"] <= 11


async def test_a_ground_station_commands_hold_mid_flight_and_is_answered_on_its_own_link():
    async with two_links("max") as (sim, onboard, gcs):
        pilot = Pilot(onboard)
        await until(lambda: pilot.t_ms >= 2000, onboard)
        assert sim.commander.mode is Mode.OFFBOARD and sim.commander.armed and sim.plant.state.p[2] < -1.0
        gcs.command(SET_MODE, 1, 4, 3)  # AUTO.LOITER, as QGC's Hold button
        ack = await gcs.ack(SET_MODE)
        assert ack.result == mavlink.MAV_RESULT_ACCEPTED and (ack.target_system, ack.target_component) == (255, 190)
        assert sim.commander.mode is Mode.AUTO_LOITER  # obeyed at once, though setpoints keep coming
        hb, before = await onboard.receive(is_type("HEARTBEAT"))
        assert hb.custom_mode == LOITER and hb.base_mode & 128
        assert not any(m.get_type() == "COMMAND_ACK" and m.command == SET_MODE for m in before)
        held = sim.plant.state.p
        await until(lambda: pilot.t_ms >= 3000, onboard)
        assert sim.commander.mode is Mode.AUTO_LOITER and abs(sim.plant.state.p[2] - held[2]) < 0.3


async def test_a_failsafe_at_a_simulated_time_switches_to_return_in_px4s_words():
    async with two_links("max", failsafes=[(2.0, Mode.AUTO_RTL)]) as (sim, onboard, gcs):
        pilot = Pilot(onboard)
        gcs.hello()
        await until(lambda: pilot.t_ms >= 1500, onboard)
        assert sim.commander.mode is Mode.OFFBOARD
        # PX4 puts its mavlink_log on every link a ground station has been heard on, and only there.
        text, _ = await gcs.receive(lambda m: m.get_type() == "STATUSTEXT" and m.text == FAILSAFE_TEXT)
        assert text.severity == mavlink.MAV_SEVERITY_CRITICAL
        await until(lambda: pilot.heartbeats and pilot.heartbeats[-1][1].custom_mode != OFFBOARD, onboard)
        assert pilot.texts == []
        t_ms, hb = pilot.heartbeats[-1]  # stamped with the attitude before it: up to 20 ms early
        assert hb.custom_mode == RTL and hb.system_status == mavlink.MAV_STATE_CRITICAL and 1980 <= t_ms <= 3004
        assert sim.commander.mode is Mode.AUTO_RTL and sim.commander.armed


def test_cli_failsafe_option_is_time_and_kind():
    parse = cli.build_parser().parse_args
    assert parse(["--failsafe-at", "12.5:rtl", "--failsafe-at", "3:HOLD"]).failsafe_at == [
        (12.5, Mode.AUTO_RTL),
        (3.0, Mode.AUTO_LOITER),
    ]


@pytest.mark.parametrize("value", ["12", "x:rtl", "-1:land", "3:posctl", "nan:hold"])
def test_cli_bad_failsafe_is_one_line_and_exit_2(value):
    out = subprocess.run(
        [sys.executable, "-m", "sitl_stub", "--failsafe-at", value], capture_output=True, text=True, timeout=60
    )
    assert out.returncode == 2 and out.stderr.count("\n") == 1 and "--failsafe-at" in out.stderr


@pytest.mark.parametrize("args", [("--instance", "255"), ("--instance", "-1"), ("--parent-pid", "1")])
def test_cli_bad_instance_or_parent_is_one_line_and_exit_2(args):
    out = subprocess.run([sys.executable, "-m", "sitl_stub", *args], capture_output=True, text=True, timeout=60)
    assert out.returncode == 2 and out.stderr.count("\n") == 1 and "Traceback" not in out.stderr


def test_cli_instance_with_free_ports_prints_both_links_and_its_system_id():
    with contextlib.ExitStack() as stack:
        socks = [stack.enter_context(socket.socket(socket.AF_INET, socket.SOCK_DGRAM)) for _ in range(2)]
        for sock in socks:
            sock.bind(("127.0.0.1", 0))
            sock.settimeout(TIMEOUT)
        port, gcs_port = (sock.getsockname()[1] for sock in socks)
        args = ["--instance", "3", "--local-port", "0", "--port", str(port), "--gcs-port", str(gcs_port)]
        proc = subprocess.Popen(
            [sys.executable, "-m", "sitl_stub", *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
        )
        try:
            line = proc.stdout.readline()
            link = r"127\.0\.0\.1:(\d+) -> 127\.0\.0\.1:(\d+)"
            m = re.fullmatch(rf"sitl-stub: udp {link} gcs {link} sysid 4\n", line)
            assert m and (int(m.group(2)), int(m.group(4))) == (port, gcs_port), line
            for sock, local in zip(socks, (m.group(1), m.group(3)), strict=True):
                data, addr = sock.recvfrom(65536)
                heartbeats = [x for x in mavlink.MAVLink(None).parse_buffer(data) or [] if x.get_type() == "HEARTBEAT"]
                assert addr == ("127.0.0.1", int(local)) and heartbeats and heartbeats[0].get_srcSystem() == 4
            proc.terminate()
            _, err = proc.communicate(timeout=TIMEOUT)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
    assert proc.returncode == 0 and "Traceback" not in err


async def test_builtin_simulator_as_an_instance_with_a_ground_station_link():
    app, gcs = await Client.open(), await Client.open()
    try:
        async with BuiltinSimulator(app.port, speed="10", instance=2, gcs_port=gcs.port) as sim:
            assert sim.sysid == 3 and sim.local_port and sim.gcs_local_port and sim.local_port != sim.gcs_local_port
            hb, _ = await gcs.receive(is_type("HEARTBEAT"), 30.0)
            assert hb.get_srcSystem() == 3 and gcs.vehicle == ("127.0.0.1", sim.gcs_local_port)
            await app.receive(is_type("HEARTBEAT"), 30.0)
            assert app.vehicle == ("127.0.0.1", sim.local_port)
            gcs.command(SET_MODE, 1, 3, 0, target=(3, 1))
            assert (await gcs.ack(SET_MODE)).result == mavlink.MAV_RESULT_ACCEPTED
            hb, _ = await app.receive(lambda m: m.get_type() == "HEARTBEAT" and m.custom_mode == int(Mode.POSCTL))
            assert hb.get_srcSystem() == 3
    finally:
        app.close()
        gcs.close()


async def test_builtin_simulator_default_has_no_ground_station_link():
    app = await Client.open()
    try:
        async with BuiltinSimulator(app.port, speed="10") as sim:
            assert (sim.sysid, sim.gcs_local_port) == (1, None) and "--parent-pid" in sim.args
            await asyncio.wait_for(app.receive(is_type("HEARTBEAT")), 30.0)
    finally:
        app.close()
