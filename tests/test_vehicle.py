"""The vehicle over real loopback UDP against a fake autopilot: telemetry, control samples, commands and waits."""

from __future__ import annotations

import asyncio
import itertools
import math

import pytest
from fake_autopilot import LOITER, OFFBOARD, FakeAutopilot, FrameWaiter, ManualClock
from mavsdk import ComponentType, Configuration
from mavsdk.asyncio import Mavsdk
from mavsdk.asyncio.plugins.action_server import ActionServerAsync
from pymavlink.dialects.v20 import common as mavlink
from vehicle_waits import wait_heartbeat, wait_mode

from offboard.geometry import quat_to_rot
from offboard.link.commands import CommandTimeout
from offboard.link.queue import DropOldestQueue
from offboard.link.telemetry import Attitude, LocalPosition, Pairing, Verdict, pair_attitude, pair_position
from offboard.link.transport import MavlinkLink
from offboard.vehicle import (
    CONTROL_STREAMS,
    TELEMETRY_STREAMS,
    CommandRefused,
    StreamRequest,
    Vehicle,
    VehicleTimeout,
)
from sitl_stub.simulator import Simulator

pytestmark = pytest.mark.timeout(20)

ACCEPTED = mavlink.MAV_RESULT_ACCEPTED
REJECTED = mavlink.MAV_RESULT_TEMPORARILY_REJECTED
TRY_S = 0.05  # per-try ack timeout in these tests, so that retries and timeouts take a fraction of a second
GYRO, ACCEL, GPS = 1, 2, 32
PREARM = mavlink.MAV_SYS_STATUS_PREARM_CHECK


class Rig:
    """A fake autopilot, a link on an injected clock and a vehicle, already introduced to each other."""

    def __init__(self, fake: FakeAutopilot, link: MavlinkLink, vehicle: Vehicle, clock: ManualClock, frames) -> None:
        self.fake, self.link, self.vehicle, self.clock, self.frames = fake, link, vehicle, clock, frames

    async def settle(self, condition) -> None:
        await self.frames.until(condition)


@pytest.fixture
async def rig():
    clock = ManualClock()
    frames = FrameWaiter()
    fake = await FakeAutopilot().start()
    link = await MavlinkLink("udpin://127.0.0.1:0", clock=clock, on_frame=frames).start()
    vehicle = Vehicle(link, command_timeout=TRY_S)
    fake.heartbeat(link.local_address)
    await wait_heartbeat(vehicle, 2)
    await fake.expect("HEARTBEAT")  # the link's answer
    yield Rig(fake, link, vehicle, clock, frames)
    vehicle.close()
    await link.close()
    fake.close()


def _unused_params_are_nan(cmd, first_unused: int) -> bool:
    params = [cmd.param1, cmd.param2, cmd.param3, cmd.param4, cmd.param5, cmd.param6, cmd.param7]
    return all(math.isnan(p) for p in params[first_unused - 1 :])


# -- telemetry requests --------------------------------------------------------------------------------------------


async def test_telemetry_is_requested_stream_by_stream_with_its_interval(rig):
    home = mavlink.MAVLINK_MSG_ID_HOME_POSITION
    rig.fake.responder = lambda cmd: mavlink.MAV_RESULT_FAILED if cmd.param1 == home else ACCEPTED

    answers = await rig.vehicle.commands.request_telemetry()

    sent = [await rig.fake.expect("COMMAND_LONG") for _ in answers]
    assert [(c.command, c.param1, c.param2) for c in sent] == [
        (mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_SYS_STATUS, 200000),
        (mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, 200000),
        (mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, home, 1000000),
        (mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_HIL_STATE_QUATERNION, 20000),  # the truth
    ]
    assert all(_unused_params_are_nan(c, 3) and (c.target_system, c.target_component) == (1, 1) for c in sent)
    assert answers == (
        StreamRequest("SYS_STATUS", 1, 5.0, "ACCEPTED"),
        StreamRequest("EXTENDED_SYS_STATE", 245, 5.0, "ACCEPTED"),
        StreamRequest("HOME_POSITION", 242, 1.0, "FAILED"),
        StreamRequest("HIL_STATE_QUATERNION", 115, 50.0, "ACCEPTED"),
    )


# -- commands ------------------------------------------------------------------------------------------------------


