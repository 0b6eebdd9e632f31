"""Total thrust in newtons <-> PX4's normalised collective thrust, and PX4's online hover-thrust estimator.

In offboard attitude and rate mode PX4 passes the SET_ATTITUDE_TARGET ``thrust`` (0..1) straight to the control
allocator: no MPC_THR_HOVER scaling. For a symmetric quad every motor then runs at ``u = thrust``, so the collective
maps to newtons through the motors' curve alone:

    F(u) = F_max (c u² + (1 - c) u),    u in [0, 1],

``c`` being the curvature PX4 calls THR_MDL_FAC (``rel_thrust = c sig² + (1 - c) sig``). ``c = 0`` (PX4's default,
and SIH's rotors) is linear. Its inverse is the positive root of ``c u² + (1 - c) u - F / F_max = 0``, written
without cancellation as

    u = 2 r / ((1 - c) + sqrt((1 - c)² + 4 c r)),    r = F / F_max,

which is exact for every ``c`` in [0, 1], including ``c = 0`` (``u = r``) and ``c = 1`` (``u = sqrt(r)``).

The estimator is PX4's ``mc_hover_thrust_estimator`` (``ZeroOrderHoverThrustEkf``, M. Bresciani, 2020) on plain
floats: a 1-state Kalman filter on the hover thrust ``T_h`` from the measured vertical acceleration and the thrust
command. :class:`HoverThrustTracker` feeds it from the vehicle's states alone (acceleration from consecutive
velocities), so re-running a flight's recorded states reproduces its estimate exactly.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from offboard.geometry import ZERO3, Vec3
from offboard.state import RigidBodyState

GRAVITY = 9.81


def _finite(name: str, value: float) -> float:
    if not math.isfinite(value):
        raise ValueError(f"{name} must be finite, got {value!r}")
    return value


@dataclass(frozen=True, slots=True)
class ThrustModel:
    """The collective-thrust curve ``F(u) = max_thrust (curve u² + (1 - curve) u)`` of a multirotor.

    ``max_thrust`` is the total thrust in newtons at full collective (``u = 1``); ``curve`` is PX4's THR_MDL_FAC
    in [0, 1] (0 = linear).
    """

    max_thrust: float
    curve: float = 0.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.max_thrust) and self.max_thrust > 0.0):
            raise ValueError(f"max_thrust must be a positive number of newtons, got {self.max_thrust!r}")
        if not 0.0 <= self.curve <= 1.0:
            raise ValueError(f"curve (THR_MDL_FAC) must be in [0, 1], got {self.curve!r}")

    @classmethod
    def from_hover(cls, mass: float, hover_thrust: float, g: float = GRAVITY, curve: float = 0.0) -> ThrustModel:
        """The model in which the collective ``hover_thrust`` holds ``mass`` kg against gravity:
        ``max_thrust = m g / (c h² + (1 - c) h)``."""
        if not 0.0 < hover_thrust < 1.0:
            raise ValueError(f"hover_thrust must be in (0, 1), got {hover_thrust!r}")
        return cls(max_thrust=_weight(mass, g) / _relative(hover_thrust, curve), curve=curve)

    @classmethod
    def from_estimate(
        cls, est: HoverThrustEstimate, mass: float, g: float = GRAVITY, curve: float = 0.0
    ) -> ThrustModel:
        """The model implied by a hover-thrust estimate.

        The estimator works in relative thrust ``r = F / max_thrust`` (linear in newtons, as PX4 assumes), so
        ``max_thrust = m g / r_h`` whatever the curve; with ``curve = 0`` this equals ``from_hover(mass, r_h, g)``.
        """
        return cls(max_thrust=_weight(mass, g) / est.hover_thrust, curve=curve)

    def relative(self, u: float) -> float:
        """``r = F(u) / max_thrust = c u² + (1 - c) u`` for ``u`` clamped to [0, 1]: the estimator's thrust input."""
        u = min(max(_finite("normalised thrust", u), 0.0), 1.0)
        return _relative(u, self.curve)

    def newtons(self, u: float) -> float:
        """Total thrust in newtons at the normalised collective ``u`` (clamped to [0, 1])."""
        return self.max_thrust * self.relative(u)

    def normalized(self, f_newtons: float) -> float:
        """The normalised collective (PX4 offboard ``thrust``, in [0, 1]) that produces ``f_newtons``.

        Thrust the vehicle cannot produce saturates: negative thrust (which the paper's model allows) gives 0,
        more than ``max_thrust`` gives 1.
        """
        r = min(max(_finite("thrust", f_newtons) / self.max_thrust, 0.0), 1.0)
        c = self.curve
        if r == 0.0:
            return 0.0
        return 2.0 * r / ((1.0 - c) + math.sqrt((1.0 - c) * (1.0 - c) + 4.0 * c * r))

    def hover_thrust(self, mass: float, g: float = GRAVITY) -> float:
        """The collective that holds ``mass`` kg against gravity (clamped to [0, 1])."""
        return self.normalized(mass * g)


