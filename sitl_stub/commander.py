"""PX4's commander for the simulator, as a pure state machine: flight modes, arming, failsafes, land detector, and
what each mode flies.

Sources are PX4 v1.15 (``Commander.cpp``, ``UserModeIntention``, ``ModeUtil/mode_requirements.cpp``,
``ModeUtil/control_mode.cpp``, ``failsafe/failsafe.cpp``, ``HEARTBEAT.hpp``), and a real v1.15 SIH SITL where it
was measured:

* Modes are PX4 custom modes, ``custom_mode = main << 16 | sub << 24`` (:class:`Mode`). Boot mode is AUTO.LOITER.
* While disarmed any known mode is accepted, even OFFBOARD with no setpoints; armed, the mode must be able to run
  (OFFBOARD needs a live offboard signal), else TEMPORARILY_REJECTED. An unknown main mode is accepted and changes
  nothing; an unknown AUTO sub mode is TEMPORARILY_REJECTED.
* ARM_DISARM: ``param1`` rounds to 1 (arm) or 0 (disarm); anything else is not acknowledged at all. ``param2`` =
  21196 forces it (skips the checks; disarms in the air). Arming needs a mode that allows arming and can run;
  disarming needs the vehicle landed. Refusals are TEMPORARILY_REJECTED; success or "already so" ACCEPTED.
* Offboard signal: a SET_ATTITUDE_TARGET with an attitude or body rates, or a SET_POSITION_TARGET_LOCAL_NED with a
  position, velocity or acceleration, in any mode, fresh for COM_OF_LOSS_T.
  When it goes stale while armed in OFFBOARD, the vehicle leaves OFFBOARD for COM_OBL_RC_ACT (0 = Position) and
  that becomes the user's mode. PX4 v1.15 SITL left OFFBOARD 1.49 s after the last setpoint with COM_OF_LOSS_T = 1 s:
  the fallback engages :data:`OFFBOARD_FALLBACK_DELAY` after the signal is lost.
* Warm-up: until ``ready_at`` (the estimator's start-up, about 35 s on a v1.15 SIH SITL) the pre-arm checks fail:
  HEARTBEAT says UNINIT, SYS_STATUS has no PREARM_CHECK, and arming is TEMPORARILY_REJECTED with PX4's
  "Arming denied: Resolve system health failures first". PX4 sends no STATUSTEXT at the end of warm-up ("Ready for
  takeoff!" is an event); measured, it sent one CRITICAL "Preflight Fail: horizontal velocity unstable" about 2 s
  before (the estimator resetting onto GPS), and the stub does the same :data:`UNSTABLE_LEAD` before ``ready_at``.
* Texts are PX4's, with the tab PX4 puts at the end of the ones that also go out as events ("Armed by external
  command\t", "Takeoff detected\t", "Landing detected\t", "Disarmed by landing\t", ...), measured on the wire.
* Failsafes (``failsafe/framework.cpp``): an action taken at once is announced "Failsafe activated" (CRITICAL, with
  PX4's tab), and while one is active, armed, HEARTBEAT says CRITICAL (measured: 5 in the offboard-loss fallback);
  a mode change by the user or disarming ends it. :func:`inject_failsafe` triggers one from outside (a test's fault).
* Auto-disarm: COM_DISARM_PRFLT (10 s) after arming if it never took off, COM_DISARM_LAND (2 s) after landing.
* AUTO.TAKEOFF climbs at MPC_TKO_SPEED to MIS_TAKEOFF_ALT above home (or ``param7`` AMSL), then holds (LOITER);
  AUTO.LOITER holds where it was entered; AUTO.LAND descends at MPC_LAND_SPEED (faster above MPC_LAND_ALT2/ALT1);
  AUTO.RTL climbs at MPC_Z_V_AUTO_UP to its return altitude (RTL_RETURN_ALT, lowered near home by RTL_CONE_ANG),
  returns at MPC_XY_CRUISE and lands. These fly the plant's position controller.
* Manual modes (MANUAL, STABILIZED, ACRO, ALTCTL, POSCTL) need manual control, as on PX4 SITL (no RC; a ground
  station's joystick, MANUAL_CONTROL, fresh within COM_RC_LOSS_T): without it a disarmed vehicle takes the mode
  but cannot arm in it (UNINIT, no PREARM_CHECK; measured on v1.15), and an armed one refuses to switch to it. The
  offboard-loss fallback enters POSCTL regardless, as PX4 does. The stub flies centred sticks whatever the axes say:
  POSCTL holds position, ALTCTL holds altitude and brakes horizontally, STABILIZED/MANUAL level at MPC_THR_HOVER,
  ACRO zero rates at MPC_THR_HOVER.

Everything takes the simulated time and a :class:`Sample` of the vehicle; nothing reads a clock or a socket.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from enum import IntEnum

from sitl_stub import quat
from sitl_stub.geo import GeoOrigin
from sitl_stub.plant import AttitudeCommand, Command, PositionCommand, RateCommand
from sitl_stub.setpoint import OffboardSetpoint

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]

_NAN = math.nan
_INF = math.inf
_ZERO: Vec3 = (0.0, 0.0, 0.0)

FORCE_MAGIC = 21196
"""``param2`` of ARM_DISARM that forces arming (skipping checks) or disarming in the air."""

OFFBOARD_FALLBACK_DELAY = 0.5
"""s from losing the offboard signal (COM_OF_LOSS_T after the last setpoint) to leaving OFFBOARD, as measured."""

LAND_DETECT_TIME = 0.3
"""s of continuous ground contact before the land detector reports landed."""

ALT_ACCEPTANCE = 0.8
"""m, NAV_MC_ALT_RAD: a takeoff is complete within this of its altitude."""

# MAV_CMD ids the commander answers.
CMD_NAV_RETURN_TO_LAUNCH = 20
CMD_NAV_LAND = 21
CMD_NAV_TAKEOFF = 22
CMD_DO_SET_MODE = 176
CMD_DO_FLIGHTTERMINATION = 185
CMD_DO_REPOSITION = 192
CMD_COMPONENT_ARM_DISARM = 400
COMMANDS = frozenset(
    {
        CMD_NAV_RETURN_TO_LAUNCH,
        CMD_NAV_LAND,
        CMD_NAV_TAKEOFF,
        CMD_DO_SET_MODE,
        CMD_DO_FLIGHTTERMINATION,
        CMD_DO_REPOSITION,
        CMD_COMPONENT_ARM_DISARM,
    }
)


class Result(IntEnum):
    """MAV_RESULT."""

    ACCEPTED = 0
    TEMPORARILY_REJECTED = 1
    DENIED = 2
    UNSUPPORTED = 3
    FAILED = 4


class LandedState(IntEnum):
    """MAV_LANDED_STATE."""

    ON_GROUND = 1
    IN_AIR = 2
    TAKEOFF = 3
    LANDING = 4


class Mode(IntEnum):
    """PX4 flight modes; the value is HEARTBEAT.custom_mode (``main << 16 | sub << 24``)."""

    MANUAL = 1 << 16
    ALTCTL = 2 << 16
    POSCTL = 3 << 16
    AUTO_TAKEOFF = 4 << 16 | 2 << 24
    AUTO_LOITER = 4 << 16 | 3 << 24
    AUTO_MISSION = 4 << 16 | 4 << 24
    AUTO_RTL = 4 << 16 | 5 << 24
    AUTO_LAND = 4 << 16 | 6 << 24
    AUTO_FOLLOW_TARGET = 4 << 16 | 8 << 24
    AUTO_PRECLAND = 4 << 16 | 9 << 24
    AUTO_VTOL_TAKEOFF = 4 << 16 | 10 << 24
    ACRO = 5 << 16
    OFFBOARD = 6 << 16
    STABILIZED = 7 << 16
    TERMINATION = 10 << 16

    @property
    def label(self) -> str:
        """PX4's spelling, e.g. ``AUTO.LOITER``."""
        return self.name.replace("AUTO_", "AUTO.")