async def test_a_command_is_retried_until_acknowledged(rig):
    rig.fake.responder = lambda cmd: ACCEPTED if cmd.confirmation == 2 else None  # the third try gets through

    ack = await rig.vehicle.commands.arm()

    tries = [await rig.fake.expect("COMMAND_LONG") for _ in range(3)]
    assert ack.tries == 3
    assert ack.result_name == "ACCEPTED"
    assert [c.confirmation for c in tries] == [0, 1, 2]
    assert all(c.command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM and c.param1 == 1 for c in tries)
    assert all(_unused_params_are_nan(c, 2) for c in tries)


async def test_silence_fails_after_four_tries(rig):
    with pytest.raises(CommandTimeout) as info:
        await rig.vehicle.commands.disarm()
    assert str(info.value) == "disarm: no COMMAND_ACK from the autopilot after 4 tries of 0.05 s"
    assert len(rig.fake.received("COMMAND_LONG")) == 4


async def test_a_refusal_carries_the_autopilots_reason(rig):
    def refuse(cmd):
        rig.fake.status_text("Arming denied: No offboard signal")
        return REJECTED

    rig.fake.responder = refuse
    with pytest.raises(CommandRefused) as info:
        await rig.vehicle.commands.arm()
    assert str(info.value) == "arm: TEMPORARILY_REJECTED (Arming denied: No offboard signal)"
    assert info.value.result == REJECTED


async def test_a_reason_sent_just_after_the_ack_is_still_used(rig):
    arming = asyncio.create_task(rig.vehicle.commands.arm())
    cmd = await rig.fake.expect("COMMAND_LONG")
    rig.fake.ack(cmd, mavlink.MAV_RESULT_DENIED)
    rig.fake.status_text("Boring info", severity=mavlink.MAV_SEVERITY_INFO)
    rig.fake.status_text("Arming denied: Resolve system health failures")
    with pytest.raises(CommandRefused, match=r"^arm: DENIED \(Arming denied: Resolve system health failures\)$"):
        await arming


async def test_a_refusal_without_words_is_explained_by_its_result(rig):
    rig.fake.responder = lambda cmd: mavlink.MAV_RESULT_UNSUPPORTED
    with pytest.raises(CommandRefused) as info:
        await rig.vehicle.commands.land()
    assert str(info.value) == "land: UNSUPPORTED (the autopilot does not support this command)"


async def test_in_progress_waits_for_the_final_result_without_resending(rig):
    rig.fake.responder = lambda cmd: mavlink.MAV_RESULT_IN_PROGRESS
    landing = asyncio.create_task(rig.vehicle.commands.land())
    cmd = await rig.fake.expect("COMMAND_LONG")
    with pytest.raises(TimeoutError):  # no re-send in the time of three more tries
        await rig.fake.expect("COMMAND_LONG", timeout=3 * TRY_S)
    rig.fake.ack(cmd, ACCEPTED)
    ack = await landing
    assert (ack.command, ack.tries) == (mavlink.MAV_CMD_NAV_LAND, 1)


async def test_mode_commands_use_px4_custom_modes(rig):
    rig.fake.responder = lambda cmd: ACCEPTED
    await rig.vehicle.commands.set_mode("offboard")
    disarmed = await rig.fake.expect("COMMAND_LONG")
    rig.fake.heartbeat(armed=True)
    await rig.settle(lambda: rig.vehicle.telemetry.armed)
    await rig.vehicle.commands.hold()
    armed = await rig.fake.expect("COMMAND_LONG")
    await rig.vehicle.commands.land()
    land = await rig.fake.expect("COMMAND_LONG")

    assert (disarmed.command, disarmed.param1, disarmed.param2, disarmed.param3) == (176, 1, 6, 0)
    assert (armed.command, armed.param1, armed.param2, armed.param3) == (176, 129, 4, 3)
    assert _unused_params_are_nan(disarmed, 4) and _unused_params_are_nan(armed, 4)
    assert land.command == 21 and _unused_params_are_nan(land, 1)
    with pytest.raises(ValueError, match="unknown PX4 mode 'SPORT'"):
        await rig.vehicle.commands.set_mode("SPORT")


