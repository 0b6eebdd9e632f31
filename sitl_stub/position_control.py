"""Multicopter position controller of PX4's ``mc_pos_control`` (``PositionControl.cpp``, ``ControlMath.cpp``).

Cascade, all in NED::

    v_sp = v_ff + K_p (p_sp − p)                 (an axis with NaN position uses v_ff alone)
    a_sp = K_v (v_sp − v) + ∫ K_i (v_sp − v) dt − K_d a
    body_z ∝ (−a_x, −a_y, g)  tilted at most MPC_TILTMAX_AIR
    T = (a_z · h / g − h) / cos(tilt)            (h: hover thrust; T ≤ −MPC_THR_MIN)

then vertical thrust has priority over horizontal thrust (keeping an MPC_THR_XY_MARG margin), horizontal integral
anti-windup is the tracking kind (gain 2 / K_v), and the thrust vector plus a yaw give the attitude setpoint
(``thrustToAttitude``). The hover thrust is the vehicle's true one, which PX4's hover-thrust estimator
(MPC_USE_HTE = 1) converges to.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from sitl_stub import quat
from sitl_stub.vehicle import PositionGains

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]

_G = 9.80665  # PX4 CONSTANTS_ONE_G


@dataclass(frozen=True, slots=True)
class PositionControlState:
    velocity_integral: Vec3 = (0.0, 0.0, 0.0)


@dataclass(frozen=True, slots=True)
class PositionOutput:
    q_sp: Quat
    thrust: float  # normalised collective, 0..1
    velocity_sp: Vec3
    acceleration_sp: Vec3


def _finite(x: float) -> bool:
    return x == x and abs(x) != math.inf


def _constrain_xy(v0: tuple[float, float], v1: tuple[float, float], limit: float) -> tuple[float, float]:
    """``v0 + v1`` limited to ``limit``, giving up ``v1`` (feed-forward) before ``v0`` (ControlMath::constrainXY)."""
    sx, sy = v0[0] + v1[0], v0[1] + v1[1]
    n0 = math.hypot(v0[0], v0[1])
    if math.hypot(sx, sy) <= limit:
        return (sx, sy)
    if n0 >= limit:
        return (v0[0] / n0 * limit, v0[1] / n0 * limit)
    n1 = math.hypot(v1[0], v1[1])
    if math.hypot(v1[0] - v0[0], v1[1] - v0[1]) < 1e-3:
        return (v0[0] / n0 * limit, v0[1] / n0 * limit)
    if n0 < 1e-3:
        return (v1[0] / n1 * limit, v1[1] / n1 * limit)
    ux, uy = v1[0] / n1, v1[1] / n1
    m = ux * v0[0] + uy * v0[1]
    c = n0 * n0 - limit * limit
    s = -m + math.sqrt(m * m - c)
    return (v0[0] + ux * s, v0[1] + uy * s)


def _limit_tilt(body_z: Vec3, max_angle: float) -> Vec3:
    """Tilt the unit vector ``body_z`` back towards world z so it is at most ``max_angle`` from it."""
    d = body_z[2]
    angle = min(math.acos(max(-1.0, min(1.0, d))), max_angle)
    rx, ry = body_z[0], body_z[1]
    n = math.hypot(rx, ry)
    if n * n < 1e-7:
        rx, ry, n = 1.0, 0.0, 1.0
    s = math.sin(angle)
    return (s * rx / n, s * ry / n, math.cos(angle))


def thrust_to_attitude(thrust_ned: Vec3, yaw: float) -> Quat:
    """Attitude whose body z axis opposes ``thrust_ned`` with heading ``yaw`` (ControlMath::bodyzToAttitude)."""
    bz = (-thrust_ned[0], -thrust_ned[1], -thrust_ned[2])
    n = math.sqrt(bz[0] ** 2 + bz[1] ** 2 + bz[2] ** 2)
    bz = (0.0, 0.0, 1.0) if n * n < 1e-7 else (bz[0] / n, bz[1] / n, bz[2] / n)
    yc = (-math.sin(yaw), math.cos(yaw), 0.0)
    bx = (yc[1] * bz[2] - yc[2] * bz[1], yc[2] * bz[0] - yc[0] * bz[2], yc[0] * bz[1] - yc[1] * bz[0])
    if bz[2] < 0.0:
        bx = (-bx[0], -bx[1], -bx[2])  # keep the nose forward when inverted
    if abs(bz[2]) < 1e-6:
        bx = (0.0, 0.0, 1.0)
    n = math.sqrt(bx[0] ** 2 + bx[1] ** 2 + bx[2] ** 2)
    bx = (bx[0] / n, bx[1] / n, bx[2] / n)
    by = (bz[1] * bx[2] - bz[2] * bx[1], bz[2] * bx[0] - bz[0] * bx[2], bz[0] * bx[1] - bz[1] * bx[0])
    return quat.from_matrix(((bx[0], by[0], bz[0]), (bx[1], by[1], bz[1]), (bx[2], by[2], bz[2])))


@dataclass(frozen=True, slots=True)
class PositionController:
    gains: PositionGains

    def update(
        self,
        state: PositionControlState,
        position: Vec3,
        velocity: Vec3,
        acceleration: Vec3,
        position_sp: Vec3,
        velocity_sp: Vec3,
        yaw_sp: float,
        hover_thrust: float,
        dt: float,
        landed: bool = False,
        acceleration_sp: Vec3 = (math.nan, math.nan, math.nan),
    ) -> tuple[PositionOutput, PositionControlState]:
        """One control step; NaN position components are not controlled, NaN velocity components mean zero where
        the position is controlled; an axis with neither is left to the acceleration feed-forward (NaN: none), as
        PX4's ``PositionControl`` adds its velocity loop's output only where that is finite."""
        g = self.gains
        kp = (g.xy_p, g.xy_p, g.z_p)
        vel_pos = [0.0, 0.0, 0.0]
        vel_ff = [0.0, 0.0, 0.0]
        for k in range(3):
            if _finite(position_sp[k]):
                vel_pos[k] = kp[k] * (position_sp[k] - position[k])
            if _finite(velocity_sp[k]):
                vel_ff[k] = velocity_sp[k]
        vxy = _constrain_xy((vel_pos[0], vel_pos[1]), (vel_ff[0], vel_ff[1]), g.xy_vel_max)
        vsp = (vxy[0], vxy[1], min(g.z_vel_max_down, max(-g.z_vel_max_up, vel_pos[2] + vel_ff[2])))

        integral = (0.0, 0.0, 0.0) if landed else state.velocity_integral
        iz = min(_G, max(-_G, integral[2]))
        integral = (integral[0], integral[1], iz)
        kv = (g.xy_vel_p, g.xy_vel_p, g.z_vel_p)
        kd = (g.xy_vel_d, g.xy_vel_d, g.z_vel_d)
        free = [not _finite(position_sp[k]) and not _finite(velocity_sp[k]) for k in range(3)]
        err = [0.0 if free[k] else vsp[k] - velocity[k] for k in range(3)]
        acc = [
            (0.0 if free[k] else kv[k] * err[k] + integral[k] - kd[k] * acceleration[k])
            + (acceleration_sp[k] if _finite(acceleration_sp[k]) else 0.0)
            for k in range(3)
        ]

        # acceleration -> thrust vector (PositionControl::_accelerationControl)
        bz = (-acc[0], -acc[1], _G - acc[2])
        n = math.sqrt(bz[0] ** 2 + bz[1] ** 2 + bz[2] ** 2)
        bz = _limit_tilt((bz[0] / n, bz[1] / n, bz[2] / n), math.radians(g.tilt_max))
        thrust_z = acc[2] * (hover_thrust / _G) - hover_thrust
        collective = min(thrust_z / bz[2], -g.thrust_min)
        thr = [bz[0] * collective, bz[1] * collective, bz[2] * collective]

        if (thr[2] >= -g.thrust_min and err[2] >= 0.0) or (thr[2] <= -g.thrust_max and err[2] <= 0.0):
            err[2] = 0.0  # vertical anti-windup
        # vertical thrust first, keeping a horizontal margin
        thr_xy = math.hypot(thr[0], thr[1])
        tz_max_sq = g.thrust_max**2 - min(thr_xy, g.thrust_xy_margin) ** 2
        thr[2] = max(thr[2], -math.sqrt(tz_max_sq))
        txy_max_sq = g.thrust_max**2 - thr[2] ** 2
        txy_max = math.sqrt(txy_max_sq) if txy_max_sq > 0.0 else 0.0
        if thr_xy > txy_max:
            thr[0] *= txy_max / thr_xy
            thr[1] *= txy_max / thr_xy
        # horizontal tracking anti-windup
        produced = (thr[0] * _G / hover_thrust, thr[1] * _G / hover_thrust)
        if acc[0] ** 2 + acc[1] ** 2 > produced[0] ** 2 + produced[1] ** 2:
            arw = 2.0 / g.xy_vel_p
            err[0] -= arw * (acc[0] - produced[0])
            err[1] -= arw * (acc[1] - produced[1])
        ki = (g.xy_vel_i, g.xy_vel_i, g.z_vel_i)
        if not landed:
            integral = (
                integral[0] + ki[0] * err[0] * dt,
                integral[1] + ki[1] * err[1] * dt,
                integral[2] + ki[2] * err[2] * dt,
            )

        thrust_vec = (thr[0], thr[1], thr[2])
        out = PositionOutput(
            q_sp=thrust_to_attitude(thrust_vec, yaw_sp),
            thrust=math.sqrt(thr[0] ** 2 + thr[1] ** 2 + thr[2] ** 2),
            velocity_sp=vsp,
            acceleration_sp=(acc[0], acc[1], acc[2]),
        )
        return out, PositionControlState(integral)