_MAIN_MODES = {1: Mode.MANUAL, 2: Mode.ALTCTL, 3: Mode.POSCTL, 5: Mode.ACRO, 6: Mode.OFFBOARD, 7: Mode.STABILIZED}
_AUTO_SUB_MODES = {
    2: Mode.AUTO_TAKEOFF,
    3: Mode.AUTO_LOITER,
    4: Mode.AUTO_MISSION,
    5: Mode.AUTO_RTL,
    6: Mode.AUTO_LAND,
    8: Mode.AUTO_FOLLOW_TARGET,
    9: Mode.AUTO_PRECLAND,
    10: Mode.AUTO_VTOL_TAKEOFF,
}
_MAIN_AUTO = 4
_NEEDS_STICKS = frozenset({Mode.MANUAL, Mode.STABILIZED, Mode.ACRO, Mode.ALTCTL, Mode.POSCTL})
"""Modes that need manual control (PX4's ``mode_req_manual_control``): RC or a ground station's MANUAL_CONTROL."""
# Modes that never run here: no mission, no follow target, no landing target, not a VTOL.
_NEVER_RUNS = frozenset({Mode.AUTO_MISSION, Mode.AUTO_FOLLOW_TARGET, Mode.AUTO_PRECLAND, Mode.AUTO_VTOL_TAKEOFF})
# mode_req_prevent_arming
_PREVENTS_ARMING = frozenset(
    {Mode.AUTO_RTL, Mode.AUTO_LAND, Mode.AUTO_FOLLOW_TARGET, Mode.AUTO_PRECLAND, Mode.TERMINATION}
)
# MAV_MODE_FLAG bits per mode (control_mode.cpp): 64 manual input, 16 stabilize, 8 guided, 4 auto; 1 custom mode.
_MANUAL_FLAGS = 1 | 16 | 64
_BASE_FLAGS = {
    Mode.MANUAL: _MANUAL_FLAGS,
    Mode.ALTCTL: _MANUAL_FLAGS,
    Mode.POSCTL: _MANUAL_FLAGS,
    Mode.STABILIZED: _MANUAL_FLAGS,
    Mode.ACRO: 1 | 64,
    Mode.OFFBOARD: 1,
    Mode.TERMINATION: 1,
}
_AUTO_FLAGS = 1 | 4 | 8 | 16
_ARMED_FLAG = 128
_STABILIZE_FLAG = 16
# COM_OBL_RC_ACT -> the mode offboard loss switches to (7 = disarm is handled apart).
_OFFBOARD_LOSS_MODES = {
    0: Mode.POSCTL,
    1: Mode.ALTCTL,
    2: Mode.STABILIZED,
    3: Mode.AUTO_RTL,
    4: Mode.AUTO_LAND,
    5: Mode.AUTO_LOITER,
    6: Mode.TERMINATION,
}
_OFFBOARD_LOSS_DISARM = 7

