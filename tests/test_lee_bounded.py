"""The controller's additions for real flights: bounded integral action (Goodarzi, Lee & Lee 2013) and the tilt limit
on the commanded thrust direction. Both keep the analytic Omega_c chain exact (checked against finite differences
along closed loops that exercise them), the integral removes a constant disturbance the papers' law leaves, and
the limit holds the command within the tilt while keeping the vertical demand."""

from __future__ import annotations

import math

import pytest

from offboard.control.lee import (
    LEE2010_GAINS,
    LEE2010_VEHICLE,
    ControlOutput,
    Integral,
    position_control,
)
from offboard.geometry import cross, matmul, quat_to_rot, rot_to_quat, transpose
from offboard.reference import TrajectoryPoint
from offboard.state import RigidBodyState

M, G, J = LEE2010_VEHICLE.mass, LEE2010_VEHICLE.g, LEE2010_VEHICLE.inertia
K_I, C1 = (3.0 * M,) * 3, 1.5
PUSH = (2.0, -1.0, 3.0)  # N: a constant disturbance force on the plant (wind, a payload)


def _closed_loop(control, t1: float, dt: float, integral: bool, push=PUSH):
    """RK4 of the papers' vehicle under ``control(state, e_i)``, with the integral e_i' = e_v + c1 e_x as a state
    of its own (no clamp: the chain's "live" case) and a constant force ``push`` on the plant."""

    def f(t, y):
        x, v, q, w, ei = y[0:3], y[3:6], y[6:10], y[10:13], y[13:16]
        R = quat_to_rot(tuple(q))
        s = RigidBodyState(t, tuple(x), tuple(v), R, tuple(w))
        out, e_x, e_v = control(t, s, tuple(ei) if integral else None)
        fm = out.f / M
        dv = [-fm * R[i][2] + push[i] / M for i in range(3)]
        dv[2] += G
        qw, qx, qy, qz = q
        dq = (
            -0.5 * (qx * w[0] + qy * w[1] + qz * w[2]),
            0.5 * (qw * w[0] + qy * w[2] - qz * w[1]),
            0.5 * (qw * w[1] + qz * w[0] - qx * w[2]),
            0.5 * (qw * w[2] + qx * w[1] - qy * w[0]),
        )
        gyro = cross(w, tuple(J[i] * w[i] for i in range(3)))
        dw = [(out.M[i] - gyro[i]) / J[i] for i in range(3)]
        dei = [e_v[i] + C1 * e_x[i] for i in range(3)]
        return [*v, *dv, *dq, *dw, *dei], out

    y = [0.0] * 6 + list(rot_to_quat(quat_to_rot((1.0, 0.0, 0.0, 0.0)))) + [0.0] * 6
    t, outs = 0.0, []
    for _ in range(round(t1 / dt)):
        k1, out = f(t, y)
        outs.append((t, out))
        k2, _ = f(t + dt / 2, [a + dt / 2 * b for a, b in zip(y, k1, strict=True)])
        k3, _ = f(t + dt / 2, [a + dt / 2 * b for a, b in zip(y, k2, strict=True)])
        k4, _ = f(t + dt, [a + dt * b for a, b in zip(y, k3, strict=True)])
        y = [a + dt / 6 * (b + 2 * c + 2 * d + e) for a, b, c, d, e in zip(y, k1, k2, k3, k4, strict=True)]
        t += dt
    return outs


def _ref(t: float) -> TrajectoryPoint:
    """A circle of 2 m at 1 rad/s, 3 m up, with every derivative in closed form."""
    c, s = math.cos(t), math.sin(t)
    return TrajectoryPoint(
        x=(2 * c, 2 * s, -3.0), v=(-2 * s, 2 * c, 0.0), a=(-2 * c, -2 * s, 0.0), j=(2 * s, -2 * c, 0.0),
        s=(2 * c, 2 * s, 0.0),
    )  # fmt: skip


HOVER = TrajectoryPoint(x=(1.0, -1.0, -3.0))


def _law(max_tilt=None, reference=_ref):
    def control(t, state, e_i):
        ref = reference(t)
        integral = None if e_i is None else Integral(e_i, K_I, C1)
        out = position_control(state, ref, LEE2010_VEHICLE, LEE2010_GAINS, integral, max_tilt)
        return out, out.e_x, out.e_v

    return control


def _d5(f_2, f_1, f1, f2, h):
    return (f_2 - 8.0 * f_1 + 8.0 * f1 - f2) / (12.0 * h)


