"""On the ground: identity, health through boot, the onboard link's streams and their control, command answers, the
parameter protocol, the modes a disarmed vehicle accepts and where it arms once ready. One scripted session per
backend (``ground``); the expectations are PX4 v1.15 SIH's, measured (docs/fidelity.md has the table)."""

from __future__ import annotations

import itertools
import math
import re
import struct
from dataclasses import dataclass, field

import pytest
from client import Message, NotSeen, Received, rates
from conftest import Backend
from pymavlink.dialects.v20 import common as mavlink

LOITER = 4 << 16 | 3 << 24  # PX4 custom_mode: main mode AUTO, sub mode LOITER (Hold), what PX4 boots in
POSCTL, OFFBOARD = 3 << 16, 6 << 16
TAKEOFF, LAND = 4 << 16 | 2 << 24, 4 << 16 | 6 << 24
UNINIT, STANDBY = mavlink.MAV_STATE_UNINIT, mavlink.MAV_STATE_STANDBY
PREARM = mavlink.MAV_SYS_STATUS_PREARM_CHECK
MAV_CMD_USER_1 = 31000  # nobody's command: PX4's commander answers UNSUPPORTED

# Rates (Hz, vehicle time) on the onboard link with no requests; ±20 % or one message.
STREAMS_AT_BOOT = {
    "HEARTBEAT": 1, "HIGHRES_IMU": 50, "LOCAL_POSITION_NED": 30, "ODOMETRY": 30, "ALTITUDE": 10, "ATTITUDE_TARGET": 10,
    "VFR_HUD": 10, "TIMESYNC": 10, "SERVO_OUTPUT_RAW": 10, "DISTANCE_SENSOR": 10, "GPS_RAW_INT": 8, "SYS_STATUS": 5,
    "EXTENDED_SYS_STATE": 5, "SYSTEM_TIME": 1, "SCALED_PRESSURE": 1, "ESTIMATOR_STATUS": 1, "MISSION_CURRENT": 1,
    "PING": 1,
}  # fmt: skip
STREAMS_ONCE_READY = {**STREAMS_AT_BOOT, "ATTITUDE": 100, "ATTITUDE_QUATERNION": 50, "GLOBAL_POSITION_INT": 50}
NOT_BEFORE_THE_ATTITUDE_IS_KNOWN = ("ATTITUDE", "ATTITUDE_QUATERNION", "GLOBAL_POSITION_INT")
READY_S = (30.0, 45.0)  # PX4 v1.15 SIH with stock parameters: 35.6 and 35.6 s of vehicle time in two runs


POSITION_TARGETS_REFUSED = (("local offset frame", 7, 0b100111111000), ("all ignored", 1, 0xFFF),
                            ("force", 1, 0xC3F | 512))  # fmt: skip
"""SET_POSITION_TARGET_LOCAL_NED that PX4 refuses: MAV_FRAME_LOCAL_OFFSET_NED, nothing set, an acceleration as a
force; and SET_POSITION_TARGET_GLOBAL_INT in a local frame, with nothing set, with a force (``global ...``)."""
GLOBAL_TARGETS_REFUSED = (("global local frame", 1, 0b100111111000), ("global all ignored", 5, 0xFFF),
                          ("global force", 5, 0xC3F | 512))  # fmt: skip


@dataclass
class Ground:
    first_heartbeat: Message
    version: list[Message] = field(default_factory=list)  # AUTOPILOT_VERSION seen before REQUEST_MESSAGE's ack
    acks: dict[str, Message] = field(default_factory=dict)
    texts: dict[str, list[str]] = field(default_factory=dict)  # STATUSTEXT seen while waiting for each ack
    home_before_ack: bool = False
    boot: list[Received] = field(default_factory=list)
    params: dict[str, Message | None] = field(default_factory=dict)
    ready_t: float = 0.0
    ready_status: Message | None = None
    ready: list[Received] = field(default_factory=list)
    interval_rates: dict[int, float] = field(default_factory=dict)
    reported_interval: Message | None = None
    modes: dict[str, tuple[int, int, int, int]] = field(default_factory=dict)  # result, base, custom, status
    odometry: list[tuple[float, float, float, float, int]] = field(default_factory=list)  # t, x, y, z, resets
    arming: dict[str, tuple[int, bool, str]] = field(default_factory=dict)  # mode -> ack result, armed, texts
    refusals: dict[str, list[str]] = field(default_factory=dict)  # a refused position target -> STATUSTEXTs