# MAV_STATE
STATE_UNINIT, STATE_STANDBY, STATE_ACTIVE, STATE_CRITICAL, STATE_FLIGHT_TERMINATION = 0, 3, 4, 5, 8
# MAV_SEVERITY for notices
CRITICAL, WARNING, INFO = 2, 4, 6

Notice = tuple[int, str]
"""A STATUSTEXT to send: (MAV_SEVERITY, text)."""

NOT_READY_TEXT = "Arming denied: Resolve system health failures first\t"
"""PX4 v1.15's refusal while its pre-arm checks fail (measured, tab and all)."""
UNSTABLE_TEXT = "Preflight Fail: horizontal velocity unstable"
"""What PX4 v1.15 SIH said (CRITICAL, no tab) about 2 s before its pre-arm checks passed (measured)."""
UNSTABLE_LEAD = 2.0
"""s before the end of warm-up that :data:`UNSTABLE_TEXT` is sent (at boot if the warm-up is shorter)."""
FAILSAFE_TEXT = "Failsafe activated\t"
"""PX4 v1.15's announcement of a failsafe action taken without delay (``FailsafeBase::notifyUser``)."""
FAILSAFE_MODES = frozenset({Mode.AUTO_LOITER, Mode.AUTO_RTL, Mode.AUTO_LAND})
"""The modes :func:`inject_failsafe` can switch to: PX4's Hold, Return and Land actions."""


@dataclass(frozen=True, slots=True)
class Settings:
    """The PX4 parameters the commander obeys (names in the comments)."""

    offboard_loss_timeout: float = 1.0  # COM_OF_LOSS_T, s
    offboard_loss_action: int = 0  # COM_OBL_RC_ACT
    takeoff_altitude: float = 2.5  # MIS_TAKEOFF_ALT, m above home
    disarm_preflight: float = 10.0  # COM_DISARM_PRFLT, s (<= 0: never)
    disarm_land: float = 2.0  # COM_DISARM_LAND, s (<= 0: never)
    takeoff_speed: float = 1.5  # MPC_TKO_SPEED, m/s
    land_speed: float = 0.7  # MPC_LAND_SPEED, m/s
    land_alt1: float = 10.0  # MPC_LAND_ALT1, m: above it, descend at MPC_Z_VEL_MAX_DN
    land_alt2: float = 5.0  # MPC_LAND_ALT2, m: below it, descend at MPC_LAND_SPEED
    land_alt3: float = 1.0  # MPC_LAND_ALT3, m: below it, crawl at MPC_LAND_CRWL
    land_crawl: float = 0.3  # MPC_LAND_CRWL, m/s
    descent_speed_max: float = 1.5  # MPC_Z_VEL_MAX_DN, m/s
    cruise_speed: float = 5.0  # MPC_XY_CRUISE, m/s
    auto_climb_speed: float = 3.0  # MPC_Z_V_AUTO_UP, m/s: AUTO.RTL's climb
    rtl_return_altitude: float = 30.0  # RTL_RETURN_ALT, m above home (PX4 SITL's, measured)
    rtl_cone_angle: int = 45  # RTL_CONE_ANG, deg (<= 0: no cone)
    rtl_min_dist: float = 10.0  # RTL_MIN_DIST, m: within it of home the cone lowers the return altitude
    acceptance_radius: float = 2.0  # NAV_ACC_RAD, m
    manual_thrust: float = 0.5  # MPC_THR_HOVER: the collective of a centred throttle stick
    manual_loss_timeout: float = 0.5  # COM_RC_LOSS_T, s after the last MANUAL_CONTROL


@dataclass(frozen=True, slots=True)
class Sample:
    """The vehicle as the commander sees it at time ``t``: NED position and velocity, attitude (w, x, y, z), ground
    contact, and the attitude/thrust setpoint its controllers currently hold."""

    t: float
    position: Vec3
    velocity: Vec3
    q: Quat
    on_ground: bool
    attitude_setpoint_q: Quat = (0.0, 0.0, 0.0, 0.0)
    thrust_setpoint: float = 0.0


