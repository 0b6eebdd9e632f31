"""In the air: auto-disarm, offboard entry, take-off detection, hover thrust, the estimate against the ground truth,
attitude and body-rate step responses, offboard loss and AUTO.LAND, flown by a small altitude-hold pilot that
answers every ATTITUDE_QUATERNION (so the same script flies the same flight at any wall-clock pace). One session
per backend (``flight``)."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from statistics import fmean, median

import numpy as np
import pytest
from client import Client, Message, NotSeen
from conftest import Backend
from px4_sitl import SOUND_ESTIMATE_PARAMS
from pymavlink.dialects.v20 import common as mavlink

from offboard.log.ulog import project

PX4_PARAMS = SOUND_ESTIMATE_PARAMS
"""The tier's EKF2 parameters: with PX4's stock ones SIH's estimate can lose position validity in this script's
roll and rate steps (seen once: an ALTCTL fallback mid-script, then AUTO.LAND refused), and what is measured here
(the inner loops, offboard loss, AUTO.LAND) does not depend on the estimator's tuning. The ground session boots
stock PX4."""
STUB_WARMUP = "13"  # s: PX4's pre-arm checks pass at 12.8 s with those parameters
PREARM = mavlink.MAV_SYS_STATUS_PREARM_CHECK
OFFBOARD, POSCTL, LAND = 6 << 16, 3 << 16, 4 << 16 | 6 << 24
IGNORE_RATES = 7
IGNORE_ATTITUDE = mavlink.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE
ALTITUDE = 2.0  # m above the arming point
ROLL_STEP = 0.2  # rad
RATE_STEP = 1.0  # rad/s
RATE_PULSE = 0.4  # s: the step, then as long the other way, back to level
# The script, in vehicle seconds after arming in OFFBOARD.
HOVER_FROM, ROLL_AT, RATE_AT, STOP_AT = 8.0, 14.0, 17.5, 20.0
ESTIMATE_FROM = 3.0  # the estimate is compared with the truth from here to ROLL_AT: the climb and the hover


@dataclass
class Trace:
    t: list[float] = field(default_factory=list)
    v: list[float] = field(default_factory=list)

    def add(self, t: float, v: float) -> None:
        self.t.append(t)
        self.v.append(v)

    def between(self, t0: float, t1: float) -> list[tuple[float, float]]:
        return [(t, v) for t, v in zip(self.t, self.v, strict=True) if t0 <= t < t1]


@dataclass
class Flight:
    auto_disarm_s: float = math.nan
    offboard_ack: int = -1
    offboard_heartbeat: tuple[int, int] = (0, 0)
    arm_ack: int = -1
    takeoff_s: float = math.nan  # arm -> EXTENDED_SYS_STATE IN_AIR
    thrust: Trace = field(default_factory=Trace)
    roll: Trace = field(default_factory=Trace)
    rollspeed: Trace = field(default_factory=Trace)
    t0: float = 0.0  # vehicle time of arming in OFFBOARD
    loss_bracket: tuple[float, float] = (math.nan, math.nan)  # last setpoint -> (last OFFBOARD, first other) beat
    loss_heartbeat: tuple[int, int] = (0, 0)
    land_ack: int = -1
    landing: Trace = field(default_factory=Trace)  # vz while LANDING
    touchdown_to_landed_s: float = math.nan
    landed_to_disarmed_s: float = math.nan
    origin: tuple[float, float, float] | None = None  # GPS_GLOBAL_ORIGIN (deg, deg, m)
    estimate: list[tuple[float, ...]] = field(default_factory=list)  # (t, x, y, z, vx, vy, vz) in the estimate window
    truth: list[tuple[float, ...]] = field(default_factory=list)  # (t, lat, lon, alt, vx, vy, vz) in the same window


class Pilot:
    """Altitude hold with PID on LOCAL_POSITION_NED, one SET_ATTITUDE_TARGET per ATTITUDE_QUATERNION."""

    def __init__(self, c: Client, system_id: int) -> None:
        self.c, self.system_id = c, system_id
        self.z = self.vz = math.nan
        self.z_ref = math.nan
        self.integral = 0.0
        self.landed_state = 0
        self.mode = 0
        self.armed = False
        self.heartbeat_t = 0.0

    def see(self, m: Message, t: float) -> None:
        kind = m.get_type()
        if kind == "LOCAL_POSITION_NED":
            self.z, self.vz = m.z, m.vz
        elif kind == "EXTENDED_SYS_STATE":
            self.landed_state = m.landed_state
        elif kind == "HEARTBEAT" and m.get_srcComponent() == 1:
            self.mode, self.armed, self.heartbeat_t = m.custom_mode, bool(m.base_mode & 128), t

    def thrust(self, dt: float, tilt: float = 0.0) -> float:
        if math.isnan(self.z_ref):
            return 0.3
        error = self.z - self.z_ref
        self.integral = min(0.2, max(-0.2, self.integral + 0.05 * error * dt))
        u = 0.49 + 0.15 * error + 0.12 * self.vz + self.integral
        return min(0.9, max(0.1, u / max(0.5, math.cos(tilt))))

    def send(self, thrust: float, roll: float = 0.0, rates: tuple[float, float, float] | None = None) -> None:
        q = [math.cos(roll / 2), math.sin(roll / 2), 0.0, 0.0]
        mask, body = (IGNORE_ATTITUDE, rates) if rates is not None else (IGNORE_RATES, (0.0, 0.0, 0.0))
        self.c.send(self.c.codec.set_attitude_target_encode(0, self.system_id, 1, mask, q, *body, thrust))


@pytest.fixture(scope="module")
def flight(backend: Backend) -> Flight:
    c, f = backend.client, Flight()
    pilot = Pilot(c, backend.system_id)
    c.wait("SYS_STATUS", 120.0, lambda m: m.onboard_control_sensors_health & PREARM)
    c.collect(1.0)
    # Armed on the ground in Hold and left alone: PX4 disarms it (COM_DISARM_PRFLT).
    assert c.ask(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == mavlink.MAV_RESULT_ACCEPTED
    armed_at = c.t
    f.auto_disarm_s = c.wait("HEARTBEAT", 60.0, lambda m: not m.base_mode & 128).t - armed_at
    c.collect(1.0)
    # The ground truth (PX4's GROUND_TRUTH stream of SIH's truth) and the EKF origin it is compared in.
    c.command(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN)
    origin = c.wait("GPS_GLOBAL_ORIGIN", 10.0).msg
    f.origin = (origin.latitude * 1e-7, origin.longitude * 1e-7, origin.altitude * 1e-3)
    truth_rate = c.ask(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_HIL_STATE_QUATERNION, 20_000)
    assert truth_rate.result == mavlink.MAV_RESULT_ACCEPTED

    _fly_the_script(c, pilot, f)

    # Setpoints stop: PX4 leaves OFFBOARD for its COM_OBL_RC_ACT fallback (Position).
    stopped = c.t
    in_offboard = stopped
    r = c.wait("HEARTBEAT", 30.0)
    while r.msg.custom_mode == OFFBOARD and r.t - stopped < 10.0:
        in_offboard = r.t
        r = c.wait("HEARTBEAT", 30.0)
    f.loss_bracket = (in_offboard - stopped, r.t - stopped)
    f.loss_heartbeat = (r.msg.base_mode, r.msg.custom_mode)

    f.land_ack = c.ask(mavlink.MAV_CMD_NAV_LAND).result
    _watch_the_landing(c, pilot, f)
    return f


def test_auto_disarm_after_arming_without_take_off(flight: Flight):
    assert 10.0 <= flight.auto_disarm_s <= 12.0  # COM_DISARM_PRFLT 10 s; PX4 measured 10.99


def test_offboard_is_entered_with_a_setpoint_stream_and_armed(flight: Flight):
    assert (flight.offboard_ack, flight.arm_ack) == (mavlink.MAV_RESULT_ACCEPTED, mavlink.MAV_RESULT_ACCEPTED)
    assert flight.offboard_heartbeat == (1 | 16, OFFBOARD)  # disarmed, attitude-controlled OFFBOARD


def test_take_off_is_detected_promptly(flight: Flight):
    assert 0.0 < flight.takeoff_s < 1.0  # PX4 0.17 s with 0.3 -> PID thrust


def test_hover_thrust(flight: Flight):
    held = flight.thrust.between(HOVER_FROM, ROLL_AT)
    hover = fmean(v for _, v in held)
    print(f"hover thrust {hover:.4f}")
    assert hover == pytest.approx(0.49, abs=0.02)


def _record(f: Flight, m: Message, t: float) -> None:
    kind = m.get_type()
    if kind == "COMMAND_ACK" and m.command == mavlink.MAV_CMD_DO_SET_MODE and f.offboard_ack < 0:
        f.offboard_ack = m.result
    elif kind == "COMMAND_ACK" and m.command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM and f.arm_ack < 0:
        f.arm_ack, f.t0 = m.result, t
    elif kind == "HEARTBEAT" and m.custom_mode == OFFBOARD and f.offboard_heartbeat == (0, 0):
        f.offboard_heartbeat = (m.base_mode, m.custom_mode)
    elif kind == "EXTENDED_SYS_STATE" and m.landed_state == 2 and math.isnan(f.takeoff_s) and f.t0 < t:
        f.takeoff_s = t - f.t0
    elif kind == "ATTITUDE":
        f.roll.add(t - f.t0, m.roll)
        f.rollspeed.add(t - f.t0, m.rollspeed)
    elif ESTIMATE_FROM <= t - f.t0 < ROLL_AT:
        if kind == "LOCAL_POSITION_NED":
            f.estimate.append((t, m.x, m.y, m.z, m.vx, m.vy, m.vz))
        elif kind == "HIL_STATE_QUATERNION":
            f.truth.append((t, m.lat * 1e-7, m.lon * 1e-7, m.alt * 1e-3, m.vx * 0.01, m.vy * 0.01, m.vz * 0.01))


def _fly_the_script(c: Client, pilot: Pilot, f: Flight, wall_s: float = 120.0) -> None:
    """Stream setpoints, switch to OFFBOARD, arm, and fly the script (hover, roll step, rate pulses) until
    :data:`STOP_AT`: one setpoint per ATTITUDE_QUATERNION, so the script runs on the vehicle's clock."""
    stage, started, last_t = "stream", c.t, c.t
    f.t0 = math.inf
    deadline = time.monotonic() + wall_s
    while time.monotonic() < deadline:
        for r in c.read():
            m, t = r.msg, r.t
            pilot.see(m, t)
            _record(f, m, t)
            if m.get_type() != "ATTITUDE_QUATERNION":
                continue
            dt, last_t = t - last_t, t
            if stage == "stream" and t - started >= 0.5:  # PX4 wants the stream before OFFBOARD
                c.command(mavlink.MAV_CMD_DO_SET_MODE, 1, 6, 0)
                stage = "mode"
            elif stage == "mode" and pilot.mode == OFFBOARD:
                pilot.z_ref = pilot.z - ALTITUDE
                c.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
                stage = "fly"
            elapsed = t - f.t0
            if elapsed >= STOP_AT:
                return
            roll, rates = 0.0, None
            if ROLL_AT <= elapsed < ROLL_AT + 1.5:
                roll = ROLL_STEP
            elif RATE_AT <= elapsed < RATE_AT + RATE_PULSE:
                rates = (RATE_STEP, 0.0, 0.0)
            elif RATE_AT + RATE_PULSE <= elapsed < RATE_AT + 2 * RATE_PULSE:
                rates = (-RATE_STEP, 0.0, 0.0)
            thrust = pilot.thrust(dt, roll) if elapsed >= 0.0 else 0.3  # 0.3 until armed: no jump at take-off
            pilot.send(thrust, roll, rates)
            if elapsed >= 0.0:
                f.thrust.add(elapsed, thrust)
    raise NotSeen(f"the script did not finish within {wall_s:g} s of wall time (vehicle time {c.t:.1f} s)")


