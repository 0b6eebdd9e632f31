"""The telemetry PX4 streams on its ONBOARD (offboard API) link and its ground-station link, with their default rates,
built from the simulator's state at one control tick.

Rates follow ``Mavlink::configure_streams_to_default`` for MAVLINK_MODE_ONBOARD and what a real v1.15 SIH SITL sent
with no requests (ATTITUDE 100 Hz; ATTITUDE_QUATERNION, GLOBAL_POSITION_INT, HIGHRES_IMU 50; LOCAL_POSITION_NED,
ODOMETRY 30; ATTITUDE_TARGET, ALTITUDE, VFR_HUD, TIMESYNC, SERVO_OUTPUT_RAW, DISTANCE_SENSOR 10; GPS_RAW_INT 8 (SIH's
GPS rate: PX4 sends it as each fix comes); SYS_STATUS, EXTENDED_SYS_STATE 5; SYSTEM_TIME, SCALED_PRESSURE,
ESTIMATOR_STATUS, MISSION_CURRENT, PING 1; HOME_POSITION, BATTERY_STATUS 0.5; HEARTBEAT 1 Hz, fixed).
AUTOPILOT_VERSION, GPS_GLOBAL_ORIGIN and HIL_STATE_QUATERNION (the ground truth, PX4's GROUND_TRUTH stream of SIH's
truth) exist but are off until asked for (REQUEST_MESSAGE or SET_MESSAGE_INTERVAL). Contents follow PX4's
``streams/*.hpp``; notably ODOMETRY is in LOCAL_NED with NED velocity, HIGHRES_IMU.abs_pressure is in Pa as v1.15
writes it, and ATTITUDE_TARGET always has type_mask 0 with ``q`` zero until there has been an attitude setpoint.

The ground-station link (PX4 SITL's ``mavlink start -u 18570`` in normal mode, plus the 50 Hz streams
``px4-rc.mavlink`` adds) gets fewer messages, as a v1.15 SIH SITL sent them: LOCAL_POSITION_NED, GLOBAL_POSITION_INT,
ATTITUDE, ATTITUDE_QUATERNION, ATTITUDE_TARGET, SERVO_OUTPUT_RAW 50 Hz; GPS_RAW_INT 5; VFR_HUD 4; HEARTBEAT, SYS_STATUS,
EXTENDED_SYS_STATE, ALTITUDE, SCALED_PRESSURE, MISSION_CURRENT 1; HOME_POSITION, BATTERY_STATUS, DISTANCE_SENSOR,
ESTIMATOR_STATUS 0.5; PING 0.1; no HIGHRES_IMU, ODOMETRY, TIMESYNC or SYSTEM_TIME.

Not sent, though PX4 v1.15 SIH sends them: POSITION_TARGET_LOCAL_NED and POSITION_TARGET_GLOBAL_INT (PX4's
trajectory setpoint, none in OFFBOARD attitude or rates), VIBRATION, OPEN_DRONE_ID_LOCATION and _SYSTEM, and the
development dialect's LINK_NODE_STATUS, TIME_ESTIMATE_TO_TARGET, EVENT, CURRENT_EVENT_SEQUENCE and CURRENT_MODE.

A stream is due at a tick when the tick's time has reached its next due time; each send moves that on by one
interval, so a 100 Hz stream on the 250 Hz tick goes out at 0, 12, 20, 32, 40 ms ... (100 Hz on average, every sample
stamped with the time it was taken). Rates above the tick rate give one message per tick.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink

from sitl_stub import quat
from sitl_stub.battery import CURRENT_CA, BatteryReading, battery_reading
from sitl_stub.commander import Commander
from sitl_stub.geo import GeoOrigin
from sitl_stub.rigid_body import BodyState

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]

MAV_TYPE_QUADROTOR = 2
MAV_AUTOPILOT_PX4 = 12
FLIGHT_SW_VERSION = 1 << 24 | 15 << 16 | 0 << 8 | 255  # v1.15.0, FIRMWARE_VERSION_TYPE_OFFICIAL
CAPABILITIES = (
    mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
    | mavlink.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
    | mavlink.MAV_PROTOCOL_CAPABILITY_FLIGHT_TERMINATION
    | mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
)
"""What the stub implements of MAV_PROTOCOL_CAPABILITY (no missions, FTP or position targets)."""

# SYS_STATUS bits as a PX4 v1.15 SIH SITL sends them (measured): present gyro, mag, baro, AHRS and battery, GPS only
# once the estimator is ready (about 35 s after boot); enabled adds the RC receiver; health has these and more
# (accel, differential pressure, motor outputs, obstacle avoidance) from the start, plus PREARM_CHECK while arming is
# possible. No 3D_ACCEL bit in present or enabled, ever.
_PRESENT = (
    mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO
    | mavlink.MAV_SYS_STATUS_SENSOR_3D_MAG
    | mavlink.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
    | mavlink.MAV_SYS_STATUS_AHRS
    | mavlink.MAV_SYS_STATUS_SENSOR_BATTERY
)
_GPS = mavlink.MAV_SYS_STATUS_SENSOR_GPS
_ENABLED_EXTRA = mavlink.MAV_SYS_STATUS_SENSOR_RC_RECEIVER
_HEALTH = (
    _PRESENT
    | _GPS
    | mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | mavlink.MAV_SYS_STATUS_SENSOR_DIFFERENTIAL_PRESSURE
    | mavlink.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
    | mavlink.MAV_SYS_STATUS_OBSTACLE_AVOIDANCE
)
_PREARM = mavlink.MAV_SYS_STATUS_PREARM_CHECK

# Earth's field at the default origin (NED, gauss): 0.54 G, inclination 70 deg, declination -14 deg.
MAG_FIELD_NED: Vec3 = (0.179, -0.045, 0.507)
_FIELDS_UPDATED = 0x1BFF  # HIGHRES_IMU: accel, gyro, mag, abs pressure, pressure alt, temperature
_VARIANCE = 1e-4  # ODOMETRY diagonal covariances: the stub's estimate is the truth
_NAN = math.nan
_MAX_INTERVAL_US = 2**31 - 1  # MESSAGE_INTERVAL.interval_us is an int32


@dataclass(frozen=True, slots=True)
class Telemetry:
    """What the vehicle reports at one tick: time since boot (µs), the estimate (the true state when the vehicle's
    estimator is off), the truth and its acceleration, the IMU's specific force, the commander, the controllers'
    setpoints, the frame origin, how many times the estimate has been reset, and the mixer's rotor commands (0..1)."""

    time_us: int
    state: BodyState
    truth: BodyState
    truth_acceleration: Vec3
    specific_force: Vec3
    commander: Commander
    attitude_setpoint: Quat
    rates_setpoint: Vec3
    thrust_setpoint: float
    origin: GeoOrigin
    unix_epoch_us: int = 0
    reset_counter: int = 0
    motor_commands: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)


