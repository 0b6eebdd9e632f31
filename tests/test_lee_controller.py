"""The geometric controller: analytic Omega_c chain against finite differences along closed loops (with and without
linear drag), the attitude closed-loop identities, the drag feed-forward, frame conventions with asymmetric cases,
degenerate inputs, and finiteness under random inputs."""

from __future__ import annotations

import hashlib
import math
import random
import struct
from collections.abc import Callable, Iterator

import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from offboard.control.lee import (
    LEE2010_GAINS,
    LEE2010_VEHICLE,
    ControlOutput,
    Gains,
    VehicleParams,
    attitude_control,
    position_control,
    velocity_control,
)
from offboard.geometry import (
    IDENTITY,
    Mat3,
    Vec3,
    column,
    cross,
    matmul,
    quat_to_rot,
    rot_to_quat,
    so3_exp,
    transpose,
)
from offboard.reference import AttitudePoint, TrajectoryPoint
from offboard.reproduce import CASES
from offboard.state import RigidBodyState

M, G = LEE2010_VEHICLE.mass, LEE2010_VEHICLE.g
J = LEE2010_VEHICLE.inertia
DRAG = 3.0  # N/(m/s): on the papers' 4.34 kg vehicle, 0.7 m/s² of deceleration at 1 m/s
DRAG_VEHICLE = VehicleParams(M, J, G, drag=DRAG)
Control = Callable[[float, RigidBodyState], ControlOutput]


# --- a smooth closed loop: the control law evaluated at every RK4 stage (no zero-order hold), so that finite
# --- differences of controller outputs along the trajectory converge at the order of the difference scheme. The
# --- plant is the papers' vehicle, with the linear drag force -drag v when a drag is given.


def _derivative(t: float, y: list[float], control: Control, drag: float) -> list[float]:
    x, v, q, w = tuple(y[0:3]), tuple(y[3:6]), tuple(y[6:10]), tuple(y[10:13])
    R = quat_to_rot(q)  # type: ignore[arg-type]
    out = control(t, RigidBodyState(t, x, v, R, w))  # type: ignore[arg-type]
    fm, dm = out.f / M, drag / M
    dv = (-fm * R[0][2] - dm * v[0], -fm * R[1][2] - dm * v[1], G - fm * R[2][2] - dm * v[2])
    qw, qx, qy, qz = q
    dq = (
        -0.5 * (qx * w[0] + qy * w[1] + qz * w[2]),
        0.5 * (qw * w[0] + qy * w[2] - qz * w[1]),
        0.5 * (qw * w[1] + qz * w[0] - qx * w[2]),
        0.5 * (qw * w[2] + qx * w[1] - qy * w[0]),
    )
    Jw = (J[0] * w[0], J[1] * w[1], J[2] * w[2])
    gyro = cross(w, Jw)
    dw = tuple((out.M[i] - gyro[i]) / J[i] for i in range(3))
    return [*v, *dv, *dq, *dw]


def _state(t: float, y: list[float]) -> RigidBodyState:
    return RigidBodyState(t, tuple(y[0:3]), tuple(y[3:6]), quat_to_rot(tuple(y[6:10])), tuple(y[10:13]))  # type: ignore[arg-type]


def _closed_loop(
    control: Control, s0: RigidBodyState, t1: float, dt: float, drag: float = 0.0
) -> list[tuple[float, ControlOutput]]:
    y = [*s0.x, *s0.v, *rot_to_quat(s0.R), *s0.Omega]
    t = s0.t
    outs = [(t, control(t, _state(t, y)))]
    for _ in range(round((t1 - s0.t) / dt)):
        k1 = _derivative(t, y, control, drag)
        k2 = _derivative(t + dt / 2, [a + dt / 2 * b for a, b in zip(y, k1, strict=True)], control, drag)
        k3 = _derivative(t + dt / 2, [a + dt / 2 * b for a, b in zip(y, k2, strict=True)], control, drag)
        k4 = _derivative(t + dt, [a + dt * b for a, b in zip(y, k3, strict=True)], control, drag)
        y = [a + dt / 6 * (b + 2 * c + 2 * d + e) for a, b, c, d, e in zip(y, k1, k2, k3, k4, strict=True)]
        t += dt
        outs.append((t, control(t, _state(t, y))))
    return outs