def _command(g: Ground, b: Backend, name: str, command: int, *params: float, linger_s: float = 0.0) -> list[Received]:
    """Send a command; keep its ack and the STATUSTEXTs before it and ``linger_s`` of vehicle time after it."""
    b.client.command(command, *params)
    g.acks[name], seen = b.client.ack(command)
    after = b.client.collect(linger_s) if linger_s else []
    g.texts[name] = [r.msg.text for r in seen + after if r.msg.get_type() == "STATUSTEXT"]
    return seen


def _param(b: Backend, name: str) -> Message | None:
    c = b.client
    c.send(c.codec.param_request_read_encode(b.system_id, 1, name.encode(), -1))
    try:
        return c.wait("PARAM_VALUE", 3.0, lambda m: m.param_id == name).msg
    except NotSeen:
        return None


def _refused(g: Ground, b: Backend, targets: tuple[tuple[str, int, int], ...], global_int: bool = False) -> None:
    """Send each of ``targets`` (name, frame, type_mask) as a position target at SIH's start and keep the
    STATUSTEXTs of the next 0.3 s."""
    c = b.client
    for name, frame, mask in targets:
        if global_int:
            at = (round(45.467116 * 1e7), round(-73.757837 * 1e7), 40.0)
            c.send(c.codec.set_position_target_global_int_encode(0, b.system_id, 1, frame, mask, *at, *(0.0,) * 8))
        else:
            c.send(c.codec.set_position_target_local_ned_encode(0, b.system_id, 1, frame, mask, *(0.0,) * 11))
        g.refusals[name] = [r.msg.text for r in c.collect(0.3) if r.msg.get_type() == "STATUSTEXT"]


def _heartbeat_after(b: Backend) -> Message:
    """The second heartbeat from now: the first may have been built before the change."""
    b.client.wait("HEARTBEAT")
    return b.client.wait("HEARTBEAT").msg