Encoder = Callable[[Telemetry], mavlink.MAVLink_message]


def heartbeat(t: Telemetry) -> mavlink.MAVLink_message:
    c = t.commander
    return mavlink.MAVLink_heartbeat_message(
        MAV_TYPE_QUADROTOR, MAV_AUTOPILOT_PX4, c.base_mode, int(c.mode), c.system_status(t.time_us * 1e-6), 3
    )


def sys_status(t: Telemetry) -> mavlink.MAVLink_message:
    c, now = t.commander, t.time_us * 1e-6
    present = _PRESENT | _GPS if c.ready(now) else _PRESENT
    health = _HEALTH | _PREARM if c.can_arm(now) else _HEALTH
    b = _battery(t)
    return mavlink.MAVLink_sys_status_message(
        present, present | _ENABLED_EXTRA, health, 200, b.voltage_mv, CURRENT_CA, b.remaining_pct, 0, 0, 0, 0, 0, 0
    )


def _battery(t: Telemetry) -> BatteryReading:
    c = t.commander
    return battery_reading(t.time_us * 1e-6 - c.armed_at if c.armed else None, t.thrust_setpoint)


def extended_sys_state(t: Telemetry) -> mavlink.MAVLink_message:
    return mavlink.MAVLink_extended_sys_state_message(mavlink.MAV_VTOL_STATE_UNDEFINED, int(t.commander.landed_state))


