"""sitl_stub on the wire, driven by a raw pymavlink client over loopback UDP: what PX4's offboard link does.

Times are simulated time (the vehicle's time_boot_ms); waits are on messages, bounded by timeouts.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import os
import re
import signal
import socket
import struct
import subprocess
import sys
from collections.abc import AsyncIterator, Callable
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import common as mavlink

from sitl_stub import params
from sitl_stub.commander import Mode
from sitl_stub.simulator import Simulator
from sitl_stub.vehicle import VehicleConfig, Wind

NAN = math.nan
ATT_Q = mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION
LPN = mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED
OFFBOARD, POSCTL = int(Mode.OFFBOARD), int(Mode.POSCTL)
TIMEOUT = 10.0

Messages = list[mavlink.MAVLink_message]


class Client(asyncio.DatagramProtocol):
    """A ground station on one UDP socket (sysid 255, compid 190), with a queue of received messages. It says so
    (:meth:`hello`, a GCS heartbeat) once it has heard the vehicle, as QGroundControl does: PX4 sends STATUSTEXT only
    to links a ground station has been heard on."""

    def __init__(self) -> None:
        self.parser = mavlink.MAVLink(None)
        self.parser.robust_parsing = True
        self.packer = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
        self.inbox: asyncio.Queue[mavlink.MAVLink_message] = asyncio.Queue()
        self.vehicle: tuple[str, int] | None = None
        self.on_datagram: Callable[[Messages], None] | None = None
        self.transport: asyncio.DatagramTransport | None = None

    @classmethod
    async def open(cls) -> Client:
        loop = asyncio.get_running_loop()
        _, client = await loop.create_datagram_endpoint(cls, local_addr=("127.0.0.1", 0))
        return client

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self.transport = transport  # type: ignore[assignment]

    @property
    def port(self) -> int:
        return self.transport.get_extra_info("sockname")[1]

    def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
        self.vehicle = addr
        messages = self.parser.parse_buffer(data) or []
        if self.on_datagram is not None:
            self.on_datagram(messages)
        for msg in messages:
            self.inbox.put_nowait(msg)

    def send(self, msg: mavlink.MAVLink_message) -> None:
        self.send_raw(msg.pack(self.packer))
        self.packer.seq = (self.packer.seq + 1) & 0xFF

    def send_raw(self, data: bytes) -> None:
        assert self.vehicle is not None, "the vehicle has not been heard yet"
        self.transport.sendto(data, self.vehicle)

    def hello(self) -> None:
        self.send(mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3))

    def command(self, cmd: int, *p: float, target: tuple[int, int] = (1, 1)) -> None:
        p7 = list(p) + [NAN] * (7 - len(p))
        self.send(mavlink.MAVLink_command_long_message(target[0], target[1], cmd, 0, *p7))

    async def receive(self, match: Callable[[mavlink.MAVLink_message], bool], timeout: float = TIMEOUT):
        """The next message ``match`` accepts, and every message received before it."""
        before: Messages = []
        async with asyncio.timeout(timeout):
            while True:
                msg = await self.inbox.get()
                if match(msg):
                    return msg, before
                before.append(msg)

    async def ack(self, cmd: int, timeout: float = TIMEOUT) -> mavlink.MAVLink_message:
        msg, _ = await self.receive(lambda m: m.get_type() == "COMMAND_ACK" and m.command == cmd, timeout)
        return msg

    def close(self) -> None:
        self.transport.close()


def stamp_ms(msg: mavlink.MAVLink_message) -> int:
    """The vehicle time of a telemetry message (ms), -1 for messages without one."""
    if hasattr(msg, "time_boot_ms"):
        return msg.time_boot_ms
    return msg.time_usec // 1000 if hasattr(msg, "time_usec") else -1


def is_type(name: str) -> Callable[[mavlink.MAVLink_message], bool]:
    return lambda m: m.get_type() == name


@contextlib.asynccontextmanager
async def stub(
    speed: float | str = 10.0, ground_station: bool = True, **kwargs
) -> AsyncIterator[tuple[Simulator, Client]]:
    """A simulator sending to a fresh client, and that client once it has heard the vehicle (and, as a
    ``ground_station``, said hello)."""
    client = await Client.open()
    try:
        async with Simulator(port=client.port, local_port=0, speed=speed, **kwargs) as sim:
            await client.receive(is_type("HEARTBEAT"))
            if ground_station:
                client.hello()
            yield sim, client
    finally:
        client.close()


async def arm_in_hold_once_ready(client: Client) -> None:
    """Wait for the pre-arm checks, then arm where the stub boots, in Hold on the ground (PX4 arms there); the ack
    must be ACCEPTED."""
    ready = mavlink.MAV_SYS_STATUS_PREARM_CHECK
    await client.receive(lambda m: m.get_type() == "SYS_STATUS" and m.onboard_control_sensors_health & ready)
    client.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert (await client.ack(mavlink.MAV_CMD_COMPONENT_ARM_DISARM)).result == mavlink.MAV_RESULT_ACCEPTED


def attitude_target(time_boot_ms: int, thrust: float, mask: int = 7, q=(1.0, 0.0, 0.0, 0.0)):
    return mavlink.MAVLink_set_attitude_target_message(time_boot_ms, 1, 1, mask, list(q), 0.0, 0.0, 0.0, thrust)


# --- link behaviour -------------------------------------------------------------------------------------------------


async def test_heartbeat_goes_out_before_any_traffic_and_says_px4_quadrotor():
    client = await Client.open()
    try:
        async with Simulator(port=client.port, local_port=0, speed=10.0) as sim:
            hb, _ = await client.receive(is_type("HEARTBEAT"))
            assert client.vehicle == ("127.0.0.1", sim.local_port) and sim.peer is None
            assert (hb.get_srcSystem(), hb.get_srcComponent()) == (1, 1)
            assert (hb.type, hb.autopilot, hb.mavlink_version) == (2, 12, 3)
            assert hb.base_mode == 29 and hb.custom_mode == int(Mode.AUTO_LOITER) and hb.system_status == 3
            assert hb.get_header().mlen and hb.get_msgbuf()[0] == 0xFD  # MAVLink 2
    finally:
        client.close()


async def test_locks_onto_the_first_sender_and_answers_from_the_same_socket():
    async with stub(ground_station=False) as (sim, listener):
        other = await Client.open()
        try:
            other.vehicle = listener.vehicle
            other.send(mavlink.MAVLink_ping_message(123, 7, 0, 0))
            ping, _ = await other.receive(is_type("PING"))
            assert (ping.time_usec, ping.seq, ping.target_system, ping.target_component) == (123, 7, 255, 190)
            await other.receive(is_type("HEARTBEAT"))  # telemetry now goes to the peer
            assert sim.peer == ("127.0.0.1", other.port) and other.vehicle == listener.vehicle
        finally:
            other.close()


async def test_garbage_is_counted_and_ignored():
    async with stub(ground_station=False) as (sim, client):
        good = mavlink.MAVLink_ping_message(1, 1, 0, 0).pack(client.packer)
        bad_crc = bytearray(good)
        bad_crc[-1] ^= 0xFF
        client.send_raw(os.urandom(64).replace(b"\xfd", b"\x00").replace(b"\xfe", b"\x00"))
        client.send_raw(bytes(bad_crc))
        client.send_raw(good[:-4])  # cut off
        client.send_raw(b"\xfd\xff" + b"\x00" * 8)  # a header that announces 255 bytes
        client.send(mavlink.MAVLink_ping_message(99, 2, 0, 0))
        await client.receive(lambda m: m.get_type() == "PING" and m.time_usec == 99)
        assert sim.link_counters.bad_data >= 4
        assert sim.link_counters.messages_in == 1  # only the good ping got through


async def test_hostile_values_are_answered_not_fatal():
    async with stub() as (sim, client):
        client.command(512, math.inf)
        assert (await client.ack(512)).result == mavlink.MAV_RESULT_DENIED
        client.command(511, ATT_Q, 1e30)
        assert (await client.ack(511)).result == mavlink.MAV_RESULT_ACCEPTED
        client.command(510, ATT_Q)
        interval, _ = await client.receive(is_type("MESSAGE_INTERVAL"))
        assert interval.interval_us == 2**31 - 1
        client.command(176, math.nan, math.inf, -math.inf)
        assert (await client.ack(176)).result == mavlink.MAV_RESULT_ACCEPTED
        client.send(
            mavlink.MAVLink_command_int_message(1, 1, 6, 192, 0, 0, NAN, NAN, NAN, NAN, 2**31 - 1, 2**31 - 1, NAN)
        )
        assert (await client.ack(192)).result == mavlink.MAV_RESULT_ACCEPTED
        client.send(attitude_target(0, math.inf, 7, (NAN, 0.0, 0.0, 0.0)))
        client.send(mavlink.MAVLink_param_set_message(1, 1, b"COM_OF_LOSS_T", NAN, 9))
        value, _ = await client.receive(is_type("PARAM_VALUE"))
        assert value.param_value == 1.0  # refused
        assert sim.link_counters.rejected == 0


async def test_timesync_request_is_answered_with_vehicle_time():
    async with stub() as (sim, client):
        client.send(mavlink.MAVLink_timesync_message(0, 424242))
        reply, _ = await client.receive(lambda m: m.get_type() == "TIMESYNC" and m.ts1 == 424242)
        assert 0 < reply.tc1 <= sim.time_s * 1e9 + 1
        periodic, _ = await client.receive(lambda m: m.get_type() == "TIMESYNC" and m.tc1 == 0)
        assert periodic.ts1 % 4_000_000 == 0  # the vehicle's own request, stamped on its 250 Hz tick


# --- commands -------------------------------------------------------------------------------------------------------


async def test_unknown_command_is_unsupported():
    async with stub() as (_, client):
        client.command(31010, 1)  # MAV_CMD_USER_1
        assert (await client.ack(31010)).result == mavlink.MAV_RESULT_UNSUPPORTED


async def test_wrong_target_fails_unless_the_target_was_heard():
    async with stub() as (sim, client):
        client.command(400, 1, target=(2, 1))
        ack = await client.ack(400)
        assert ack.result == mavlink.MAV_RESULT_FAILED and (ack.target_system, ack.target_component) == (255, 190)
        client.command(400, 1, target=(1, 100))
        assert (await client.ack(400)).result == mavlink.MAV_RESULT_FAILED
        client.command(400, 1, target=(255, 190))  # a component heard on the link: forwarded, not answered
        client.command(31010, target=(1, 1))
        _, before = await client.receive(lambda m: m.get_type() == "COMMAND_ACK" and m.command == 31010)
        assert not any(m.get_type() == "COMMAND_ACK" for m in before)  # acks come in order: none for the 400
        assert not sim.commander.armed and sim.counters.foreign == 1


async def test_request_message_sends_the_message_before_accepted():
    async with stub() as (_, client):
        for msg_id, name in ((148, "AUTOPILOT_VERSION"), (242, "HOME_POSITION"), (ATT_Q, "ATTITUDE_QUATERNION")):
            client.command(512, msg_id)
            ack, before = await client.receive(lambda m: m.get_type() == "COMMAND_ACK" and m.command == 512)
            assert ack.result == mavlink.MAV_RESULT_ACCEPTED
            assert before and before[-1].get_type() == name
        client.command(512, 9999)
        assert (await client.ack(512)).result == mavlink.MAV_RESULT_DENIED
        client.command(520, 1, target=(0, 0))  # legacy autopilot-capabilities request, broadcast
        ack, before = await client.receive(lambda m: m.get_type() == "COMMAND_ACK" and m.command == 520)
        assert ack.result == mavlink.MAV_RESULT_ACCEPTED and before[-1].get_type() == "AUTOPILOT_VERSION"
        version = before[-1]
        assert version.capabilities & mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
        assert version.flight_sw_version >> 16 == 0x010F  # 1.15


async def test_set_message_interval_changes_rates_on_sim_time():
    async with stub() as (_, client):
        client.command(511, mavlink.MAVLINK_MSG_ID_HEARTBEAT, 100000)
        assert (await client.ack(511)).result == mavlink.MAV_RESULT_FAILED
        client.command(511, 9999, 100000)
        assert (await client.ack(511)).result == mavlink.MAV_RESULT_FAILED
        client.command(511, mavlink.MAVLINK_MSG_ID_ATTITUDE, 50000)  # 20 Hz
        client.command(511, LPN, 10000)  # 100 Hz
        client.command(511, mavlink.MAVLINK_MSG_ID_ODOMETRY, -1)  # off
        assert (await client.ack(511)).result == mavlink.MAV_RESULT_ACCEPTED
        first, _ = await client.receive(is_type("LOCAL_POSITION_NED"))
        t0 = first.time_boot_ms + 100  # well after the change
        _, before = await client.receive(lambda m: stamp_ms(m) >= t0 + 2000)
        counts = {name: 0 for name in ("ATTITUDE", "LOCAL_POSITION_NED", "ODOMETRY")}
        for m in before:
            if m.get_type() in counts and t0 <= stamp_ms(m) < t0 + 2000:
                counts[m.get_type()] += 1
        assert counts == {"ATTITUDE": pytest.approx(40, abs=1), "LOCAL_POSITION_NED": pytest.approx(200, abs=1),
                          "ODOMETRY": 0}  # fmt: skip
        client.command(510, LPN)
        interval, _ = await client.receive(is_type("MESSAGE_INTERVAL"))
        assert (interval.message_id, interval.interval_us) == (LPN, 10000)
        client.command(510, mavlink.MAVLINK_MSG_ID_ODOMETRY)
        interval, _ = await client.receive(is_type("MESSAGE_INTERVAL"))
        assert interval.interval_us == -1


async def test_refusals_explain_themselves_in_chunked_statustext():
    async with stub() as (_, client):
        client.command(400, 1)
        await client.ack(400)
        client.command(176, 1 | 128, 4, 8)  # AUTO.FOLLOW_TARGET: nothing to follow
        ack, before = await client.receive(lambda m: m.get_type() == "COMMAND_ACK" and m.command == 176)
        assert ack.result == mavlink.MAV_RESULT_TEMPORARILY_REJECTED
        chunks = [m for m in before if m.get_type() == "STATUSTEXT"]
        assert len(chunks) == 2 and chunks[0].id == chunks[1].id != 0 and [c.chunk_seq for c in chunks] == [0, 1]
        text = "".join(c.text for c in chunks)
        assert text.startswith("Switching to AUTO.FOLLOW_TARGET") and len(chunks[0].text) == 50


async def test_set_mode_message_is_acked_as_do_set_mode():
    async with stub() as (_, client):
        client.send(mavlink.MAVLink_set_mode_message(1, 1, POSCTL))
        assert (await client.ack(176)).result == mavlink.MAV_RESULT_ACCEPTED
        hb, _ = await client.receive(is_type("HEARTBEAT"))
        assert hb.custom_mode == POSCTL and hb.base_mode == 81


async def test_command_int_reposition_in_relative_altitude():
    async with stub() as (sim, client):
        client.command(400, 1, 21196)
        await client.ack(400)
        client.command(22)
        await client.ack(22)
        await client.receive(lambda m: m.get_type() == "HEARTBEAT" and m.custom_mode == int(Mode.AUTO_LOITER))
        lat, lon, _ = sim.origin.to_global(3.0, 4.0, 0.0)
        client.send(
            mavlink.MAVLink_command_int_message(
                1, 1, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, 192, 0, 0, -1, 1, 0, NAN,
                round(lat * 1e7), round(lon * 1e7), 6.0,
            )
        )  # fmt: skip
        assert (await client.ack(192)).result == mavlink.MAV_RESULT_ACCEPTED
        assert sim.commander.leg.goal == pytest.approx((3.0, 4.0, -6.0), abs=0.01)


# --- parameters -----------------------------------------------------------------------------------------------------


def as_int(value: float) -> int:
    return struct.unpack("<i", struct.pack("<f", value))[0]


def as_float_bits(value: int) -> float:
    return struct.unpack("<f", struct.pack("<i", value))[0]


async def test_params_read_by_name_and_index_bytewise():
    async with stub() as (_, client):
        client.send(mavlink.MAVLink_param_request_read_message(1, 1, b"COM_OF_LOSS_T", -1))
        value, _ = await client.receive(is_type("PARAM_VALUE"))
        assert (value.param_id, value.param_value, value.param_type) == ("COM_OF_LOSS_T", 1.0, 9)
        index = params.Params.defaults(VehicleConfig(), params.Settings()).index("COM_OBL_RC_ACT")
        client.send(mavlink.MAVLink_param_request_read_message(1, 1, b"", index))
        value, _ = await client.receive(is_type("PARAM_VALUE"))
        assert value.param_id == "COM_OBL_RC_ACT" and value.param_type == 6 and as_int(value.param_value) == 0
        assert value.param_index == index and value.param_count == len(params.SPECS)
        client.send(mavlink.MAVLink_param_request_read_message(1, 1, b"SYS_FAILURE_EN", -1))
        value, _ = await client.receive(is_type("PARAM_VALUE"))
        assert as_int(value.param_value) == 0


async def test_param_set_takes_effect_and_is_echoed():
    async with stub() as (sim, client):
        client.send(mavlink.MAVLink_param_set_message(1, 1, b"MIS_TAKEOFF_ALT", 5.0, 9))
        value, _ = await client.receive(is_type("PARAM_VALUE"))
        assert (value.param_id, value.param_value) == ("MIS_TAKEOFF_ALT", 5.0)
        assert sim.commander.settings.takeoff_altitude == 5.0
        client.send(mavlink.MAVLink_param_set_message(1, 1, b"COM_OBL_RC_ACT", as_float_bits(5), 6))
        value, _ = await client.receive(is_type("PARAM_VALUE"))
        assert as_int(value.param_value) == 5 and sim.commander.settings.offboard_loss_action == 5
        client.send(mavlink.MAVLink_param_set_message(1, 1, b"SIH_MASS", 1.2, 9))
        value, _ = await client.receive(is_type("PARAM_VALUE"))
        assert value.param_value == pytest.approx(1.2) and sim.plant.config.airframe.mass == pytest.approx(1.2)
        client.send(mavlink.MAVLink_param_set_message(1, 1, b"NO_SUCH_PARAM", 1.0, 9))
        text, _ = await client.receive(is_type("STATUSTEXT"))
        assert "unknown param: NO_SUCH_PARAM" in text.text


async def test_a_px4_parameter_the_stub_does_not_act_on_is_kept_and_answered():
    """PX4's EKF2_HGT_REF (INT32, 1 on SITL) and MPC_ACC_HOR (REAL32, 3.0): read, set, read back."""
    async with stub() as (sim, client):
        before = sim.commander.settings
        client.send(mavlink.MAVLink_param_request_read_message(1, 1, b"EKF2_HGT_REF", -1))
        value, _ = await client.receive(is_type("PARAM_VALUE"))
        assert (value.param_id, value.param_type, as_int(value.param_value)) == ("EKF2_HGT_REF", 6, 1)
        client.send(mavlink.MAVLink_param_set_message(1, 1, b"EKF2_HGT_REF", as_float_bits(0), 6))
        value, _ = await client.receive(is_type("PARAM_VALUE"))
        assert as_int(value.param_value) == 0
        client.send(mavlink.MAVLink_param_set_message(1, 1, b"MPC_ACC_HOR", 2.5, 9))
        value, _ = await client.receive(is_type("PARAM_VALUE"))
        assert (value.param_id, value.param_value) == ("MPC_ACC_HOR", 2.5)
        client.send(mavlink.MAVLink_param_request_read_message(1, 1, b"", value.param_index))
        again, _ = await client.receive(is_type("PARAM_VALUE"))
        assert (again.param_id, again.param_value, again.param_count) == ("MPC_ACC_HOR", 2.5, len(params.SPECS))
        assert sim.commander.settings == before