@dataclass(frozen=True, slots=True)
class Leg:
    """A position target moving from ``start`` to ``goal`` at ``speed`` from time ``t0`` (PX4's smoothed approach,
    simplified to constant speed)."""

    start: Vec3
    goal: Vec3
    t0: float
    speed: float

    def at(self, t: float) -> tuple[Vec3, Vec3, bool]:
        """(position, feed-forward velocity, arrived) at time ``t``."""
        d = (self.goal[0] - self.start[0], self.goal[1] - self.start[1], self.goal[2] - self.start[2])
        length = math.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
        run = self.speed * (t - self.t0)
        if length < 1e-9 or run >= length:
            return self.goal, _ZERO, True
        s = max(0.0, run) / length
        v = self.speed / length
        return (
            (self.start[0] + s * d[0], self.start[1] + s * d[1], self.start[2] + s * d[2]),
            (v * d[0], v * d[1], v * d[2]),
            False,
        )


class _Phase(IntEnum):
    """Where an AUTO mode is in its plan."""

    HOLD = 0  # at the target (LOITER, POSCTL, after takeoff)
    TRAVEL = 1  # following the leg (takeoff climb, reposition, RTL climb)
    RETURN = 2  # RTL: flying home
    DESCEND = 3  # LAND, and RTL's last part


@dataclass(frozen=True, slots=True)
class Commander:
    """The commander's state; change it only through the functions of this module."""

    settings: Settings
    origin: GeoOrigin
    mode: Mode = Mode.AUTO_LOITER
    armed: bool = False
    armed_at: float = 0.0
    took_off: bool = False  # since arming
    landed: bool = True
    ground_since: float | None = -_INF  # plant in ground contact since (None: in the air)
    landed_at: float = -_INF
    home: Vec3 = _ZERO
    home_yaw: float = 0.0
    offboard_at: float = -_INF  # last offboard proof of life
    offboard_flags: int = 0  # the base_mode flags of the controllers its kind engages
    offboard_command: Command = None  # what OFFBOARD flies
    leg: Leg | None = None  # the AUTO target (None before any)
    yaw: float = 0.0  # heading held by the current mode
    phase: _Phase = _Phase.HOLD
    takeoff_z: float = _NAN  # NED down of the last NAV_TAKEOFF's altitude (NaN: MIS_TAKEOFF_ALT above home)
    terminated: bool = False
    ready_at: float = 0.0  # s: the warm-up ends (pre-arm checks can pass from then on)
    failsafe: bool = False  # a failsafe action is active
    unstable_reported: bool = False  # UNSTABLE_TEXT has been sent
    manual_at: float = -math.inf  # s: the latest MANUAL_CONTROL addressed to the vehicle

    def ready(self, t: float) -> bool:
        """The estimator's warm-up is over (GPS fused, pre-arm checks no longer fail for it)."""
        return t >= self.ready_at

    def offboard_signal(self, t: float) -> bool:
        return t < self.offboard_at + self.settings.offboard_loss_timeout

    def manual_control(self, t: float) -> bool:
        return t < self.manual_at + self.settings.manual_loss_timeout

    def can_run(self, mode: Mode, t: float) -> bool:
        """Whether ``mode`` can run now (PX4 ``canRun``: the mode's requirements are met)."""
        if mode is Mode.OFFBOARD:
            return self.offboard_signal(t)
        if mode in _NEEDS_STICKS:
            return self.manual_control(t)
        return mode not in _NEVER_RUNS and mode is not Mode.TERMINATION

    def can_arm(self, t: float) -> bool:
        """Pre-arm checks in the current mode pass (SYS_STATUS PREARM_CHECK, HEARTBEAT STANDBY)."""
        return (
            self.ready(t) and not self.terminated and self.mode not in _PREVENTS_ARMING and self.can_run(self.mode, t)
        )

    @property
    def base_mode(self) -> int:
        """HEARTBEAT.base_mode: custom-mode flag, the mode's control flags, armed."""
        flags = _BASE_FLAGS.get(self.mode, _AUTO_FLAGS)
        if self.mode is Mode.OFFBOARD:
            flags |= self.offboard_flags
        return flags | _ARMED_FLAG if self.armed else flags

    def system_status(self, t: float) -> int:
        """HEARTBEAT.system_status (MAV_STATE)."""
        if self.terminated:
            return STATE_FLIGHT_TERMINATION
        if self.armed:
            return STATE_CRITICAL if self.failsafe else STATE_ACTIVE
        return STATE_STANDBY if self.can_arm(t) else STATE_UNINIT

    @property
    def landed_state(self) -> LandedState:
        """EXTENDED_SYS_STATE.landed_state."""
        if self.landed:
            return LandedState.ON_GROUND
        if self.mode is Mode.AUTO_TAKEOFF:
            return LandedState.TAKEOFF
        if self.mode is Mode.AUTO_LAND or (self.mode is Mode.AUTO_RTL and self.phase is _Phase.DESCEND):
            return LandedState.LANDING
        return LandedState.IN_AIR


