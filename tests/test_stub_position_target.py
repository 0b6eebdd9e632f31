"""SET_POSITION_TARGET_LOCAL_NED read as PX4 v1.15's ``handle_message_set_position_target_local_ned`` reads it:
fields by type_mask, LOCAL_NED as given, BODY_NED turned by the heading (velocity) or the attitude (acceleration),
refusals with PX4's texts; the flags it raises in HEARTBEAT; and the position controller's treatment of an axis
left to the acceleration alone."""

from __future__ import annotations

import math

import pytest
from test_stub_commander import boot, set_mode

from sitl_stub import commander as cm
from sitl_stub import setpoint
from sitl_stub.geo import GeoOrigin
from sitl_stub.position_control import PositionController, PositionControlState
from sitl_stub.vehicle import PositionGains

LEVEL = (1.0, 0.0, 0.0, 0.0)
FACING_EAST = (math.cos(math.pi / 4), 0.0, 0.0, math.sin(math.pi / 4))
ZERO = (0.0, 0.0, 0.0)
# MAVSDK's masks: set_position_ned (position, yaw), set_velocity_ned (velocity, yaw), set_velocity_body (velocity,
# yaw rate), and acceleration alone
POSITION_YAW, VELOCITY_YAW, VELOCITY_YAW_RATE, ACCELERATION = 0b100111111000, 0b100111000111, 0b010111000111, 0xC3F


def _decode(frame: int, mask: int, p=ZERO, v=ZERO, a=ZERO, yaw=0.0, yaw_rate=0.0, q=LEVEL) -> setpoint.OffboardSetpoint:
    return setpoint.decode_position_target(frame, mask, p, v, a, yaw, yaw_rate, q)


def _nan(v) -> bool:
    return all(math.isnan(x) for x in v)


def test_a_local_position_with_a_yaw_is_a_position_setpoint_and_nothing_else():
    sp = _decode(1, POSITION_YAW, p=(1.0, 2.0, -3.0), v=(9.0, 9.0, 9.0), a=(9.0, 9.0, 9.0), yaw=0.5, yaw_rate=9.0)
    assert (sp.position, sp.velocity, sp.acceleration, sp.proof_of_life) == (True, False, False, True)
    c = sp.command
    assert c.position == (1.0, 2.0, -3.0) and _nan(c.velocity) and _nan(c.acceleration)
    assert c.yaw == 0.5 and math.isnan(c.yaw_rate)


def test_a_local_velocity_leaves_the_position_free():
    sp = _decode(1, VELOCITY_YAW, p=(5.0, 5.0, 5.0), v=(1.0, -0.5, 0.2), yaw=1.0)
    assert (sp.position, sp.velocity, sp.acceleration) == (False, True, False)
    assert _nan(sp.command.position) and sp.command.velocity == (1.0, -0.5, 0.2)


def test_a_body_velocity_turns_with_the_heading_only_and_keeps_its_down_axis():
    pitched_east = (
        0.6532814824381883,
        0.27059805007309845,
        0.27059805007309845,
        0.6532814824381883,
    )  # yaw 90, pitch 45
    for q in (FACING_EAST, pitched_east):
        sp = _decode(8, VELOCITY_YAW_RATE, p=(5.0, 5.0, 5.0), v=(1.0, 0.0, 0.5), yaw_rate=0.3, q=q)
        assert sp.command.velocity == pytest.approx((0.0, 1.0, 0.5), abs=1e-9)
        assert _nan(sp.command.position) and math.isnan(sp.command.yaw) and sp.command.yaw_rate == 0.3


def test_a_body_acceleration_turns_with_the_whole_attitude():
    rolled_right = (math.cos(math.pi / 4), math.sin(math.pi / 4), 0.0, 0.0)  # 90 deg: body y points down
    sp = _decode(8, ACCELERATION, a=(0.0, 1.0, 0.0), q=rolled_right)
    assert sp.acceleration and sp.command.acceleration == pytest.approx((0.0, 0.0, 1.0), abs=1e-9)


def test_an_ignored_axis_in_the_body_frame_counts_as_zero_but_all_ignored_is_none():
    sp = _decode(8, VELOCITY_YAW_RATE | 16, v=(1.0, 7.0, 0.0), q=FACING_EAST)  # vy ignored
    assert sp.command.velocity == pytest.approx((0.0, 1.0, 0.0), abs=1e-9)
    assert _nan(sp.command.acceleration)


@pytest.mark.parametrize(
    ("frame", "mask", "text"),
    [
        (7, POSITION_YAW, "SET_POSITION_TARGET_LOCAL_NED coordinate frame 7 unsupported"),  # LOCAL_OFFSET_NED
        (9, VELOCITY_YAW, "SET_POSITION_TARGET_LOCAL_NED coordinate frame 9 unsupported"),  # BODY_OFFSET_NED
        (1, 0xFFF, "SET_POSITION_TARGET_LOCAL_NED invalid"),
        (1, ACCELERATION | 512, "SET_POSITION_TARGET_LOCAL_NED force not supported"),
    ],
)
def test_refusals_say_what_px4_says_and_are_no_proof_of_life(frame, mask, text):
    sp = _decode(frame, mask, p=(1.0, 1.0, 1.0), v=(1.0, 1.0, 1.0), a=(1.0, 1.0, 1.0))
    assert (sp.refusal, sp.command, sp.proof_of_life) == (text, None, False)