async def test_vehicle_params_change_only_while_disarmed():
    async with stub() as (sim, client):
        client.command(400, 1)
        await client.ack(400)
        client.send(mavlink.MAVLink_param_set_message(1, 1, b"SIH_MASS", 2.0, 9))
        value, before = await client.receive(is_type("PARAM_VALUE"))
        assert value.param_value == 1.0 and sim.plant.config.airframe.mass == 1.0
        assert any(m.get_type() == "STATUSTEXT" and "SIH_MASS" in m.text for m in before)


async def test_param_list_sends_hash_then_every_parameter():
    async with stub() as (_, client):
        client.send(mavlink.MAVLink_param_request_list_message(1, 1))
        seen: dict[int, str] = {}
        first, _ = await client.receive(is_type("PARAM_VALUE"))
        assert first.param_id == "_HASH_CHECK" and first.param_index == 65535  # index -1 in a uint16
        while len(seen) < len(params.SPECS):
            value, _ = await client.receive(is_type("PARAM_VALUE"))
            seen[value.param_index] = value.param_id
        assert [seen[i] for i in range(len(seen))] == [s.name for s in params.SPECS]


# --- offboard, lockstep ---------------------------------------------------------------------------------------------


class Pilot:
    """A lockstep client: answers every datagram carrying ATTITUDE_QUATERNION with exactly one SET_ATTITUDE_TARGET,
    from an altitude hold (level, PD on LOCAL_POSITION_NED), arming in OFFBOARD once 0.5 s have passed. ``mask``
    195 keeps stepping without offboard proof of life; ``poll`` asks for a HEARTBEAT before each answer."""

    def __init__(self, client: Client, target_z: float = -2.0, roll: float = 0.0) -> None:
        self.client = client
        self.target_z, self.roll = target_z, roll
        self.z = self.vz = 0.0
        self.t_ms = 0
        self.mask = 7
        self.poll = False
        self.armed = False
        self.positions: list[tuple[int, tuple[float, ...]]] = []
        self.heartbeats: list[tuple[int, mavlink.MAVLink_message]] = []
        self.texts: list[str] = []
        self.last_proof_ms = 0
        client.on_datagram = self.step

    def step(self, messages: Messages) -> None:
        att = None
        for m in messages:
            kind = m.get_msgId()
            if kind == ATT_Q:
                att = m
            elif kind == LPN:
                self.z, self.vz = m.z, m.vz
                self.positions.append((m.time_boot_ms, (m.x, m.y, m.z, m.vx, m.vy, m.vz)))
            elif kind == mavlink.MAVLINK_MSG_ID_HEARTBEAT and att is None:
                self.heartbeats.append((self.t_ms, m))
            elif kind == mavlink.MAVLINK_MSG_ID_STATUSTEXT:
                self.texts.append(m.text)
        if att is None:
            return
        self.t_ms = att.time_boot_ms
        if self.t_ms >= 500 and not self.armed:
            self.client.command(176, 1, 6, 0)
            self.client.command(400, 1)
            self.armed = True
        if self.poll:
            self.client.command(512, 0)
        thrust = min(1.0, max(0.0, 0.49 + 0.15 * (self.z - self.target_z) + 0.2 * self.vz))
        q = (math.cos(self.roll / 2), math.sin(self.roll / 2), 0.0, 0.0)
        self.client.send(attitude_target(self.t_ms, thrust, self.mask, q))
        if self.mask == 7:
            self.last_proof_ms = self.t_ms