Outcome = tuple[Commander, Result | None, tuple[Notice, ...]]
"""New state, the MAV_RESULT to acknowledge (``None``: no ack at all) and STATUSTEXTs to send."""


def boot(settings: Settings, origin: GeoOrigin, sample: Sample, ready_at: float = 0.0) -> Commander:
    """The commander after power-on: disarmed in AUTO.LOITER, home where the vehicle stands, pre-arm checks failing
    until ``ready_at`` (s)."""
    return Commander(
        settings,
        origin,
        ready_at=ready_at,
        landed=sample.on_ground,
        ground_since=-_INF if sample.on_ground else None,
        home=sample.position,
        home_yaw=quat.yaw_of(sample.q),
        yaw=quat.yaw_of(sample.q),
    )


def reconfigure(c: Commander, settings: Settings) -> Commander:
    """Take new parameter values (a PARAM_SET)."""
    return dataclasses.replace(c, settings=settings)


# --- commands ------------------------------------------------------------------------------------------------------


def handle_command(c: Commander, command: int, params: tuple[float, ...], sample: Sample) -> Outcome:
    """Apply one COMMAND_LONG/INT (``params`` = param1..param7, NaN where unused; lat/lon in degrees, altitude
    AMSL). Returns the new state, the MAV_RESULT to acknowledge (``None``: send no ack) and STATUSTEXTs."""
    p = tuple(params) + (_NAN,) * (7 - len(params))
    if command == CMD_DO_SET_MODE:
        return _set_mode_command(c, p, sample)
    if command == CMD_COMPONENT_ARM_DISARM:
        return _arm_disarm(c, p, sample)
    if command == CMD_NAV_TAKEOFF:
        return _takeoff(c, p[6], sample)
    if command == CMD_NAV_LAND:
        return _change(c, Mode.AUTO_LAND, sample)
    if command == CMD_NAV_RETURN_TO_LAUNCH:
        return _change(c, Mode.AUTO_RTL, sample)
    if command == CMD_DO_REPOSITION:
        return _reposition(c, p, sample)
    if command == CMD_DO_FLIGHTTERMINATION:
        return _terminate(c, p[0])
    return c, Result.UNSUPPORTED, ()


def set_mode_message(c: Commander, base_mode: int, custom_mode: int, sample: Sample) -> tuple[Commander, Result]:
    """SET_MODE (#11): PX4 turns it into DO_SET_MODE with main ``(custom >> 16) & 0xFF`` and sub ``custom >> 24``."""
    params = (float(base_mode), float((custom_mode >> 16) & 0xFF), float(custom_mode >> 24))
    c, result, _ = _set_mode_command(c, params + (_NAN,) * 4, sample)
    assert result is not None  # mode changes are always acknowledged
    return c, result


def _int(x: float) -> int:
    """C's float-to-int conversion for a command parameter; NaN (unset) reads as 0."""
    return int(x) if math.isfinite(x) else 0


def _lround(x: float) -> int:
    """C ``lroundf``: halves round away from zero."""
    return int(math.copysign(math.floor(abs(x) + 0.5), x))


def _set_mode_command(c: Commander, p: tuple[float, ...], sample: Sample) -> Outcome:
    base, main, sub = _int(p[0]), _int(p[1]), _int(p[2]) & 0xFF
    if base & 1:
        if main == _MAIN_AUTO:
            mode = _AUTO_SUB_MODES.get(sub) if sub else Mode.AUTO_MISSION
            if mode is None:
                return c, Result.TEMPORARILY_REJECTED, ((CRITICAL, "Unsupported auto mode"),)
        else:
            mode = _MAIN_MODES.get(main)
    elif base & 4:
        mode = Mode.AUTO_MISSION
    elif base & 64:
        mode = Mode.POSCTL if base & 8 else Mode.STABILIZED if base & 16 else Mode.MANUAL
    else:
        mode = None
    if mode is None:
        return c, Result.ACCEPTED, ()
    return _change(c, mode, sample)


def _change(c: Commander, mode: Mode, sample: Sample) -> Outcome:
    """UserModeIntention::change: always allowed disarmed, otherwise only into a mode that can run."""
    if c.armed and not c.can_run(mode, sample.t):
        reason = "no offboard signal" if mode is Mode.OFFBOARD else "mode not available"
        return (
            c,
            Result.TEMPORARILY_REJECTED,
            ((CRITICAL, f"Switching to {mode.label} is currently not possible: {reason}"),),
        )
    return _enter(c, mode, sample), Result.ACCEPTED, ()


