"""sitl_stub's commander and SET_ATTITUDE_TARGET reading, as pure functions: PX4's modes, arming, failsafes."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from sitl_stub import commander as cm
from sitl_stub import setpoint
from sitl_stub.commander import FORCE_MAGIC, LandedState, Mode, Result, Sample, Settings
from sitl_stub.geo import GeoOrigin
from sitl_stub.plant import AttitudeCommand, PositionCommand, RateCommand

NAN = math.nan
ORIGIN = GeoOrigin()
LEVEL = (1.0, 0.0, 0.0, 0.0)
ATTITUDE_SP = setpoint.decode(7, LEVEL, (0.0, 0.0, 0.0), 0.6)  # MAVSDK set_attitude
RATES_SP = setpoint.decode(128, (0.0, 0.0, 0.0, 0.0), (0.1, 0.0, 0.0), 0.5)  # MAVSDK set_attitude_rate


def sample(t: float, z: float = 0.0, on_ground: bool | None = None, x: float = 0.0) -> Sample:
    return Sample(t, (x, 0.0, z), (0.0, 0.0, 0.0), LEVEL, z >= 0.0 if on_ground is None else on_ground)


def boot(**settings: float) -> cm.Commander:
    return cm.boot(Settings(**settings), ORIGIN, sample(0.0))


def command(c: cm.Commander, cmd: int, *params: float, t: float = 0.0, z: float = 0.0) -> tuple[cm.Commander, Result]:
    c, result, _ = cm.handle_command(c, cmd, params, sample(t, z))
    return c, result


def set_mode(c: cm.Commander, mode: Mode, t: float = 0.0, z: float = 0.0) -> tuple[cm.Commander, Result]:
    main, sub = (int(mode) >> 16) & 0xFF, int(mode) >> 24
    return command(c, cm.CMD_DO_SET_MODE, 1 | (128 if c.armed else 0), main, sub, NAN, NAN, NAN, NAN, t=t, z=z)


def armed_in_offboard(t: float = 0.0) -> cm.Commander:
    c = cm.on_setpoint(boot(), ATTITUDE_SP, t)
    c, _ = set_mode(c, Mode.OFFBOARD, t)
    c = cm.on_setpoint(c, ATTITUDE_SP, t)
    c, result = command(c, cm.CMD_COMPONENT_ARM_DISARM, 1, t=t)
    assert result is Result.ACCEPTED
    return c


def run(c: cm.Commander, t0: float, t1: float, z: float = 0.0, on_ground: bool | None = None) -> cm.Commander:
    """Commander cycles at 250 Hz over [t0, t1)."""
    n = round((t1 - t0) * 250)
    for k in range(n):
        c, _ = cm.update(c, sample(t0 + k * 0.004, z, on_ground))
    return c


# --- boot and HEARTBEAT fields ------------------------------------------------------------------------------------


def test_boots_disarmed_in_hold_ready_to_arm():
    c = boot()
    assert c.mode is Mode.AUTO_LOITER and int(c.mode) == 0x03040000
    assert not c.armed and c.landed_state is LandedState.ON_GROUND
    assert c.base_mode == 29  # custom | auto | guided | stabilize
    assert c.system_status(0.0) == cm.STATE_STANDBY


def test_custom_mode_is_main_shl16_or_sub_shl24():
    assert int(Mode.OFFBOARD) == 393216
    assert int(Mode.POSCTL) == 196608
    assert int(Mode.AUTO_TAKEOFF) == 33816576
    assert int(Mode.AUTO_LAND) == 100925440
    assert Mode.AUTO_LOITER.label == "AUTO.LOITER"


@pytest.mark.parametrize(
    ("mode", "disarmed", "armed"),
    [(Mode.POSCTL, 81, 209), (Mode.STABILIZED, 81, 209), (Mode.ACRO, 65, 193), (Mode.AUTO_LAND, 29, 157)],
)
def test_base_mode_per_mode(mode, disarmed, armed):
    c, result = set_mode(boot(), mode)
    assert result is Result.ACCEPTED and c.base_mode == disarmed
    c, result = command(c, cm.CMD_COMPONENT_ARM_DISARM, 1, 21196)
    assert c.armed and c.base_mode == armed


def test_offboard_base_mode_follows_the_setpoint_kind():
    c = armed_in_offboard()
    assert c.base_mode == 145  # attitude setpoints: stabilize flag
    c = cm.on_setpoint(c, RATES_SP, 0.1)
    assert c.base_mode == 129  # body rates only
    assert c.system_status(0.1) == cm.STATE_ACTIVE


# --- mode changes -------------------------------------------------------------------------------------------------


def test_disarmed_offboard_is_accepted_without_setpoints_but_cannot_arm():
    c, result = set_mode(boot(), Mode.OFFBOARD)
    assert result is Result.ACCEPTED and c.mode is Mode.OFFBOARD
    assert c.base_mode == 1 and c.system_status(0.0) == cm.STATE_UNINIT  # pre-arm checks fail in this mode
    c, result, notices = cm.handle_command(c, cm.CMD_COMPONENT_ARM_DISARM, (1.0,), sample(0.0))
    assert result is Result.TEMPORARILY_REJECTED and not c.armed
    assert notices == ((cm.CRITICAL, cm.NOT_READY_TEXT),)  # PX4's one text for every failed pre-arm check


def test_armed_offboard_needs_a_live_signal():
    c, _ = command(boot(), cm.CMD_COMPONENT_ARM_DISARM, 1)
    c, result = set_mode(c, Mode.OFFBOARD, t=0.5)
    assert result is Result.TEMPORARILY_REJECTED and c.mode is Mode.AUTO_LOITER
    c = cm.on_setpoint(c, ATTITUDE_SP, 0.5)
    c, result = set_mode(c, Mode.OFFBOARD, t=1.4)
    assert result is Result.ACCEPTED and c.mode is Mode.OFFBOARD
    c, _ = set_mode(c, Mode.AUTO_LOITER, t=1.4)
    c, result = set_mode(c, Mode.OFFBOARD, t=1.5)  # COM_OF_LOSS_T = 1 s after the last setpoint
    assert result is Result.TEMPORARILY_REJECTED


def test_unknown_main_mode_is_accepted_and_changes_nothing():
    c, result = command(boot(), cm.CMD_DO_SET_MODE, 1, 9, 0)
    assert result is Result.ACCEPTED and c.mode is Mode.AUTO_LOITER


def test_unknown_auto_sub_mode_is_rejected_and_sub_zero_means_mission():
    c, result = command(boot(), cm.CMD_DO_SET_MODE, 1, 4, 7)
    assert result is Result.TEMPORARILY_REJECTED and c.mode is Mode.AUTO_LOITER
    c, result = command(boot(), cm.CMD_DO_SET_MODE, 1, 4, 0)
    assert result is Result.ACCEPTED and c.mode is Mode.AUTO_MISSION
    c, result = command(c, cm.CMD_COMPONENT_ARM_DISARM, 1)
    assert result is Result.TEMPORARILY_REJECTED  # no mission to fly


def test_only_bit0_of_param1_selects_custom_modes():
    c, result = command(boot(), cm.CMD_DO_SET_MODE, 29, 6, 0)  # pymavlink's set_mode('OFFBOARD')
    assert result is Result.ACCEPTED and c.mode is Mode.OFFBOARD
    c, _ = command(boot(), cm.CMD_DO_SET_MODE, 64 | 8, NAN, NAN)  # MANUAL_INPUT | GUIDED, no custom flag
    assert c.mode is Mode.POSCTL
    c, _ = command(boot(), cm.CMD_DO_SET_MODE, 64 | 16, 0, 0)
    assert c.mode is Mode.STABILIZED
    c, _ = command(boot(), cm.CMD_DO_SET_MODE, 4, 0, 0)
    assert c.mode is Mode.AUTO_MISSION


def test_set_mode_message_becomes_do_set_mode():
    c, result = cm.set_mode_message(boot(), 1, int(Mode.POSCTL), sample(0.0))
    assert result is Result.ACCEPTED and c.mode is Mode.POSCTL


def test_land_and_rtl_prevent_arming():
    for mode in (Mode.AUTO_LAND, Mode.AUTO_RTL):
        c, _ = set_mode(boot(), mode)
        assert not c.can_arm(0.0)
        assert command(c, cm.CMD_COMPONENT_ARM_DISARM, 1)[1] is Result.TEMPORARILY_REJECTED


@given(st.integers(0, 255), st.integers(0, 255), st.integers(0, 255), st.booleans())
def test_disarmed_mode_changes_never_fail_silently(base, main, sub, armed):
    c = boot()
    if armed:
        c, _ = command(c, cm.CMD_COMPONENT_ARM_DISARM, 1, FORCE_MAGIC)
    c2, result, notices = cm.handle_command(c, cm.CMD_DO_SET_MODE, (base, main, sub), sample(0.0))
    assert result in (Result.ACCEPTED, Result.TEMPORARILY_REJECTED)  # always acknowledged
    if result is Result.TEMPORARILY_REJECTED:
        # not silent: PX4 says why, as a CRITICAL text (QGroundControl shows it), and nothing changed
        assert c2 == c and len(notices) == 1 and notices[0][0] == cm.CRITICAL, notices
    if not armed and base & 1 and main in (1, 2, 3, 5, 6, 7):
        assert result is Result.ACCEPTED and (int(c2.mode) >> 16) & 0xFF == main
    if not armed and base & 1 and main == 4 and sub in (0, 2, 3, 4, 5, 6, 8, 9, 10):  # every AUTO sub mode PX4 has
        assert result is Result.ACCEPTED and (int(c2.mode) >> 16) & 0xFF == 4 and c2.mode >> 24 == (sub or 4)


def test_duplicate_commands_are_idempotent():
    c, _ = command(boot(), cm.CMD_NAV_TAKEOFF, *[NAN] * 7)
    c, _ = command(c, cm.CMD_COMPONENT_ARM_DISARM, 1, t=0.1)
    again, result = command(c, cm.CMD_NAV_TAKEOFF, *[NAN] * 7, t=0.6, z=-0.5)
    assert result is Result.ACCEPTED and again is c  # MAVSDK's retry does not restart the climb
    again, result = command(c, cm.CMD_COMPONENT_ARM_DISARM, 1, t=0.6)
    assert result is Result.ACCEPTED and again is c
    again, result = set_mode(c, Mode.AUTO_TAKEOFF, t=0.6)
    assert result is Result.ACCEPTED and again is c


# --- arming -------------------------------------------------------------------------------------------------------


# float32 neighbours of the halves (COMMAND_LONG's params are float32): lroundf rounds 0.5 away from zero, to 1,
# and everything below it to 0; 1.5 goes to 2. Written out, not computed, so the rounding is checked, not copied.
BELOW_HALF = 0.4999999701976776  # the largest float32 below 0.5
BELOW_ONE_AND_A_HALF = 1.4999998807907104  # the largest float32 below 1.5


@pytest.mark.parametrize(
    ("param1", "expected"),
    [
        (1.0, True),
        (0.5, True),
        (1.49, True),
        (BELOW_ONE_AND_A_HALF, True),
        (0.4, False),
        (BELOW_HALF, False),
        (0.0, False),
        (-0.0, False),
        (1e-45, False),  # the smallest float32 subnormal
        (-0.4, False),
        (-BELOW_HALF, False),
    ],
)
def test_arm_param1_rounds_like_lroundf(param1, expected):
    c, result = command(boot(), cm.CMD_COMPONENT_ARM_DISARM, param1)
    assert result is Result.ACCEPTED and c.armed is expected


@pytest.mark.parametrize(
    ("param1", "shown"),
    [
        (1.5, "1.500"),  # lroundf: 2
        (2.0, "2.000"),
        (-0.5, "-0.500"),  # away from zero: -1
        (-1.0, "-1.000"),
        (float(FORCE_MAGIC), "21196.000"),  # the magic belongs in param2
        (3.4028234663852886e38, "340282346638528859811704183484516925440.000"),  # the largest float32
        (math.inf, "inf"),
        (-math.inf, "-inf"),
        (math.nan, "nan"),
    ],
)
def test_arm_param1_other_than_0_or_1_gets_no_ack(param1, shown):
    c, result, notices = cm.handle_command(boot(), cm.CMD_COMPONENT_ARM_DISARM, (param1,), sample(0.0))
    assert result is None and not c.armed and c == boot()
    assert notices == ((cm.CRITICAL, f"Unsupported ARM_DISARM param: {shown}"),)


@pytest.mark.parametrize(
    ("param2", "forced"),
    [
        (21196.0, True),
        (21195.5, True),  # lroundf: 21196
        (21196.499, True),
        (21195.499, False),  # 21195
        (21196.5, False),  # 21197
        (-21196.0, False),
        (math.nan, False),
    ],
)
def test_force_magic_in_param2_rounds_like_lroundf(param2, forced):
    # Disarmed in OFFBOARD without setpoints the pre-arm checks fail: only a forced arm gets through.
    c, _ = set_mode(boot(), Mode.OFFBOARD)
    c, result = command(c, cm.CMD_COMPONENT_ARM_DISARM, 1, param2)
    assert (result, c.armed) == ((Result.ACCEPTED, True) if forced else (Result.TEMPORARILY_REJECTED, False))


def test_force_magic_arms_without_checks_and_disarms_in_the_air():
    c, _ = set_mode(boot(), Mode.OFFBOARD)
    c, result = command(c, cm.CMD_COMPONENT_ARM_DISARM, 1, 21196)
    assert result is Result.ACCEPTED and c.armed
    c, _ = cm.update(c, sample(0.1, -3.0))  # in the air
    c, result = command(c, cm.CMD_COMPONENT_ARM_DISARM, 0, t=0.1, z=-3.0)
    assert result is Result.TEMPORARILY_REJECTED and c.armed
    c, result = command(c, cm.CMD_COMPONENT_ARM_DISARM, 0, 21196, t=0.1, z=-3.0)
    assert result is Result.ACCEPTED and not c.armed


def test_auto_disarm_ten_seconds_after_arming_without_takeoff():
    c, _ = command(boot(), cm.CMD_COMPONENT_ARM_DISARM, 1)
    c = run(c, 0.0, 9.996)
    assert c.armed
    c, notices = cm.update(c, sample(10.0))
    assert not c.armed and notices == ((cm.INFO, "Disarmed by auto preflight disarming\t"),)


def test_auto_disarm_two_seconds_after_landing():
    c = armed_in_offboard()
    c = run(c, 0.0, 1.0, z=-1.0)  # took off
    assert c.landed_state is LandedState.IN_AIR and c.took_off
    c = run(c, 1.0, 1.28, z=0.0)  # touch down at t = 1.0; the land detector needs 0.3 s
    assert not c.landed
    c = run(c, 1.28, 3.28)
    assert c.landed and c.armed
    c, notices = cm.update(c, sample(3.31))  # COM_DISARM_LAND = 2 s after landing
    assert not c.armed and (cm.INFO, "Disarmed by landing\t") in notices


# --- offboard -------------------------------------------------------------------------------------------------------


def test_setpoints_are_flown_only_in_offboard():
    c, _ = command(boot(), cm.CMD_COMPONENT_ARM_DISARM, 1)
    c = cm.on_setpoint(c, setpoint.decode(7, LEVEL, (0, 0, 0), 0.9), 0.0)
    assert cm.plant_command(c, sample(0.0)) == AttitudeCommand(LEVEL, 0.0)  # Hold on the ground: idle
    # The attitude controller holds a tilted setpoint at 0.3 when OFFBOARD starts: that is flown until a new one
    # arrives (not the vehicle's own attitude, nor the setpoint that came before OFFBOARD).
    tilted = (0.96, 0.28, 0.0, 0.0)
    holding = Sample(0.0, (0.0,) * 3, (0.0,) * 3, LEVEL, True, attitude_setpoint_q=tilted, thrust_setpoint=0.3)
    c, result, _ = cm.handle_command(c, cm.CMD_DO_SET_MODE, (1 | 128, 6, 0), holding)
    assert result is Result.ACCEPTED and c.mode is Mode.OFFBOARD
    assert cm.plant_command(c, sample(0.0)) == AttitudeCommand(tilted, 0.3)
    c = cm.on_setpoint(c, ATTITUDE_SP, 0.004)
    assert cm.plant_command(c, sample(0.004)) == AttitudeCommand(LEVEL, 0.6)
    c = cm.on_setpoint(c, RATES_SP, 0.008)
    assert cm.plant_command(c, sample(0.008)) == RateCommand((0.1, 0.0, 0.0), 0.5)


def test_rates_command_keeps_nan_on_an_ignored_axis():
    command_ = setpoint.decode(128 | 4, (0.0, 0.0, 0.0, 0.0), (0.1, 0.0, 0.3), 0.5).command
    assert isinstance(command_, RateCommand)
    assert command_.rates[:2] == (0.1, 0.0) and math.isnan(command_.rates[2]) and command_.thrust == 0.5


def test_offboard_loss_falls_back_to_position_after_one_and_a_half_seconds():
    c = armed_in_offboard()
    c = run(c, 0.0, 1.0, z=-2.0)
    c = cm.on_setpoint(c, ATTITUDE_SP, 1.0)  # the last setpoint
    c = run(c, 1.0, 2.496, z=-2.0)
    assert c.mode is Mode.OFFBOARD
    c, notices = cm.update(c, sample(2.5, -2.0))
    assert c.mode is Mode.POSCTL and c.armed and notices == ((cm.CRITICAL, "Failsafe activated\t"),)
    assert c.system_status(2.5) == cm.STATE_CRITICAL  # in failsafe, as PX4 v1.15 SITL said (measured)
    assert cm.plant_command(c, sample(2.5, -2.0)) == PositionCommand((0.0, 0.0, -2.0), (0.0, 0.0, 0.0), 0.0)
    c = cm.on_setpoint(c, ATTITUDE_SP, 2.6)
    c = run(c, 2.6, 3.0, z=-2.0)
    assert c.mode is Mode.POSCTL  # the fallback is now the user's mode


@pytest.mark.parametrize(
    ("action", "mode", "armed"),
    [(1, Mode.ALTCTL, True), (3, Mode.AUTO_RTL, True), (4, Mode.AUTO_LAND, True), (5, Mode.AUTO_LOITER, True),
     (6, Mode.TERMINATION, True), (7, Mode.OFFBOARD, False)],
)  # fmt: skip
def test_offboard_loss_action_follows_com_obl_rc_act(action, mode, armed):
    c = cm.reconfigure(armed_in_offboard(), Settings(offboard_loss_action=action))
    c = run(c, 0.0, 1.6, z=-2.0)
    assert c.mode is mode and c.armed is armed
    if mode is Mode.TERMINATION:
        assert cm.plant_command(c, sample(1.6, -2.0)) is None and c.system_status(1.6) == cm.STATE_FLIGHT_TERMINATION


def test_no_offboard_failsafe_while_disarmed():
    c, _ = set_mode(boot(), Mode.OFFBOARD)
    c = run(c, 0.0, 3.0)
    assert c.mode is Mode.OFFBOARD


def test_offboard_loss_timeout_is_a_parameter():
    c = cm.reconfigure(armed_in_offboard(), Settings(offboard_loss_timeout=3.0))
    c = run(c, 0.0, 3.496, z=-2.0)
    assert c.mode is Mode.OFFBOARD
    c = run(c, 3.496, 3.5, z=-2.0)
    c, _ = cm.update(c, sample(3.5, -2.0))
    assert c.mode is Mode.POSCTL


# --- warm-up and injected failsafes -------------------------------------------------------------------------------


def test_warm_up_fails_the_prearm_checks_until_ready_at():
    c = cm.boot(Settings(), ORIGIN, sample(0.0), ready_at=5.0)
    assert not c.ready(4.99) and not c.can_arm(4.99) and c.system_status(4.99) == cm.STATE_UNINIT
    c, result, notices = cm.handle_command(c, cm.CMD_COMPONENT_ARM_DISARM, (1.0,), sample(1.0))
    assert result is Result.TEMPORARILY_REJECTED and notices == ((cm.CRITICAL, cm.NOT_READY_TEXT),) and not c.armed
    c, _ = set_mode(c, Mode.OFFBOARD, t=1.0)  # mode changes are fine meanwhile
    c, _ = set_mode(c, Mode.AUTO_LOITER, t=1.0)
    assert c.ready(5.0) and c.can_arm(5.0) and c.system_status(5.0) == cm.STATE_STANDBY
    c, result = command(c, cm.CMD_COMPONENT_ARM_DISARM, 1, t=5.0)
    assert result is Result.ACCEPTED and c.armed


def test_forced_arming_skips_the_warm_up():
    c = cm.boot(Settings(), ORIGIN, sample(0.0), ready_at=5.0)
    c, result = command(c, cm.CMD_COMPONENT_ARM_DISARM, 1, FORCE_MAGIC, t=1.0)
    assert result is Result.ACCEPTED and c.armed


@pytest.mark.parametrize(("ready_at", "warned_at"), [(5.0, 3.0), (1.0, 0.0)])
def test_one_preflight_warning_two_seconds_before_ready(ready_at, warned_at):
    c = cm.boot(Settings(), ORIGIN, sample(0.0), ready_at=ready_at)
    texts = []
    for k in range(round(6.0 / 0.004)):
        t = k * 0.004
        c, notices = cm.update(c, sample(t))
        texts += [(t, n) for n in notices]
    assert texts == [(pytest.approx(warned_at), (cm.CRITICAL, cm.UNSTABLE_TEXT))]


def test_no_warm_up_no_warning():
    c, notices = cm.update(boot(), sample(0.0))
    assert notices == () and c.can_arm(0.0)


@pytest.mark.parametrize("mode", [Mode.AUTO_LOITER, Mode.AUTO_RTL, Mode.AUTO_LAND])
def test_an_injected_failsafe_switches_modes_in_px4s_words(mode):
    c = run(armed_in_offboard(), 0.0, 1.0, z=-5.0)
    c, notices = cm.inject_failsafe(c, mode, sample(1.0, -5.0))
    assert c.mode is mode and c.armed and notices == ((cm.CRITICAL, cm.FAILSAFE_TEXT),)
    assert c.system_status(1.0) == cm.STATE_CRITICAL and cm.FAILSAFE_TEXT == "Failsafe activated\t"
    flown = cm.plant_command(c, sample(1.0, -5.0))
    assert isinstance(flown, PositionCommand) and flown.position[:2] == (0.0, 0.0)
    if mode in (Mode.AUTO_LOITER, Mode.AUTO_RTL):  # Hold where it is; Return over home: no climb (the cone)
        assert flown == PositionCommand((0.0, 0.0, -5.0), (0.0, 0.0, 0.0), 0.0)
    else:  # Land: descend at MPC_LAND_SPEED (5 m up: below MPC_LAND_ALT2), the height left free
        assert math.isnan(flown.position[2]) and flown.velocity == (0.0, 0.0, 0.7)
    c, result = set_mode(cm.on_manual_control(c, 1.1), Mode.POSCTL, t=1.1, z=-5.0)  # the pilot takes over
    assert result is Result.ACCEPTED and c.system_status(1.1) == cm.STATE_ACTIVE


def test_manual_modes_need_manual_control_as_on_px4_sitl():
    """PX4 v1.15 SITL (no RC) takes POSCTL while disarmed but then reports UNINIT with no PREARM_CHECK (measured);
    armed, it refuses a manual mode until a joystick's MANUAL_CONTROL is fresh (COM_RC_LOSS_T, 0.5 s)."""
    c, result = set_mode(boot(), Mode.POSCTL, t=5.0)
    assert result is Result.ACCEPTED and c.mode is Mode.POSCTL
    assert not c.can_arm(5.0) and c.system_status(5.0) == cm.STATE_UNINIT
    sticks = cm.on_manual_control(c, 5.0)
    assert sticks.can_arm(5.4) and sticks.system_status(5.4) == cm.STATE_STANDBY
    assert not sticks.can_arm(5.5)  # the joystick fell silent
    flying = run(armed_in_offboard(), 0.0, 1.0, z=-5.0)
    for mode in (Mode.POSCTL, Mode.ALTCTL, Mode.STABILIZED, Mode.MANUAL, Mode.ACRO):
        refused, result = set_mode(flying, mode, t=1.0, z=-5.0)
        assert result is Result.TEMPORARILY_REJECTED and refused.mode is Mode.OFFBOARD
        taken, result = set_mode(cm.on_manual_control(flying, 0.9), mode, t=1.0, z=-5.0)
        assert result is Result.ACCEPTED and taken.mode is mode