async def until(condition: Callable[[], bool], client: Client, timeout: float = TIMEOUT) -> None:
    """Wait, message by message, until ``condition()`` holds."""
    async with asyncio.timeout(timeout):
        while not condition():
            await client.inbox.get()


async def test_offboard_loss_falls_back_to_position_mode_one_and_a_half_seconds_later():
    async with stub("max") as (sim, client):
        pilot = Pilot(client)
        await until(lambda: pilot.t_ms >= 2000, client)
        assert sim.stepping and sim.commander.mode is Mode.OFFBOARD and sim.commander.armed
        assert sim.plant.state.p[2] < -1.0
        pilot.mask, pilot.poll = 195, True  # still stepping, no longer proof of life
        await until(lambda: pilot.heartbeats and pilot.heartbeats[-1][1].custom_mode != OFFBOARD, client)
        t_ms, hb = pilot.heartbeats[-1]
        last_offboard = max(t for t, h in pilot.heartbeats if h.custom_mode == OFFBOARD)
        assert 1450 <= t_ms - pilot.last_proof_ms <= 1600 and last_offboard - pilot.last_proof_ms >= 1400
        assert hb.custom_mode == POSCTL and hb.base_mode & 128  # still armed, holding position
        pilot.mask = 7  # setpoints again: the fallback stays the user's mode
        t_back = pilot.t_ms
        await until(lambda: pilot.t_ms >= t_back + 500, client)
        assert pilot.heartbeats[-1][1].custom_mode == POSCTL


