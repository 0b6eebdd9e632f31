"""Several vehicles on one link: ``autopilot_system_id`` picks one, and the others' traffic is counted and ignored.

Two fake autopilots on their own loopback sockets (systems 1 and 2) speak to one udpin link, as several vehicles do
on one radio or one simulator host; the link is asked for system 2. Then ``offboard.flight.sequence.connect``, which
``offboard fly --connect URL --sysid N`` calls: the system id reaches the link it opens, and an absent one is named
in one line.
"""

from __future__ import annotations

import asyncio

import pytest
from fake_autopilot import FakeAutopilot, FrameWaiter, ManualClock
from pymavlink.dialects.v20 import common as mavlink
from vehicle_waits import wait_heartbeat

from offboard.flight.sequence import FlightError, connect
from offboard.link.transport import LinkError, MavlinkLink
from offboard.log.recorder import Recorder
from offboard.vehicle import Vehicle

pytestmark = pytest.mark.timeout(20)


def _attitude(time_boot_ms: int) -> mavlink.MAVLink_message:
    return mavlink.MAVLink_attitude_quaternion_message(time_boot_ms, 1, 0, 0, 0, 0, 0, 0, [0.0] * 4)


@pytest.fixture
async def fleet():
    one, two = await FakeAutopilot(1).start(), await FakeAutopilot(2).start()
    yield one, two
    one.close()
    two.close()


async def test_the_chosen_autopilot_is_flown_and_the_others_are_ignored(fleet):
    one, two = fleet
    frames = FrameWaiter()
    async with MavlinkLink(
        "udpin://127.0.0.1:0", clock=ManualClock(), on_frame=frames, autopilot_system_id=2, system_id=2
    ) as link:
        seen: list[tuple[str, int]] = []
        link.subscribe(lambda msgs, t: seen.extend((m.get_type(), m.get_srcSystem()) for m in msgs))
        one.heartbeat(link.local_address)  # heard first, and an autopilot: the first-heard rule would take it
        await frames.until(lambda: link.counters.datagrams_in == 1)
        assert link.autopilot is None and link.other_autopilots == {1}

        two.heartbeat(link.local_address)
        autopilot = await link.wait_autopilot(2)
        assert autopilot.system_id == 2 and link.peer_address == two.address
        hb = await two.expect("HEARTBEAT")
        assert (hb.get_srcSystem(), hb.get_srcComponent()) == (2, 191)  # the companion of vehicle 2

        one.send(_attitude(10), link.local_address)
        one.heartbeat(link.local_address)
        two.attitude(20)  # the last: when it is seen, everything before it has been handled
        await frames.until(lambda: ("ATTITUDE_QUATERNION", 2) in seen)
        assert seen == [("HEARTBEAT", 2), ("ATTITUDE_QUATERNION", 2)]
        assert link.counters.foreign_system == 3
        assert one.received("HEARTBEAT") == []  # nothing was sent to the vehicle not chosen


async def test_without_a_system_id_the_first_autopilot_heard_is_flown(fleet):
    one, two = fleet
    async with MavlinkLink("udpin://127.0.0.1:0", clock=ManualClock()) as link:
        two.heartbeat(link.local_address)
        assert (await link.wait_autopilot(2)).system_id == 2
        one.heartbeat(link.local_address)
        await two.expect("HEARTBEAT")
        assert link.autopilot is not None and link.autopilot.system_id == 2


async def test_waiting_for_a_system_that_is_not_there_names_the_ones_that_are(fleet):
    one, two = fleet
    frames = FrameWaiter()
    async with MavlinkLink("udpin://127.0.0.1:0", on_frame=frames, autopilot_system_id=3) as link:
        one.heartbeat(link.local_address)
        two.heartbeat(link.local_address)
        two.send(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3), link.local_address, system_id=9)  # a GCS
        await frames.until(lambda: link.counters.datagrams_in == 3)
        with pytest.raises(LinkError) as info:
            await link.wait_autopilot(0.05)
    assert str(info.value) == f"no autopilot 3 on {link.url} within 0.05 s (heard autopilot system ids 1, 2, not 3)"


async def test_the_vehicle_of_the_chosen_system_takes_its_telemetry_and_acks_only(fleet):
    one, two = fleet
    frames = FrameWaiter()
    async with MavlinkLink(
        "udpin://127.0.0.1:0", clock=ManualClock(), on_frame=frames, autopilot_system_id=2, system_id=2
    ) as link:
        vehicle = Vehicle(link, command_timeout=5.0)
        two.heartbeat(link.local_address)
        await wait_heartbeat(vehicle, 2)
        one.heartbeat(link.local_address, armed=True)
        one.send(mavlink.MAVLink_local_position_ned_message(5, 9.0, 9.0, -9.0, 0, 0, 0), link.local_address)
        one.send(_attitude(5), link.local_address)
        two.position(5, (1.0, 2.0, -3.0))
        two.attitude(5)
        await frames.until(lambda: vehicle.telemetry.sample is not None)
        assert vehicle.telemetry.sample.state.x == (1.0, 2.0, -3.0) and not vehicle.telemetry.armed

        task = asyncio.create_task(vehicle.commands.arm())
        command = await two.expect("COMMAND_LONG")
        assert (command.target_system, command.target_component) == (2, 1)
        # Vehicle 1 acknowledges "our" command, addressed to us: it is not the autopilot we fly, so it does not count.
        one.send(
            mavlink.MAVLink_command_ack_message(command.command, mavlink.MAV_RESULT_DENIED, 0, 0, 2, 191),
            link.local_address,
        )
        two.ack(command, mavlink.MAV_RESULT_ACCEPTED)
        assert (await asyncio.wait_for(task, 2)).result == mavlink.MAV_RESULT_ACCEPTED
        vehicle.close()


async def _connect_to(fake: FakeAutopilot, recorder: Recorder, timeout: float) -> tuple[MavlinkLink, Vehicle]:
    """``flight.sequence.connect`` over udpout to ``fake``, asking for system 2 and speaking as it; ``fake`` answers the
    link's first heartbeat with its own."""
    task = asyncio.create_task(
        connect(f"udpout://127.0.0.1:{fake.address[1]}", recorder, timeout, autopilot_system_id=2, system_id=2)
    )
    hb = await fake.expect("HEARTBEAT")
    assert (hb.get_srcSystem(), hb.get_srcComponent()) == (2, 191)
    fake.heartbeat()
    return await task


async def test_connect_flies_the_system_asked_for(fleet, tmp_path):
    _, two = fleet
    with Recorder(tmp_path / "flight.mcap") as recorder:
        link, vehicle = await _connect_to(two, recorder, 2.0)
        try:
            assert link.autopilot is not None and link.autopilot.system_id == 2 and vehicle.link is link
        finally:
            vehicle.close()
            await link.close()


@pytest.mark.slow
async def test_connect_to_a_system_that_is_not_there_is_one_line_naming_who_is(fleet, tmp_path):
    one, _ = fleet
    with Recorder(tmp_path / "flight.mcap") as recorder, pytest.raises(FlightError) as info:
        await _connect_to(one, recorder, 1.0)
    url = f"udpout://127.0.0.1:{one.address[1]}"
    assert str(info.value) == f"no autopilot heartbeat on {url} within 1 s: heard autopilot system ids 1, not 2"


@pytest.mark.parametrize("sysid", [0, 256, -1])
def test_a_system_id_out_of_range_is_refused(sysid):
    with pytest.raises(ValueError, match=rf"^autopilot_system_id {sysid} is not 1-255$"):
        MavlinkLink("udpin://127.0.0.1:0", autopilot_system_id=sysid)