def _weave(t: float) -> TrajectoryPoint:
    """A velocity reference with all three derivatives non-zero: v_d = (1 + 0.5 t, 0.2 sin 2 pi t, -0.1 cos t)."""
    w = 2 * math.pi
    return TrajectoryPoint(
        v=(1 + 0.5 * t, 0.2 * math.sin(w * t), -0.1 * math.cos(t)),
        a=(0.5, 0.2 * w * math.cos(w * t), 0.1 * math.sin(t)),
        j=(0.0, -0.2 * w * w * math.sin(w * t), 0.1 * math.cos(t)),
        s=(0.0, -0.2 * w**3 * math.cos(w * t), -0.1 * math.sin(t)),
        b1=(1.0, 0.3 * math.sin(t), 0.0),
        b1_dot=(0.0, 0.3 * math.cos(t), 0.0),
        b1_ddot=(0.0, -0.3 * math.sin(t), 0.0),
    )


_helix = CASES["helix"].phases[0].reference  # CDC Case I: x_d up to snap and b1d up to b1d'' in closed form
CASE_II_R0 = CASES["recovery"].initial.R  # 178.2 degrees about e1, re-orthonormalised

TUMBLING = RigidBodyState(v=(0.5, -1.0, 0.3), R=so3_exp((0.4, -0.7, 1.2)), Omega=(1.0, -2.0, 0.5))

# name: (control, initial state, the plant's drag); with drag the controller models the very drag of the plant.
CLOSED_LOOPS: dict[str, tuple[Control, RigidBodyState, float]] = {
    "helix from rest (position mode)": (
        lambda t, s: position_control(s, _helix(t), LEE2010_VEHICLE, LEE2010_GAINS),
        RigidBodyState(),
        0.0,
    ),
    "recovery from 178 degrees (position mode)": (
        lambda t, s: position_control(s, TrajectoryPoint(), LEE2010_VEHICLE, LEE2010_GAINS),
        RigidBodyState(R=CASE_II_R0),
        0.0,
    ),
    "weave from a tumble (velocity mode)": (
        lambda t, s: velocity_control(s, _weave(t), LEE2010_VEHICLE, LEE2010_GAINS),
        TUMBLING,
        0.0,
    ),
    "helix from a tumble with drag (position mode)": (
        lambda t, s: position_control(s, _helix(t), DRAG_VEHICLE, LEE2010_GAINS),
        TUMBLING,
        DRAG,
    ),
    "weave from a tumble with drag (velocity mode)": (
        lambda t, s: velocity_control(s, _weave(t), DRAG_VEHICLE, LEE2010_GAINS),
        TUMBLING,
        DRAG,
    ),
}


def _close(a: Vec3, b: Vec3, rel: float, abs_: float) -> bool:
    scale = max(math.hypot(*a), math.hypot(*b))
    return all(abs(x - y) <= rel * scale + abs_ for x, y in zip(a, b, strict=True))


def _d5(f_2: float, f_1: float, f1: float, f2: float, h: float) -> float:
    """Five-point central difference, error O(h^4)."""
    return (f_2 - 8.0 * f_1 + 8.0 * f1 - f2) / (12.0 * h)