def test_no_failsafe_while_disarmed_and_only_hold_return_land():
    c, notices = cm.inject_failsafe(boot(), Mode.AUTO_RTL, sample(0.0))
    assert c == boot() and notices == ()
    with pytest.raises(ValueError, match="not POSCTL"):
        cm.inject_failsafe(boot(), Mode.POSCTL, sample(0.0))


def test_px4_texts_end_with_its_tab():
    c = armed_in_offboard()
    c, notices = cm.update(c, sample(0.004, -0.5, on_ground=False))
    assert notices == ((cm.INFO, "Takeoff detected\t"),)
    c, _, notices = cm.handle_command(c, cm.CMD_COMPONENT_ARM_DISARM, (0.0, FORCE_MAGIC), sample(0.008, -0.5))
    assert notices == ((cm.INFO, "Disarmed by external command\t"),)


# --- AUTO modes -----------------------------------------------------------------------------------------------------


def test_takeoff_climbs_at_takeoff_speed_to_mis_takeoff_alt_then_holds():
    c, result = command(boot(), cm.CMD_NAV_TAKEOFF, *[NAN] * 7)  # MAVSDK's takeoff(): all NaN
    assert result is Result.ACCEPTED and c.mode is Mode.AUTO_TAKEOFF
    assert cm.plant_command(c, sample(0.0)) is None  # disarmed
    c, _ = command(c, cm.CMD_COMPONENT_ARM_DISARM, 1, t=1.0)
    sp = cm.plant_command(c, sample(2.0, 0.0))
    assert isinstance(sp, PositionCommand)
    assert sp.position == pytest.approx((0.0, 0.0, -1.5)) and sp.velocity == pytest.approx((0.0, 0.0, -1.5))
    c, _ = cm.update(c, sample(2.5, -1.0, on_ground=False))
    assert c.mode is Mode.AUTO_TAKEOFF and c.landed_state is LandedState.TAKEOFF
    c, _ = cm.update(c, sample(3.0, -1.8, on_ground=False))  # within NAV_MC_ALT_RAD of 2.5 m
    assert c.mode is Mode.AUTO_LOITER
    assert cm.plant_command(c, sample(3.0, -1.8)) == PositionCommand((0.0, 0.0, -2.5), (0.0, 0.0, 0.0), 0.0)


