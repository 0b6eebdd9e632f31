"""The geometric tracking controller on SE(3) of Lee, Leok & McClamroch, on plain floats.

Three flight modes share one attitude law:

- position mode (CDC 2010, "position controlled flight"): track x_d(t) and a heading b1d(t);
- velocity mode (arXiv:1003.2005, "velocity controlled flight"): track v_d(t) and b1d(t);
- attitude mode (arXiv:1003.2005 eq. 11): track R_d(t) with a thrust chosen by the caller.

In the translational modes the commanded attitude ``R_c`` is computed from feedback, so its angular velocity
``Omega_c`` and acceleration ``Omega_c'`` are the exact time derivatives of that feedback expression, obtained
analytically: the model's own acceleration ``e_a = g e3 - (f/m) R e3 - (drag/m) v - x_d''`` and jerk replace any
numeric differentiation (docs/controller.md writes the chain out).

Linear drag is an addition to the papers, whose model has none: a vehicle with ``VehicleParams.drag > 0`` is
modelled as ``m v' = m g e3 - f R e3 - drag v``, the translational modes add ``drag v_d`` (the drag at the reference
velocity) to the papers' ``A``, and the chain is differentiated along that model. With ``drag = 0`` (the default)
every law is the papers' own, to the bit. Frames: world NED, body FRD, ``R`` body -> world, so b3
points down in hover and a positive thrust ``f`` pushes along -b3.

The step runs on CPython floats written out as local variables: one position-mode step with the whole chain is a
few microseconds, where numpy on 3x3 arrays would cost tens of times more (benchmarks/controller_step.py).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from offboard.geometry import ZERO3, Mat3, Vec3
from offboard.reference import AttitudePoint, TrajectoryPoint
from offboard.state import RigidBodyState

# Below these relative sizes the commanded thrust direction (|A| against m g) or the heading (|b3c x b1d| against
# |b1d|) is undefined to working precision; the fallbacks are described in _fallback_b3c / _fallback_heading.
_FORCE_EPS = 1e-6
_HEADING_EPS = 1e-6


@dataclass(frozen=True, slots=True)
class VehicleParams:
    """Rigid-body parameters: mass (kg), diagonal inertia ``(Jxx, Jyy, Jzz)`` about body FRD axes (kg m²), g, and
    the linear drag coefficient ``drag`` (N per m/s: the force ``-drag v`` in the world frame; an addition to the
    papers' model, hence 0 by default)."""

    mass: float
    inertia: Vec3
    g: float = 9.81
    drag: float = 0.0

    def __post_init__(self) -> None:
        if not self.mass > 0.0:
            raise ValueError(f"vehicle mass must be positive, got {self.mass}")
        if not all(j > 0.0 for j in self.inertia):
            raise ValueError(f"vehicle inertia must be positive, got {self.inertia}")
        if not 0.0 <= self.drag < math.inf:
            raise ValueError(f"vehicle drag must be finite and non-negative, got {self.drag}")


@dataclass(frozen=True, slots=True)
class Gains:
    """Diagonal controller gains: position ``k_x`` (N/m), velocity ``k_v`` (N s/m), attitude ``k_R`` (N m) and
    angular-rate ``k_Omega`` (N m s)."""

    k_x: Vec3
    k_v: Vec3
    k_R: Vec3
    k_Omega: Vec3

    @classmethod
    def scalar(cls, k_x: float, k_v: float, k_R: float, k_Omega: float) -> Gains:
        """Gains that are the same on all three axes, as the papers state them."""
        return cls((k_x, k_x, k_x), (k_v, k_v, k_v), (k_R, k_R, k_R), (k_Omega, k_Omega, k_Omega))


@dataclass(frozen=True, slots=True)
class Integral:
    """Bounded integral action on the translational error, the geometric PID of Goodarzi, Lee & Lee (2013,
    "Geometric nonlinear PID control of a quadrotor UAV on SE(3)"): ``A`` gains ``-k_i sat(e_i)`` with
    ``e_i = ∫ (e_v + c1 e_x) dt`` (position mode; ``∫ e_v dt`` in velocity mode, where ``e_x`` is zero).

    ``e_i`` (m) is the integral as the caller holds it, already clamped to its bound; ``k_i`` (N/m) the gain; ``c1``
    (1/s) the weight of the position error; ``live`` marks the axes still integrating (inside the bound and with the
    integrator running): only those contribute ``k_i e_i'`` and ``k_i e_i''`` to the analytic Omega_c chain, since a
    clamped or frozen integral is constant."""

    e_i: Vec3
    k_i: Vec3
    c1: float
    live: tuple[bool, bool, bool] = (True, True, True)


LEE2010_VEHICLE = VehicleParams(mass=4.34, inertia=(0.0820, 0.0845, 0.1377))
"""The vehicle of the papers' numerical examples."""

LEE2010_GAINS = Gains.scalar(16.0 * 4.34, 5.6 * 4.34, 8.81, 2.54)
"""The gains of the papers' numerical examples: k_x = 16 m, k_v = 5.6 m, k_R = 8.81, k_Omega = 2.54."""


@dataclass(frozen=True, slots=True)
class ControlOutput:
    """One control step: thrust ``f`` (N, along -b3), moment ``M`` (N m, body FRD), the commanded attitude ``R_c``
    with its body rate ``Omega_c`` and rate derivative ``dOmega_c``, the tracking errors and ``Psi(R, R_c)``.
    Errors a mode does not define (``e_x`` in velocity mode, ``e_x`` and ``e_v`` in attitude mode) are zero."""

    f: float
    M: Vec3
    R_c: Mat3
    Omega_c: Vec3
    dOmega_c: Vec3
    e_x: Vec3
    e_v: Vec3
    e_R: Vec3
    e_Omega: Vec3
    Psi: float


def position_control(
    state: RigidBodyState,
    ref: TrajectoryPoint,
    vehicle: VehicleParams,
    gains: Gains,
    integral: Integral | None = None,
    max_tilt: float | None = None,
) -> ControlOutput:
    """Position mode: ``A = -k_x e_x - k_v e_v - m g e3 + m x_d''``, ``f = -A . R e3``, ``b3c = -A/|A|``,
    ``R_c = [b2c x b3c, b2c, b3c]`` with ``b2c = b3c x b1d / |b3c x b1d|``, and ``M`` from the attitude law with
    (R_c, Omega_c, Omega_c') (CDC 2010, position controlled flight mode). A vehicle with drag adds ``drag x_d'`` to
    ``A``, which cancels the drag at the reference velocity (an addition to the paper). With ``integral``, ``A``
    also gains ``-k_i sat(e_i)`` (:class:`Integral`); with ``max_tilt`` (rad) the commanded thrust direction is held
    within that tilt (:func:`_limit_tilt`). Without either the law is the paper's to the bit."""
    x, v = state.x, state.v
    e_x = (x[0] - ref.x[0], x[1] - ref.x[1], x[2] - ref.x[2])
    e_v = (v[0] - ref.v[0], v[1] - ref.v[1], v[2] - ref.v[2])
    return _translational(state, e_x, e_v, gains.k_x, ref, vehicle, gains, integral, max_tilt)


def velocity_control(
    state: RigidBodyState,
    ref: TrajectoryPoint,
    vehicle: VehicleParams,
    gains: Gains,
    integral: Integral | None = None,
    max_tilt: float | None = None,
) -> ControlOutput:
    """Velocity mode (arXiv:1003.2005): ``A = -k_v e_v - m g e3 + m v_d'``, plus ``drag v_d`` for a vehicle with
    drag (an addition to the paper), then as the position mode.

    ``ref.v``, ``ref.a``, ``ref.j``, ``ref.s`` are v_d and its first three derivatives; ``ref.x`` is ignored and
    ``e_x`` is reported as zeros. ``integral`` and ``max_tilt`` as in :func:`position_control`."""
    v = state.v
    e_v = (v[0] - ref.v[0], v[1] - ref.v[1], v[2] - ref.v[2])
    return _translational(state, ZERO3, e_v, ZERO3, ref, vehicle, gains, integral, max_tilt)


def attitude_control(
    state: RigidBodyState, ref: AttitudePoint, f: float, vehicle: VehicleParams, gains: Gains
) -> ControlOutput:
    """Attitude mode (arXiv:1003.2005 eq. 11): track (R_d, Omega_d, Omega_d') with the caller's thrust ``f``.

    The closed loop is ``J e_Omega' = -k_R e_R - k_Omega e_Omega``."""
    M, e_R, e_Om, Psi = _attitude_law(state.R, state.Omega, ref.R, ref.Omega, ref.dOmega, vehicle.inertia, gains)
    return ControlOutput(f, M, ref.R, ref.Omega, ref.dOmega, ZERO3, ZERO3, e_R, e_Om, Psi)


def _translational(
    state: RigidBodyState,
    e_x: Vec3,
    e_v: Vec3,
    k_x: Vec3,
    ref: TrajectoryPoint,
    vehicle: VehicleParams,
    gains: Gains,
    integral: Integral | None = None,
    max_tilt: float | None = None,
) -> ControlOutput:
    """Thrust, commanded attitude and its analytic derivatives, then the attitude law (docs/controller.md).

    ``ref.a``, ``ref.j``, ``ref.s`` are x_d'' .. x_d'''' (v_d' .. v_d''' in velocity mode, which passes
    ``k_x = 0``). Works on ``u = -A`` (the thrust vector: ``b3c = u/|u|``, ``f = u . R e3``).

    The drag feed-forward ``-drag v_d`` in ``u`` uses the reference velocity, not the measured one: velocity noise
    stays out of the thrust, and its derivatives ``-drag x_d''``, ``-drag x_d'''`` are known exactly. The measured
    velocity enters only the model's acceleration ``v' = g e3 - (f/m) b3 - (drag/m) v``, whose derivative gains
    ``-(drag/m) v'``. The integral term ``k_i e_i`` is added to ``u`` last, and on its live axes ``k_i e_i'`` and
    ``k_i e_i''`` (``e_i' = e_v + c1 e_x``, ``e_i'' = e_a + c1 e_v``) to ``u'`` and ``u''``."""
    m, g, dr = vehicle.mass, vehicle.g, vehicle.drag
    dm = dr / m
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = R = state.R
    Omega = state.Omega
    w0, w1 = Omega[0], Omega[1]
    v0, v1, v2 = state.v
    ex0, ex1, ex2 = e_x
    ev0, ev1, ev2 = e_v
    kx0, kx1, kx2 = k_x
    kv0, kv1, kv2 = gains.k_v
    vd0, vd1, vd2 = ref.v
    a0, a1, a2 = ref.a
    j0, j1, j2 = ref.j
    s0, s1, s2 = ref.s

    # u = -A and f = u . b3 with b3 = R e3; b3' = R hat(Omega) e3 = Omega_y R e1 - Omega_x R e2. The drag terms
    # come last so that with drag = 0 every sum is the papers' to the bit.
    u0 = kx0 * ex0 + kv0 * ev0 - m * a0 - dr * vd0
    u1 = kx1 * ex1 + kv1 * ev1 - m * a1 - dr * vd1
    u2 = kx2 * ex2 + kv2 * ev2 + m * (g - a2) - dr * vd2
    if integral is not None:
        ki0, ki1, ki2 = integral.k_i
        ei0, ei1, ei2 = integral.e_i
        u0 += ki0 * ei0
        u1 += ki1 * ei1
        u2 += ki2 * ei2
    min_vertical = _MIN_VERTICAL * m * g
    limit = max_tilt is not None and _tilt_exceeds(u0, u1, u2, max_tilt, min_vertical)
    if limit:
        raw = (u0, u1, u2)
        u0, u1, u2 = _limit_tilt(raw, ZERO3, ZERO3, max_tilt, min_vertical)[0]  # type: ignore[arg-type]
    f = u0 * r02 + u1 * r12 + u2 * r22
    d30 = w1 * r00 - w0 * r01
    d31 = w1 * r10 - w0 * r11
    d32 = w1 * r20 - w0 * r21
    # The model's acceleration v' under this very thrust, the error acceleration e_a = e_v' and jerk e_j = e_a'.
    fm = f / m
    acc0 = -fm * r02 - dm * v0
    acc1 = -fm * r12 - dm * v1
    acc2 = g - fm * r22 - dm * v2
    ea0 = acc0 - a0
    ea1 = acc1 - a1
    ea2 = acc2 - a2
    du0 = kx0 * ev0 + kv0 * ea0 - m * j0 - dr * a0
    du1 = kx1 * ev1 + kv1 * ea1 - m * j1 - dr * a1
    du2 = kx2 * ev2 + kv2 * ea2 - m * j2 - dr * a2
    if integral is not None:
        c1 = integral.c1
        live0, live1, live2 = integral.live
        if live0:
            du0 += ki0 * (ev0 + c1 * ex0)
        if live1:
            du1 += ki1 * (ev1 + c1 * ex1)
        if live2:
            du2 += ki2 * (ev2 + c1 * ex2)
    if limit:
        raw_d = (du0, du1, du2)
        du0, du1, du2 = _limit_tilt(raw, raw_d, ZERO3, max_tilt, min_vertical)[1]  # type: ignore[arg-type]
    dfm = (du0 * r02 + du1 * r12 + du2 * r22 + u0 * d30 + u1 * d31 + u2 * d32) / m
    ej0 = -dfm * r02 - fm * d30 - dm * acc0 - j0
    ej1 = -dfm * r12 - fm * d31 - dm * acc1 - j1
    ej2 = -dfm * r22 - fm * d32 - dm * acc2 - j2
    ddu0 = kx0 * ea0 + kv0 * ej0 - m * s0 - dr * j0
    ddu1 = kx1 * ea1 + kv1 * ej1 - m * s1 - dr * j1
    ddu2 = kx2 * ea2 + kv2 * ej2 - m * s2 - dr * j2
    if integral is not None:
        if live0:
            ddu0 += ki0 * (ea0 + c1 * ev0)
        if live1:
            ddu1 += ki1 * (ea1 + c1 * ev1)
        if live2:
            ddu2 += ki2 * (ea2 + c1 * ev2)

    if limit:
        ddu0, ddu1, ddu2 = _limit_tilt(raw, raw_d, (ddu0, ddu1, ddu2), max_tilt, min_vertical)[2]  # type: ignore[arg-type]
    nn = u0 * u0 + u1 * u1 + u2 * u2
    lim = _FORCE_EPS * m * g
    if nn > lim * lim:
        c0, c1, c2, dc0, dc1, dc2, ddc0, ddc1, ddc2 = _unit(u0, u1, u2, du0, du1, du2, ddu0, ddu1, ddu2, nn)
    else:
        c0, c1, c2 = _fallback_b3c(R)
        dc0 = dc1 = dc2 = ddc0 = ddc1 = ddc2 = 0.0

    # b2c = C/|C| with C = b3c x b1d, and its derivatives.
    c, dc, ddc = (c0, c1, c2), (dc0, dc1, dc2), (ddc0, ddc1, ddc2)
    b2c = _b2c(c, dc, ddc, ref.b1, ref.b1_dot, ref.b1_ddot)
    if b2c is None:
        b2c = _b2c(c, dc, ddc, _fallback_heading(R, c0, c1, c2), ZERO3, ZERO3)
    e0, e1, e2, de0, de1, de2, dde0, dde1, dde2 = b2c  # type: ignore[misc]

    # b1c = b2c x b3c and its derivatives.
    b0, b1, b2, db0, db1, db2, ddb0, ddb1, ddb2 = _cross_chain(b2c[:3], b2c[3:6], b2c[6:], c, dc, ddc)

    # hat(Omega_c) = R_c^T R_c' read off column by column, and its derivative.
    Omega_c = (c0 * de0 + c1 * de1 + c2 * de2, b0 * dc0 + b1 * dc1 + b2 * dc2, e0 * db0 + e1 * db1 + e2 * db2)
    dOmega_c = (
        dc0 * de0 + dc1 * de1 + dc2 * de2 + c0 * dde0 + c1 * dde1 + c2 * dde2,
        db0 * dc0 + db1 * dc1 + db2 * dc2 + b0 * ddc0 + b1 * ddc1 + b2 * ddc2,
        de0 * db0 + de1 * db1 + de2 * db2 + e0 * ddb0 + e1 * ddb1 + e2 * ddb2,
    )
    R_c = ((b0, e0, c0), (b1, e1, c1), (b2, e2, c2))
    M, e_R, e_Om, Psi = _attitude_law(R, Omega, R_c, Omega_c, dOmega_c, vehicle.inertia, gains)
    return ControlOutput(f, M, R_c, Omega_c, dOmega_c, e_x, e_v, e_R, e_Om, Psi)


def _unit(
    u0: float,
    u1: float,
    u2: float,
    du0: float,
    du1: float,
    du2: float,
    ddu0: float,
    ddu1: float,
    ddu2: float,
    nn: float,
) -> tuple[float, float, float, float, float, float, float, float, float]:
    """``b = u/|u|`` with ``b'`` and ``b''`` by the quotient rule, given ``nn = |u|² > 0``:
    ``b' = (u' - u p)/|u|``, ``b'' = (u'' - 2 u' p - u (q - 3 p²))/|u|`` with ``p = u.u'/|u|²``,
    ``q = (u'.u' + u.u'')/|u|²``."""
    inv = 1.0 / math.sqrt(nn)
    p = (u0 * du0 + u1 * du1 + u2 * du2) / nn
    r = (du0 * du0 + du1 * du1 + du2 * du2 + u0 * ddu0 + u1 * ddu1 + u2 * ddu2) / nn - 3.0 * p * p
    p2 = 2.0 * p
    return (
        u0 * inv,
        u1 * inv,
        u2 * inv,
        (du0 - u0 * p) * inv,
        (du1 - u1 * p) * inv,
        (du2 - u2 * p) * inv,
        (ddu0 - p2 * du0 - r * u0) * inv,
        (ddu1 - p2 * du1 - r * u1) * inv,
        (ddu2 - p2 * du2 - r * u2) * inv,
    )


_MIN_VERTICAL = 0.1  # of the weight: the least vertical thrust a tilt limit keeps (PX4: MPC_THR_MIN = 0.12 of max)


def _tilt_exceeds(u0: float, u1: float, u2: float, max_tilt: float, min_vertical: float) -> bool:
    """Whether the thrust vector ``u`` (NED, ``u2 > 0`` pushing up) is tilted beyond ``max_tilt`` from vertical, or
    pushes up by less than ``min_vertical``."""
    return u2 < min_vertical or math.hypot(u0, u1) > u2 * math.tan(max_tilt)


def _limit_tilt(u: Vec3, du: Vec3, ddu: Vec3, max_tilt: float, min_vertical: float) -> tuple[Vec3, Vec3, Vec3]:
    """The thrust vector held to ``max_tilt`` with altitude first, as PX4's position controller limits its thrust
    (``ControlMath::limitTilt`` keeps the vertical demand and gives the horizontal what the tilt leaves):
    ``u_xy -> tan(max_tilt) u_z n``, ``n = u_xy / |u_xy|``, with the derivatives of that expression
    (``tan(max_tilt) (u_z' n + u_z n')`` and ``tan(max_tilt) (u_z'' n + 2 u_z' n' + u_z n'')``) so the analytic
    Omega_c chain stays exact where the limit holds. A vertical demand below ``min_vertical`` (N; asking to fall
    nearly as fast as g, or faster) is raised to it, a constant, so its derivatives are zero."""
    h = math.hypot(u[0], u[1])
    z, dz, ddz = u[2], du[2], ddu[2]
    if z < min_vertical:
        z, dz, ddz = min_vertical, 0.0, 0.0
    if not h > 0.0:
        return (0.0, 0.0, z), (0.0, 0.0, dz), (0.0, 0.0, ddz)
    n0, n1, _, dn0, dn1, _, ddn0, ddn1, _ = _unit(u[0], u[1], 0.0, du[0], du[1], 0.0, ddu[0], ddu[1], 0.0, h * h)
    k = math.tan(max_tilt)
    return (
        (k * z * n0, k * z * n1, z),
        (k * (dz * n0 + z * dn0), k * (dz * n1 + z * dn1), dz),
        (k * (ddz * n0 + 2.0 * dz * dn0 + z * ddn0), k * (ddz * n1 + 2.0 * dz * dn1 + z * ddn1), ddz),
    )


def _fallback_b3c(R: Mat3) -> Vec3:
    """Thrust axis when the desired force vanishes (|A| <= 1e-6 m g): keep the current one, ``R e3``, held constant
    for this step (zero derivatives). Its direction does not matter to translation because ``f = -A . R e3 ~ 0``."""
    x, y, z = R[0][2], R[1][2], R[2][2]
    n = math.sqrt(x * x + y * y + z * z)
    if not n > 0.0:  # R is not a rotation; any unit axis keeps the output finite
        return (0.0, 0.0, 1.0)
    return (x / n, y / n, z / n)


def _b2c(
    c: Vec3, dc: Vec3, ddc: Vec3, h: Vec3, dh: Vec3, ddh: Vec3
) -> tuple[float, float, float, float, float, float, float, float, float] | None:
    """``b2c = C/|C|`` with ``C = b3c x b1d`` (``c``, ``h``) and both derivatives, or None where the heading is
    degenerate: b1d (nearly) along b3c, or so small against its own derivatives that b2c's rates overflow."""
    C0, C1, C2, dC0, dC1, dC2, ddC0, ddC1, ddC2 = _cross_chain(c, dc, ddc, h, dh, ddh)
    cc = C0 * C0 + C1 * C1 + C2 * C2
    if cc <= _HEADING_EPS * _HEADING_EPS * (h[0] * h[0] + h[1] * h[1] + h[2] * h[2]):
        return None
    out = _unit(C0, C1, C2, dC0, dC1, dC2, ddC0, ddC1, ddC2, cc)
    rates = out[3] + out[4] + out[5] + out[6] + out[7] + out[8]
    return out if rates - rates == 0.0 else None  # inf or NaN somewhere: not a usable heading


def _cross_chain(
    a: Sequence[float], da: Sequence[float], dda: Sequence[float], b: Vec3, db: Vec3, ddb: Vec3
) -> tuple[float, float, float, float, float, float, float, float, float]:
    """``a x b`` and its two derivatives by the product rule (``a' x b + a x b'``, and so on)."""
    a0, a1, a2 = a
    da0, da1, da2 = da
    dda0, dda1, dda2 = dda
    b0, b1, b2 = b
    db0, db1, db2 = db
    ddb0, ddb1, ddb2 = ddb
    return (
        a1 * b2 - a2 * b1,
        a2 * b0 - a0 * b2,
        a0 * b1 - a1 * b0,
        da1 * b2 - da2 * b1 + a1 * db2 - a2 * db1,
        da2 * b0 - da0 * b2 + a2 * db0 - a0 * db2,
        da0 * b1 - da1 * b0 + a0 * db1 - a1 * db0,
        dda1 * b2 - dda2 * b1 + 2.0 * (da1 * db2 - da2 * db1) + a1 * ddb2 - a2 * ddb1,
        dda2 * b0 - dda0 * b2 + 2.0 * (da2 * db0 - da0 * db2) + a2 * ddb0 - a0 * ddb2,
        dda0 * b1 - dda1 * b0 + 2.0 * (da0 * db1 - da1 * db0) + a0 * ddb1 - a1 * ddb0,
    )


def _fallback_heading(R: Mat3, c0: float, c1: float, c2: float) -> Vec3:
    """Heading when b1d is (anti)parallel to b3c or zero: the current nose ``R e1``; if that too lies along b3c, the
    heading that keeps the current right wing, ``R e2 x b3c``. Held constant for this step (zero derivatives). The
    first candidate with ``|b3c x h|² >= |h|²/4`` is taken; world e1, then e2, end the list so that an ``R`` that is
    not a rotation still yields a heading."""
    r = (R[0][1], R[1][1], R[2][1])
    wing = (r[1] * c2 - r[2] * c1, r[2] * c0 - r[0] * c2, r[0] * c1 - r[1] * c0)
    for h in ((R[0][0], R[1][0], R[2][0]), wing, (1.0, 0.0, 0.0)):
        C0 = c1 * h[2] - c2 * h[1]
        C1 = c2 * h[0] - c0 * h[2]
        C2 = c0 * h[1] - c1 * h[0]
        if C0 * C0 + C1 * C1 + C2 * C2 >= 0.25 * (h[0] * h[0] + h[1] * h[1] + h[2] * h[2]) > 0.0:
            return h
    return (0.0, 1.0, 0.0)  # b3c is within 30 degrees of world e1, so e2 is far from it


def _attitude_law(
    R: Mat3, Omega: Vec3, Rd: Mat3, Omega_d: Vec3, dOmega_d: Vec3, inertia: Vec3, gains: Gains
) -> tuple[Vec3, Vec3, Vec3, float]:
    """``M = -k_R e_R - k_Omega e_Omega + Omega x J Omega - J (hat(Omega) R^T R_d Omega_d - R^T R_d Omega_d')``
    (arXiv:1003.2005 eq. 11) with ``e_R``, ``e_Omega``, ``Psi`` of CDC eqs. 9-11; returns (M, e_R, e_Omega, Psi)."""
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = R
    (c00, c01, c02), (c10, c11, c12), (c20, c21, c22) = Rd
    w0, w1, w2 = Omega
    o0, o1, o2 = Omega_d
    do0, do1, do2 = dOmega_d
    # Q = R_d^T R
    q00 = c00 * r00 + c10 * r10 + c20 * r20
    q01 = c00 * r01 + c10 * r11 + c20 * r21
    q02 = c00 * r02 + c10 * r12 + c20 * r22
    q10 = c01 * r00 + c11 * r10 + c21 * r20
    q11 = c01 * r01 + c11 * r11 + c21 * r21
    q12 = c01 * r02 + c11 * r12 + c21 * r22
    q20 = c02 * r00 + c12 * r10 + c22 * r20
    q21 = c02 * r01 + c12 * r11 + c22 * r21
    q22 = c02 * r02 + c12 * r12 + c22 * r22
    e_R = (0.5 * (q21 - q12), 0.5 * (q02 - q20), 0.5 * (q10 - q01))
    Psi = 0.5 * (3.0 - q00 - q11 - q22)
    # The desired rate and its derivative carried into the body frame: Q^T Omega_d = R^T R_d Omega_d.
    t0 = q00 * o0 + q10 * o1 + q20 * o2
    t1 = q01 * o0 + q11 * o1 + q21 * o2
    t2 = q02 * o0 + q12 * o1 + q22 * o2
    dt0 = q00 * do0 + q10 * do1 + q20 * do2
    dt1 = q01 * do0 + q11 * do1 + q21 * do2
    dt2 = q02 * do0 + q12 * do1 + q22 * do2
    e_Om = (w0 - t0, w1 - t1, w2 - t2)
    J0, J1, J2 = inertia
    kR, kO = gains.k_R, gains.k_Omega
    Jw0, Jw1, Jw2 = J0 * w0, J1 * w1, J2 * w2
    M = (
        -kR[0] * e_R[0] - kO[0] * e_Om[0] + w1 * Jw2 - w2 * Jw1 - J0 * (w1 * t2 - w2 * t1 - dt0),
        -kR[1] * e_R[1] - kO[1] * e_Om[1] + w2 * Jw0 - w0 * Jw2 - J1 * (w2 * t0 - w0 * t2 - dt1),
        -kR[2] * e_R[2] - kO[2] * e_Om[2] + w0 * Jw1 - w1 * Jw0 - J2 * (w0 * t1 - w1 * t0 - dt2),
    )
    return M, e_R, e_Om, Psi
