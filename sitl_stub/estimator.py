"""The state estimate the stub reports (the vehicle's ``[estimator]``, on by default): the truth plus PX4 EKF2-like
errors, drawn from the run's seed. The simulator keeps the truth (``Simulator.plant.state``, also sent as
HIL_STATE_QUATERNION on request, as PX4's GROUND_TRUTH stream does); only the telemetry (LOCAL_POSITION_NED,
ODOMETRY, GLOBAL_POSITION_INT, ALTITUDE, VFR_HUD, HIGHRES_IMU's pressure altitude) sees this.

Fitted to a PX4 v1.15 SIH SITL (its estimate against SIH's ground truth, on the wire and in its ULog):

* Before GPS fusion the estimate dead-reckons away (tens of metres there); here a constant start-up offset, one
  Gaussian draw per axis (``startup_offset_std``). At the end of the warm-up the EKF resets onto GPS: the offset
  goes at once (a position jump in one tick) and ODOMETRY.reset_counter counts up, as PX4's did (3 to 7 within
  0.1 s at fusion).
* Afterwards, in flight, the position error is a Gauss–Markov process per NED axis (hovering: 3–11 cm std, a
  correlation time of 1–2 s), and the velocity error another one, *not* the position error's derivative: PX4's
  estimated velocity disagrees with the rate of its own estimated position (hovering: 0.07–0.16 m/s, correlated over
  about a second). A controller that trusts both is pulled between them; that, more than the size of either error,
  is what sets an offboard controller's error against PX4's estimate (12.6 cm RMS for this app's hover), and the
  east velocity error its largest part (PX4: 7.7–13.1 cm east, 3.7–7.3 north, 4.0–8.0 down).
* The height estimate also wanders slowly: a first-order Gauss–Markov bias on down with ``vertical_bias_std`` and
  ``vertical_bias_time_constant``, fitted in flight (RMS less its mean: 5.9 cm over 11 s, 10.7 cm over a 25–50 s
  flight), where PX4's height errs less than standing still.
* On top, a little white noise per sample (hovering: the estimate's second difference is 0.6–1.3 mm per 4 ms
  sample, the truth's 0.1–0.2 mm).

Attitude and body rates are reported true. PX4's own modes (Hold, Land, RTL, Position) fly the estimate, as PX4's
position controller does: the simulator moves their setpoints by the estimate's error (:attr:`position_error`,
:attr:`velocity_error`), so the truth goes where an estimate on the setpoint puts it.
"""

from __future__ import annotations

import math
import random

from sitl_stub.rigid_body import BodyState
from sitl_stub.vehicle import Estimator as EstimatorConfig

Vec3 = tuple[float, float, float]
_ZERO: Vec3 = (0.0, 0.0, 0.0)


def _gauss_markov(dt: float, tau: float, std: tuple[float, ...]) -> tuple[float, tuple[float, ...]]:
    """The exact discretisation of a first-order Gauss–Markov process over ``dt``: ``x' = a x + b n``, n ~ N(0, 1),
    stationary std ``std`` per axis, correlation time ``tau``."""
    a = math.exp(-dt / tau)
    return a, tuple(s * math.sqrt(1.0 - a * a) for s in std)


class Estimator:
    """The estimate at each tick; call :meth:`step` once per tick with the truth, in time order."""

    def __init__(self, config: EstimatorConfig, seed: int, ready_at: float) -> None:
        self.config = config
        self._rng = rng = random.Random(f"{seed}:estimator")
        self._ready_at = ready_at
        s = config.startup_offset_std
        self._offset: Vec3 = (
            (rng.gauss(0.0, s[0]), rng.gauss(0.0, s[1]), rng.gauss(0.0, s[2])) if ready_at > 0.0 else _ZERO
        )
        self._position: Vec3 = _ZERO  # the correlated position error (m, NED)
        self._velocity: Vec3 = _ZERO  # the correlated velocity error (m/s, NED)
        self._height = 0.0  # the height's slow wander (m, down)
        self._dt = -1.0
        self._coefficients: tuple[float, ...] = ()
        self._t: float | None = None
        self.reset_counter = 0
        """ODOMETRY.reset_counter: how many times the estimate has jumped (reset)."""

    @property
    def offset(self) -> Vec3:
        """The start-up offset still in the estimate (zero once reset)."""
        return self._offset

    @property
    def vertical_bias(self) -> float:
        """The height estimate's slow error now (m, down)."""
        return self._height

    @property
    def position_error(self) -> Vec3:
        """Estimate minus truth, position (m, NED), without the white noise: what PX4's position controller, which
        holds the estimate on its setpoint, moves the truth by."""
        (ex, ey, ez), o = self._position, self._offset
        return (ex + o[0], ey + o[1], ez + o[2] + self._height)

    @property
    def velocity_error(self) -> Vec3:
        """Estimate minus truth, velocity (m/s, NED), without the white noise."""
        return self._velocity

    def _discretise(self, dt: float) -> tuple[float, ...]:
        c = self.config
        ap, bp = _gauss_markov(dt, c.position_error_time_constant, c.position_error_std)
        av, bv = _gauss_markov(dt, c.velocity_error_time_constant, c.velocity_error_std)
        ah, bh = _gauss_markov(dt, c.vertical_bias_time_constant, (c.vertical_bias_std,))
        self._dt = dt
        self._coefficients = (ap, *bp, av, *bv, ah, *bh)
        return self._coefficients

    def step(self, t: float, truth: BodyState) -> BodyState:
        """The estimate of ``truth`` at time ``t`` (s)."""
        c, g = self.config, self._rng.gauss
        dt = 0.0 if self._t is None else t - self._t
        self._t = t
        ex, ey, ez = self._position
        ux, uy, uz = self._velocity
        h = self._height
        if dt > 0.0:
            # one tick of each process; the tick is fixed (up to float rounding): the coefficients are computed once
            k = self._coefficients if abs(dt - self._dt) < 1e-9 else self._discretise(dt)
            ap, bx, by, bz, av, cx, cy, cz, ah, bh = k
            ex, ey, ez = ap * ex + bx * g(0.0, 1.0), ap * ey + by * g(0.0, 1.0), ap * ez + bz * g(0.0, 1.0)
            ux, uy, uz = av * ux + cx * g(0.0, 1.0), av * uy + cy * g(0.0, 1.0), av * uz + cz * g(0.0, 1.0)
            h = ah * h + bh * g(0.0, 1.0)
            self._position, self._velocity, self._height = (ex, ey, ez), (ux, uy, uz), h
        if t >= self._ready_at and self._offset != _ZERO:
            self._offset = _ZERO  # GPS fused: the EKF resets onto it
            self.reset_counter += 1
        o, sp, sv = self._offset, c.position_noise_std, c.velocity_noise_std
        p, v = truth.p, truth.v
        return BodyState(
            (p[0] + o[0] + ex + g(0.0, sp), p[1] + o[1] + ey + g(0.0, sp), p[2] + o[2] + ez + h + g(0.0, sp)),
            (v[0] + ux + g(0.0, sv), v[1] + uy + g(0.0, sv), v[2] + uz + g(0.0, sv)),
            truth.q,
            truth.w,
        )