def test_the_force_bit_without_an_acceleration_is_harmless_and_non_finite_values_are_uncontrolled():
    sp = _decode(1, POSITION_YAW | 512, p=(1.0, math.nan, math.inf))
    assert sp.refusal is None and sp.position
    assert sp.command.position[0] == 1.0 and math.isnan(sp.command.position[1]) and math.isnan(sp.command.position[2])


@pytest.mark.parametrize(
    ("sp", "flags"),
    [
        (_decode(1, POSITION_YAW, p=(0.0, 0.0, -2.0)), 1 | 16),  # PX4 v1.15: no GUIDED flag in OFFBOARD
        (_decode(1, VELOCITY_YAW, v=(1.0, 0.0, 0.0)), 1 | 16),
        (_decode(1, ACCELERATION, a=(1.0, 0.0, 0.0)), 1 | 16),
        (setpoint.decode(7, LEVEL, ZERO, 0.5), 1 | 16),
        (setpoint.decode(128, LEVEL, (0.1, 0.0, 0.0), 0.5), 1),
    ],
)
def test_heartbeat_flags_the_controllers_the_offboard_setpoint_engages(sp, flags):
    c, _ = set_mode(cm.on_setpoint(boot(), sp, 0.0), cm.Mode.OFFBOARD)
    c = cm.on_setpoint(c, sp, 0.0)
    assert c.mode is cm.Mode.OFFBOARD and c.base_mode == flags


def test_an_axis_with_neither_position_nor_velocity_follows_the_acceleration_alone():
    """PX4's velocity loop adds nothing where its setpoint is NaN: no damping of the speed the vehicle has."""
    controller = PositionController(PositionGains())
    moving, unset = (2.0, 0.0, 0.0), (math.nan,) * 3
    acceleration = (1.0, math.nan, math.nan)
    free, _ = controller.update(
        PositionControlState(), ZERO, moving, ZERO, unset, (math.nan, math.nan, 0.0), 0.0, 0.5, 0.01,
        acceleration_sp=acceleration,
    )  # fmt: skip
    damped, _ = controller.update(
        PositionControlState(), ZERO, moving, ZERO, unset, (0.0, math.nan, 0.0), 0.0, 0.5, 0.01,
        acceleration_sp=acceleration,
    )  # fmt: skip
    assert free.acceleration_sp[0] == pytest.approx(1.0)
    assert damped.acceleration_sp[0] < 1.0 - 2.0  # the velocity loop pulls 2 m/s back to 0


ORIGIN = GeoOrigin()
NORTH_20M = (round((ORIGIN.lat + 20.0 / 111_195.0) * 1e7), round(ORIGIN.lon * 1e7))  # about 20 m north


def _decode_global(frame: int, mask: int, alt: float = 3.0, home_alt=32.34):
    return setpoint.decode_position_target_global(frame, mask, NORTH_20M, alt, (1.0, 2.0, 3.0), ZERO, 0.0, 0.0,
                                                  ORIGIN, home_alt)  # fmt: skip


@pytest.mark.parametrize(
    ("frame", "alt", "home_alt", "down"),
    [
        (5, 40.34, 32.34, -8.0),  # AMSL
        (6, 3.0, 32.34, -3.0),  # above home, home at the origin's altitude
        (6, 3.0, 31.34, -4.0),  # PX4's own formula, home 1 m below the origin: home_alt - alt - origin.alt
        (11, 3.0, 32.34, -3.0),  # above SIH's flat ground
    ],
)
def test_a_global_position_is_projected_about_the_ekf_origin(frame, alt, home_alt, down):
    sp = _decode_global(frame, POSITION_YAW, alt, home_alt=home_alt)
    north, east, z = sp.command.position
    assert (north, east) == pytest.approx((20.0, 0.0), abs=0.05) and z == pytest.approx(down)
    assert sp.position and not sp.velocity and sp.refusal is None


def test_a_global_target_with_nothing_set_is_dropped_without_a_word():
    sp = _decode_global(5, 0xFFF)
    assert (sp.command, sp.proof_of_life, sp.refusal) == (None, False, None)


def test_a_global_target_refuses_other_frames_for_a_position_only_and_a_force_in_px4s_words():
    assert _decode_global(1, POSITION_YAW).refusal == "SET_POSITION_TARGET_GLOBAL_INT invalid coordinate frame 1"
    velocity = _decode_global(1, VELOCITY_YAW)  # the frame is read for the position alone
    assert velocity.velocity and velocity.command.velocity == (1.0, 2.0, 3.0)
    assert _decode_global(5, ACCELERATION | 512).refusal == "SET_POSITION_TARGET_GLOBAL_INT force not supported"