def _enter(c: Commander, mode: Mode, sample: Sample, force: bool = False) -> Commander:
    """Make ``mode`` current and set up what it flies, ending any failsafe; re-entering the mode it is in changes
    nothing unless forced (duplicates of a command are harmless)."""
    if mode is c.mode and not force:
        return c
    t, p = sample.t, sample.position
    yaw = quat.yaw_of(sample.q)
    here = Leg(p, p, t, 0.0)
    changes: dict[str, object] = {"mode": mode, "yaw": yaw, "leg": here, "phase": _Phase.HOLD, "failsafe": False}
    if mode is Mode.OFFBOARD and c.mode is not Mode.OFFBOARD:
        # Until the first setpoint arrives the attitude controller keeps the setpoint it last had.
        q_sp = sample.attitude_setpoint_q
        held = q_sp if any(q_sp) else sample.q
        changes["offboard_command"] = AttitudeCommand(held, sample.thrust_setpoint)
    elif mode is Mode.AUTO_TAKEOFF:
        goal_z = c.takeoff_z if math.isfinite(c.takeoff_z) else c.home[2] - c.settings.takeoff_altitude
        changes["leg"] = Leg(p, (p[0], p[1], min(goal_z, p[2])), t, c.settings.takeoff_speed)
        changes["phase"] = _Phase.TRAVEL
    elif mode is Mode.AUTO_LAND:
        changes["phase"] = _Phase.DESCEND
    elif mode is Mode.AUTO_RTL:
        goal_z = min(p[2], c.home[2] - return_height(c.settings, math.dist(p[:2], c.home[:2])))
        changes["leg"] = Leg(p, (p[0], p[1], goal_z), t, c.settings.auto_climb_speed)
        changes["phase"] = _Phase.TRAVEL
    if mode is Mode.TERMINATION:
        changes["terminated"] = True
    return dataclasses.replace(c, **changes)


def return_height(settings: Settings, distance: float) -> float:
    """The height above home AUTO.RTL climbs to (if it is below it) before flying home from ``distance`` m away:
    v1.15's ``RTL::calculate_return_alt_from_cone_half_angle`` for a multicopter. Near home the cone of half angle
    RTL_CONE_ANG lowers RTL_RETURN_ALT, but never below twice NAV_ACC_RAD outside that radius, nor twice the
    distance inside it."""
    s = settings
    if s.rtl_cone_angle <= 0.0:
        return s.rtl_return_altitude
    if distance <= s.acceptance_radius:
        return 2.0 * distance
    height = s.rtl_return_altitude
    if distance <= s.rtl_min_dist:
        height = min(height, distance / math.tan(math.radians(min(max(s.rtl_cone_angle, 1.0), 89.0))))
    return max(height, 2.0 * s.acceptance_radius)


def _takeoff(c: Commander, alt_amsl: float, sample: Sample) -> Outcome:
    """NAV_TAKEOFF: AUTO.TAKEOFF to ``param7`` (m AMSL), or MIS_TAKEOFF_ALT above home when it is NaN. AUTO.TAKEOFF
    always can run here, so it is accepted armed or not."""
    takeoff_z = c.origin.alt - alt_amsl if math.isfinite(alt_amsl) else _NAN
    unchanged = takeoff_z == c.takeoff_z or (math.isnan(takeoff_z) and math.isnan(c.takeoff_z))
    if c.mode is Mode.AUTO_TAKEOFF and unchanged:
        return c, Result.ACCEPTED, ()  # a retry
    c = dataclasses.replace(c, takeoff_z=takeoff_z)
    return _enter(c, Mode.AUTO_TAKEOFF, sample, force=True), Result.ACCEPTED, ()


def _reposition(c: Commander, p: tuple[float, ...], sample: Sample) -> Outcome:
    """DO_REPOSITION: switch to LOITER if bit 0 of ``param2`` asks for it, and fly LOITER to the given point."""
    if _int(p[1]) & 1:
        c, result, notices = _change(c, Mode.AUTO_LOITER, sample)
        if result is not Result.ACCEPTED:
            return c, result, notices
    if c.mode is not Mode.AUTO_LOITER or not c.armed or c.landed:
        return c, Result.ACCEPTED, ()
    here = sample.position
    lat, lon, alt = p[4], p[5], p[6]
    north, east, down = here
    if math.isfinite(lat) and math.isfinite(lon):
        north, east, _ = c.origin.to_local(lat, lon, c.origin.alt)
    if math.isfinite(alt):
        down = c.origin.alt - alt
    goal = (north, east, down)
    if c.leg is not None and c.leg.goal == goal:
        return c, Result.ACCEPTED, ()
    speed = p[0] if math.isfinite(p[0]) and p[0] > 0.0 else c.settings.cruise_speed
    yaw = math.radians(p[3]) if math.isfinite(p[3]) else c.yaw
    return (
        dataclasses.replace(c, leg=Leg(here, goal, sample.t, speed), yaw=yaw, phase=_Phase.TRAVEL),
        Result.ACCEPTED,
        (),
    )


def _terminate(c: Commander, param1: float) -> Outcome:
    """DO_FLIGHTTERMINATION: param1 > 0.5 cuts the motors for good (until param1 = 0 clears it)."""
    if math.isfinite(param1) and param1 > 0.5:
        return dataclasses.replace(c, terminated=True), Result.ACCEPTED, ((CRITICAL, "Flight termination active"),)
    return dataclasses.replace(c, terminated=False), Result.ACCEPTED, ()