def test_takeoff_altitude_from_param7_amsl_or_mis_takeoff_alt():
    c, _ = command(boot(), cm.CMD_NAV_TAKEOFF, NAN, NAN, NAN, NAN, NAN, NAN, ORIGIN.alt + 7.0)
    c, _ = command(c, cm.CMD_COMPONENT_ARM_DISARM, 1)
    assert c.leg is not None and c.leg.goal[2] == pytest.approx(-7.0)
    c, _ = command(boot(takeoff_altitude=4.0), cm.CMD_NAV_TAKEOFF, *[NAN] * 7)
    assert c.leg is not None and c.leg.goal[2] == pytest.approx(-4.0)


def test_land_descends_at_land_speed_low_and_faster_high():
    c = armed_in_offboard()
    c = run(c, 0.0, 0.5, z=-20.0)
    c, result = command(c, cm.CMD_NAV_LAND, *[NAN] * 7, t=0.5, z=-20.0)
    assert result is Result.ACCEPTED
    high = cm.plant_command(c, sample(0.5, -20.0))
    low = cm.plant_command(c, sample(0.5, -3.0))
    mid = cm.plant_command(c, sample(0.5, -7.5))
    assert isinstance(high, PositionCommand) and math.isnan(high.position[2])
    assert high.velocity[2] == pytest.approx(1.5) and low.velocity[2] == pytest.approx(0.7)
    assert mid.velocity[2] == pytest.approx(1.1)
    c, _ = cm.update(c, sample(0.6, -1.0, on_ground=False))
    assert c.landed_state is LandedState.LANDING
    c = run(c, 1.0, 1.4, z=0.0)
    assert c.landed and cm.plant_command(c, sample(1.4)) == AttitudeCommand(LEVEL, 0.0)  # idle