@pytest.mark.parametrize("name", list(CLOSED_LOOPS))
def test_omega_c_and_its_derivative_are_the_time_derivatives_of_R_c(name: str) -> None:
    control, s0, drag = CLOSED_LOOPS[name]
    dt = 1e-3
    outs = [o for _, o in _closed_loop(control, s0, 1.2, dt, drag)]
    checked = 0
    largest = 0.0
    for k in range(2, len(outs) - 2, 37):
        o_2, o_1, now, o1, o2 = outs[k - 2 : k + 3]
        dR = tuple(
            tuple(_d5(o_2.R_c[i][j], o_1.R_c[i][j], o1.R_c[i][j], o2.R_c[i][j], dt) for j in range(3)) for i in range(3)
        )
        S = matmul(transpose(now.R_c), dR)  # type: ignore[arg-type]  # hat(Omega_c) = R_c^T R_c'
        fd_Omega = (0.5 * (S[2][1] - S[1][2]), 0.5 * (S[0][2] - S[2][0]), 0.5 * (S[1][0] - S[0][1]))
        fd_dOmega = tuple(_d5(o_2.Omega_c[i], o_1.Omega_c[i], o1.Omega_c[i], o2.Omega_c[i], dt) for i in range(3))
        assert _close(now.Omega_c, fd_Omega, 1e-6, 1e-7), (k, now.Omega_c, fd_Omega)
        assert _close(now.dOmega_c, fd_dOmega, 1e-6, 1e-6), (k, now.dOmega_c, fd_dOmega)  # type: ignore[arg-type]
        largest = max(largest, math.hypot(*now.Omega_c))
        checked += 1
    assert checked > 25
    assert largest > 0.5  # the check ran where R_c actually turns, not on a trivially constant command


# --- linear drag (an addition to the papers): the feed-forward drag v_d, and drag = 0 is the papers' law exactly


def test_drag_feed_forward_is_the_drag_at_the_reference_velocity() -> None:
    """Level, on the reference, flying 2 m/s north and 1 m/s up: the thrust vector leans north against the drag and
    grows by the drag of the climb; the measured velocity plays no part in it (only e_v feedback sees it)."""
    v_d = (2.0, 0.0, -1.0)
    at_speed = RigidBodyState(v=v_d)
    out = position_control(at_speed, TrajectoryPoint(v=v_d), DRAG_VEHICLE, LEE2010_GAINS)
    u = (-DRAG * 2.0, 0.0, M * G + DRAG)  # f b3c = -A = m g e3 - drag v_d, and the thrust pushes along -b3
    n = math.hypot(*u)
    assert column(out.R_c, 2) == pytest.approx(tuple(c / n for c in u), abs=1e-15)
    assert -column(out.R_c, 2)[0] > 0.0  # thrust leans north
    assert out.f == pytest.approx(u[2])  # measured along the current, level thrust axis
    without = position_control(at_speed, TrajectoryPoint(v=v_d), LEE2010_VEHICLE, LEE2010_GAINS)
    assert column(without.R_c, 2) == pytest.approx((0.0, 0.0, 1.0), abs=1e-15)
    assert without.f == pytest.approx(M * G)
    still = RigidBodyState()
    with_ff = position_control(still, TrajectoryPoint(v=v_d), DRAG_VEHICLE, LEE2010_GAINS)
    no_ff = position_control(still, TrajectoryPoint(v=v_d), LEE2010_VEHICLE, LEE2010_GAINS)
    assert with_ff.f - no_ff.f == pytest.approx(-DRAG * v_d[2])  # the same feed-forward at rest


_V_D = (1.0, -0.5, -0.3)  # m/s: north, west and up


@pytest.mark.parametrize("mode", ["position", "velocity"])
@pytest.mark.slow
def test_drag_feed_forward_removes_the_steady_error_of_a_constant_velocity_reference(mode: str) -> None:
    """The plant has drag. With the feed-forward and the chain along the model with drag the error goes to zero.
    The papers' law leaves at least the steady error that drag alone would (a position reference lags by
    drag v_d / k_x, a velocity reference settles short by drag v_d / (k_v + drag)); in fact more, because its chain
    differentiates R_c along a model without drag and so commands an Omega_c that holds the attitude off R_c."""
    law = position_control if mode == "position" else velocity_control

    def ref(t: float) -> TrajectoryPoint:
        return TrajectoryPoint(x=(_V_D[0] * t, _V_D[1] * t, _V_D[2] * t), v=_V_D)

    finals = {}
    for vehicle in (DRAG_VEHICLE, LEE2010_VEHICLE):
        outs = _closed_loop(lambda t, s, v=vehicle: law(s, ref(t), v, LEE2010_GAINS), RigidBodyState(), 6.0, 2e-3, DRAG)
        finals[vehicle.drag] = outs[-1][1]
    with_ff, without_ff = finals[DRAG], finals[0.0]
    assert math.hypot(*with_ff.e_v) < 1e-6
    assert math.hypot(*with_ff.e_x) < 1e-6
    assert with_ff.Psi < 1e-12
    k = LEE2010_GAINS.k_x[0] if mode == "position" else LEE2010_GAINS.k_v[0] + DRAG
    error = without_ff.e_x if mode == "position" else without_ff.e_v
    assert math.hypot(*error) > DRAG * math.hypot(*_V_D) / k
    assert without_ff.Psi > 1e-3