@pytest.mark.parametrize("speed", [10.0, "max"])
@pytest.mark.slow
async def test_a_client_killed_mid_flight_leaves_offboard_for_position_hold_one_and_a_half_seconds_later(speed):
    async with stub(speed, lockstep_grace=0.2) as (sim, client):
        client.command(511, mavlink.MAVLINK_MSG_ID_ATTITUDE, 4000)  # a time stamp in every datagram
        pilot = Pilot(client)
        await until(lambda: pilot.t_ms >= 2500 and sim.commander.mode is Mode.OFFBOARD, client)
        assert sim.commander.armed and sim.plant.state.p[2] < -1.0
        client.on_datagram = None  # kill -9: nothing more is sent, not even a last word
        failsafe, _ = await client.receive(lambda m: m.get_type() == "STATUSTEXT" and "Failsafe" in m.text)
        assert failsafe.text == "Failsafe activated\t"  # PX4's words
        stamped, _ = await client.receive(lambda m: m.get_type() == "ATTITUDE")
        assert stamped.time_boot_ms / 1000 - sim.commander.offboard_at == pytest.approx(1.5, abs=0.0045)
        assert sim.commander.mode is Mode.POSCTL and sim.commander.armed  # COM_OBL_RC_ACT 0, as PX4 SITL measured
        held = sim.commander.leg.goal
        await client.receive(lambda m: m.get_type() == "ATTITUDE" and m.time_boot_ms > stamped.time_boot_ms + 500)
        assert math.dist(sim.plant.state.p, held) < 0.5 and sim.commander.mode is Mode.POSCTL