def test_position_and_hold_hold_where_they_were_entered():
    c = armed_in_offboard()
    c = cm.on_manual_control(run(c, 0.0, 0.5, z=-3.0), 0.5)
    for mode in (Mode.POSCTL, Mode.AUTO_LOITER):
        held, result = set_mode(c, mode, t=0.5, z=-3.0)
        assert result is Result.ACCEPTED
        assert cm.plant_command(held, sample(0.6, -3.5)) == PositionCommand((0.0, 0.0, -3.0), (0.0, 0.0, 0.0), 0.0)


def test_return_climbs_returns_and_lands():
    """20 m from home at 5 m, as flown on PX4 v1.15 SITL with MAVSDK's goto and return (its ULog's
    trajectory_setpoint): it climbed at 3 m/s (MPC_Z_V_AUTO_UP) to 30 m (RTL_RETURN_ALT), flew home, descended at
    1.5 m/s (MPC_Z_V_AUTO_DN) and landed."""
    c = armed_in_offboard()
    c = run(c, 0.0, 0.5, z=-5.0)
    c, _ = cm.update(c, sample(0.5, -5.0, x=20.0))
    c, result, _ = cm.handle_command(c, cm.CMD_NAV_RETURN_TO_LAUNCH, (), sample(0.5, -5.0, x=20.0))
    assert result is Result.ACCEPTED and c.mode is Mode.AUTO_RTL
    sp = cm.plant_command(c, sample(1.5, -5.0, x=20.0))
    assert sp.position == pytest.approx((20.0, 0.0, -8.0))  # climbing towards RTL_RETURN_ALT at MPC_Z_V_AUTO_UP
    t = 0.5 + 25.0 / 3.0
    c, _ = cm.update(c, Sample(t, (20.0, 0.0, -30.0), (0, 0, 0), LEVEL, False))
    sp = cm.plant_command(c, Sample(t + 1.0, (20.0, 0.0, -30.0), (0, 0, 0), LEVEL, False))
    assert sp.position == pytest.approx((15.0, 0.0, -30.0))  # flying home at MPC_XY_CRUISE
    c, _ = cm.update(c, Sample(t + 4.0, (0.0, 0.0, -30.0), (0, 0, 0), LEVEL, False))
    sp = cm.plant_command(c, Sample(t + 4.0, (0.0, 0.0, -30.0), (0, 0, 0), LEVEL, False))
    assert math.isnan(sp.position[2]) and sp.velocity[2] > 0.0 and c.landed_state is LandedState.LANDING