def _drag_free_outputs() -> Iterator[ControlOutput]:
    """Position- and velocity-mode outputs over seeded random states, references, vehicles and gains, and at rest
    (exact zeros everywhere), all with the default drag = 0."""
    rng = random.Random(2010)

    def vec(s: float) -> Vec3:
        return (rng.uniform(-s, s), rng.uniform(-s, s), rng.uniform(-s, s))

    for _ in range(300):
        state = RigidBodyState(0.0, vec(5), vec(3), so3_exp(vec(2)), vec(4))
        ref = TrajectoryPoint(vec(5), vec(3), vec(5), vec(10), vec(30), vec(1), vec(1), vec(1))
        vehicle = VehicleParams(
            rng.uniform(0.5, 5), (rng.uniform(0.01, 0.1), rng.uniform(0.01, 0.1), rng.uniform(0.01, 0.1))
        )
        gains = Gains(*(tuple(rng.uniform(0.1, 50) for _ in range(3)) for _ in range(4)))  # type: ignore[arg-type]
        for law in (position_control, velocity_control):
            yield law(state, ref, vehicle, gains)
    yield position_control(RigidBodyState(), TrajectoryPoint(), LEE2010_VEHICLE, LEE2010_GAINS)
    yield velocity_control(RigidBodyState(), TrajectoryPoint(), LEE2010_VEHICLE, LEE2010_GAINS)


def test_without_drag_the_outputs_are_those_of_the_papers_law_bit_for_bit() -> None:
    """The digest was taken from the controller before the drag extension (commit 250b1f1): adding the drag terms
    must not change a single bit of any output, zeros and their signs included, when drag = 0."""
    digest = hashlib.sha256()
    for o in _drag_free_outputs():
        values = [o.f, o.Psi, *o.M, *o.Omega_c, *o.dOmega_c, *o.e_x, *o.e_v, *o.e_R, *o.e_Omega]
        values += [c for row in o.R_c for c in row]
        digest.update(struct.pack(f"<{len(values)}d", *values))
    assert digest.hexdigest() == "9f126717f7b11d35fe88885b5b7b924bcfc4e5f17fcc1a9bc765eed69366e74d"


# --- attitude mode: J e_Omega' = -k_R e_R - k_Omega e_Omega and Psi' = e_R . e_Omega along the closed loop


def _tumbling_attitude(t: float) -> AttitudePoint:
    """R_d = Rz(1.3 t) Ry(0.8 sin t): Omega_d = Ry^T (0, 0, 1.3) + (0, 0.8 cos t, 0) with its exact derivative."""
    a, b = 1.3, 0.8
    beta, dbeta, ddbeta = b * math.sin(t), b * math.cos(t), -b * math.sin(t)
    Rz = so3_exp((0.0, 0.0, a * t))
    Ry = so3_exp((0.0, beta, 0.0))
    w1 = (-math.sin(beta) * a, 0.0, math.cos(beta) * a)  # Ry^T (0, 0, a)
    Omega = (w1[0], dbeta, w1[2])
    w2 = (0.0, dbeta, 0.0)
    rot = cross(w2, w1)
    dOmega = (-rot[0], ddbeta - rot[1], -rot[2])
    return AttitudePoint(matmul(Rz, Ry), Omega, dOmega)