def _watch_the_landing(c: Client, pilot: Pilot, f: Flight, wall_s: float = 120.0) -> None:
    """AUTO.LAND from the offboard-loss hover: the descent, touchdown (the estimated vz below 0.15 m/s from then
    on), the land detector's ON_GROUND, and the disarm after it."""
    landed_at = moving = math.nan
    deadline = time.monotonic() + wall_s
    while time.monotonic() < deadline:
        for r in c.read():
            m, t = r.msg, r.t
            pilot.see(m, t)
            kind = m.get_type()
            if kind == "LOCAL_POSITION_NED" and pilot.landed_state == mavlink.MAV_LANDED_STATE_LANDING:
                f.landing.add(t, m.vz)
                if abs(m.vz) >= 0.15:
                    moving = t  # touchdown is the first sample after the last one still moving
            elif kind == "EXTENDED_SYS_STATE" and m.landed_state == 1 and math.isnan(landed_at):
                landed_at = t
                f.touchdown_to_landed_s = t - moving
            elif kind == "HEARTBEAT" and not m.base_mode & 128 and not math.isnan(landed_at):
                f.landed_to_disarmed_s = t - landed_at
                return
    raise NotSeen(f"no landing and disarm within {wall_s:g} s of wall time (vehicle time {c.t:.1f} s)")


