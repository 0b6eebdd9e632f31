"""sitl_stub flown by the real MAVSDK 4 client (in-process binding) as it flies PX4 SITL.

The stub runs at :data:`SPEED` times real time: MAVSDK's own timers (20 Hz setpoint resend, 0.5 s command retries,
3 s heartbeat timeout) run on the wall clock, and these all stay well inside PX4's limits at that speed. Waits are
on MAVSDK's telemetry streams, and simulated durations are measured on the vehicle's IMU timestamps.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import socket
from collections.abc import AsyncIterator, Callable
from typing import TypeVar

import pytest
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.offboard import (
    Attitude,
    AttitudeRate,
    OffboardAsync,
    PositionGlobalYaw,
    PositionNedYaw,
    VelocityBodyYawspeed,
    VelocityNedYaw,
)
from mavsdk.asyncio.plugins.param import ParamAsync
from mavsdk.asyncio.plugins.telemetry import FixType, TelemetryAsync

from sitl_stub.simulator import Simulator

SPEED = 4.0
TIMEOUT = 30.0  # wall seconds for any one wait
T = TypeVar("T")


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


async def first(stream: AsyncIterator[T], condition: Callable[[T], bool], timeout: float = TIMEOUT) -> T:
    """The first item of a MAVSDK subscription that meets ``condition``."""
    try:
        async with asyncio.timeout(timeout):
            async for item in stream:
                if condition(item):
                    return item
    finally:
        await stream.aclose()
    raise AssertionError("subscription ended")


class Drone:
    """One MAVSDK system with one instance of each plugin (a new TelemetryAsync has no cached state)."""

    def __init__(self, system) -> None:
        self.system = system
        self.telemetry = TelemetryAsync(system)
        self.action = ActionAsync(system)
        self.offboard = OffboardAsync(system)
        self.param = ParamAsync(system)

    async def sim_time_us(self) -> int:
        return (await first(self.telemetry.subscribe_imu(), lambda imu: imu.timestamp_us > 0)).timestamp_us

    async def fly_for(self, seconds: float) -> None:
        """Wait ``seconds`` of simulated time."""
        start = await self.sim_time_us()
        await first(self.telemetry.subscribe_imu(), lambda imu: imu.timestamp_us >= start + seconds * 1e6)

    async def down_m(self) -> tuple[float, float]:
        pv = await first(self.telemetry.subscribe_position_velocity_ned(), lambda pv: True)
        return pv.position.down_m, pv.velocity.down_m_s


@contextlib.asynccontextmanager
async def drone_on_stub() -> AsyncIterator[tuple[Drone, Simulator]]:
    port = free_udp_port()
    async with Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION)) as m:
        await m.add_any_connection(f"udpin://0.0.0.0:{port}")
        async with Simulator(port=port, local_port=0, speed=SPEED) as sim:
            system = await m.first_autopilot(10.0)
            assert system is not None and await system.has_autopilot()
            drone = Drone(system)
            health = await first(
                drone.telemetry.subscribe_health(),
                lambda h: h.is_armable and h.is_global_position_ok and h.is_home_position_ok,
            )
            assert health.is_gyrometer_calibration_ok and health.is_local_position_ok
            yield drone, sim


async def test_mavsdk_flies_offboard_attitude_then_rates_then_holds_and_lands():
    async with drone_on_stub() as (drone, sim):
        tel, action, offboard = drone.telemetry, drone.action, drone.offboard
        await action.arm()
        await first(tel.subscribe_armed(), bool)
        down0, _ = await drone.down_m()

        await offboard.set_attitude(Attitude(0.0, 0.0, 0.0, 0.65))  # thrust above hover (0.49)
        await offboard.start()
        await first(tel.subscribe_flight_mode(), lambda mode: mode.name == "OFFBOARD")
        await drone.fly_for(2.0)
        down, _ = await drone.down_m()
        assert down0 - down > 2.0

        await offboard.set_attitude_rate(AttitudeRate(0.0, 0.0, 0.0, 0.49))  # hover thrust, hold attitude
        await drone.fly_for(2.0)
        down, speed_down = await drone.down_m()
        assert abs(speed_down) < 0.6 and down0 - down > 2.0

        await offboard.stop()
        await first(tel.subscribe_flight_mode(), lambda mode: mode.name == "HOLD")
        held, _ = await drone.down_m()
        await drone.fly_for(1.0)
        assert (await drone.down_m())[0] == pytest.approx(held, abs=0.3)

        await action.land()
        await first(tel.subscribe_flight_mode(), lambda mode: mode.name == "LAND")
        await first(tel.subscribe_landed_state(), lambda state: state.name == "ON_GROUND")
        await first(tel.subscribe_armed(), lambda armed: not armed)  # PX4 disarms 2 s after landing
        assert sim.plant.on_ground and sim.plant.state.p[2] == 0.0


async def test_mavsdk_flies_offboard_position_then_velocity_then_body_velocity_turning_as_on_px4():
    """MAVSDK's position and velocity offboard (SET_POSITION_TARGET_LOCAL_NED in LOCAL_NED and BODY_NED) as on PX4
    v1.15 SIH, this sequence flown there by MAVSDK: to (2, -1, -3) m facing east (PX4 within 0.25 m and 0.1° after
    6 s); 1 m/s north (PX4's speed 0.75 and 0.86 m/s 3 and 4 s in, its height free: 0.27 m up by then); 30°/s of
    yaw (PX4 28°/s between 1 and 3 s in); 1 m/s forward (PX4 0.74 m/s along its heading 3 s in, 0.03 across)."""
    async with drone_on_stub() as (drone, _sim):
        tel, action, offboard = drone.telemetry, drone.action, drone.offboard

        async def heading() -> float:
            return (await first(tel.subscribe_heading(), lambda _: True)).heading_deg

        await action.arm()
        await offboard.set_position_ned(PositionNedYaw(0.0, 0.0, -3.0, 0.0))
        await offboard.start()
        await first(tel.subscribe_flight_mode(), lambda mode: mode.name == "OFFBOARD")
        await drone.fly_for(8.0)
        await offboard.set_position_ned(PositionNedYaw(2.0, -1.0, -3.0, 90.0))
        await drone.fly_for(6.0)
        pv = await first(tel.subscribe_position_velocity_ned(), lambda _: True)
        assert (pv.position.north_m, pv.position.east_m, pv.position.down_m) == pytest.approx(
            (2.0, -1.0, -3.0), abs=0.35
        )
        assert await heading() == pytest.approx(90.0, abs=3.0)

        await offboard.set_velocity_ned(VelocityNedYaw(1.0, 0.0, 0.0, 90.0))
        await drone.fly_for(3.0)
        speeds = []
        for _ in range(2):
            pv = await first(tel.subscribe_position_velocity_ned(), lambda _: True)
            speeds.append(pv.velocity.north_m_s)
            assert abs(pv.velocity.east_m_s) < 0.25 and pv.position.down_m == pytest.approx(-3.0, abs=0.6)
            await drone.fly_for(1.0)
        assert 0.65 <= sum(speeds) / 2 <= 1.05

        await offboard.set_velocity_body(VelocityBodyYawspeed(0.0, 0.0, 0.0, 0.0))
        await drone.fly_for(2.0)
        await offboard.set_velocity_body(VelocityBodyYawspeed(0.0, 0.0, 0.0, 30.0))
        await drone.fly_for(1.0)
        at_one = await heading()
        await drone.fly_for(2.0)
        assert ((await heading()) - at_one) / 2.0 == pytest.approx(30.0, abs=5.0)

        await offboard.set_velocity_body(VelocityBodyYawspeed(1.0, 0.0, 0.0, 0.0))
        await drone.fly_for(3.0)
        facing = math.radians(await heading())
        pv = await first(tel.subscribe_position_velocity_ned(), lambda _: True)
        v = (pv.velocity.north_m_s, pv.velocity.east_m_s)
        along = v[0] * math.cos(facing) + v[1] * math.sin(facing)
        across = v[1] * math.cos(facing) - v[0] * math.sin(facing)
        assert 0.55 <= along <= 1.05 and abs(across) < 0.3
        await offboard.stop()
        await first(tel.subscribe_flight_mode(), lambda mode: mode.name == "HOLD")


async def test_mavsdk_flies_offboard_to_a_global_position_above_home_as_on_px4():
    """MAVSDK's ``set_position_global`` (SET_POSITION_TARGET_GLOBAL_INT, altitude above home): 10 m north of home,
    3 m up. PX4 v1.15 SIH, this sequence by MAVSDK: 10.4-10.8 m north 4-8 s later, but 4.69 m up, as PX4 computes
    down as home's altitude - the target's - the EKF origin's, and its home sat 1.69 m below its origin; the stub
    does the same sum."""
    async with drone_on_stub() as (drone, sim):
        tel, action, offboard = drone.telemetry, drone.action, drone.offboard
        home = await first(tel.subscribe_home(), lambda _: True)
        await action.arm()
        await offboard.set_position_ned(PositionNedYaw(0.0, 0.0, -3.0, 0.0))
        await offboard.start()
        await drone.fly_for(6.0)
        north = home.latitude_deg + 10.0 / 111_195.0
        above_home = PositionGlobalYaw.AltitudeType.REL_HOME
        await offboard.set_position_global(PositionGlobalYaw(north, home.longitude_deg, 3.0, 0.0, above_home))
        await drone.fly_for(8.0)
        pv = await first(tel.subscribe_position_velocity_ned(), lambda _: True)
        assert (pv.position.north_m, pv.position.east_m) == pytest.approx((10.0, 0.0), abs=0.8)
        assert pv.position.down_m == pytest.approx(-sim.commander.home[2] - 3.0, abs=0.4)
        await offboard.stop()


async def test_mavsdk_reads_and_sets_params_and_takes_off_to_mis_takeoff_alt():
    async with drone_on_stub() as (drone, sim):
        tel, action, param = drone.telemetry, drone.action, drone.param
        assert await param.get_param_float("COM_OF_LOSS_T") == 1.0
        assert await param.get_param_int("COM_OBL_RC_ACT") == 0
        assert await param.get_param_int("SYS_FAILURE_EN") == 0
        await action.set_takeoff_altitude(4.0)
        assert await action.get_takeoff_altitude() == 4.0

        await action.arm()
        await action.takeoff()
        await first(tel.subscribe_flight_mode(), lambda mode: mode.name == "TAKEOFF")
        await first(tel.subscribe_flight_mode(), lambda mode: mode.name == "HOLD")  # takeoff done
        await drone.fly_for(2.0)
        position = await first(tel.subscribe_position(), lambda p: True)
        assert position.relative_altitude_m == pytest.approx(4.0, abs=0.3)
        assert (await first(tel.subscribe_in_air(), lambda _: True)) is True

        await action.land()
        await first(tel.subscribe_armed(), lambda armed: not armed)
        assert sim.plant.on_ground


async def test_mavsdk_reads_the_gps_fix_and_the_battery_without_asking_as_on_px4():
    """PX4 v1.15 SIH streams GPS_RAW_INT (8 Hz, from boot) and BATTERY_STATUS on the onboard link unasked, so a
    MAVSDK script that only subscribes gets them: a 3D fix of 10 satellites, HDOP 0.7, 16.2 V at 100 %."""
    async with drone_on_stub() as (drone, _):
        tel = drone.telemetry
        info = await first(tel.subscribe_gps_info(), lambda _: True)
        assert (info.fix_type, info.num_satellites) == (FixType.FIX_3D, 10)
        raw = await first(tel.subscribe_raw_gps(), lambda _: True)
        home = await first(tel.subscribe_home(), lambda _: True)
        assert raw.hdop == pytest.approx(0.7) and raw.vdop == pytest.approx(1.1)
        assert raw.horizontal_uncertainty_m == pytest.approx(0.9) and raw.vertical_uncertainty_m == pytest.approx(1.78)
        assert raw.latitude_deg == pytest.approx(home.latitude_deg, abs=1e-5)
        assert raw.longitude_deg == pytest.approx(home.longitude_deg, abs=1e-5)
        assert raw.absolute_altitude_m == pytest.approx(home.absolute_altitude_m, abs=0.5)
        battery = await first(tel.subscribe_battery(), lambda _: True)
        assert battery.voltage_v == pytest.approx(16.2) and battery.remaining_percent == pytest.approx(100.0)


async def test_mavsdk_reads_the_rangefinder_the_barometer_and_the_outputs_without_asking_as_on_px4():
    """PX4 v1.15 SIH streams DISTANCE_SENSOR (10 Hz) and SCALED_PRESSURE (1 Hz) on the onboard
    link unasked: on the ground its laser reads 0 of 0-100 m and the barometer 1009.36 hPa at SIH's home."""
    async with drone_on_stub() as (drone, _):
        tel = drone.telemetry
        laser = await first(tel.subscribe_distance_sensor(), lambda _: True)
        assert (laser.minimum_distance_m, laser.maximum_distance_m) == (0.0, 100.0)
        assert laser.current_distance_m == 0.0
        baro = await first(tel.subscribe_scaled_pressure(), lambda _: True)
        assert baro.absolute_pressure_hpa == pytest.approx(1009.36, abs=0.05)
        assert baro.temperature_deg == pytest.approx(14.79)