def test_attitude_closed_loop_error_dynamics_and_psi_rate() -> None:
    def control(t: float, s: RigidBodyState) -> ControlOutput:
        return attitude_control(s, _tumbling_attitude(t), M * G, LEE2010_VEHICLE, LEE2010_GAINS)

    dt = 1e-3
    s0 = RigidBodyState(R=so3_exp((1.5, -1.0, 0.5)), Omega=(2.0, -3.0, 1.0))
    outs = _closed_loop(control, s0, 1.0, dt)
    kR, kO = LEE2010_GAINS.k_R, LEE2010_GAINS.k_Omega
    for k in range(2, len(outs) - 2, 23):
        o_2, o_1, now, o1, o2 = (o for _, o in outs[k - 2 : k + 3])
        de = [_d5(o_2.e_Omega[i], o_1.e_Omega[i], o1.e_Omega[i], o2.e_Omega[i], dt) for i in range(3)]
        lhs = (J[0] * de[0], J[1] * de[1], J[2] * de[2])
        rhs = tuple(-kR[i] * now.e_R[i] - kO[i] * now.e_Omega[i] for i in range(3))
        assert _close(lhs, rhs, 1e-6, 1e-8), (k, lhs, rhs)  # type: ignore[arg-type]
        dPsi = _d5(o_2.Psi, o_1.Psi, o1.Psi, o2.Psi, dt)
        expected = sum(a * b for a, b in zip(now.e_R, now.e_Omega, strict=True))
        assert dPsi == pytest.approx(expected, rel=1e-6, abs=1e-6)  # Psi' runs up to 3 per second here
    # and the loop converges from 1.9 rad away while the reference keeps turning
    assert outs[0][1].Psi > 0.8
    assert outs[-1][1].Psi < 1e-2 * outs[0][1].Psi


def test_attitude_mode_passes_the_reference_and_thrust_through() -> None:
    ref = _tumbling_attitude(0.4)
    out = attitude_control(RigidBodyState(), ref, -12.5, LEE2010_VEHICLE, LEE2010_GAINS)
    assert out.f == -12.5
    assert (out.R_c, out.Omega_c, out.dOmega_c) == (ref.R, ref.Omega, ref.dOmega)
    assert out.e_x == out.e_v == (0.0, 0.0, 0.0)


# --- conventions: NED world, FRD body, R body -> world; cases chosen so that any sign slip fails


def _rotation_error(A: Mat3, B: Mat3) -> float:
    return max(abs(A[i][j] - B[i][j]) for i in range(3) for j in range(3))


def test_hover_is_identity_attitude_with_weight_thrust_and_no_torque() -> None:
    out = position_control(
        RigidBodyState(x=(2.0, -1.0, -5.0)), TrajectoryPoint(x=(2.0, -1.0, -5.0)), LEE2010_VEHICLE, LEE2010_GAINS
    )
    assert out.f == pytest.approx(M * G)
    assert _rotation_error(out.R_c, IDENTITY) < 1e-15
    assert pytest.approx((0.0, 0.0, 0.0), abs=1e-12) == out.M
    assert out.Psi == pytest.approx(0.0, abs=1e-15)


def test_target_north_and_east_tilts_nose_down_and_right_wing_down() -> None:
    """Target 20 cm north and 10 cm east of a level vehicle facing north: fly forward and to the right."""
    out = position_control(RigidBodyState(), TrajectoryPoint(x=(0.2, 0.1, 0.0)), LEE2010_VEHICLE, LEE2010_GAINS)
    nose, right, down = column(out.R_c, 0), column(out.R_c, 1), column(out.R_c, 2)
    assert nose[2] > 0.0  # nose below the horizon (NED z is down)
    assert right[2] > 0.0  # right wing below the horizon
    assert nose[2] > 1.5 * right[2]  # pitch about twice the roll, as 20 cm is twice 10 cm
    thrust_dir = tuple(-c for c in down)  # thrust pushes along -b3
    assert thrust_dir[0] > thrust_dir[1] > 0.0 > thrust_dir[2]  # north, east, up
    # torques that start that motion: pitch nose down (negative about FRD y), roll right (positive about FRD x)
    assert out.M[1] < 0.0 < out.M[0]
    assert out.f == pytest.approx(M * G)  # the desired force measured along the current (level) thrust axis