def _step_response(trace: Trace, t0: float, t1: float, target: float) -> tuple[float, float]:
    """(10-90 % rise time s, overshoot fraction) of ``trace`` stepping to ``target`` at ``t0``."""
    samples = trace.between(t0, t1)
    start = samples[0][1]
    span = target - start
    t10 = next(t for t, v in samples if (v - start) / span >= 0.1)
    t90 = next(t for t, v in samples if (v - start) / span >= 0.9)
    peak = max((v - start) / span for _, v in samples)
    return t90 - t10, max(0.0, peak - 1.0)


PX4_ESTIMATE_ERRORS = {"position horizontal": 0.051, "position down": 0.078, "velocity horizontal": 0.114,
                       "velocity down": 0.086}  # fmt: skip
"""RMS of PX4's estimate minus SIH's truth (m, m/s; horizontal: north and east pooled; each less its mean),
climbing and hovering with the tier's EKF2 parameters: the mean of four flights on PX4 v1.15 SIH (the app's hover
and circle, this script twice). From one flight to the next PX4's figures move by up to 2x (position down
0.051-0.108 m, velocity down 0.065-0.113 m/s), hence :data:`ESTIMATE_FACTOR`."""
ESTIMATE_FACTOR = 2.0


def estimate_errors(f: Flight) -> dict[str, float]:
    """RMS of estimate minus truth, less its mean, over the estimate window: the truth (HIL_STATE_QUATERNION)
    carried into the EKF origin's frame and interpolated at the estimate's times."""
    assert f.origin is not None and len(f.estimate) > 100 and len(f.truth) > 100, (len(f.estimate), len(f.truth))
    est, tru = np.asarray(f.estimate), np.asarray(f.truth)
    lat0, lon0, alt0 = f.origin
    north, east = project(np.float64(lat0), np.float64(lon0), tru[:, 1], tru[:, 2])
    truth = np.column_stack([north, east, alt0 - tru[:, 3], tru[:, 4:7]])
    inside = (est[:, 0] >= tru[0, 0]) & (est[:, 0] <= tru[-1, 0])
    at = est[inside, 0]
    errors = est[inside, 1:] - np.column_stack([np.interp(at, tru[:, 0], truth[:, k]) for k in range(6)])
    var = errors.var(axis=0)
    return {
        "position horizontal": float(np.sqrt(var[:2].mean())),
        "position down": float(np.sqrt(var[2])),
        "velocity horizontal": float(np.sqrt(var[3:5].mean())),
        "velocity down": float(np.sqrt(var[5])),
    }