GUSTY = Wind(velocity=(1.0, 0.0, 0.0), gust_std=0.8)


async def fly(client: Client) -> list[tuple[int, tuple[float, ...]]]:
    """A lockstep flight of 3 s: tilted, in gusts; LOCAL_POSITION_NED from 0.6 s on."""
    pilot = Pilot(client, roll=0.05)
    client.command(511, ATT_Q, 4000)
    client.command(511, LPN, 4000)
    await until(lambda: pilot.t_ms >= 3000, client)
    assert pilot.positions[-1][1][1] > 0.1  # rolled right, drifted east
    return [p for p in pilot.positions if 600 <= p[0] <= 3000]


async def fly_in_process(seed: int) -> list[tuple[int, tuple[float, ...]]]:
    async with stub("max", vehicle=VehicleConfig(wind=GUSTY), seed=seed) as (sim, client):
        trajectory = await fly(client)
        assert sim.stepping
        return trajectory


async def fly_in_a_child(seed: int, tmp_path: Path) -> list[tuple[int, tuple[float, ...]]]:
    """The same flight against ``python -m sitl_stub``, as the app launches it."""
    vehicle = tmp_path / "gusty.toml"
    vehicle.write_text(f"[wind]\nvelocity = {list(GUSTY.velocity)}\ngust_std = {GUSTY.gust_std}\n")
    client = await Client.open()
    args = ["--speed", "max", "--local-port", "0", "--port", str(client.port), "--seed", str(seed), "--warmup", "0"]
    proc = await asyncio.create_subprocess_exec(
        sys.executable, "-m", "sitl_stub", *args, "--vehicle", str(vehicle), stdout=subprocess.PIPE
    )
    try:
        await client.receive(is_type("HEARTBEAT"))
        return await fly(client)
    finally:
        client.close()
        proc.terminate()
        assert await proc.wait() == 0