@pytest.fixture(scope="module")
def ground(backend: Backend) -> Ground:
    c = backend.client
    g = Ground(first_heartbeat=c.wait("HEARTBEAT").msg)
    seen = _command(g, backend, "request version", mavlink.MAV_CMD_REQUEST_MESSAGE, 148)
    g.version = [r.msg for r in seen if r.msg.get_type() == "AUTOPILOT_VERSION"]
    g.boot = c.collect(5.0)
    _command(g, backend, "arm before ready", mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, linger_s=1.0)
    _command(g, backend, "unsupported", MAV_CMD_USER_1)
    _command(g, backend, "interval of HEARTBEAT", mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0, 50_000)
    _command(g, backend, "interval of an unknown id", mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 12345, 50_000)
    seen = _command(g, backend, "request home", mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_HOME_POSITION)
    g.home_before_ack = any(r.msg.get_type() == "HOME_POSITION" for r in seen)
    for name in ("MAV_SYS_ID", "COM_OF_LOSS_T", "COM_DISARM_PRFLT", "NO_SUCH_PARAM"):
        g.params[name] = _param(backend, name)
    # A ground station (a GCS heartbeat on this link) is told why arming is refused.
    c.heartbeat_type = mavlink.MAV_TYPE_GCS
    c.heartbeat()
    c.collect(1.5)
    _command(g, backend, "arm before ready, as a ground station", mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, linger_s=1.0)
    _refused(g, backend, POSITION_TARGETS_REFUSED)
    _refused(g, backend, (("global local frame, warming up", 1, 0b100111111000),), global_int=True)
    ready, waited = c.until(
        lambda r: r.msg.get_type() == "SYS_STATUS" and r.msg.onboard_control_sensors_health & PREARM, 120.0, "ready"
    )
    g.ready_t, g.ready_status = ready.t, ready.msg
    g.ready = c.collect(4.0)
    _refused(g, backend, GLOBAL_TARGETS_REFUSED, global_int=True)
    g.odometry = [
        (r.t, r.msg.x, r.msg.y, r.msg.z, r.msg.reset_counter)
        for r in (*waited, *g.ready)
        if r.msg.get_type() == "ODOMETRY"
    ]
    for interval_us in (50_000, -1, 0):
        _command(g, backend, f"interval {interval_us}", mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 30, interval_us)
        g.interval_rates[interval_us] = rates(c.collect(3.0)).get("ATTITUDE", 0.0)
    c.command(mavlink.MAV_CMD_GET_MESSAGE_INTERVAL, 30)
    g.reported_interval = c.wait("MESSAGE_INTERVAL").msg
    for name, main, sub in (("offboard", 6, 0), ("posctl", 3, 0), ("takeoff", 4, 2), ("land", 4, 6), ("hold", 4, 3)):
        _command(g, backend, name, mavlink.MAV_CMD_DO_SET_MODE, 1, main, sub)
        hb = _heartbeat_after(backend)
        g.modes[name] = (g.acks[name].result, hb.base_mode, hb.custom_mode, hb.system_status)
    # Once ready: arming in each mode a disarmed vehicle takes, with no setpoint stream and no joystick; disarmed
    # again where it armed. Then the commands that make no sense disarmed.
    for name, main, sub in (("offboard", 6, 0), ("posctl", 3, 0), ("land", 4, 6), ("hold", 4, 3)):
        _command(g, backend, f"to {name}", mavlink.MAV_CMD_DO_SET_MODE, 1, main, sub)
        _heartbeat_after(backend)
        _command(g, backend, f"arm in {name}", mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, linger_s=1.0)
        if name == "hold" and any(PREFLIGHT_FAIL.match(text) for text in g.texts["arm in hold"]):
            c.collect(2.0)  # stock EKF2's health of the moment (PREFLIGHT_FAIL), not its rules: once more
            _command(g, backend, "arm in hold", mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, linger_s=1.0)
        armed = bool(_heartbeat_after(backend).base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
        g.arming[name] = (g.acks[f"arm in {name}"].result, armed, "".join(g.texts[f"arm in {name}"]))
        if armed:
            _command(g, backend, f"disarm in {name}", mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0)
            _heartbeat_after(backend)
    for name, command in (
        ("disarm, disarmed", mavlink.MAV_CMD_COMPONENT_ARM_DISARM),
        ("land, disarmed", mavlink.MAV_CMD_NAV_LAND),
    ):
        _command(g, backend, name, command, *((0,) if command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM else ()))
    return g


def _off_rate(received: list[Received], expected: dict[str, float], tolerance: float = 0.2) -> dict[str, float]:
    """The streams whose rate is off by more than ``tolerance`` (missing ones at 0). A window holds one message more
    or fewer than rate x span depending on where it starts (a 1 Hz stream shows 4 or 5 times in 4.0 s), so that
    much is always allowed."""
    measured = rates(received)
    span = received[-1].t - received[0].t
    print(f"over {span:.2f} s: " + ", ".join(f"{k} {measured.get(k, 0.0):.2f}" for k in expected))
    return {
        k: measured.get(k, 0.0)
        for k, hz in expected.items()
        if abs(measured.get(k, 0.0) - hz) * span > max(tolerance * hz * span, 1.0)
    }


def test_heartbeat_identity_at_boot(ground: Ground, backend: Backend):
    hb = ground.first_heartbeat
    assert (hb.get_srcSystem(), hb.get_srcComponent()) == (backend.system_id, 1)
    assert (hb.type, hb.autopilot, hb.mavlink_version) == (mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, 3)
    assert (hb.base_mode, hb.custom_mode, hb.system_status) == (29, LOITER, UNINIT)


def test_autopilot_version_comes_before_its_ack(ground: Ground):
    assert ground.acks["request version"].result == mavlink.MAV_RESULT_ACCEPTED
    (version,) = ground.version
    assert version.flight_sw_version >> 16 == 0x010F  # v1.15
    needed = (mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | mavlink.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
              | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT)  # fmt: skip
    assert version.capabilities & needed == needed
    assert version.capabilities & ~0xE8FF == 0  # nothing PX4 v1.15 SITL does not claim (it sends 0xE8FF)


def test_streams_at_boot_and_none_of_the_attitude_before_the_estimator_has_it(ground: Ground):
    assert _off_rate(ground.boot, STREAMS_AT_BOOT) == {}
    assert [k for k in NOT_BEFORE_THE_ATTITUDE_IS_KNOWN if k in rates(ground.boot)] == []


def test_sys_status_before_and_after_ready(ground: Ground):
    before = [r.msg for r in ground.boot if r.msg.get_type() == "SYS_STATUS"][-1]
    bits = (before.onboard_control_sensors_present, before.onboard_control_sensors_enabled,
            before.onboard_control_sensors_health)  # fmt: skip
    assert tuple(map(hex, bits)) == ("0x220000d", "0x221000d", "0x2220803f")  # no GPS yet, PREARM_CHECK clear
    after = ground.ready_status
    bits = (after.onboard_control_sensors_present, after.onboard_control_sensors_enabled,
            after.onboard_control_sensors_health)  # fmt: skip
    assert tuple(map(hex, bits)) == ("0x220002d", "0x221002d", "0x3220803f")
    assert (before.voltage_battery, before.battery_remaining) == (16200, 100)


def test_estimator_status_mission_pressure_and_pings_before_and_after_ready(ground: Ground):
    """ESTIMATOR_STATUS without a horizontal position until GPS is fused (PX4: 192, then 228 with baro height), all
    of it once ready (895); no mission; the barometer in hPa and c°C as HIGHRES_IMU has it; PX4's latency pings to
    everyone on the link."""
    booting = [r.msg for r in ground.boot if r.msg.get_type() == "ESTIMATOR_STATUS"]
    fused = [r.msg for r in ground.ready if r.msg.get_type() == "ESTIMATOR_STATUS"]
    assert booting and fused
    assert {m.flags for m in booting} <= {192, 228} and {m.flags for m in fused} == {895}
    assert all(m.pos_horiz_accuracy > 1.0 for m in booting) and all(m.pos_horiz_accuracy < 1.0 for m in fused)
    both = [r.msg for r in (*ground.boot, *ground.ready)]
    missions = {(m.seq, m.total, m.mission_state, m.mission_mode) for m in both if m.get_type() == "MISSION_CURRENT"}
    assert missions == {(0, 65535, 0, 0)}
    pings = [m for m in both if m.get_type() == "PING"]
    assert pings and {(m.target_system, m.target_component) for m in pings} == {(0, 0)}
    imu = [m for m in both if m.get_type() == "HIGHRES_IMU"][-1]
    baro = [m for m in both if m.get_type() == "SCALED_PRESSURE"][-1]
    assert baro.press_abs * 100.0 == pytest.approx(imu.abs_pressure, abs=30.0)  # PX4's baro noise: some 10 Pa
    assert baro.temperature == pytest.approx(imu.temperature * 100.0, abs=20)


def test_ready_after_the_estimator_warm_up(ground: Ground):
    print(f"ready at {ground.ready_t:.1f} s")
    assert READY_S[0] <= ground.ready_t <= READY_S[1]
    hb = [r.msg for r in ground.ready if r.msg.get_type() == "HEARTBEAT"][-1]
    assert (hb.base_mode, hb.custom_mode, hb.system_status) == (29, LOITER, STANDBY)
    landed = [r.msg.landed_state for r in ground.ready if r.msg.get_type() == "EXTENDED_SYS_STATE"]
    assert set(landed) == {mavlink.MAV_LANDED_STATE_ON_GROUND}


def test_the_estimate_jumps_and_counts_a_reset_as_gps_is_fused_before_ready(ground: Ground):
    """Until GPS is fused the estimate dead-reckons away; at fusion it resets onto GPS, a jump of metres in one
    sample that ODOMETRY.reset_counter counts (PX4 v1.15 SIH, stock: 75 m, the counter 3 -> 7, 4 s before ready)."""
    odometry = [o for o in ground.odometry if ground.ready_t - 8.0 <= o[0] <= ground.ready_t + 1.0]
    assert len(odometry) > 100
    jump, at = max((math.dist(a[1:4], b[1:4]), b[0]) for a, b in itertools.pairwise(odometry))
    counted = [b[0] for a, b in itertools.pairwise(odometry) if b[4] != a[4]]
    print(f"estimate jump {jump:.2f} m at {at - ground.ready_t:+.2f} s from ready; resets at {counted}")
    assert jump > 0.5
    assert any(abs(t - at) <= 0.2 for t in counted)  # the jump is a counted reset


def test_streams_once_ready(ground: Ground):
    assert _off_rate(ground.ready, STREAMS_ONCE_READY) == {}


def test_position_targets_px4_refuses_are_refused_in_its_words(ground: Ground):
    assert ground.refusals == {  # each one it is sent, in 50-character chunks
        "local offset frame": ["SET_POSITION_TARGET_LOCAL_NED coordinate frame 7 u", "nsupported\t"],
        "all ignored": ["SET_POSITION_TARGET_LOCAL_NED invalid\t"],
        "force": ["SET_POSITION_TARGET_LOCAL_NED force not supported\t"],
        # PX4's EKF has its global origin long before it is ready, so its frame is read then too
        "global local frame, warming up": ["SET_POSITION_TARGET_GLOBAL_INT invalid coordinate ", "frame 1\t"],
        "global local frame": ["SET_POSITION_TARGET_GLOBAL_INT invalid coordinate ", "frame 1\t"],
        "global all ignored": [],  # dropped without a word
        "global force": ["SET_POSITION_TARGET_GLOBAL_INT force not supported", "\t"],
    }


def test_arming_before_ready_is_refused_and_said_only_to_a_ground_station(ground: Ground):
    assert ground.acks["arm before ready"].result == mavlink.MAV_RESULT_TEMPORARILY_REJECTED
    assert ground.texts["arm before ready"] == []  # an onboard peer (no GCS heartbeat) gets no STATUSTEXT
    assert ground.acks["arm before ready, as a ground station"].result == mavlink.MAV_RESULT_TEMPORARILY_REJECTED
    assert "".join(ground.texts["arm before ready, as a ground station"]) == (
        "Arming denied: Resolve system health failures first\t"
    )


def test_command_answers(ground: Ground):
    assert ground.acks["unsupported"].result == mavlink.MAV_RESULT_UNSUPPORTED
    assert ground.acks["interval of HEARTBEAT"].result == mavlink.MAV_RESULT_FAILED
    assert ground.acks["interval of an unknown id"].result == mavlink.MAV_RESULT_FAILED
    assert ground.acks["request home"].result == mavlink.MAV_RESULT_ACCEPTED and ground.home_before_ack
    ack = ground.acks["unsupported"]
    assert (ack.target_system, ack.target_component) == (255, mavlink.MAV_COMP_ID_ONBOARD_COMPUTER)


def test_set_message_interval_sets_stops_and_restores_a_stream(ground: Ground):
    assert all(ground.acks[f"interval {i}"].result == mavlink.MAV_RESULT_ACCEPTED for i in (50_000, -1, 0))
    assert ground.interval_rates[50_000] == pytest.approx(20.0, rel=0.2)
    assert ground.interval_rates[-1] == 0.0
    assert ground.interval_rates[0] == pytest.approx(100.0, rel=0.2)
    assert ground.reported_interval.interval_us == 10_000


def test_parameters(ground: Ground, backend: Backend):
    sys_id = ground.params["MAV_SYS_ID"]
    assert sys_id is not None and sys_id.param_type == mavlink.MAV_PARAM_TYPE_INT32
    assert struct.unpack("<i", struct.pack("<f", sys_id.param_value))[0] == backend.system_id  # bytewise encoding
    for name, value in (("COM_OF_LOSS_T", 1.0), ("COM_DISARM_PRFLT", 10.0)):
        p = ground.params[name]
        assert p is not None and (p.param_type, p.param_value) == (mavlink.MAV_PARAM_TYPE_REAL32, value)
        assert 0 <= p.param_index < p.param_count
    assert ground.params["NO_SUCH_PARAM"] is None  # PX4 does not answer a name it does not have


def test_modes_a_disarmed_vehicle_takes(ground: Ground):
    assert ground.modes == {
        "offboard": (0, 1, OFFBOARD, UNINIT),  # accepted, but not armable without a setpoint stream
        "posctl": (0, 81, POSCTL, UNINIT),  # accepted, but not armable without manual control
        "takeoff": (0, 29, TAKEOFF, STANDBY),
        "land": (0, 29, LAND, UNINIT),
        "hold": (0, 29, LOITER, STANDBY),
    }


REFUSED = "Arming denied: Resolve system health failures first\t"  # PX4 v1.15 gives every refusal this text
ARMING_ONCE_READY = {
    "offboard": (mavlink.MAV_RESULT_TEMPORARILY_REJECTED, False, REFUSED),  # no setpoint stream
    "posctl": (mavlink.MAV_RESULT_TEMPORARILY_REJECTED, False, REFUSED),  # no joystick
    "land": (mavlink.MAV_RESULT_TEMPORARILY_REJECTED, False, REFUSED),  # a mode that does not allow arming
    "hold": (mavlink.MAV_RESULT_ACCEPTED, True, "Armed by external command\t"),
}
"""Ack result, armed at the next heartbeat, and the STATUSTEXT a ground station is sent (measured on PX4 v1.15 SIH)."""
PREFLIGHT_FAIL = re.compile(r"Preflight Fail: [^\t]*\t?")
"""Stock EKF2's health of the moment, which PX4 may report beside a refusal ("Preflight Fail: Yaw estimate error",
seen once): PX4's estimator state, not its arming rules."""


def test_arming_once_ready_in_each_mode_and_commands_that_need_an_armed_vehicle(ground: Ground):
    arming = {
        mode: (result, armed, PREFLIGHT_FAIL.sub("", texts)) for mode, (result, armed, texts) in ground.arming.items()
    }
    assert arming == ARMING_ONCE_READY
    # disarming a disarmed vehicle, and landing one: both ACCEPTED, nothing happens
    assert ground.acks["disarm, disarmed"].result == mavlink.MAV_RESULT_ACCEPTED
    assert ground.acks["land, disarmed"].result == mavlink.MAV_RESULT_ACCEPTED