def test_target_south_pitches_nose_up_and_target_below_reduces_thrust() -> None:
    out = position_control(RigidBodyState(), TrajectoryPoint(x=(-1.0, 0.0, 0.5)), LEE2010_VEHICLE, LEE2010_GAINS)
    assert column(out.R_c, 0)[2] < 0.0  # nose up to fly backwards
    assert out.M[1] > 0.0
    assert out.f < M * G  # target 0.5 m below (NED +z): less thrust


def test_heading_follows_b1d_east_with_a_positive_yaw_torque() -> None:
    out = position_control(RigidBodyState(), TrajectoryPoint(b1=(0.0, 1.0, 0.0)), LEE2010_VEHICLE, LEE2010_GAINS)
    assert column(out.R_c, 0) == pytest.approx((0.0, 1.0, 0.0), abs=1e-15)  # nose east
    assert column(out.R_c, 1) == pytest.approx((-1.0, 0.0, 0.0), abs=1e-15)  # right wing west
    assert out.M[2] > 0.0  # yaw clockwise seen from above = positive about FRD z
    assert out.Psi == pytest.approx(1.0)


def test_upside_down_vehicle_gets_negative_thrust() -> None:
    out = position_control(RigidBodyState(R=CASE_II_R0), TrajectoryPoint(), LEE2010_VEHICLE, LEE2010_GAINS)
    assert out.f < 0.0
    assert out.f == pytest.approx(-M * G * 0.9995, rel=1e-4)
    assert out.Psi == pytest.approx(1.9995, abs=2e-4)


# --- degenerate inputs: zero desired force, heading along the thrust axis


def _assert_finite(out: ControlOutput) -> None:
    values = [out.f, out.Psi, *out.M, *out.Omega_c, *out.dOmega_c, *out.e_x, *out.e_v, *out.e_R, *out.e_Omega]
    values += [c for row in out.R_c for c in row]
    assert all(math.isfinite(v) for v in values), out


def _assert_rotation(R: Mat3) -> None:
    RtR = matmul(transpose(R), R)
    assert _rotation_error(RtR, IDENTITY) < 1e-9
    det = (
        R[0][0] * (R[1][1] * R[2][2] - R[1][2] * R[2][1])
        - R[0][1] * (R[1][0] * R[2][2] - R[1][2] * R[2][0])
        + R[0][2] * (R[1][0] * R[2][1] - R[1][1] * R[2][0])
    )
    assert det == pytest.approx(1.0)


TUMBLE = RigidBodyState(R=so3_exp((0.3, -0.2, 2.0)), Omega=(0.5, -1.0, 2.0))


def _free_fall_ref(scale: float, b1: Vec3 = (1.0, 0.0, 0.0)) -> TrajectoryPoint:
    """x_d'' = scale * g e3: the desired force is (1 - scale) m g, zero for scale = 1."""
    return TrajectoryPoint(
        a=(0.0, 0.0, scale * G), j=(0.3, -0.2, 0.1), s=(1.0, 2.0, -1.0), b1=b1, b1_dot=(0.0, 1.0, 0.0)
    )


def test_zero_desired_force_keeps_the_current_thrust_axis() -> None:
    out = position_control(TUMBLE, _free_fall_ref(1.0), LEE2010_VEHICLE, LEE2010_GAINS)
    _assert_finite(out)
    _assert_rotation(out.R_c)
    assert out.f == 0.0
    assert column(out.R_c, 2) == pytest.approx(column(TUMBLE.R, 2), abs=1e-15)


@pytest.mark.parametrize("scale", [1.0 - 1e-12, 1.0 - 1e-7, 1.0 + 9e-7, 1.0 - 1.1e-6, 1.0 + 1e-5, 1.0 - 1e-3])
def test_nearly_zero_desired_force_is_finite_on_both_sides_of_the_threshold(scale: float) -> None:
    out = position_control(TUMBLE, _free_fall_ref(scale), LEE2010_VEHICLE, LEE2010_GAINS)
    _assert_finite(out)
    _assert_rotation(out.R_c)
    if abs(1.0 - scale) > 1e-6:  # outside the fallback the axis is the force direction, whatever its size
        sign = 1.0 if scale < 1.0 else -1.0
        assert column(out.R_c, 2) == pytest.approx((0.0, 0.0, sign), abs=1e-9)


