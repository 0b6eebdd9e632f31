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
    battery: list[tuple[float, int, int]] = field(default_factory=list)  # (s armed, mV, %) of SYS_STATUS
    servos: list[tuple[float, tuple[int, ...]]] = field(default_factory=list)  # (s armed, SERVO_OUTPUT_RAW 1-16)
    distance: Trace = field(default_factory=Trace)  # DISTANCE_SENSOR (m)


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
    print(f"auto-disarm after {flight.auto_disarm_s:.2f} s")
    assert 10.0 <= flight.auto_disarm_s <= 12.0  # COM_DISARM_PRFLT 10 s; PX4 measured 10.99


def test_offboard_is_entered_with_a_setpoint_stream_and_armed(flight: Flight):
    assert (flight.offboard_ack, flight.arm_ack) == (mavlink.MAV_RESULT_ACCEPTED, mavlink.MAV_RESULT_ACCEPTED)
    assert flight.offboard_heartbeat == (1 | 16, OFFBOARD)  # disarmed, attitude-controlled OFFBOARD


def test_take_off_is_detected_promptly(flight: Flight):
    print(f"take-off detected after {flight.takeoff_s:.2f} s")
    assert 0.0 < flight.takeoff_s < 1.0  # PX4 0.17 s with 0.3 -> PID thrust


def test_hover_thrust(flight: Flight):
    held = flight.thrust.between(HOVER_FROM, ROLL_AT)
    hover = fmean(v for _, v in held)
    print(f"hover thrust {hover:.4f}")
    assert hover == pytest.approx(0.49, abs=0.02)


def test_the_battery_drains_while_armed_as_px4s_simulated_one(flight: Flight):
    """PX4 v1.15 SITL's battery_simulator: 16.2 V full, 1.8 V less over 60 s armed (to a 50 % floor, past this
    script); the remaining charge is PX4's estimate from the voltage, raised by 0.1 V a cell times the throttle."""
    held = [(s, mv, pct) for s, mv, pct in flight.battery if HOVER_FROM <= s < ROLL_AT]
    assert len(held) > 10
    mv_off = max(abs(mv - (16200 - 1800 * s / 60.0)) for s, mv, _ in held)
    pct_off = max(abs(pct - (100.0 * (1.0 - s / 60.0) + 10.9)) for s, _, pct in held)
    print(f"battery: voltage within {mv_off:.0f} mV, remaining within {pct_off:.1f} % of PX4's model")
    for s, mv, pct in held:
        assert mv == pytest.approx(16200 - 1800 * s / 60.0, abs=60), s  # PX4's voltage filter: 30 mV behind
        # 100 % x (1 - s / 60), plus 0.1 V of 0.45 V at the hover throttle (0.49)
        assert pct == pytest.approx(100.0 * (1.0 - s / 60.0) + 10.9, abs=5), s  # PX4: within 2.7


def test_the_outputs_are_pwm_at_the_hover_throttle_armed_and_900_disarmed(flight: Flight):
    """SERVO_OUTPUT_RAW: the rotors' PWM, 900 until armed, then 1000 + 1000 x the rotor command; the other twelve
    channels at 900 throughout (PX4 v1.15 SIH: 1414-1530 hovering)."""
    before = [raw for s, raw in flight.servos if s < 0.0]
    held = [raw for s, raw in flight.servos if HOVER_FROM <= s < ROLL_AT]
    assert len(before) > 3 and len(held) > 30
    assert set(before) == {(900,) * 16}
    assert {raw[4:] for raw in held} == {(900,) * 12}
    rotors = fmean(fmean(raw[:4]) for raw in held)
    print(f"hovering rotors at {rotors:.0f} us")
    assert rotors == pytest.approx(1000 + 1000 * 0.49, abs=40)
    assert all(1000 <= pwm <= 2000 for raw in held for pwm in raw[:4])


def test_the_rangefinder_reads_the_height_over_the_ground(flight: Flight):
    """SIH's downward laser (DISTANCE_SENSOR): 0 on the ground, the hover's height (2 m over the arming point, give
    or take the height estimate's error) in the air."""
    before = [v for s, v in flight.distance.between(-math.inf, 0.0)]
    height = median(v for _, v in flight.distance.between(HOVER_FROM, ROLL_AT))
    print(f"rangefinder in the hover {height:.2f} m")
    assert len(before) > 3 and max(before) <= 0.05
    assert 1.5 <= height <= 2.5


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
    elif kind == "SYS_STATUS" and f.t0 < t:
        f.battery.append((t - f.t0, m.voltage_battery, m.battery_remaining))
    elif kind == "SERVO_OUTPUT_RAW":
        f.servos.append((t - f.t0, tuple(getattr(m, f"servo{k}_raw") for k in range(1, 17))))
    elif kind == "DISTANCE_SENSOR":
        f.distance.add(t - f.t0, m.current_distance * 0.01)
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