def _arm_disarm(c: Commander, p: tuple[float, ...], sample: Sample) -> Outcome:
    action = _lround(p[0]) if math.isfinite(p[0]) else -1
    if action not in (0, 1):
        return c, None, ((CRITICAL, f"Unsupported ARM_DISARM param: {p[0]:.3f}"),)
    forced = math.isfinite(p[1]) and _lround(p[1]) == FORCE_MAGIC
    if action == 1:
        if c.armed:
            return c, Result.ACCEPTED, ()
        if not forced and not c.can_arm(sample.t):
            return c, Result.TEMPORARILY_REJECTED, ((CRITICAL, _arming_refusal(c)),)
        return _arm(c, sample), Result.ACCEPTED, ((INFO, "Armed by external command\t"),)
    if not c.armed:
        return c, Result.ACCEPTED, ()
    if not forced and not (c.landed or sample.on_ground):
        return c, Result.TEMPORARILY_REJECTED, ((CRITICAL, "Disarming denied: not landed"),)
    return _disarm(c), Result.ACCEPTED, ((INFO, "Disarmed by external command\t"),)


def _arming_refusal(c: Commander) -> str:
    """PX4 v1.15 gives one text for every failed pre-arm check (measured during the warm-up and in OFFBOARD with no
    setpoint stream); the reasons themselves go out as events."""
    if c.terminated:
        return "Arming denied: flight termination active"
    return NOT_READY_TEXT


def _arm(c: Commander, sample: Sample) -> Commander:
    """Arm; home is set where the vehicle stands, and the mode starts afresh (a takeoff climbs from here)."""
    c = dataclasses.replace(
        c,
        armed=True,
        armed_at=sample.t,
        took_off=False,
        failsafe=False,
        home=sample.position,
        home_yaw=quat.yaw_of(sample.q),
    )
    return _enter(c, c.mode, sample, force=True) if c.mode is not Mode.OFFBOARD else c


def _disarm(c: Commander) -> Commander:
    return dataclasses.replace(c, armed=False, took_off=False, failsafe=False)


def inject_failsafe(c: Commander, mode: Mode, sample: Sample) -> tuple[Commander, tuple[Notice, ...]]:
    """A failsafe whose action is ``mode`` (one of :data:`FAILSAFE_MODES`: Hold, Return or Land) triggers now, as
    PX4's failsafe state machine takes an action without delay. PX4 has no failsafes while disarmed, so then nothing
    happens; a terminated vehicle stays terminated."""
    if mode not in FAILSAFE_MODES:
        raise ValueError(f"a failsafe switches to {', '.join(m.label for m in FAILSAFE_MODES)}, not {mode.label}")
    if not c.armed or c.terminated:
        return c, ()
    return dataclasses.replace(_enter(c, mode, sample), failsafe=True), ((CRITICAL, FAILSAFE_TEXT),)


# --- offboard setpoints -------------------------------------------------------------------------------------------


def on_setpoint(c: Commander, setpoint: OffboardSetpoint, t: float) -> Commander:
    """A SET_ATTITUDE_TARGET or SET_POSITION_TARGET_LOCAL_NED addressed to the vehicle: proof of life in any mode;
    flown only in OFFBOARD. PX4's HEARTBEAT then flags STABILIZE for all but body rates (measured on v1.15: base_mode
    17 in OFFBOARD with an attitude, a position, a velocity or an acceleration, 1 with body rates)."""
    if not setpoint.proof_of_life:
        return c
    command = setpoint.command if c.mode is Mode.OFFBOARD and setpoint.command is not None else c.offboard_command
    flags = 0 if not setpoint.attitude and setpoint.body_rate else _STABILIZE_FLAG
    return dataclasses.replace(c, offboard_at=t, offboard_flags=flags, offboard_command=command)


def on_manual_control(c: Commander, t: float) -> Commander:
    """A MANUAL_CONTROL addressed to the vehicle (a ground station's joystick): the manual modes can run. The stub
    flies centred sticks whatever the axes say."""
    return dataclasses.replace(c, manual_at=t)


# --- time ------------------------------------------------------------------------------------------------------------