@pytest.mark.parametrize(
    ("distance", "height"),
    [
        (30.0, 30.0),  # beyond RTL_MIN_DIST: RTL_RETURN_ALT
        (10.0, 10.0),  # at RTL_MIN_DIST: the 45° cone, distance / tan 45°
        (6.0, 6.0),
        (3.0, 4.0),  # the cone would give 3 m: at least twice NAV_ACC_RAD outside it
        (1.5, 3.0),  # inside NAV_ACC_RAD: twice the distance
        (0.0, 0.0),
    ],
)
def test_the_return_altitude_is_px4s_cone_near_home(distance: float, height: float):
    assert cm.return_height(cm.Settings(), distance) == pytest.approx(height)
    assert cm.return_height(cm.Settings(rtl_cone_angle=0), distance) == 30.0  # no cone: RTL_RETURN_ALT
    wide = cm.Settings(rtl_cone_angle=80)  # a wider cone lowers it more, down to the same floors
    assert cm.return_height(wide, distance) <= height


def test_return_from_near_home_climbs_only_to_the_cone():
    c = armed_in_offboard()
    c = run(c, 0.0, 0.5, z=-2.0)
    at = sample(0.5, -2.0, x=6.0)
    c, result, _ = cm.handle_command(c, cm.CMD_NAV_RETURN_TO_LAUNCH, (), at)
    assert result is Result.ACCEPTED and c.leg is not None and c.leg.goal == pytest.approx((6.0, 0.0, -6.0))
    higher = sample(0.5, -8.0, x=6.0)  # above the cone already: returns at its height
    c2, _, _ = cm.handle_command(run(armed_in_offboard(), 0.0, 0.5, z=-8.0), cm.CMD_NAV_RETURN_TO_LAUNCH, (), higher)
    assert c2.leg is not None and c2.leg.goal == pytest.approx((6.0, 0.0, -8.0))


