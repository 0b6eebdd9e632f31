"""sitl_stub's rangefinder, actuator outputs, barometer, estimator status, mission state and pings, as PX4 v1.15 SIH
fills DISTANCE_SENSOR, SERVO_OUTPUT_RAW, SCALED_PRESSURE, ESTIMATOR_STATUS, MISSION_CURRENT and PING (the figures
in the docstrings measured on it); on the wire from a real stub, and the rangefinder's geometry on its own."""

from __future__ import annotations

import dataclasses
import math

import pytest
from pymavlink.dialects.v20 import common as mavlink
from test_stub_pymavlink import arm_in_hold_once_ready, is_type, stub

from sitl_stub.rigid_body import BodyState
from sitl_stub.streams import distance_sensor


def _quat_roll(roll: float) -> tuple[float, float, float, float]:
    return (math.cos(roll / 2.0), math.sin(roll / 2.0), 0.0, 0.0)


async def test_on_the_ground_the_laser_reads_zero_the_outputs_are_disarmed_and_there_is_no_mission():
    async with stub(20.0) as (_sim, client):
        laser, _ = await client.receive(is_type("DISTANCE_SENSOR"))
        # PX4: min 0, max 10000 cm, 0 on the ground, a laser (0), facing down (PITCH_270 = 25), no covariance
        assert (laser.min_distance, laser.max_distance, laser.current_distance) == (0, 10000, 0)
        assert (laser.type, laser.orientation, laser.covariance, laser.signal_quality) == (0, 25, 0, 0)
        servo, _ = await client.receive(is_type("SERVO_OUTPUT_RAW"))
        assert servo.port == 0 and [getattr(servo, f"servo{k}_raw") for k in range(1, 17)] == [900] * 16
        mission, _ = await client.receive(is_type("MISSION_CURRENT"))
        assert (mission.seq, mission.total, mission.mission_state, mission.mission_mode) == (0, 65535, 0, 0)
        ping, _ = await client.receive(is_type("PING"))
        assert (ping.target_system, ping.target_component) == (0, 0)


async def test_the_barometer_reads_the_standard_atmosphere_at_sihs_home():
    """PX4 v1.15 SIH at its home (32.3 m AMSL): 1009.36 hPa, 14.79 °C."""
    async with stub(20.0) as (_sim, client):
        baro, _ = await client.receive(is_type("SCALED_PRESSURE"))
        assert baro.press_abs == pytest.approx(1009.36, abs=0.05)
        assert baro.temperature == 1479
        assert baro.press_diff == 0.0


async def test_the_estimator_reports_no_horizontal_position_until_gps_is_fused_at_ready():
    """PX4 (the tier's parameters, ready at 12.8 s): flags 192 at 1.2 s, 228 (baro height, vertical velocity) from
    2.2 s, 895 once GPS is fused; the horizontal accuracy 1.5-13.5 m before, 0.3 m after."""
    async with stub(20.0, warmup=3.0) as (_sim, client):
        seen: list[tuple[float, int, float]] = []
        while not seen or seen[-1][0] < 4.5:
            status, _ = await client.receive(is_type("ESTIMATOR_STATUS"))
            seen.append((status.time_usec * 1e-6, status.flags, status.pos_horiz_accuracy))
        assert {f for t, f, _ in seen if t < 2.0} == {192}
        assert {f for t, f, _ in seen if 2.0 <= t < 3.0} == {228}
        assert {f for t, f, _ in seen if t >= 3.0} == {895}
        assert all(a > 1.0 for t, _, a in seen if t < 3.0) and all(a < 1.0 for t, _, a in seen if t >= 3.0)


async def test_armed_the_rotors_leave_900_for_the_pwm_range_and_come_back_disarmed():
    async with stub(20.0, warmup=0.5) as (_sim, client):
        await arm_in_hold_once_ready(client)
        await client.receive(is_type("SERVO_OUTPUT_RAW"))  # the one built before the ack
        servo, _ = await client.receive(is_type("SERVO_OUTPUT_RAW"))
        raw = [getattr(servo, f"servo{k}_raw") for k in range(1, 17)]
        assert all(1000 <= pwm <= 2000 for pwm in raw[:4]) and raw[4:] == [900] * 12
        client.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0)
        assert (await client.ack(mavlink.MAV_CMD_COMPONENT_ARM_DISARM)).result == mavlink.MAV_RESULT_ACCEPTED
        await client.receive(is_type("SERVO_OUTPUT_RAW"))
        servo, _ = await client.receive(is_type("SERVO_OUTPUT_RAW"))
        assert [getattr(servo, f"servo{k}_raw") for k in range(1, 17)] == [900] * 16


@pytest.mark.parametrize(
    ("height", "roll_deg", "cm"),
    [
        (2.0, 0.0, 200),
        (2.0, 60.0, 400),  # the beam slants: twice as far at 60 degrees
        (1.234567, 0.0, 123),  # truncated, as PX4's stream casts it
        (99.0, 0.0, 9900),
        (101.0, 0.0, 65535),  # beyond 100 m: the LW20's out-of-range reading
        (2.0, 120.0, 65535),  # pointing at the sky
    ],
)
async def test_the_laser_measures_along_the_body_axis(height, roll_deg, cm):
    async with stub(20.0) as (sim, _client):
        tel = sim.telemetry()
    truth = BodyState(p=(0.0, 0.0, -height), q=_quat_roll(math.radians(roll_deg)))
    assert distance_sensor(dataclasses.replace(tel, truth=truth)).current_distance == cm