def update(c: Commander, sample: Sample) -> tuple[Commander, tuple[Notice, ...]]:
    """One commander cycle at ``sample.t``: land detector, auto-disarm, offboard loss, AUTO mode progress."""
    t = sample.t
    changes: dict[str, object] = {}
    notices: tuple[Notice, ...] = ()

    ground_since = c.ground_since
    if sample.on_ground:
        if ground_since is None:
            ground_since = changes["ground_since"] = t
    elif ground_since is not None:
        ground_since = changes["ground_since"] = None
    landed = ground_since is not None and t - ground_since >= LAND_DETECT_TIME
    if landed != c.landed:
        changes["landed"] = landed
        if landed:
            changes["landed_at"] = t
            if c.armed and c.took_off:
                notices = ((INFO, "Landing detected\t"),)
        elif c.armed:
            changes["took_off"] = True
            notices = ((INFO, "Takeoff detected\t"),)
    if not c.unstable_reported and c.ready_at > 0.0 and t >= c.ready_at - UNSTABLE_LEAD:
        changes["unstable_reported"] = True
        notices = (*notices, (CRITICAL, UNSTABLE_TEXT))
    if changes:
        c = dataclasses.replace(c, **changes)

    if c.armed:
        s = c.settings
        if not c.took_off and c.landed and 0.0 < s.disarm_preflight <= t - c.armed_at:
            return _disarm(c), (*notices, (INFO, "Disarmed by auto preflight disarming\t"))
        if c.took_off and c.landed and 0.0 < s.disarm_land <= t - c.landed_at:
            return _disarm(c), (*notices, (INFO, "Disarmed by landing\t"))
        if c.mode is Mode.OFFBOARD and t >= c.offboard_at + s.offboard_loss_timeout + OFFBOARD_FALLBACK_DELAY:
            return _offboard_lost(c, sample), (*notices, (CRITICAL, FAILSAFE_TEXT))
        c = _progress(c, sample)
    return c, notices


def _offboard_lost(c: Commander, sample: Sample) -> Commander:
    action = c.settings.offboard_loss_action
    if action == _OFFBOARD_LOSS_DISARM:
        return _disarm(c)
    return dataclasses.replace(_enter(c, _OFFBOARD_LOSS_MODES.get(action, Mode.POSCTL), sample), failsafe=True)


def _progress(c: Commander, sample: Sample) -> Commander:
    """Advance AUTO plans: a finished takeoff holds, RTL returns then descends."""
    leg = c.leg
    if leg is None or c.phase is _Phase.HOLD or c.phase is _Phase.DESCEND:
        return c
    t, p = sample.t, sample.position
    if c.mode is Mode.AUTO_TAKEOFF:
        if abs(p[2] - leg.goal[2]) < ALT_ACCEPTANCE:
            held = Leg(leg.goal, leg.goal, t, 0.0)
            return dataclasses.replace(c, mode=Mode.AUTO_LOITER, leg=held, phase=_Phase.HOLD)
        return c
    _, _, arrived = leg.at(t)
    if not arrived:
        return c
    if c.mode is Mode.AUTO_RTL:
        if c.phase is _Phase.TRAVEL:
            home = (c.home[0], c.home[1], leg.goal[2])
            return dataclasses.replace(c, leg=Leg(leg.goal, home, t, c.settings.cruise_speed), phase=_Phase.RETURN)
        return dataclasses.replace(c, leg=Leg(leg.goal, leg.goal, t, 0.0), phase=_Phase.DESCEND, yaw=c.home_yaw)
    return dataclasses.replace(c, phase=_Phase.HOLD)


# --- what to fly ---------------------------------------------------------------------------------------------------


def plant_command(c: Commander, sample: Sample) -> Command:
    """The setpoint the vehicle's controllers follow now; ``None`` stops the motors."""
    if not c.armed or c.terminated:
        return None
    mode = c.mode
    if mode is Mode.OFFBOARD:
        return c.offboard_command
    if mode is Mode.STABILIZED or mode is Mode.MANUAL:
        return AttitudeCommand(quat.from_yaw(c.yaw), c.settings.manual_thrust)
    if mode is Mode.ACRO:
        return RateCommand(_ZERO, c.settings.manual_thrust)
    if c.landed and mode is not Mode.AUTO_TAKEOFF:
        return AttitudeCommand(quat.from_yaw(c.yaw), 0.0)  # idle on the ground
    leg = c.leg
    if leg is None:
        return PositionCommand(sample.position, _ZERO, c.yaw)
    target, velocity, _ = leg.at(sample.t)
    if c.phase is _Phase.DESCEND:
        return PositionCommand((target[0], target[1], _NAN), (0.0, 0.0, _descent_speed(c, sample)), c.yaw)
    if mode is Mode.ALTCTL:
        return PositionCommand((_NAN, _NAN, target[2]), _ZERO, c.yaw)
    return PositionCommand(target, velocity, c.yaw)


def _descent_speed(c: Commander, sample: Sample) -> float:
    """PX4 land speed: MPC_LAND_CRWL below MPC_LAND_ALT3 (SIH has a distance sensor; measured on v1.15: 0.7 m/s,
    then 0.3 m/s for the last metre), MPC_LAND_SPEED below MPC_LAND_ALT2, MPC_Z_VEL_MAX_DN above MPC_LAND_ALT1,
    linear between."""
    s = c.settings
    height = c.home[2] - sample.position[2]
    if height <= s.land_alt3:
        return min(s.land_crawl, s.land_speed)
    if height <= s.land_alt2 or s.land_alt1 <= s.land_alt2:
        return s.land_speed
    if height >= s.land_alt1:
        return max(s.land_speed, s.descent_speed_max)
    f = (height - s.land_alt2) / (s.land_alt1 - s.land_alt2)
    return s.land_speed + f * (max(s.land_speed, s.descent_speed_max) - s.land_speed)