def _weight(mass: float, g: float) -> float:
    if not (math.isfinite(mass) and mass > 0.0):
        raise ValueError(f"mass must be a positive number of kilograms, got {mass!r}")
    return mass * g


def _relative(u: float, c: float) -> float:
    return c * u * u + (1.0 - c) * u


# SIH quadrotor (PX4's default simulator): 1 kg, 4 x 5 N rotors; PX4 hovers it at about 0.49.
SIH_MASS = 1.0
SIH_HOVER_THRUST = 0.49
SIH_THRUST_MODEL = ThrustModel.from_hover(SIH_MASS, SIH_HOVER_THRUST)


@dataclass(frozen=True, slots=True)
class HoverThrustParams:
    """Tuning of the hover-thrust estimator; defaults are PX4's (parameter names in the comments)."""

    hover_thrust: float = SIH_HOVER_THRUST  # MPC_THR_HOVER: initial value, and the value after a reset
    hover_thrust_std: float = 0.1  # HTE_HT_ERR_INIT: 1-sigma initial uncertainty
    process_noise: float = 0.0036  # HTE_HT_NOISE: process noise std
    gate: float = 3.0  # HTE_ACC_GATE: innovation gate in standard deviations
    vz_threshold: float = 2.0  # HTE_VZ_THR (m/s): above it the measurement noise grows with |v_z|
    vxy_threshold: float = 10.0  # HTE_VXY_THR (m/s): same for the horizontal speed
    hover_min: float = 0.1
    hover_max: float = 0.9
    accel_var_init: float = 5.0  # (m/s²)², ``resetAccelNoise``
    g: float = GRAVITY


PX4_HOVER_THRUST_PARAMS = HoverThrustParams()

# PX4's fixed constants of the filter.
_NOISE_LEARNING_TIME = 2.0  # s, adaptive measurement-noise forgetting time
_LPF_TIME = 1.0  # s, low-pass on the residual and on the signed test ratio
_LARGE_OFFSET = 0.2  # |filtered signed test ratio| above which rejected measurements bump the variance
_VALID_VAR = 0.001  # PX4 calls the estimate valid below this variance
_MIN_DT, _MAX_DT = 0.001, 1.0  # PX4 skips samples outside this interval


@dataclass(frozen=True, slots=True)
class HoverThrustEstimate:
    """State of the hover-thrust filter: the estimate ``hover_thrust`` (relative thrust), its variance ``P``,
    the adaptive acceleration-noise variance ``R`` and the two low-passed signals of the recovery logic; ``innov``,
    ``innov_var`` and ``test_ratio`` are the last update's, kept for logging."""

    hover_thrust: float
    hover_thrust_var: float
    accel_var: float
    residual_lpf: float = 0.0
    signed_test_ratio_lpf: float = 0.0
    innov: float = 0.0
    innov_var: float = 0.0
    test_ratio: float = 0.0

    @classmethod
    def initial(cls, params: HoverThrustParams = PX4_HOVER_THRUST_PARAMS) -> HoverThrustEstimate:
        """The estimate after PX4's ``reset()``: MPC_THR_HOVER with variance HTE_HT_ERR_INIT²."""
        h = min(max(params.hover_thrust, params.hover_min), params.hover_max)
        return cls(hover_thrust=h, hover_thrust_var=params.hover_thrust_std**2, accel_var=params.accel_var_init)

    @property
    def valid(self) -> bool:
        """PX4's validity test on the variance (without its 2 s hysteresis)."""
        return self.hover_thrust_var < _VALID_VAR