def test_the_estimate_errs_from_the_truth_as_px4s_does(flight: Flight):
    errors = estimate_errors(flight)
    print("estimate - truth: " + ", ".join(f"{k} {v:.3f}" for k, v in errors.items()))
    for name, px4 in PX4_ESTIMATE_ERRORS.items():
        assert px4 / ESTIMATE_FACTOR <= errors[name] <= px4 * ESTIMATE_FACTOR, (name, errors[name], px4)


def test_attitude_step_response(flight: Flight):
    rise, overshoot = _step_response(flight.roll, ROLL_AT, ROLL_AT + 1.5, ROLL_STEP)
    print(f"roll step: rise {rise:.3f} s, overshoot {overshoot:.3f}")
    assert rise == pytest.approx(PX4_ROLL_RISE_S, rel=0.2)  # PX4 0.16-0.18 s
    assert overshoot <= PX4_ROLL_OVERSHOOT + 0.05


def test_rate_step_response(flight: Flight):
    rise, overshoot = _step_response(flight.rollspeed, RATE_AT, RATE_AT + RATE_PULSE, RATE_STEP)
    print(f"rate step: rise {rise:.3f} s, overshoot {overshoot:.3f}")
    assert PX4_RATE_RISE_S[0] * 0.8 <= rise <= PX4_RATE_RISE_S[1] * 1.2
    assert overshoot <= PX4_RATE_OVERSHOOT