def _step_response(trace: Trace, t0: float, t1: float, target: float, smoothing_s: float = 0.0) -> tuple[float, float]:
    """(10-90 % rise time s, overshoot fraction) of ``trace`` stepping to ``target`` at ``t0``, each sample first
    replaced by the mean of those within ``smoothing_s`` around it."""
    half = smoothing_s / 2.0
    around = trace.between(t0 - half, t1 + half)
    samples = [(t, fmean(u for s, u in around if abs(s - t) <= half)) for t, _ in around if t0 <= t < t1]
    start = samples[0][1]
    span = target - start
    t10 = next(t for t, v in samples if (v - start) / span >= 0.1)
    t90 = next(t for t, v in samples if (v - start) / span >= 0.9)
    peak = max((v - start) / span for _, v in samples)
    return t90 - t10, max(0.0, peak - 1.0)


PX4_ESTIMATE_ERRORS = {"position horizontal": 0.038, "position down": 0.059, "velocity horizontal": 0.094,
                       "velocity down": 0.070}  # fmt: skip
"""RMS of PX4's estimate minus SIH's truth (m, m/s; horizontal: north and east pooled; each less its mean),
climbing and hovering in this script with the tier's EKF2 parameters: the geometric mean of twelve flights on PX4
v1.15 SIH. From one flight to the next PX4's figures spread as a log-normal with a log standard deviation of 0.14
(velocity down) to 0.29 (position down: 0.034-0.096 m), hence :data:`ESTIMATE_FACTOR`."""
ESTIMATE_FACTOR = 2.75
"""exp(3.5 x 0.29): a PX4 flight falls outside once in some 4,000 on its most spread figure. The stub's one seeded
flight is held to the same band: any flight PX4 could fly. The stub's model is held to PX4's mean over forty seeds
in ``test_stub_estimator.py``."""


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


@pytest.mark.xfail_on_stub(
    reason="docs/fidelity.md: PX4's body-rate step rises in two stages with its late switch, the stub's in one",
    strict=False,  # its 0.11 s is inside the band PX4 spans (0.12 s once); the one stage is what differs
)
def test_rate_step_response(flight: Flight):
    rise, overshoot = _step_response(flight.rollspeed, RATE_AT, RATE_AT + RATE_PULSE, RATE_STEP, RATE_SMOOTHING_S)
    print(f"rate step: rise {rise:.3f} s, overshoot {overshoot:.3f}")
    assert PX4_RATE_RISE_S[0] * 0.8 <= rise <= PX4_RATE_RISE_S[1] * 1.2
    assert overshoot <= PX4_RATE_OVERSHOOT


@pytest.mark.xfail_on_stub(
    reason="docs/fidelity.md: PX4 applies a switch to body rates within OFFBOARD ~0.15 s late",
    strict=False,  # the stub's 0.07 s against a floor of 0.08 s: a loaded machine delays its pilot that much
)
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
    # the ground varies), 0.21-0.39 m/s at the end; once 0.34 then 0.38 m/s, its estimate already within 1 m of the
    # ground as the descent began: then it crawls all the way. Never faster at the end than at the start.
    assert 0.3 <= fast <= 0.85 and crawl <= fast + 0.05
    assert 0.18 <= crawl <= 0.45
    # PX4's estimated vz is noisy on the ground, so "touchdown" from MAVLink is rough (PX4: 0.0-2.1 s measured);
    # the land detector must confirm within a few seconds of the last motion.
    assert flight.touchdown_to_landed_s <= 3.5
    assert 1.5 <= flight.landed_to_disarmed_s <= 3.1  # COM_DISARM_LAND 2 s, seen on 1 Hz heartbeats (PX4 1.99-2.4)


# PX4 v1.15 SIH at 2x, measured with this script: roll step 0.2 rad rise 0.16-0.18 s (10-90 %), overshoot
# 0.09-0.14 (ten runs); body-rate step 1 rad/s acting 0.10-0.25 s after the switch from attitude setpoints, then
# rising in two stages (to about a quarter, held for some 0.07 s, then the rest): rise 0.12-0.27 s, overshoot
# 0.07-0.23 (seven runs, smoothed as below). The stub's rate step rises in one stage in 0.11 s.
PX4_ROLL_RISE_S, PX4_ROLL_OVERSHOOT = 0.17, 0.11
PX4_RATE_RISE_S, PX4_RATE_OVERSHOOT = (0.12, 0.27), 0.3
"""0.12 s once in CI: the quarter stage lasts until PX4's next 2 Hz vehicle_control_mode publication (fidelity.md),
so its length, and the rise, move with that publication's phase."""
RATE_SMOOTHING_S = 0.05
"""PX4's rollspeed carries some 0.15 rad/s of gyro noise, more than the 10 % threshold of the rate step: unsmoothed,
a noisy sample moved PX4's rise anywhere from 0.05 to 0.27 s. The mean over 50 ms around each sample (on both
backends) leaves PX4's own spread."""
PX4_RATE_ONSET_S = (0.10, 0.25)