@pytest.mark.parametrize(
    ("b1", "fallback"),
    [
        ((0.0, 0.0, 1.0), True),
        ((0.0, 0.0, -3.0), True),
        ((0.0, 0.0, 0.0), True),
        ((1e-9, 0.0, 1.0), True),
        ((1e-300, 0.0, 0.0), True),  # |b1d|^2 underflows: treated as no heading at all
        ((1e-5, 0.0, 1.0), False),
        ((1e-150, 0.0, 0.0), False),
    ],
)
def test_heading_along_the_thrust_axis_keeps_the_current_heading(b1: Vec3, fallback: bool) -> None:
    yawed = RigidBodyState(R=so3_exp((0.0, 0.0, 0.7)), Omega=(0.0, 0.0, 0.4))
    ref = TrajectoryPoint(b1=b1, b1_dot=(0.5, 0.0, 0.0), b1_ddot=(0.0, -0.2, 0.0))
    out = position_control(yawed, ref, LEE2010_VEHICLE, LEE2010_GAINS)
    _assert_finite(out)
    _assert_rotation(out.R_c)
    assert column(out.R_c, 2) == pytest.approx((0.0, 0.0, 1.0), abs=1e-15)
    if fallback:  # the current heading, and no turn commanded
        assert _rotation_error(out.R_c, yawed.R) < 1e-12
        assert out.Omega_c == pytest.approx((0.0, 0.0, 0.0), abs=1e-12)
    else:  # the horizontal part of b1d, however small, is the heading, exactly as the law says
        assert column(out.R_c, 0) == pytest.approx((1.0, 0.0, 0.0), abs=1e-9)


def test_fallback_heading_when_the_nose_is_also_along_the_thrust_axis() -> None:
    """Vehicle pitched 90 degrees nose down, desired thrust axis down, b1d down: nose and b1d are both useless."""
    nose_down = RigidBodyState(R=so3_exp((0.0, -math.pi / 2, 0.0)))
    out = position_control(nose_down, TrajectoryPoint(b1=(0.0, 0.0, 1.0)), LEE2010_VEHICLE, LEE2010_GAINS)
    _assert_finite(out)
    _assert_rotation(out.R_c)
    assert column(out.R_c, 1) == pytest.approx(column(nose_down.R, 1), abs=1e-12)  # keeps the current right wing


def test_both_degeneracies_at_once_and_a_non_rotation_attitude_stay_finite() -> None:
    for R in (TUMBLE.R, ((0.0,) * 3,) * 3):
        s = RigidBodyState(R=R, Omega=TUMBLE.Omega)  # type: ignore[arg-type]
        out = position_control(s, _free_fall_ref(1.0, b1=(0.0, 0.0, 0.0)), LEE2010_VEHICLE, LEE2010_GAINS)
        _assert_finite(out)
        _assert_rotation(out.R_c)


# --- random finite inputs

coord = st.floats(-1e3, 1e3, allow_nan=False)
vec = st.tuples(coord, coord, coord)
rate = st.tuples(*(st.floats(-1e2, 1e2),) * 3)
positive = st.floats(1e-2, 1e3)
quat = st.tuples(*(st.floats(-1.0, 1.0),) * 4).filter(lambda q: sum(c * c for c in q) > 1e-3)


@st.composite
def cases(draw: st.DrawFn) -> tuple[RigidBodyState, TrajectoryPoint, VehicleParams, Gains]:
    state = RigidBodyState(draw(coord), draw(vec), draw(vec), quat_to_rot(draw(quat)), draw(rate))
    ref = TrajectoryPoint(*(draw(vec) for _ in range(8)))
    vehicle = VehicleParams(
        draw(st.floats(0.1, 100.0)), draw(st.tuples(*(st.floats(1e-3, 10.0),) * 3)), drag=draw(st.floats(0.0, 1e2))
    )
    gains = Gains(*(draw(st.tuples(positive, positive, positive)) for _ in range(4)))
    return state, ref, vehicle, gains