async def test_acks_from_other_components_are_not_taken_for_the_autopilots(rig):
    arming = asyncio.create_task(rig.vehicle.commands.arm())
    cmd = await rig.fake.expect("COMMAND_LONG")
    ack = mavlink.MAVLink_command_ack_message(cmd.command, REJECTED, 0, 0, 1, 191)
    rig.fake.send(ack, component_id=mavlink.MAV_COMP_ID_CAMERA)
    rig.fake.ack(cmd, ACCEPTED)
    assert (await arming).result == ACCEPTED


# -- control samples -----------------------------------------------------------------------------------------------


async def test_each_fresh_attitude_and_position_pair_makes_one_sample(rig):
    samples = rig.vehicle.telemetry.samples(maxsize=16)
    yaw90 = (math.cos(math.pi / 4), 0.0, 0.0, math.sin(math.pi / 4))
    fake = rig.fake
    fake.attitude(1000)  # no position yet: unpaired
    fake.position(1000, x=(1.0, 2.0, -3.0), v=(0.1, 0.2, 0.3))
    fake.attitude(1004, q=yaw90, rates=(0.01, 0.02, 0.03))
    fake.attitude(1008)
    fake.attitude(1006)  # out of order: old
    fake.attitude(1012, q=(math.nan, 0.0, 0.0, 0.0))  # rejected
    fake.attitude(1016, q=(0.0, 0.0, 0.0, 0.0))  # no rotation: rejected
    fake.position(999)  # older than the one held: old
    fake.position(1020, x=(math.inf, 0.0, 0.0))  # rejected
    fake.attitude(1100)  # the position is 100 ms old: unpaired
    await rig.settle(
        lambda: rig.vehicle.telemetry.counters.attitudes == 7 and rig.vehicle.telemetry.counters.positions == 3
    )

    first, second = samples.get_nowait(), samples.get_nowait()
    assert samples.get_nowait() is None
    assert first is not None and second is not None
    assert (first.state.t, second.state.t) == (1.004, 1.008)
    # The wire carries float32: compare at its precision.
    assert first.state.x == (1.0, 2.0, -3.0) and first.state.v == pytest.approx((0.1, 0.2, 0.3), rel=1e-6)
    for row, expected in zip(first.state.R, quat_to_rot(yaw90), strict=True):
        assert row == pytest.approx(expected, abs=1e-6)
    assert first.state.Omega == pytest.approx((0.01, 0.02, 0.03), rel=1e-6)
    assert first.position_t == 1.0
    assert first.rx_time == rig.clock()
    assert rig.vehicle.telemetry.sample == second
    assert rig.vehicle.telemetry.counters.as_dict() == {
        "attitudes": 7,
        "positions": 3,
        "samples": 2,
        "old": 2,
        "superseded": 0,
        "unpaired": 2,
        "non_finite": 3,
        "status_texts": 0,
    }


async def test_a_datagram_is_paired_whole_whatever_its_order(rig):
    samples = rig.vehicle.telemetry.samples(maxsize=4)
    fake = rig.fake
    fake.position(996)
    await rig.settle(lambda: rig.vehicle.telemetry.counters.positions == 1)

    def att(t: int) -> bytes:
        return fake.pack(mavlink.MAVLink_attitude_quaternion_message(t, 1, 0, 0, 0, 0, 0, 0, [0.0] * 4))

    def pos(t: int, x: float) -> bytes:
        return fake.pack(mavlink.MAVLink_local_position_ned_message(t, x, 0, 0, 0, 0, 0))

    fake.send_raw(att(1000) + pos(1000, 1.0))  # a simulator tick, attitude first
    fake.send_raw(att(1004) + att(1008) + pos(1008, 2.0))  # a burst: only the newest attitude is paired
    await rig.settle(lambda: rig.vehicle.telemetry.counters.positions == 3)

    first, second = samples.get_nowait(), samples.get_nowait()
    assert first is not None and (first.state.t, first.position_t, first.state.x[0]) == (1.0, 1.0, 1.0)
    assert second is not None and (second.state.t, second.position_t, second.state.x[0]) == (1.008, 1.008, 2.0)
    assert samples.get_nowait() is None
    assert (rig.vehicle.telemetry.counters.samples, rig.vehicle.telemetry.counters.superseded) == (2, 1)


