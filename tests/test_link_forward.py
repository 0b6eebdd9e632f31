"""Forwarding a ground station through the app's link, over real loopback sockets and a pty, with real MAVLink bytes.

A fake ground station (the fake autopilot's socket, speaking as system 255, component 190) sits on a forward
endpoint. What the autopilot sends reaches it byte for byte, what it sends reaches the autopilot byte for byte, the
app's own traffic stays between the app and the autopilot, and the autopilot's answer to the ground station's
command never answers the app's pending command of the same id.
"""

from __future__ import annotations

import asyncio

import pytest
from fake_autopilot import FakeAutopilot, FrameWaiter, ManualClock
from pymavlink.dialects.v20 import common as mavlink
from stream_fakes import PtyAutopilot
from vehicle_waits import wait_heartbeat

from offboard.link.transport import LinkError, MavlinkLink
from offboard.link.url import LinkUrlError
from offboard.vehicle import CommandRefused, Vehicle

pytestmark = pytest.mark.timeout(20)

GCS_SYSID, GCS_COMPID = 255, 190
DO_SET_MODE = mavlink.MAV_CMD_DO_SET_MODE


@pytest.fixture
async def autopilot():
    peer = await FakeAutopilot().start()
    yield peer
    peer.close()


@pytest.fixture
async def gcs():
    peer = await FakeAutopilot(GCS_SYSID, GCS_COMPID).start()
    yield peer
    peer.close()


def _udpout(peer: FakeAutopilot) -> str:
    host, port = peer.address
    return f"udpout://{host}:{port}"


def _gcs_heartbeat(gcs: FakeAutopilot, to=None) -> bytes:
    data = gcs.pack(mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 4, 3))
    gcs.send_raw(data, to)
    return data


async def test_every_frame_is_relayed_both_ways_byte_for_byte(autopilot, gcs):
    frames = FrameWaiter()
    async with MavlinkLink("udpin://127.0.0.1:0", clock=ManualClock(), on_frame=frames, forward=[_udpout(gcs)]) as link:
        (forward,) = link.forwards
        autopilot.heartbeat(link.local_address)
        await link.wait_autopilot(2)
        tick = autopilot.pack(mavlink.MAVLink_attitude_quaternion_message(5, 1, 0, 0, 0, 0, 0, 0, [0.0] * 4))
        tick += autopilot.pack(mavlink.MAVLink_local_position_ned_message(5, 0, 0, 0, 0, 0, 0))
        autopilot.send_raw(tick)  # one datagram, two frames
        await gcs.expect("LOCAL_POSITION_NED")
        rx = [f.data for f in frames.frames if f.direction == "rx"]
        assert [d for d, _ in gcs.datagrams] == rx  # the autopilot's datagrams, unchanged, and nothing of the app's
        assert gcs.received("HEARTBEAT")[0].get_srcComponent() == 1

        up = _gcs_heartbeat(gcs, gcs.peer)  # answers where the relay spoke from
        cmd = gcs.pack(mavlink.MAVLink_command_long_message(1, 1, mavlink.MAV_CMD_REQUEST_MESSAGE, 0, 148, *[0] * 6))
        gcs.send_raw(b"noise" + cmd)  # the noise is not relayed; the frame after it is
        await autopilot.expect("COMMAND_LONG")
        relayed = [d for d, _ in autopilot.datagrams if d in (up, cmd)]
        assert relayed == [up, cmd]
        assert all(addr == link.local_address or addr[1] == link.local_address[1] for _, addr in autopilot.datagrams)
        assert all(f.data not in (up, cmd) for f in frames.frames)  # not the app's traffic: not in its record

        c = forward.counters
        assert (c.to_gcs_frames, c.to_gcs_bytes) == (3, sum(map(len, rx)))
        assert (c.from_gcs_frames, c.from_gcs_bytes, c.from_gcs_bad) == (2, len(up) + len(cmd), 1)
        assert link.counters.messages_in == 3  # the ground station's frames are not read by the app
        assert c.as_dict()["to_gcs_dropped"] == 0


async def test_a_udpin_endpoint_waits_for_the_ground_station_and_counts_what_it_could_not_send(autopilot, gcs):
    frames = FrameWaiter()
    async with MavlinkLink(
        "udpin://127.0.0.1:0", clock=ManualClock(), on_frame=frames, forward=["udpin://127.0.0.1:0"]
    ) as link:
        (forward,) = link.forwards
        autopilot.heartbeat(link.local_address)
        await link.wait_autopilot(2)
        assert forward.counters.to_gcs_dropped == 1  # nobody to send to yet

        _gcs_heartbeat(gcs, forward.local_address)
        await autopilot.expect("HEARTBEAT", lambda m: m.get_srcSystem() == GCS_SYSID)
        autopilot.attitude(7)
        await gcs.expect("ATTITUDE_QUATERNION")
        assert (forward.counters.to_gcs_frames, forward.counters.from_gcs_frames) == (1, 1)