def test_reposition_flies_hold_to_a_global_point():
    c = armed_in_offboard()
    c = run(c, 0.0, 0.5, z=-5.0)
    lat, lon, _ = ORIGIN.to_global(20.0, 0.0, 0.0)
    c, result = command(c, cm.CMD_DO_REPOSITION, -1, 1, 0, NAN, lat, lon, ORIGIN.alt + 8.0, t=0.5, z=-5.0)
    assert result is Result.ACCEPTED and c.mode is Mode.AUTO_LOITER
    sp = cm.plant_command(c, sample(100.0, -8.0))
    assert sp.position == pytest.approx((20.0, 0.0, -8.0), abs=1e-6)


def test_termination_stops_the_motors_until_cleared():
    c = armed_in_offboard()
    c, result = command(c, cm.CMD_DO_FLIGHTTERMINATION, 1)
    assert result is Result.ACCEPTED and cm.plant_command(c, sample(0.0)) is None
    assert c.system_status(0.0) == cm.STATE_FLIGHT_TERMINATION
    c, result = command(c, cm.CMD_DO_FLIGHTTERMINATION, 0)
    assert result is Result.ACCEPTED and c.system_status(0.0) == cm.STATE_ACTIVE
    assert cm.plant_command(c, sample(0.0)) == AttitudeCommand(LEVEL, 0.6)  # the offboard setpoint again