_TINY_HEADING = (  # found by this test: |b3c x b1d|^2 was 2e-309 and its cube underflowed to 0 (NaN moments)
    RigidBodyState(0.0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), ((-1.0, 0.0, 0.0), (0.0, -1.0, 0.0), (0.0, 0.0, 1.0))),
    TrajectoryPoint((0.0, 0.0, 0.0), b1=(0.0, 4.802219316750713e-155, 0.0), b1_dot=(0.0, 1.0, 0.0)),
    VehicleParams(1.0, (1.0, 1.0, 1.0), 9.81, 0.0),
    Gains((1.0,) * 3, (1.0,) * 3, (1.0,) * 3, (1.0,) * 3),
)


@settings(max_examples=300, deadline=None)
@given(cases())
@example(_TINY_HEADING)
@pytest.mark.slow
def test_outputs_are_finite_for_random_finite_inputs(
    case: tuple[RigidBodyState, TrajectoryPoint, VehicleParams, Gains],
) -> None:
    state, ref, vehicle, gains = case
    for out in (position_control(*case), velocity_control(*case)):
        _assert_finite(out)
        _assert_rotation(out.R_c)
    att = AttitudePoint(quat_to_rot((0.3, -0.5, 0.1, 0.8)), ref.v, ref.a)
    _assert_finite(attitude_control(state, att, ref.x[0], vehicle, gains))


# --- modes and parameters


def test_velocity_mode_ignores_position_and_reports_no_position_error() -> None:
    s = RigidBodyState(x=(5.0, -3.0, -2.0), v=(1.0, 0.5, 0.0), R=so3_exp((0.1, 0.0, 0.2)))
    ref = _weave(0.3)
    out = velocity_control(s, ref, LEE2010_VEHICLE, LEE2010_GAINS)
    moved = velocity_control(
        s,
        TrajectoryPoint(
            x=(100.0, 0.0, 0.0), v=ref.v, a=ref.a, j=ref.j, s=ref.s, b1=ref.b1, b1_dot=ref.b1_dot, b1_ddot=ref.b1_ddot
        ),
        LEE2010_VEHICLE,
        LEE2010_GAINS,
    )
    assert out == moved
    assert out.e_x == (0.0, 0.0, 0.0)
    assert out.e_v == pytest.approx((1.0 - ref.v[0], 0.5 - ref.v[1], -ref.v[2]))


def test_velocity_mode_at_matched_velocity_hovers_against_gravity_plus_feed_forward() -> None:
    ref = TrajectoryPoint(v=(1.0, 0.0, 0.0), a=(0.0, 0.0, -1.0))  # accelerate upwards at 1 m/s^2
    out = velocity_control(RigidBodyState(v=(1.0, 0.0, 0.0)), ref, LEE2010_VEHICLE, LEE2010_GAINS)
    assert out.f == pytest.approx(M * (G + 1.0))
    assert _rotation_error(out.R_c, IDENTITY) < 1e-15


def test_paper_constants_and_parameter_checks() -> None:
    assert VehicleParams(4.34, (0.0820, 0.0845, 0.1377), 9.81) == LEE2010_VEHICLE
    assert LEE2010_GAINS.k_x == (16 * 4.34,) * 3 and LEE2010_GAINS.k_v == (5.6 * 4.34,) * 3
    assert LEE2010_GAINS.k_R == (8.81,) * 3 and LEE2010_GAINS.k_Omega == (2.54,) * 3
    assert Gains.scalar(1.0, 2.0, 3.0, 4.0) == Gains((1.0,) * 3, (2.0,) * 3, (3.0,) * 3, (4.0,) * 3)
    with pytest.raises(ValueError, match="mass"):
        VehicleParams(0.0, (1.0, 1.0, 1.0))
    with pytest.raises(ValueError, match="inertia"):
        VehicleParams(1.0, (1.0, -1.0, 1.0))
    for drag in (-0.1, math.inf, math.nan):
        with pytest.raises(ValueError, match="drag"):
            VehicleParams(1.0, (1.0, 1.0, 1.0), drag=drag)
    assert VehicleParams(1.0, (1.0, 1.0, 1.0)).drag == 0.0