def update(
    est: HoverThrustEstimate,
    thrust_cmd: float,
    accel_z_ned: float,
    dt: float,
    *,
    tilt_cos: float = 1.0,
    v: Vec3 = ZERO3,
    armed: bool = True,
    in_air: bool = True,
    params: HoverThrustParams = PX4_HOVER_THRUST_PARAMS,
) -> HoverThrustEstimate:
    """One step of PX4's hover-thrust filter (``MulticopterHoverThrustEstimator::Run`` and ``fuseAccZ``).

    ``thrust_cmd`` is the relative collective (the normalised thrust when the curve is linear, else
    ``ThrustModel.relative(u)``), ``accel_z_ned`` the measured vertical acceleration in NED (down positive, gravity
    included: 0 at hover), ``dt`` the time since the previous sample, ``tilt_cos = R33 = cos(tilt)`` projects the
    collective onto the vertical, ``v`` is the NED velocity.

    With ``a = -accel_z_ned`` (up positive) and ``T = thrust_cmd * tilt_cos`` the vertical thrust:

    - predict: ``P += Q dt²``, ``Q = HTE_HT_NOISE²`` (PX4's discretisation);
    - measurement model ``h = g T / T_h - g``, Jacobian ``H = -g T / T_h²``;
    - innovation ``y = a - h``, variance ``S = max(H P H + R s, R s)`` where ``s`` = (max(1, |v_z| - HTE_VZ_THR + 1,
      |v_xy| - HTE_VXY_THR + 1))² de-weights fast flight (drag, prop wash);
    - gate: fuse only if ``y² / (gate² S) < 1``: ``K = P H / S``, ``T_h = clamp(T_h + K y, min, max)``,
      ``P = clamp((1 - K H) P, 1e-10, 1)``; a long run of rejections (``|lpf(sign(y) ratio)| > 0.2``) instead
      bumps ``P += 1000 Q dt²`` so that a real change of hover thrust is picked up again;
    - adaptive noise: ``R = clamp((1 - α) R + α ((z - lpf(z))² + H P H), 1, 400)``, ``α = dt / (2 + dt)``, on the
      residual ``z`` after the update (Akhlaghi et al. 2017).

    Not armed resets the filter (PX4 resets on disarm); on the ground, or with ``dt`` outside (1 ms, 1 s) or a
    non-finite acceleration, the sample is skipped and ``est`` returned unchanged.
    """
    if not armed:
        return HoverThrustEstimate.initial(params)
    if not (in_air and _MIN_DT < dt < _MAX_DT and math.isfinite(accel_z_ned) and math.isfinite(thrust_cmd)):
        return est
    g = params.g
    q_var = params.process_noise * params.process_noise
    P = est.hover_thrust_var + q_var * dt * dt
    h = est.hover_thrust
    T = thrust_cmd * tilt_cos
    a = -accel_z_ned
    vxy = math.hypot(v[0], v[1])
    scale = max(abs(v[2]) - params.vz_threshold + 1.0, vxy - params.vxy_threshold + 1.0, 1.0)
    R_meas = est.accel_var * scale * scale

    H = -g * T / (h * h)
    S = max(H * P * H + R_meas, R_meas)
    innov = a - (g * T / h - g)
    K = P * H / S
    ratio = innov * innov / (params.gate * params.gate * S)

    residual = innov
    if ratio < 1.0:
        h = min(max(h + K * innov, params.hover_min), params.hover_max)
        P = min(max((1.0 - K * H) * P, 1e-10), 1.0)
        residual = a - (g * T / h - g)
    elif abs(est.signed_test_ratio_lpf) > _LARGE_OFFSET:
        P += 1e3 * q_var * dt * dt

    alpha = dt / (_LPF_TIME + dt)
    residual_lpf = (1.0 - alpha) * est.residual_lpf + alpha * residual
    signed = math.copysign(min(ratio, 1.0), innov)
    signed_lpf = (1.0 - alpha) * est.signed_test_ratio_lpf + alpha * signed
    beta = dt / (_NOISE_LEARNING_TIME + dt)
    unbiased = residual - residual_lpf
    accel_var = min(max((1.0 - beta) * est.accel_var + beta * (unbiased * unbiased + H * P * H), 1.0), 400.0)
    return HoverThrustEstimate(h, P, accel_var, residual_lpf, signed_lpf, innov, S, ratio)