def test_unknown_commands_are_unsupported():
    assert command(boot(), 31010, 1)[1] is Result.UNSUPPORTED


# --- SET_ATTITUDE_TARGET ---------------------------------------------------------------------------------------------


def test_mask_7_is_attitude_and_thrust():
    sp = setpoint.decode(7, (0.9, 0.1, 0.0, 0.0), (1.0, 2.0, 3.0), 0.7)
    assert sp.attitude and not sp.body_rate and sp.proof_of_life
    assert sp.command.q == (0.9, 0.1, 0.0, 0.0) and sp.command.thrust == 0.7 and math.isnan(sp.command.yaw_rate_ff)


def test_yaw_rate_is_a_feed_forward_unless_ignored():
    sp = setpoint.decode(3, LEVEL, (0.0, 0.0, 0.5), 0.5)
    assert sp.body_rate is False and sp.command.yaw_rate_ff == 0.5


def test_mask_0_sets_both_and_attitude_wins():
    sp = setpoint.decode(0, LEVEL, (0.1, 0.2, 0.3), 0.5)
    assert sp.attitude and sp.body_rate and isinstance(sp.command, AttitudeCommand)


def test_thrust_ignore_means_zero_thrust_and_thrust_body_sets_collective():
    assert setpoint.decode(7 | 64, LEVEL, (0, 0, 0), 0.8).command.thrust == 0.0
    assert setpoint.decode(7 | 32, LEVEL, (0, 0, 0), 0.8, (0.0, 0.0, -0.3)).command.thrust == pytest.approx(0.3)
    assert setpoint.decode(128 | 32, LEVEL, (0, 0, 0), 0.8, (0.0, 0.0, -0.3)).command.thrust == 0.8  # rates: ignored


def test_attitude_ignored_with_roll_or_pitch_ignored_is_no_proof_of_life():
    for mask in (128 | 1, 128 | 2, 195):
        sp = setpoint.decode(mask, LEVEL, (0, 0, 0), 0.5)
        assert not sp.proof_of_life and sp.command is None
    c = armed_in_offboard()
    c2 = cm.on_setpoint(c, setpoint.decode(195, LEVEL, (0, 0, 0), 0.5), 0.9)
    assert c2 is c


def test_unusable_setpoint_is_proof_of_life_but_not_flown():
    sp = setpoint.decode(7, (0.0, 0.0, 0.0, 0.0), (0, 0, 0), 0.5)
    assert sp.proof_of_life and sp.command is None
    c = armed_in_offboard()
    c2 = cm.on_setpoint(c, sp, 0.5)
    assert c2.offboard_at == 0.5 and c2.offboard_command == c.offboard_command