@pytest.mark.slow
async def test_lockstep_gives_the_same_trajectory_for_the_same_seed_bit_for_bit(tmp_path: Path):
    first = await fly_in_process(7)
    assert len(first) == 601  # one LOCAL_POSITION_NED per 4 ms tick
    assert await fly_in_process(7) == first
    assert await fly_in_a_child(7, tmp_path) == first  # another process, the same flight
    assert await fly_in_process(8) != first


async def test_silent_lockstep_client_gets_real_time_and_a_stalled_one_is_released():
    async with stub("max", lockstep_grace=0.2) as (sim, client):
        first, _ = await client.receive(is_type("ATTITUDE"))
        await client.receive(lambda m: m.get_type() == "ATTITUDE" and m.time_boot_ms > first.time_boot_ms)
        assert not sim.stepping  # nothing answered: paced by the wall clock
        pilot = Pilot(client)
        await until(lambda: pilot.t_ms >= 1000, client)
        assert sim.stepping
        client.on_datagram = None  # the client stalls
        stalled_at = pilot.t_ms
        await client.receive(lambda m: m.get_type() == "ATTITUDE" and m.time_boot_ms > stalled_at + 300)
        assert not sim.stepping


# --- the command line -----------------------------------------------------------------------------------------------


def run_cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "sitl_stub", *args], capture_output=True, text=True, timeout=60)


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_cli_prints_its_ports_streams_and_exits_cleanly_on_signal(sig):
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("127.0.0.1", 0))
        sock.settimeout(TIMEOUT)
        port = sock.getsockname()[1]
        proc = subprocess.Popen(
            [sys.executable, "-m", "sitl_stub", "--local-port", "0", "--port", str(port), "--speed", "max"],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        try:
            line = proc.stdout.readline()
            m = re.fullmatch(r"sitl-stub: udp 127\.0\.0\.1:(\d+) -> 127\.0\.0\.1:(\d+) gcs off sysid 1\n", line)
            assert m and int(m.group(2)) == port
            parser = mavlink.MAVLink(None)
            data, addr = sock.recvfrom(65536)
            assert addr == ("127.0.0.1", int(m.group(1)))
            assert any(msg.get_type() == "HEARTBEAT" for msg in parser.parse_buffer(data) or [])
            proc.send_signal(sig)
            _, err = proc.communicate(timeout=TIMEOUT)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
    assert proc.returncode == 0 and "Traceback" not in err


def test_cli_bad_vehicle_file_is_one_line_and_exit_2(tmp_path: Path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[airframe]\nmass = -1.0\n")
    out = run_cli("--vehicle", str(bad), "--local-port", "0")
    assert out.returncode == 2 and out.stderr.count("\n") == 1 and "airframe.mass" in out.stderr
    assert str(bad) in out.stderr


@pytest.mark.parametrize("args", [("--speed", "fast"), ("--speed", "0"), ("--port", "0"), ("--local-port", "x")])
def test_cli_bad_argument_is_one_line_and_exit_2(args):
    out = run_cli(*args)
    assert out.returncode == 2 and out.stderr.count("\n") == 1 and "Traceback" not in out.stderr


@pytest.mark.slow
async def test_lockstep_without_a_stepping_client_runs_at_the_idle_speed():
    """A client that only watches gets ``idle_speed`` times real time: 12 s of vehicle time pass within 8 s of wall
    time at 8x (1.5 s due), which real time (1x, 12 s) could not do."""
    async with stub("max", idle_speed=8.0, ground_station=False) as (sim, client):
        await client.receive(lambda m: m.get_type() == "ATTITUDE_QUATERNION" and m.time_boot_ms >= 12_000, 8.0)
        assert not sim.stepping