# The tracker's own constants (not PX4's: PX4 reads the acceleration from its EKF and in_air from its land detector).
IN_AIR_HEIGHT = 0.5
"""m above the first state: airborne, clear of the ground's contact forces, and above what an estimate wanders while
the vehicle still sits on the ground (PX4 SIH's height estimate moved 0.14 m within a second of arming, which at
0.1 m had the filter fuse zero acceleration under idle thrust and walk down to 0.29)."""
ACCEL_FILTER_TIME = 0.05  # s, low-pass on the differentiated velocity (and, to match, on the thrust)
MAX_SAMPLE_GAP = 0.5  # s between states beyond which the velocity difference is no acceleration any more


@dataclass(frozen=True, slots=True)
class HoverThrustTracker:
    """The hover-thrust filter fed from the vehicle's states: what one flight (one arm cycle) has learned so far.

    The measurement is the vertical acceleration ``(v_z - v_z_prev) / dt`` between consecutive states on the vehicle
    clock, plus ``(drag / m) v_z`` (the known linear drag, so a climb is not mistaken for a lighter vehicle); the
    input is the relative collective commanded at the previous state times the mean ``R33`` of the two states. Both
    go through the same first-order low-pass (``ACCEL_FILTER_TIME``): the measurement model is affine in the thrust,
    so filtering both sides alike adds no bias, only delay. The low-pass starts from hover at the current estimate
    (``accel_z = 0``, ``thrust_z = hover_thrust``), a pair the model agrees with, so a start only scales the first
    innovations down for a few time constants. ``in_air`` holds while the vehicle is more than ``IN_AIR_HEIGHT``
    above ``ground_z``, the altitude of the first state (the flight starts a flight on the ground); on the ground
    the filter only keeps its inputs warm.

    ``t``, ``v_z`` and ``tilt_cos`` are the previous state's; ``accel_z`` (NED, m/s², 0 at hover) and ``thrust_z``
    are the low-passed measurement and input.
    """

    estimate: HoverThrustEstimate
    ground_z: float
    t: float
    v_z: float
    tilt_cos: float
    accel_z: float
    thrust_z: float
    in_air: bool = False

    @classmethod
    def start(cls, state: RigidBodyState, params: HoverThrustParams = PX4_HOVER_THRUST_PARAMS) -> HoverThrustTracker:
        """A fresh filter (PX4's reset: ``params.hover_thrust``) at the first state of a flight."""
        est = HoverThrustEstimate.initial(params)
        return cls(est, state.x[2], state.t, state.v[2], state.R[2][2], 0.0, est.hover_thrust)

    @property
    def hover_thrust(self) -> float:
        return self.estimate.hover_thrust


def track(
    tracker: HoverThrustTracker,
    state: RigidBodyState,
    thrust: float,
    *,
    drag_per_mass: float = 0.0,
    params: HoverThrustParams = PX4_HOVER_THRUST_PARAMS,
) -> HoverThrustTracker:
    """Fuse the interval from the previous state to ``state``, over which the relative collective ``thrust``
    (commanded at the previous state) acted; ``drag_per_mass`` is ``drag / m`` (1/s).

    States less than 2 ms apart are skipped (the difference waits for a later state; PX4's filter wants dt > 1 ms).
    A gap over ``MAX_SAMPLE_GAP``, a clock going back, or a non-finite value restarts the difference and the
    low-pass at ``state`` without fusing.
    """
    dt = state.t - tracker.t
    if 0.0 <= dt < 2.0 * _MIN_DT:
        return tracker
    v_z, tilt_cos = state.v[2], state.R[2][2]
    in_air = tracker.ground_z - state.x[2] > IN_AIR_HEIGHT
    accel = (v_z - tracker.v_z) / dt + drag_per_mass * 0.5 * (v_z + tracker.v_z)
    thrust_z = thrust * 0.5 * (tilt_cos + tracker.tilt_cos)
    est = tracker.estimate
    if not (0.0 < dt <= MAX_SAMPLE_GAP and math.isfinite(accel + thrust_z)):
        return HoverThrustTracker(est, tracker.ground_z, state.t, v_z, tilt_cos, 0.0, est.hover_thrust, in_air)
    alpha = dt / (ACCEL_FILTER_TIME + dt)
    accel_z = tracker.accel_z + alpha * (accel - tracker.accel_z)
    thrust_z = tracker.thrust_z + alpha * (thrust_z - tracker.thrust_z)
    est = update(est, thrust_z, accel_z, dt, v=state.v, in_air=in_air, params=params)
    return HoverThrustTracker(est, tracker.ground_z, state.t, v_z, tilt_cos, accel_z, thrust_z, in_air)