def attitude(t: Telemetry) -> mavlink.MAVLink_message:
    s = t.state
    roll, pitch, yaw = quat.to_euler(s.q)
    return mavlink.MAVLink_attitude_message(t.time_us // 1000, roll, pitch, yaw, s.w[0], s.w[1], s.w[2])


def attitude_quaternion(t: Telemetry) -> mavlink.MAVLink_message:
    s = t.state
    q, w = s.q, s.w
    return mavlink.MAVLink_attitude_quaternion_message(
        t.time_us // 1000, q[0], q[1], q[2], q[3], w[0], w[1], w[2], (0.0, 0.0, 0.0, 0.0)
    )


def local_position_ned(t: Telemetry) -> mavlink.MAVLink_message:
    p, v = t.state.p, t.state.v
    return mavlink.MAVLink_local_position_ned_message(t.time_us // 1000, p[0], p[1], p[2], v[0], v[1], v[2])


_POSE_COV = tuple(_VARIANCE if i in (0, 6, 11, 15, 18, 20) else _NAN for i in range(21))
_VEL_COV = tuple(_VARIANCE if i in (0, 6, 11) else _NAN for i in range(21))


def odometry(t: Telemetry) -> mavlink.MAVLink_message:
    s = t.state
    p, v, q, w = s.p, s.v, s.q, s.w
    return mavlink.MAVLink_odometry_message(
        t.time_us,
        mavlink.MAV_FRAME_LOCAL_NED,
        mavlink.MAV_FRAME_LOCAL_NED,
        p[0],
        p[1],
        p[2],
        q,
        v[0],
        v[1],
        v[2],
        w[0],
        w[1],
        w[2],
        _POSE_COV,
        _VEL_COV,
        t.reset_counter & 0xFF,
        mavlink.MAV_ESTIMATOR_TYPE_AUTOPILOT,
        0,
    )


def _heading_cdeg(q: Quat) -> int:
    return round(math.degrees(quat.yaw_of(q)) * 100.0) % 36000


def global_position_int(t: Telemetry) -> mavlink.MAVLink_message:
    s = t.state
    p, v = s.p, s.v
    lat, lon, alt = t.origin.to_global(*p)
    home_z = t.commander.home[2]
    return mavlink.MAVLink_global_position_int_message(
        t.time_us // 1000,
        round(lat * 1e7),
        round(lon * 1e7),
        round(alt * 1000.0),
        round((home_z - p[2]) * 1000.0),
        round(v[0] * 100.0),
        round(v[1] * 100.0),
        round(v[2] * 100.0),
        _heading_cdeg(s.q),
    )


def gps_raw_int(t: Telemetry) -> mavlink.MAVLink_message:
    """The receiver's fix, from boot: where the vehicle truly is (SIH's GPS adds its noise to the truth; the stub
    adds none), with the accuracies and satellite count a v1.15 SIH sends."""
    s = t.truth
    lat, lon, alt = t.origin.to_global(*s.p)
    v = s.v
    speed = math.hypot(v[0], v[1])
    cog = round(math.degrees(math.atan2(v[1], v[0])) * 100.0) % 36000 if speed > 0.1 else 65535
    return mavlink.MAVLink_gps_raw_int_message(
        t.time_us,
        mavlink.GPS_FIX_TYPE_3D_FIX,
        round(lat * 1e7),
        round(lon * 1e7),
        round(alt * 1000.0),
        70,  # eph, HDOP x 100
        110,  # epv, VDOP x 100
        round(speed * 100.0),
        cog,
        10,
        round(alt * 1000.0),
        900,  # h_acc, mm
        1780,  # v_acc, mm
        400,  # vel_acc, mm/s
        0,
        0,
    )


def _barometer(t: Telemetry) -> tuple[float, float, float]:
    """(altitude m AMSL, ISA static pressure Pa, ISA temperature °C) at the estimate's height."""
    alt = t.origin.alt - t.state.p[2]
    return alt, 101325.0 * (1.0 - 2.25577e-5 * alt) ** 5.25588, 15.0 - 0.0065 * alt


def highres_imu(t: Telemetry) -> mavlink.MAVLink_message:
    s = t.state
    a, w = t.specific_force, s.w
    m = quat.rotate_inv(s.q, MAG_FIELD_NED)
    alt, pressure, temperature = _barometer(t)
    return mavlink.MAVLink_highres_imu_message(
        t.time_us,
        a[0],
        a[1],
        a[2],
        w[0],
        w[1],
        w[2],
        m[0],
        m[1],
        m[2],
        pressure,
        0.0,
        alt,
        temperature,
        _FIELDS_UPDATED,
        0,
    )


def attitude_target(t: Telemetry) -> mavlink.MAVLink_message:
    r = t.rates_setpoint
    return mavlink.MAVLink_attitude_target_message(
        t.time_us // 1000, 0, t.attitude_setpoint, r[0], r[1], r[2], abs(t.thrust_setpoint)
    )


def altitude(t: Telemetry) -> mavlink.MAVLink_message:
    z = t.state.p[2]
    amsl = t.origin.alt - z
    return mavlink.MAVLink_altitude_message(t.time_us, amsl, amsl, -z, t.commander.home[2] - z, _NAN, _NAN)


def vfr_hud(t: Telemetry) -> mavlink.MAVLink_message:
    s = t.state
    v = s.v
    speed = math.hypot(v[0], v[1])
    throttle = round(100.0 * t.thrust_setpoint) if t.commander.armed else 0
    heading = round(math.degrees(quat.yaw_of(s.q))) % 360
    return mavlink.MAVLink_vfr_hud_message(speed, speed, heading, throttle, t.origin.alt - s.p[2], -v[2])


def timesync(t: Telemetry) -> mavlink.MAVLink_message:
    return mavlink.MAVLink_timesync_message(0, t.time_us * 1000)


def system_time(t: Telemetry) -> mavlink.MAVLink_message:
    return mavlink.MAVLink_system_time_message(t.unix_epoch_us + t.time_us, t.time_us // 1000)


def home_position(t: Telemetry) -> mavlink.MAVLink_message:
    c = t.commander
    h = c.home
    lat, lon, alt = t.origin.to_global(*h)
    return mavlink.MAVLink_home_position_message(
        round(lat * 1e7),
        round(lon * 1e7),
        round(alt * 1000.0),
        h[0],
        h[1],
        h[2],
        quat.from_yaw(c.home_yaw),
        0.0,
        0.0,
        0.0,
        t.time_us,
    )


def gps_global_origin(t: Telemetry) -> mavlink.MAVLink_message:
    """The local frame's origin, which the estimate and the truth (HIL_STATE_QUATERNION) share here; PX4 sends its
    EKF2's on request only."""
    o = t.origin
    return mavlink.MAVLink_gps_global_origin_message(
        round(o.lat * 1e7), round(o.lon * 1e7), round(o.alt * 1000.0), t.time_us
    )


def battery_status(t: Telemetry) -> mavlink.MAVLink_message:
    b = _battery(t)
    return mavlink.MAVLink_battery_status_message(
        0,
        mavlink.MAV_BATTERY_FUNCTION_ALL,
        mavlink.MAV_BATTERY_TYPE_LIPO,
        32767,
        (b.voltage_mv,) + (65535,) * 9,  # PX4 v1.15 gives the pack's voltage in the first cell, no cells
        CURRENT_CA,
        0,
        -1,
        b.remaining_pct,
        0,
        mavlink.MAV_BATTERY_CHARGE_STATE_OK,
        (0, 0, 0, 0),
        0,
        0,
    )


def hil_state_quaternion(t: Telemetry) -> mavlink.MAVLink_message:
    """PX4's GROUND_TRUTH stream (``streams/HIL_STATE_QUATERNION.hpp``: SIH's ``*_groundtruth`` topics), off until
    requested. As PX4 v1.15 fills it: no time_usec (0), velocities in cm/s, the acceleration in whole m/s² (PX4
    casts ``vehicle_local_position.ax`` to the int16 field unscaled, not to mG), no airspeed."""
    s = t.truth
    lat, lon, alt = t.origin.to_global(*s.p)
    v, a = s.v, t.truth_acceleration
    return mavlink.MAVLink_hil_state_quaternion_message(
        0,
        s.q,
        s.w[0],
        s.w[1],
        s.w[2],
        int(lat * 1e7),
        int(lon * 1e7),
        int(alt * 1000.0),
        _int16(v[0] * 100.0),
        _int16(v[1] * 100.0),
        _int16(v[2] * 100.0),
        0,
        0,
        _int16(a[0]),
        _int16(a[1]),
        _int16(a[2]),
    )


def _int16(x: float) -> int:
    """C's float to int16_t conversion as PX4 does it: toward zero, clamped (the overflow is undefined in C)."""
    return max(-32768, min(32767, int(x)))


def scaled_pressure(t: Telemetry) -> mavlink.MAVLink_message:
    """The barometer HIGHRES_IMU reports, in hPa and c°C (PX4 v1.15 SIH at its 32 m home: 1009.36 hPa, 1479)."""
    _, pressure, temperature = _barometer(t)
    return mavlink.MAVLink_scaled_pressure_message(
        t.time_us // 1000, pressure / 100.0, 0.0, round(temperature * 100.0), 0
    )


DISTANCE_MAX_CM = 10_000  # SIH_DISTSNSR_MAX: 100 m


def distance_sensor(t: Telemetry) -> mavlink.MAVLink_message:
    """SIH's downward laser (``Sih::send_dist_snsr``): the true height over the flat ground along the body's z axis,
    as the LightWare LW20 it copies reads beyond its range (655.35 m) and never below the ground; in cm, truncated
    as PX4's stream casts it."""
    s = t.truth
    height = -s.p[2]
    x, y = s.q[1], s.q[2]
    down_z = 1.0 - 2.0 * (x * x + y * y)  # the body z axis's down component: cos(roll) cos(pitch)
    cm = height * 100.0 / down_z if down_z > 0.0 else math.inf
    current = 65535 if cm > DISTANCE_MAX_CM else max(0, int(cm + 1e-6))  # not 399 for 399.99999999999994
    return mavlink.MAVLink_distance_sensor_message(
        t.time_us // 1000,
        0,
        DISTANCE_MAX_CM,
        current,
        mavlink.MAV_DISTANCE_SENSOR_LASER,
        0,
        mavlink.MAV_SENSOR_ROTATION_PITCH_270,
        0,
    )


PWM_DISARMED, PWM_MIN, PWM_MAX = 900, 1000, 2000  # PX4 SIH's PWM_MAIN_DIS, _MIN, _MAX


def servo_output_raw(t: Telemetry) -> mavlink.MAVLink_message:
    """PX4's actuator outputs as PWM: the four rotors' commands mapped onto 1000-2000 µs while armed, every channel at
    the disarmed 900 otherwise; the twelve unused channels at 900 always (as PX4 v1.15 SIH sends them)."""
    if t.commander.armed:
        rotors = tuple(int(PWM_MIN + (PWM_MAX - PWM_MIN) * min(1.0, max(0.0, u))) for u in t.motor_commands)
    else:
        rotors = (PWM_DISARMED,) * 4
    return mavlink.MAVLink_servo_output_raw_message(t.time_us & 0xFFFFFFFF, 0, *rotors, *(PWM_DISARMED,) * 12)


ESTIMATOR_FUSED = 895
"""ESTIMATOR_STATUS.flags once GPS is fused: attitude, horizontal and vertical velocity, relative and absolute
horizontal position, absolute vertical position, height above ground, and both predicted horizontal positions."""
ESTIMATOR_BARO, ESTIMATOR_BOOT = 228, 192  # before it: baro height and vertical velocity from 2 s, none before
BARO_FUSED_S = 2.0


def estimator_status(t: Telemetry) -> mavlink.MAVLink_message:
    """EKF2's status as PX4 v1.15 SIH reports it (tier parameters): flags and the reported accuracies from PX4; the
    stub has no innovations, so its test ratios are PX4's typical hovering ones. Before GPS fusion (the end of the
    warm-up, where the estimate resets) the horizontal accuracy grows as PX4's dead reckoning did (1.5 m at 1.2 s,
    13.5 m at 7.2 s)."""
    now = t.time_us * 1e-6
    if t.commander.ready(now):
        return mavlink.MAVLink_estimator_status_message(
            t.time_us, ESTIMATOR_FUSED, 0.08, 0.04, 0.05, 0.1, 0.002, 0.0, 0.3, 0.05
        )
    baro = now >= BARO_FUSED_S
    return mavlink.MAVLink_estimator_status_message(
        t.time_us,
        ESTIMATOR_BARO if baro else ESTIMATOR_BOOT,
        _NAN,
        _NAN,
        0.13 if baro else _NAN,
        0.0,
        0.02,
        0.0,
        1.2 * max(now, 1.0) ** 1.2,
        0.1 if baro else 5.0,
    )


def mission_current(t: Telemetry) -> mavlink.MAVLink_message:
    """No mission (the stub keeps none): item 0 of 65535 (UINT16_MAX, "no mission"), state and mode unknown."""
    return mavlink.MAVLink_mission_current_message(0, 65535, 0, 0)


def ping(t: Telemetry) -> mavlink.MAVLink_message:
    """PX4's latency probe to everyone on the link (target 0/0); PX4 counts its sends, the stub numbers each by the
    second it goes out in (the same count at the onboard link's 1 Hz)."""
    return mavlink.MAVLink_ping_message(t.time_us, (t.time_us // 1_000_000) & 0xFFFFFFFF, 0, 0)


def autopilot_version(t: Telemetry) -> mavlink.MAVLink_message:
    zeros = (0,) * 8
    return mavlink.MAVLink_autopilot_version_message(
        CAPABILITIES, FLIGHT_SW_VERSION, FLIGHT_SW_VERSION, 0, 0, zeros, zeros, zeros, 0, 0, 0x5354554253495453
    )


@dataclass(frozen=True, slots=True)
class Stream:
    """One message the stub sends: its default rate on the onboard (offboard API) link and on the GCS link (Hz; 0 =
    off until requested)."""

    msg_id: int
    onboard_hz: float
    gcs_hz: float
    encode: Encoder


STREAMS: tuple[Stream, ...] = (
    Stream(mavlink.MAVLINK_MSG_ID_HEARTBEAT, 1.0, 1.0, heartbeat),
    Stream(mavlink.MAVLINK_MSG_ID_SYS_STATUS, 5.0, 1.0, sys_status),
    Stream(mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, 5.0, 1.0, extended_sys_state),
    Stream(mavlink.MAVLINK_MSG_ID_HOME_POSITION, 0.5, 0.5, home_position),
    Stream(mavlink.MAVLINK_MSG_ID_BATTERY_STATUS, 0.5, 0.5, battery_status),
    Stream(mavlink.MAVLINK_MSG_ID_SYSTEM_TIME, 1.0, 0.0, system_time),
    Stream(mavlink.MAVLINK_MSG_ID_TIMESYNC, 10.0, 0.0, timesync),
    Stream(mavlink.MAVLINK_MSG_ID_HIGHRES_IMU, 50.0, 0.0, highres_imu),
    Stream(mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 30.0, 50.0, local_position_ned),
    Stream(mavlink.MAVLINK_MSG_ID_ODOMETRY, 30.0, 0.0, odometry),
    Stream(mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 50.0, 50.0, global_position_int),
    Stream(mavlink.MAVLINK_MSG_ID_GPS_RAW_INT, 8.0, 5.0, gps_raw_int),
    Stream(mavlink.MAVLINK_MSG_ID_ALTITUDE, 10.0, 1.0, altitude),
    Stream(mavlink.MAVLINK_MSG_ID_VFR_HUD, 10.0, 4.0, vfr_hud),
    Stream(mavlink.MAVLINK_MSG_ID_ATTITUDE_TARGET, 10.0, 50.0, attitude_target),
    Stream(mavlink.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW, 10.0, 50.0, servo_output_raw),
    Stream(mavlink.MAVLINK_MSG_ID_DISTANCE_SENSOR, 10.0, 0.5, distance_sensor),
    Stream(mavlink.MAVLINK_MSG_ID_SCALED_PRESSURE, 1.0, 1.0, scaled_pressure),
    Stream(mavlink.MAVLINK_MSG_ID_ESTIMATOR_STATUS, 1.0, 0.5, estimator_status),
    Stream(mavlink.MAVLINK_MSG_ID_MISSION_CURRENT, 1.0, 1.0, mission_current),
    Stream(mavlink.MAVLINK_MSG_ID_PING, 1.0, 0.1, ping),
    Stream(mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 0.0, 0.0, autopilot_version),
    Stream(mavlink.MAVLINK_MSG_ID_HIL_STATE_QUATERNION, 0.0, 0.0, hil_state_quaternion),
    Stream(mavlink.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN, 0.0, 0.0, gps_global_origin),
    Stream(mavlink.MAVLINK_MSG_ID_ATTITUDE, 100.0, 50.0, attitude),
    Stream(mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, 50.0, 50.0, attitude_quaternion),
)
"""Every message the stub can send periodically or on request, in the order a tick sends them: the attitude last,
so a client that steps on ATTITUDE_QUATERNION (as the lockstep clock expects) already has the tick's position."""

BY_ID = {s.msg_id: s for s in STREAMS}
NEED_ATTITUDE = frozenset(
    {
        mavlink.MAVLINK_MSG_ID_ATTITUDE,
        mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION,
        mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
    }
)
"""Streams PX4 does not send before its estimator has an attitude (measured on v1.15 SIH: about 33 s of 35.6)."""
ATTITUDE_LEAD_S = 2.5
"""How long before the end of the warm-up the estimator has the attitude and those streams start."""
FIXED_RATE = frozenset({mavlink.MAVLINK_MSG_ID_HEARTBEAT})
"""Streams SET_MESSAGE_INTERVAL may not change (PX4 answers FAILED for HEARTBEAT)."""


class Schedule:
    """When each stream is next due on one link (``gcs``: the ground-station link's rates, else the onboard link's),
    on the tick grid (integer µs, so the schedule never drifts)."""

    def __init__(self, tick_us: int, gcs: bool = False) -> None:
        self.tick_us = tick_us
        self._gcs = gcs
        self._interval: dict[int, int | None] = {}
        self._next: dict[int, int] = {}
        for s in STREAMS:
            self._interval[s.msg_id] = self._default_interval(s)
            self._next[s.msg_id] = 0
        self._active = tuple(s for s in STREAMS if self._interval[s.msg_id] is not None)

    def _default_interval(self, s: Stream) -> int | None:
        hz = s.gcs_hz if self._gcs else s.onboard_hz
        return round(1e6 / hz) if hz > 0.0 else None

    def due(self, now_us: int) -> list[Stream]:
        """The streams to send at the tick at ``now_us``, in send order; marks them sent."""
        out = []
        nxt = self._next
        for s in self._active:
            mid = s.msg_id
            due_at = nxt[mid]
            if now_us >= due_at:
                out.append(s)
                interval = self._interval[mid] or 0
                due_at += interval
                nxt[mid] = due_at if due_at > now_us else now_us + interval
        return out

    def interval_us(self, msg_id: int) -> int:
        """MESSAGE_INTERVAL.interval_us: the current interval, -1 if the stream is off, 0 if it does not exist."""
        if msg_id not in self._interval:
            return 0
        interval = self._interval[msg_id]
        return -1 if interval is None else max(interval, self.tick_us)

    def set_interval(self, msg_id: int, interval_us: float, now_us: int) -> bool:
        """SET_MESSAGE_INTERVAL: < 0 stops, 0 restores the default, > 0 sets it (at most one per tick). False when
        the stream does not exist or its rate is fixed (PX4 answers FAILED)."""
        stream = BY_ID.get(msg_id)
        if stream is None or msg_id in FIXED_RATE or not math.isfinite(interval_us):
            return False
        if interval_us < 0.0:
            interval = None
        elif interval_us == 0.0:
            interval = self._default_interval(stream)
        else:
            interval = min(max(1, round(interval_us)), _MAX_INTERVAL_US)
        self._interval[msg_id] = interval
        if interval is not None:
            self._next[msg_id] = min(self._next[msg_id], now_us + interval) if self._next[msg_id] > now_us else now_us
        self._active = tuple(s for s in STREAMS if self._interval[s.msg_id] is not None)
        return True
