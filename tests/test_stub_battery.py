"""sitl_stub's battery drains as PX4 SITL's simulated one does: full while disarmed, linearly while armed over 60 s
down to 50 %, the remaining charge PX4's throttle-compensated estimate from the voltage; and on the wire in
SYS_STATUS and BATTERY_STATUS as PX4 v1.15 fills them."""

from __future__ import annotations

import itertools

import pytest
from pymavlink.dialects.v20 import common as mavlink
from test_stub_pymavlink import arm_in_hold_once_ready, is_type, stub

from sitl_stub.battery import BatteryReading, battery_reading

HOVER_THROTTLE = 0.49


@pytest.mark.parametrize(
    ("armed_for_s", "throttle", "px4_mv", "px4_pct"),
    [
        (None, 0.0, 16200, 100),  # disarmed, before and after a flight
        (15.8, HOVER_THROTTLE, 15747, 86),  # circling
        (30.0, HOVER_THROTTLE, 15304, 61),  # at the 50 % floor
        (31.6, 0.0, 15304, 51),  # landing, the throttle off
    ],
)
def test_the_reading_is_px4s_flying_the_circle(armed_for_s, throttle, px4_mv, px4_pct):
    """PX4 v1.15 SIH's SYS_STATUS in the app's circle; its voltage lags the simulated one by a filter of its own
    (some 20 mV while draining)."""
    reading = battery_reading(armed_for_s, throttle)
    assert reading.voltage_mv == pytest.approx(px4_mv, abs=30)
    assert reading.remaining_pct == pytest.approx(px4_pct, abs=2)


def test_drains_linearly_to_the_floor_and_stays_there():
    volts = [battery_reading(s, 0.0).voltage_mv for s in (0.0, 10.0, 20.0, 30.0, 45.0, 600.0)]
    assert volts[0] == 16200 and volts[3:] == [14400 + 900] * 3  # 4 x (3.6 + 0.45 x 0.5) V
    steps = [a - b for a, b in itertools.pairwise(volts[:4])]
    assert steps == [300, 300, 300]  # 1.8 V over 60 s


def test_the_estimate_reads_high_under_throttle_and_stays_within_0_100():
    assert battery_reading(0.0, 1.0) == BatteryReading(16200, 100)
    assert battery_reading(30.0, 1.0).remaining_pct == 72  # 50 % + 0.1 V of 0.45 V
    assert battery_reading(None, 0.0).remaining_pct == 100


async def test_on_the_wire_the_pack_drains_while_armed_and_is_full_again_once_disarmed():
    async with stub(20.0, warmup=0.5) as (sim, client):
        await arm_in_hold_once_ready(client)
        armed_at = sim.commander.armed_at
        readings = []  # (vehicle s since arming, SYS_STATUS) over 6 s armed
        while not readings or readings[-1][0] < 6.0:
            status, before = await client.receive(is_type("SYS_STATUS"))
            t = max((m.time_boot_ms for m in before if m.get_type() == "ATTITUDE"), default=None)
            if t is not None:
                readings.append((t * 1e-3 - armed_at, status))
        for since, status in readings:
            expected = battery_reading(since, 0.0)
            assert status.voltage_battery == pytest.approx(expected.voltage_mv, abs=15)  # 0.5 s of drain
            assert status.current_battery == -100
        assert readings[-1][1].voltage_battery <= 16200 - 150  # about 15.84 V
        battery, _ = await client.receive(is_type("BATTERY_STATUS"))
        assert battery.voltages[0] < 16200 - 150 and list(battery.voltages[1:]) == [65535] * 9
        assert (battery.current_battery, battery.current_consumed, battery.energy_consumed) == (-100, 0, -1)
        client.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0)
        assert (await client.ack(mavlink.MAV_CMD_COMPONENT_ARM_DISARM)).result == mavlink.MAV_RESULT_ACCEPTED
        status, _ = await client.receive(is_type("SYS_STATUS"))
        assert (status.voltage_battery, status.battery_remaining) == (16200, 100)
