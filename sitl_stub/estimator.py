"""The state estimate the stub reports, when its vehicle's ``[estimator]`` is enabled: the truth plus PX4 EKF2-like
errors, drawn from the run's seed. The simulator keeps the truth (``Simulator.plant.state``); only the telemetry
(LOCAL_POSITION_NED, ODOMETRY, GLOBAL_POSITION_INT, ALTITUDE, VFR_HUD, HIGHRES_IMU's pressure altitude) sees this.

Modelled on a PX4 v1.15 SIH SITL standing still (its ULog truth against its estimate, and ODOMETRY on the wire):

* Before GPS fusion the estimate dead-reckons away (tens of metres there); here a constant start-up offset, one
  Gaussian draw per axis (``startup_offset_std``). At the end of the warm-up the EKF resets onto GPS: the offset
  goes at once (a position jump in one tick) and ODOMETRY.reset_counter counts up, as PX4's did (3 to 7 within
  0.1 s at fusion).
* Afterwards the horizontal estimate sits near the truth with small noise, while the height estimate wanders
  (measured −1.05 to +0.78 m over a minute): a first-order Gauss–Markov bias on down with ``vertical_bias_std`` and
  ``vertical_bias_time_constant``, plus white noise on position and velocity.

Attitude and body rates are reported true. PX4's own modes (Hold, Land, RTL) fly the truth here, not the estimate:
the errors are what an offboard client sees, not what moves the vehicle.
"""

from __future__ import annotations

import math
import random

from sitl_stub.rigid_body import BodyState
from sitl_stub.vehicle import Estimator as EstimatorConfig

Vec3 = tuple[float, float, float]


class Estimator:
    """The estimate at each tick; call :meth:`step` once per tick with the truth, in time order."""

    def __init__(self, config: EstimatorConfig, seed: int, ready_at: float) -> None:
        self.config = config
        self._rng = random.Random(f"{seed}:estimator")
        self._ready_at = ready_at
        s = config.startup_offset_std
        rng = self._rng
        self._offset: Vec3 = (
            (rng.gauss(0.0, s[0]), rng.gauss(0.0, s[1]), rng.gauss(0.0, s[2])) if ready_at > 0.0 else (0.0, 0.0, 0.0)
        )
        self._bias_z = 0.0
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
        return self._bias_z

    def step(self, t: float, truth: BodyState) -> BodyState:
        """The estimate of ``truth`` at time ``t`` (s)."""
        c, rng = self.config, self._rng
        dt = 0.0 if self._t is None else t - self._t
        self._t = t
        if dt > 0.0 and c.vertical_bias_std > 0.0:
            a = math.exp(-dt / c.vertical_bias_time_constant)
            self._bias_z = a * self._bias_z + c.vertical_bias_std * math.sqrt(1.0 - a * a) * rng.gauss(0.0, 1.0)
        if t >= self._ready_at and self._offset != (0.0, 0.0, 0.0):
            self._offset = (0.0, 0.0, 0.0)  # GPS fused: the EKF resets onto it
            self.reset_counter += 1
        o, sp, sv = self._offset, c.position_noise_std, c.velocity_noise_std
        p, v = truth.p, truth.v
        return BodyState(
            (
                p[0] + o[0] + rng.gauss(0.0, sp),
                p[1] + o[1] + rng.gauss(0.0, sp),
                p[2] + o[2] + self._bias_z + rng.gauss(0.0, sp),
            ),
            (v[0] + rng.gauss(0.0, sv), v[1] + rng.gauss(0.0, sv), v[2] + rng.gauss(0.0, sv)),
            truth.q,
            truth.w,
        )