def _check_chain(outs: list[tuple[float, ControlOutput]], dt: float, where=lambda o: True) -> int:
    checked = 0
    for k in range(2, len(outs) - 2, 23):
        window = [o for _, o in outs[k - 2 : k + 3]]
        if not all(where(o) for o in window):
            continue
        o_2, o_1, now, o1, o2 = window
        dR = tuple(
            tuple(_d5(o_2.R_c[i][j], o_1.R_c[i][j], o1.R_c[i][j], o2.R_c[i][j], dt) for j in range(3)) for i in range(3)
        )
        S = matmul(transpose(now.R_c), dR)
        fd = (0.5 * (S[2][1] - S[1][2]), 0.5 * (S[0][2] - S[2][0]), 0.5 * (S[1][0] - S[0][1]))
        fd_d = tuple(_d5(o_2.Omega_c[i], o_1.Omega_c[i], o1.Omega_c[i], o2.Omega_c[i], dt) for i in range(3))
        scale = max(1.0, math.hypot(*now.Omega_c))
        assert now.Omega_c == pytest.approx(fd, abs=1e-6 * scale), k
        assert now.dOmega_c == pytest.approx(fd_d, abs=1e-5 * max(1.0, math.hypot(*now.dOmega_c))), k
        checked += 1
    return checked


@pytest.mark.slow
def test_the_integral_term_keeps_omega_c_exact_and_removes_a_constant_push() -> None:
    dt = 1e-3
    # The chain differentiates along the model, which knows no push: check it on the modelled plant, where the
    # integral still moves (the start, 2 m off the circle, winds it up).
    exact = _closed_loop(_law(), 3.0, dt, integral=True, push=(0.0, 0.0, 0.0))
    assert _check_chain(exact, dt) > 50
    with_i = _closed_loop(_law(reference=lambda t: HOVER), 15.0, dt, integral=True)
    without = _closed_loop(_law(reference=lambda t: HOVER), 15.0, dt, integral=False)
    err_with = math.hypot(*with_i[-1][1].e_x)
    err_without = math.hypot(*without[-1][1].e_x)
    # The papers' law holds the push with k_x e_x, |push| / k_x = 3.74 N / 69.4 N/m = 5.4 cm off, and more: its
    # chain, along a model without the push, commands an Omega_c that holds the attitude off R_c.
    assert err_without > math.hypot(*PUSH) / LEE2010_GAINS.k_x[0]
    assert err_with < 0.1 * err_without  # still closing: with the papers' k_x the integral pole is at -0.25 /s


def _tilt(R_c) -> float:
    return math.acos(max(-1.0, min(1.0, R_c[2][2])))


def test_the_tilt_limit_holds_the_command_keeps_the_vertical_demand_and_omega_c_exact() -> None:
    """Starting from rest 2 m off a circle at 1 rad/s asks for far more than 10° while the error is large; with a
    10° limit the command never tilts further, the thrust along the vertical is what the unlimited
    law asks, and the chain is exact where the limit holds."""
    limit = math.radians(10.0)
    dt = 1e-3
    outs = _closed_loop(_law(limit), 4.0, dt, integral=False, push=(0.0, 0.0, 0.0))
    tilts = [_tilt(o.R_c) for _, o in outs]
    assert max(tilts) <= limit + 1e-12
    at_limit = sum(1 for a in tilts if a > limit - 1e-9)
    assert at_limit > 200  # the limit really held for a while
    # Where the limit holds and the vertical demand is above its floor (0.1 m g, which starts to hold later: the
    # vehicle overshoots upwards); the chain is exact in either regime but not across the switch between them.
    kx, kv = LEE2010_GAINS.k_x[2], LEE2010_GAINS.k_v[2]

    def held(o: ControlOutput) -> bool:
        return _tilt(o.R_c) > limit - 1e-9 and kx * o.e_x[2] + kv * o.e_v[2] + M * G > 0.11 * M * G

    assert _check_chain(outs, dt, where=held) > 5
    # Altitude first: the limited thrust vector has the same vertical part as the unlimited one (the vehicle is
    # level, so f, the thrust vector along its axis, is that vertical part).
    state = RigidBodyState(0.0, (3.0, 0.0, -3.0), (0.0, 0.0, 0.0))
    free = position_control(state, _ref(0.0), LEE2010_VEHICLE, LEE2010_GAINS)
    held = position_control(state, _ref(0.0), LEE2010_VEHICLE, LEE2010_GAINS, None, limit)
    assert _tilt(free.R_c) > limit
    assert held.f == pytest.approx(free.f, rel=1e-12)
    assert _tilt(held.R_c) == pytest.approx(limit, abs=1e-12)


def test_without_the_additions_the_law_is_the_papers_to_the_bit() -> None:
    state = RigidBodyState(
        0.3, (0.4, -0.2, -2.5), (0.1, 0.3, -0.2), quat_to_rot((0.99, 0.05, -0.1, 0.05)), (0.2, -0.1, 0.3)
    )
    plain = position_control(state, _ref(0.3), LEE2010_VEHICLE, LEE2010_GAINS)
    assert position_control(state, _ref(0.3), LEE2010_VEHICLE, LEE2010_GAINS, None, None) == plain
    # A limit the command stays inside changes nothing either.
    assert position_control(state, _ref(0.3), LEE2010_VEHICLE, LEE2010_GAINS, None, math.radians(80.0)) == plain