async def test_telemetry_from_other_components_is_not_the_vehicles(rig):
    rig.fake.send(mavlink.MAVLink_attitude_quaternion_message(5, 1, 0, 0, 0, 0, 0, 0, [0.0] * 4), component_id=154)
    rig.fake.attitude(6)
    await rig.settle(lambda: rig.vehicle.telemetry.counters.attitudes == 1)
    assert rig.vehicle.telemetry.attitude is not None and rig.vehicle.telemetry.attitude.t == 0.006


async def test_after_link_recovery_a_rebooted_vehicle_clock_is_accepted(rig):
    rig.fake.position(50_000)
    rig.fake.attitude(50_000)
    await rig.settle(lambda: rig.vehicle.telemetry.counters.samples == 1)
    rig.clock.advance(3.5)
    rig.link.poll()
    assert not rig.link.connected
    rig.fake.heartbeat()
    await rig.settle(lambda: rig.link.connected)
    rig.fake.position(2_000)
    rig.fake.attitude(2_001)
    await rig.settle(lambda: rig.vehicle.telemetry.counters.samples == 2)
    assert rig.vehicle.telemetry.sample is not None and rig.vehicle.telemetry.sample.state.t == 2.001


async def test_a_slow_consumer_gets_the_newest_sample(rig):
    newest_only = rig.vehicle.telemetry.samples()
    rig.fake.position(10)
    for t in (11, 12, 13):
        rig.fake.attitude(t)
    await rig.settle(lambda: rig.vehicle.telemetry.counters.samples == 3)
    sample = await newest_only.get()
    assert sample.state.t == 0.013
    assert newest_only.dropped == 2