@pytest.mark.xfail_on_stub(reason="docs/fidelity.md: PX4 applies a switch to body rates within OFFBOARD ~0.15 s late")
def test_a_switch_to_body_rates_acts_as_late_as_on_px4(flight: Flight):
    onset = next(t for t, v in flight.rollspeed.between(RATE_AT, RATE_AT + RATE_PULSE) if v >= 0.3 * RATE_STEP)
    onset -= RATE_AT
    print(f"rate onset {onset:.3f} s")
    assert PX4_RATE_ONSET_S[0] * 0.8 <= onset <= PX4_RATE_ONSET_S[1] * 1.2


def test_offboard_loss_falls_back_to_position_after_one_and_a_half_seconds(flight: Flight):
    last_in, first_out = flight.loss_bracket
    print(f"offboard loss bracket {last_in:.2f} .. {first_out:.2f}")
    assert last_in < 1.49 + 0.1 and first_out > 1.49 - 0.1  # PX4 v1.15 SITL: 1.49 s (heartbeats are 1 s apart)
    assert flight.loss_heartbeat == (209, POSCTL)  # armed, manual-flagged Position mode


def test_auto_land_descends_at_land_speed_then_crawls_detects_landing_and_disarms(flight: Flight):
    assert flight.land_ack == mavlink.MAV_RESULT_ACCEPTED
    start = flight.landing.t[0]
    fast = median(v for _, v in flight.landing.between(start + 0.5, start + 2.0))
    descending = [v for v in flight.landing.v if v > 0.15]
    crawl = median(descending[-30:])  # the last second of descent (LOCAL_POSITION_NED at 30 Hz)
    print(f"land: {fast:.2f} then {crawl:.2f} m/s, touchdown -> landed {flight.touchdown_to_landed_s:.2f} s, "
          f"landed -> disarmed {flight.landed_to_disarmed_s:.2f} s")  # fmt: skip
    # MPC_LAND_SPEED (0.7) until PX4 judges itself within MPC_LAND_ALT3 (1 m) of the ground, then MPC_LAND_CRWL
    # (0.3). Measured on PX4: 0.40-0.67 m/s in the descent's second and third seconds (the estimate's height above
    # the ground varies), 0.30-0.39 m/s at the end; once 0.34 then 0.38 m/s, its estimate already within 1 m of the
    # ground as the descent began: then it crawls all the way. Never faster at the end than at the start.
    assert 0.3 <= fast <= 0.85 and crawl <= fast + 0.05
    assert 0.2 <= crawl <= 0.45
    # PX4's estimated vz is noisy on the ground, so "touchdown" from MAVLink is rough (PX4: 0.0-2.1 s measured);
    # the land detector must confirm within a few seconds of the last motion.
    assert flight.touchdown_to_landed_s <= 3.5
    assert 1.5 <= flight.landed_to_disarmed_s <= 3.1  # COM_DISARM_LAND 2 s, seen on 1 Hz heartbeats (PX4 1.99-2.4)


# PX4 v1.15 SIH at 2x, measured with this script in three runs: roll step 0.2 rad rise 0.16-0.18 s (10-90 %),
# overshoot 0.09-0.11; body-rate step 1 rad/s rise 0.11-0.30 s, overshoot up to 0.10, acting 0.10-0.25 s after the
# switch from attitude setpoints (the spread is PX4's own: its rate response arrives with its control-mode switch).
PX4_ROLL_RISE_S, PX4_ROLL_OVERSHOOT = 0.17, 0.11
PX4_RATE_RISE_S, PX4_RATE_OVERSHOOT = (0.09, 0.30), 0.3  # PX4's rollspeed is noisy: overshoot 0.03-0.25 seen
PX4_RATE_ONSET_S = (0.10, 0.25)