async def test_the_autopilots_ack_to_the_ground_station_never_answers_the_apps_command(autopilot, gcs):
    frames = FrameWaiter()
    async with MavlinkLink("udpin://127.0.0.1:0", clock=ManualClock(), on_frame=frames, forward=[_udpout(gcs)]) as link:
        vehicle = Vehicle(link, command_timeout=5.0)  # no retry within the test
        autopilot.heartbeat(link.local_address)
        await wait_heartbeat(vehicle, 2)
        apps = asyncio.create_task(vehicle.commands.command("hold", DO_SET_MODE, 1, 4, 3))
        mine = await autopilot.expect("COMMAND_LONG")
        assert (mine.get_srcSystem(), mine.get_srcComponent()) == (1, 191)

        # The ground station sends the same command through the relay; the autopilot refuses it, to the ground
        # station: COMMAND_ACK with target 255/190, from 1/1, on the app's link.
        gcs.send(mavlink.MAVLink_command_long_message(1, 1, DO_SET_MODE, 0, 1, 6, 0, 0, 0, 0, 0), gcs.peer)
        theirs = await autopilot.expect("COMMAND_LONG", lambda m: m.get_srcSystem() == GCS_SYSID)
        autopilot.ack(theirs, mavlink.MAV_RESULT_DENIED)
        ack_for_gcs = await gcs.expect("COMMAND_ACK")  # relayed: the link has read it (in the same call)
        assert (ack_for_gcs.target_system, ack_for_gcs.target_component) == (GCS_SYSID, GCS_COMPID)

        autopilot.ack(mine, mavlink.MAV_RESULT_ACCEPTED)
        ack = await asyncio.wait_for(apps, 2)  # had the DENIED been taken for ours, this would be CommandRefused
        assert (ack.result, ack.tries) == (mavlink.MAV_RESULT_ACCEPTED, 1)
        vehicle.close()


def _ack(command: int, result: int, target_system: int, target_component: int) -> mavlink.MAVLink_message:
    return mavlink.MAVLink_command_ack_message(command, result, 0, 0, target_system, target_component)


@pytest.mark.parametrize(
    ("sender", "target", "ours"),
    [
        ((1, 1), (1, 191), True),  # named us
        ((1, 1), (0, 0), True),  # named nobody: a MAVLink 1 ack, or an autopilot that leaves the extensions out
        ((1, 1), (255, 190), False),  # the ground station's
        ((1, 1), (1, 195), False),  # another component of our system (MAVSDK's companion id)
        ((1, 1), (7, 0), False),  # another system, any component
        ((2, 1), (1, 191), False),  # from another autopilot
        ((1, 2), (1, 191), False),  # from another component of the autopilot's system
    ],
)
async def test_an_ack_is_ours_only_from_the_autopilot_and_for_us(autopilot, sender, target, ours):
    async with MavlinkLink("udpin://127.0.0.1:0", clock=ManualClock()) as link:
        vehicle = Vehicle(link, command_timeout=5.0)
        autopilot.heartbeat(link.local_address)
        await wait_heartbeat(vehicle, 2)
        pending = asyncio.create_task(vehicle.commands.command("land", mavlink.MAV_CMD_NAV_LAND))
        await autopilot.expect("COMMAND_LONG")
        for sysid_compid, target_ids, result in (
            (sender, target, mavlink.MAV_RESULT_DENIED),
            ((1, 1), (1, 191), mavlink.MAV_RESULT_ACCEPTED),  # then the real answer
        ):
            ack = autopilot.pack(_ack(mavlink.MAV_CMD_NAV_LAND, result, *target_ids), *sysid_compid)
            link.handle_datagram(ack, autopilot.address)
        if ours:
            with pytest.raises(CommandRefused, match="DENIED"):
                await asyncio.wait_for(pending, 2)
        else:
            assert (await asyncio.wait_for(pending, 2)).result == mavlink.MAV_RESULT_ACCEPTED
        vehicle.close()


async def test_a_serial_link_relays_whole_frames_between_its_own(gcs):
    pty = PtyAutopilot()
    frames = FrameWaiter()
    try:
        async with MavlinkLink(
            f"serial://{pty.path}:921600", clock=ManualClock(), on_frame=frames, forward=[_udpout(gcs)]
        ) as link:
            (forward,) = link.forwards
            hb = pty.fake.pack(mavlink.MAVLink_heartbeat_message(2, 12, 1, 0, 3, 3))
            att = pty.fake.pack(mavlink.MAVLink_attitude_quaternion_message(5, 1, 0, 0, 0, 0, 0, 0, [0.0] * 4))
            pty.write(hb + att[:9])
            await gcs.expect("HEARTBEAT")
            pty.write(att[9:])
            await gcs.expect("ATTITUDE_QUATERNION")
            assert [d for d, _ in gcs.datagrams] == [hb, att]  # whole frames, though the line cut one

            up = []
            for i in range(20):  # the app's own frames go on the same line meanwhile
                up.append(_gcs_heartbeat(gcs, gcs.peer))
                link.send(link.codec.ping_encode(i, i, 1, 1))
                await asyncio.sleep(0)  # let the relay take its turns between the app's sends
            from_gcs = [await pty.fake.expect("HEARTBEAT", lambda m: m.get_srcSystem() == GCS_SYSID) for _ in range(20)]
            assert [bytes(m.get_msgbuf()) for m in from_gcs] == up
            await pty.fake.expect("PING", lambda m: m.seq == 19)
            assert [m.seq for m in pty.fake.received("PING")] == list(range(19))
            assert pty.fake.received("BAD_DATA") == []
            assert forward.counters.from_gcs_frames == 20
    finally:
        pty.close()


async def test_a_bad_forward_url_or_port_is_one_line_and_opens_nothing(gcs):
    with pytest.raises(LinkUrlError, match=r"^bad connection URL 'udp://:14550': udp:// is deprecated"):
        MavlinkLink("udpin://127.0.0.1:0", forward=["udp://:14550"])
    async with MavlinkLink("udpin://127.0.0.1:0") as taken:
        port = taken.local_address[1]
        link = MavlinkLink("udpin://127.0.0.1:0", forward=[f"udpin://127.0.0.1:{port}"])
        with pytest.raises(LinkError, match=rf"^cannot open udpin://127.0.0.1:{port}: Address already in use$"):
            await link.start()