def test_pairing_rule():
    pos = LocalPosition(1.0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0)

    def att(t: float) -> Attitude:
        return Attitude(t, (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0)

    p, verdict = pair_position(Pairing(), pos)
    assert verdict is Verdict.STORED
    p, sample, verdict = pair_attitude(p, att(1.04), max_skew=0.05)
    assert verdict is Verdict.SAMPLE and sample is not None
    p, sample, verdict = pair_attitude(p, att(1.04))
    assert (sample, verdict) == (None, Verdict.OLD)  # the same attitude again
    p2, sample, verdict = pair_attitude(Pairing(pos), att(0.97), max_skew=0.05)
    assert verdict is Verdict.SAMPLE  # a position a little newer than the attitude is fine
    _, sample, verdict = pair_attitude(p2, att(1.06), max_skew=0.05)
    assert (sample, verdict) == (None, Verdict.UNPAIRED)
    assert pair_position(p, LocalPosition(0.9, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0))[1] is Verdict.OLD


async def test_drop_oldest_queue_counts_drops_and_ends_when_closed():
    queue: DropOldestQueue[int] = DropOldestQueue(2)
    for i in range(5):
        queue.put(i)
    assert queue.dropped == 3
    queue.close()
    assert [i async for i in queue] == [3, 4]
    with pytest.raises(ValueError, match="maxsize must be at least 1"):
        DropOldestQueue(0)


# -- state and waiting ---------------------------------------------------------------------------------------------


async def test_wait_armable_says_which_check_fails(rig):
    rig.fake.status_text("Preflight Fail: vertical velocity unstable")
    rig.fake.send(mavlink.MAVLink_sys_status_message(GYRO | ACCEL | GPS, GYRO | ACCEL | GPS, GYRO | ACCEL, *[0] * 10))
    await rig.settle(lambda: rig.vehicle.telemetry.sys_status is not None)
    with pytest.raises(VehicleTimeout) as info:
        await rig.vehicle.telemetry.wait_armable(0.05)
    assert str(info.value) == (
        "not armable after 0.05 s: pre-arm checks failing (PREARM_CHECK not set); "
        "last message: 'Preflight Fail: vertical velocity unstable'"
    )

    waiting = asyncio.create_task(rig.vehicle.telemetry.wait_armable(2))
    # What PX4 v1.15 SIH sends once ready: no 3D_ACCEL bit in present or enabled, PREARM_CHECK in health.
    rig.fake.send(mavlink.MAVLink_sys_status_message(0x220002D, 0x221002D, 0x3220803F, *[0] * 10))
    status = await waiting
    assert status.arming_problems == ()


async def test_wait_armable_without_sys_status(rig):
    with pytest.raises(VehicleTimeout, match=r"^not armable after 0.01 s: no SYS_STATUS received$"):
        await rig.vehicle.telemetry.wait_armable(0.01)


async def test_waits_wake_on_each_heartbeat_and_disarming_is_awaited(rig):
    fake, telemetry = rig.fake, rig.vehicle.telemetry
    mode = asyncio.create_task(wait_mode(rig.vehicle, "OFFBOARD", 2))
    fake.heartbeat(custom_mode=LOITER)
    fake.heartbeat(custom_mode=OFFBOARD, armed=True)
    assert (await mode).mode == "OFFBOARD"
    assert telemetry.armed and telemetry.mode == "OFFBOARD"

    with pytest.raises(VehicleTimeout, match=r"^still armed after 0.01 s$"):
        await telemetry.wait_disarmed(0.01)
    disarmed = asyncio.create_task(telemetry.wait_disarmed(2))
    fake.heartbeat()
    assert not (await disarmed).armed


async def test_on_ground_is_the_land_detectors_word(rig):
    telemetry = rig.vehicle.telemetry
    assert not telemetry.on_ground  # no EXTENDED_SYS_STATE yet
    for state, on_ground in (("LANDING", False), ("IN_AIR", False), ("ON_GROUND", True)):
        rig.fake.send(mavlink.MAVLink_extended_sys_state_message(0, getattr(mavlink, f"MAV_LANDED_STATE_{state}")))
        await rig.settle(lambda s=state: telemetry.extended_sys_state and telemetry.extended_sys_state.landed == s)
        assert telemetry.on_ground is on_ground


async def test_status_texts_are_events_and_chunks_are_joined(rig):
    texts = rig.vehicle.telemetry.status_texts()
    long_text = "x" * 50 + "yz"
    rig.fake.status_text("Takeoff detected", severity=mavlink.MAV_SEVERITY_INFO)
    rig.fake.status_text(long_text[:50], id=7, chunk=0)
    rig.fake.status_text(long_text[50:], id=7, chunk=1)
    first, second = await texts.get(), await texts.get()
    assert (first.text, first.severity_name) == ("Takeoff detected", "INFO")
    assert (second.text, second.severity_name) == (long_text, "CRITICAL")
    assert rig.vehicle.telemetry.counters.status_texts == 2


async def test_records_keep_vehicle_time_and_the_link_clocks_receive_time(rig):
    rig.fake.send(mavlink.MAVLink_home_position_message(473977420, 85455940, 488000, 0.5, -0.5, 0.1, [1, 0, 0, 0],
                                                        0, 0, 0, 12_345_000))  # fmt: skip
    await rig.settle(lambda: rig.vehicle.telemetry.home is not None)
    home = rig.vehicle.telemetry.home
    assert home is not None
    assert (home.latitude_deg, home.longitude_deg, home.altitude_m) == pytest.approx((47.397742, 8.545594, 488.0))
    assert home.x == pytest.approx((0.5, -0.5, 0.1))
    assert home.t == 12.345
    assert home.rx_time == rig.link.now()
    assert rig.vehicle.telemetry.mode == "AUTO.LOITER"


# -- setpoints -----------------------------------------------------------------------------------------------------


async def test_attitude_targets_go_out_with_their_fields_and_send_time(rig):
    rig.clock.advance(0.5)
    q = (0.9, 0.1, -0.2, 0.3)
    t = rig.vehicle.setpoints.send_attitude_target(123_456, q, (0.0, 0.0, 0.0), 0.49, 7)
    msg = await rig.fake.expect("SET_ATTITUDE_TARGET")
    assert t == 1000.5
    assert (msg.time_boot_ms, msg.target_system, msg.target_component, msg.type_mask) == (123_456, 1, 1, 7)
    assert msg.q == pytest.approx(q) and msg.thrust == pytest.approx(0.49)

    rig.vehicle.setpoints.send_attitude_target(123_460, (0.0, 0.0, 0.0, 0.0), (0.1, -0.1, 0.2), 0.5, 128)
    rates = await rig.fake.expect("SET_ATTITUDE_TARGET")
    assert (rates.body_roll_rate, rates.body_pitch_rate, rates.body_yaw_rate) == pytest.approx((0.1, -0.1, 0.2))


async def test_non_finite_setpoints_are_refused_unless_ignored(rig):
    with pytest.raises(ValueError, match="non-finite"):
        rig.vehicle.setpoints.send_attitude_target(1, (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), math.nan, 7)
    with pytest.raises(ValueError, match="non-finite"):
        rig.vehicle.setpoints.send_attitude_target(1, (1.0, 0.0, 0.0, 0.0), (0.0, math.nan, 0.0), 0.5, 128)
    rig.vehicle.setpoints.send_attitude_target(1, (1.0, 0.0, 0.0, 0.0), (math.nan,) * 3, 0.5, 7)  # rates ignored: fine
    assert (await rig.fake.expect("SET_ATTITUDE_TARGET")).type_mask == 7


# -- a real third-party autopilot ----------------------------------------------------------------------------------


async def test_a_mavsdk_autopilot_is_found_and_answers_commands():
    """MAVSDK 4 configured as an autopilot (its ActionServer acks arming): another implementation's bytes."""
    async with MavlinkLink("udpin://127.0.0.1:0") as link:
        autopilot = Mavsdk(Configuration.create_with_component_type(ComponentType.AUTOPILOT))
        try:
            await autopilot.add_any_connection(f"udpout://127.0.0.1:{link.local_address[1]}")
            action = ActionServerAsync(await autopilot.server_component_by_type(ComponentType.AUTOPILOT))
            vehicle = Vehicle(link, command_timeout=TRY_S)

            await wait_heartbeat(vehicle, 5)
            assert link.autopilot is not None and (link.autopilot.system_id, link.autopilot.component_id) == (1, 1)
            with pytest.raises(CommandRefused, match=r"^arm: TEMPORARILY_REJECTED \("):
                await vehicle.commands.arm()
            await action.set_armable(True, True)
            assert (await vehicle.commands.arm()).result == ACCEPTED
            assert link.counters.bad_data == 0
        finally:
            autopilot.destroy()


# -- the simulator -------------------------------------------------------------------------------------------------


@pytest.mark.slow
async def test_sitl_stub_is_found_streams_paired_telemetry_and_answers_commands():
    """Against sitl_stub in real time: discovery, rate requests, one sample per tick, a refusal and acceptances."""
    async with MavlinkLink("udpin://127.0.0.1:0") as link, Simulator(port=link.local_address[1], local_port=0):
        vehicle = Vehicle(link)
        heartbeat = await wait_heartbeat(vehicle, 5)
        assert (heartbeat.type, heartbeat.autopilot, heartbeat.mode) == (2, 12, "AUTO.LOITER")

        answers = await vehicle.commands.request_telemetry((*TELEMETRY_STREAMS, *CONTROL_STREAMS))
        assert [a.result for a in answers] == ["ACCEPTED"] * (len(TELEMETRY_STREAMS) + len(CONTROL_STREAMS))

        stream = vehicle.telemetry.samples(maxsize=100)
        samples = [await stream.get() for _ in range(25)]
        times = [s.state.t for s in samples]
        # One sample per 4 ms tick (a datagram lost on a loaded machine would leave a whole number of ticks out).
        ticks = [(b - a) / 0.004 for a, b in itertools.pairwise(times)]
        assert all(t == pytest.approx(round(t)) and round(t) >= 1 for t in ticks), (times, vehicle.telemetry.counters)
        assert sorted(ticks)[len(ticks) // 2] == pytest.approx(1.0)
        # each tick's attitude with its own position
        mismatched = [(s.state.t, s.position_t) for s in samples if s.position_t != s.state.t]
        assert not mismatched, (mismatched, times, vehicle.telemetry.counters, link.counters)
        assert stream.dropped == 0

        await vehicle.commands.set_mode("OFFBOARD")  # accepted while disarmed, even without setpoints
        await wait_mode(vehicle, "OFFBOARD", 3)
        # An onboard link hears no STATUSTEXT (PX4 sends them only where a ground station is): the refusal's words
        # are the app's own.
        refusal = r"^arm: TEMPORARILY_REJECTED \(the autopilot cannot do it in its current state\)$"
        with pytest.raises(CommandRefused, match=refusal):
            await vehicle.commands.arm()
        await vehicle.commands.hold()
        await vehicle.telemetry.wait_armable(3)

        c = link.counters
        assert (c.bad_data, c.foreign_system, c.unknown_messages, vehicle.telemetry.counters.non_finite) == (0, 0, 0, 0)
