"""Property tests of ``offboard.geometry`` against numpy and the identities of Lee, Leok & McClamroch.

numpy is the independent check: every expected value here is computed with numpy matrices or from a closed form,
never with the function under test.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from offboard import geometry as g

# No deadline: the machine is shared and timing is noisy; speed is measured by benchmarks, not tests.
relaxed = settings(max_examples=150, deadline=None)

finite = st.floats(-10.0, 10.0, allow_nan=False, allow_infinity=False)
vec3 = st.tuples(finite, finite, finite)
mat3 = st.tuples(vec3, vec3, vec3)


@st.composite
def unit_vectors(draw: st.DrawFn) -> np.ndarray:
    v = np.array(draw(st.tuples(*[st.floats(-1.0, 1.0, allow_nan=False)] * 3)))
    n = np.linalg.norm(v)
    if n < 1e-3:
        v, n = np.array([0.3, -0.5, 0.8]), math.sqrt(0.98)
    return v / n


# Angles in [0, pi] with extra weight at and just below 180 degrees, where log and quaternion extraction are delicate.
angles = st.one_of(
    st.floats(0.0, math.pi),
    st.sampled_from([0.0, 1e-9, math.pi, math.pi - 1e-12, math.pi - 1e-9, math.pi - 1e-6, math.pi - 1e-3]),
)


@st.composite
def rotvecs(draw: st.DrawFn) -> tuple[np.ndarray, float]:
    """A rotation vector ``theta * a`` with ``theta`` in [0, pi], returned with its angle."""
    th = draw(angles)
    return th * draw(unit_vectors()), th


@st.composite
def rotations(draw: st.DrawFn) -> g.Mat3:
    return g.so3_exp(tuple(draw(rotvecs())[0]))


@st.composite
def unit_quats(draw: st.DrawFn) -> np.ndarray:
    q = np.array(draw(st.tuples(*[st.floats(-1.0, 1.0, allow_nan=False)] * 4)))
    n = np.linalg.norm(q)
    if n < 1e-3:
        q, n = np.array([0.1, 0.7, -0.2, 0.4]), math.sqrt(0.7)
    return q / n


def A(m: g.Mat3) -> np.ndarray:
    return np.array(m, dtype=float)


def np_hat(x: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -x[2], x[1]], [x[2], 0.0, -x[0]], [-x[1], x[0], 0.0]])


def np_vee(S: np.ndarray) -> np.ndarray:
    return np.array([S[2, 1], S[0, 2], S[1, 0]])


def np_rodrigues(th: float, a: np.ndarray) -> np.ndarray:
    return math.cos(th) * np.eye(3) + math.sin(th) * np_hat(a) + (1.0 - math.cos(th)) * np.outer(a, a)


def np_qmul(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Hamilton product of (w, x, y, z) quaternions."""
    pw, pv, qw, qv = p[0], p[1:], q[0], q[1:]
    return np.concatenate([[pw * qw - pv @ qv], pw * qv + qw * pv + np.cross(pv, qv)])


def np_qrotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``q (0, v) q*``: the active rotation of v by the unit quaternion q."""
    conj = q * np.array([1.0, -1.0, -1.0, -1.0])
    return np_qmul(np_qmul(q, np.concatenate([[0.0], v])), conj)[1:]


def close(a: object, b: object, tol: float = 1e-12) -> bool:
    return bool(np.allclose(np.asarray(a, dtype=float), np.asarray(b, dtype=float), rtol=0.0, atol=tol))


# --- hat / vee and the trace identities -------------------------------------------------------------------------


def test_hat_and_vee_on_a_written_out_case():
    # hat(x) = [[0, -z, y], [z, 0, -x], [-y, x, 0]], the matrix of y -> x × y, written out by hand
    assert g.hat((1.0, 2.0, 3.0)) == ((0.0, -3.0, 2.0), (3.0, 0.0, -1.0), (-2.0, 1.0, 0.0))
    assert g.vee(((0.0, -3.0, 2.0), (3.0, 0.0, -1.0), (-2.0, 1.0, 0.0))) == (1.0, 2.0, 3.0)
    # e1 × e2 = e3, e2 × e3 = e1, e3 × e1 = e2
    e1, e2, e3 = np.eye(3)
    assert np.array_equal(A(g.hat(tuple(e1))) @ e2, e3)
    assert np.array_equal(A(g.hat(tuple(e2))) @ e3, e1)
    assert np.array_equal(A(g.hat(tuple(e3))) @ e1, e2)


@relaxed
@given(vec3, vec3)
def test_hat_is_the_cross_product(x, y):
    # g.hat's matrix times y by numpy's product, against numpy's cross product: no geometry helper on either side
    assert close(A(g.hat(x)) @ np.array(y), np.cross(x, y), 1e-12)
    assert close(g.cross(x, y), np.cross(x, y), 1e-12)


@relaxed
@given(vec3)
def test_vee_inverts_hat_and_hat_is_skew(x):
    H = A(g.hat(x))
    assert g.vee(g.hat(x)) == x
    assert np.array_equal(H.T, -H) and np.array_equal(np.diag(H), np.zeros(3))
    # hat(x) x = x × x = 0: x spans its kernel
    assert close(H @ np.array(x), np.zeros(3), 1e-12)


@relaxed
@given(mat3, vec3)
def test_vee_of_a_skew_matrix_is_the_vector_of_its_cross_product(m, x):
    """For any skew S, S y = vee(S) × y: vee reads the vector a skew matrix crosses with, whatever made S."""
    M = A(m)
    S = M - M.T
    w = np.array(g.vee(tuple(map(tuple, S))))
    assert close(S @ np.array(x), np.cross(w, x), 1e-9)


@relaxed
@given(vec3, vec3)
def test_trace_of_hat_product_is_minus_twice_dot(x, y):
    assert math.isclose(-0.5 * np.trace(A(g.hat(x)) @ A(g.hat(y))), float(np.dot(x, y)), abs_tol=1e-10)


@relaxed
@given(mat3, vec3)
def test_trace_of_A_hat_x(m, x):
    """tr(A hat(x)) = -x . vee(A - A^T), with the products by numpy and hat and vee from offboard.geometry."""
    M = A(m)
    lhs = np.trace(M @ A(g.hat(x)))
    skew = tuple(map(tuple, M - M.T))
    assert math.isclose(lhs, -float(np.dot(x, g.vee(skew))), abs_tol=1e-9)


@relaxed
@given(mat3, vec3)
def test_hat_x_A_plus_A_transpose_hat_x(m, x):
    """hat(x) A + A^T hat(x) = hat((tr(A) I - A) x), both sides made with offboard.geometry's hat."""
    M, xv = A(m), np.array(x)
    H = A(g.hat(x))
    lhs = H @ M + M.T @ H
    assert close(lhs, A(g.hat(tuple((np.trace(M) * np.eye(3) - M) @ xv))), 1e-9)


@relaxed
@given(rotations(), vec3)
def test_rotation_conjugates_hat(R, x):
    lhs = A(g.matmul(g.matmul(R, g.hat(x)), g.transpose(R)))
    assert close(lhs, A(g.hat(g.matvec(R, x))), 1e-12)


@relaxed
@given(mat3, mat3, vec3)
def test_matrix_helpers_match_numpy(m, n, x):
    M, N = A(m), A(n)
    assert close(A(g.matmul(m, n)), M @ N, 1e-11)
    assert close(g.matvec(m, x), M @ np.array(x), 1e-11)
    assert close(g.matTvec(m, x), M.T @ np.array(x), 1e-11)
    assert close(A(g.transpose(m)), M.T, 0.0)
    assert g.trace(m) == pytest.approx(np.trace(M), abs=1e-12)
    assert close(A(g.from_columns(*[tuple(M[:, j]) for j in range(3)])), M, 0.0)
    assert all(g.column(m, j) == tuple(M[:, j]) for j in range(3))


# --- SO(3) exponential and logarithm ------------------------------------------------------------------------------


@relaxed
@given(rotvecs())
def test_exp_is_rodrigues(wt):
    w, th = wt
    a = w / th if th > 0 else np.array([1.0, 0.0, 0.0])
    R = A(g.so3_exp(tuple(w)))
    assert close(R, np_rodrigues(th, a), 1e-12)
    assert close(R.T @ R, np.eye(3), 1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-12)


@relaxed
@given(st.tuples(*[st.floats(-1e-7, 1e-7)] * 3))
def test_exp_near_zero_uses_the_series_without_loss(w):
    assert close(A(g.so3_exp(w)), np.eye(3) + np_hat(np.array(w)) + 0.5 * np_hat(np.array(w)) @ np_hat(np.array(w)))


@relaxed
@given(rotvecs())
def test_log_inverts_exp_up_to_and_at_180_degrees(wt):
    w, th = wt
    log = np.array(g.so3_log(g.so3_exp(tuple(w))))
    if th < math.pi - 1e-9:
        assert close(log, w, 1e-8)
    else:
        # At 180 degrees +w and -w are the same rotation: either is a correct logarithm.
        assert close(log, w, 1e-6) or close(log, -w, 1e-6)
        assert np.linalg.norm(log) == pytest.approx(math.pi, abs=1e-6)


@relaxed
@given(rotations())
def test_exp_inverts_log(R):
    w = g.so3_log(R)
    assert g.norm(w) <= math.pi + 1e-12
    assert close(A(g.so3_exp(w)), A(R), 1e-12)


def test_log_of_a_half_turn_about_each_axis():
    for axis in np.eye(3):
        R = tuple(map(tuple, np_rodrigues(math.pi, axis)))
        assert close(np.abs(g.so3_log(R)), math.pi * axis, 1e-12)


# --- quaternions ------------------------------------------------------------------------------------------------


@relaxed
@given(unit_quats(), vec3)
def test_quat_to_rot_rotates_like_the_quaternion_product(q, v):
    assert close(g.matvec(g.quat_to_rot(tuple(q)), v), np_qrotate(q, np.array(v)), 1e-11)


@relaxed
@given(unit_quats(), st.floats(0.1, 10.0))
def test_quat_to_rot_normalises_and_q_and_minus_q_agree(q, s):
    R = A(g.quat_to_rot(tuple(q)))
    assert close(A(g.quat_to_rot(tuple(s * q))), R, 1e-12)
    assert close(A(g.quat_to_rot(tuple(-q))), R, 0.0)


@relaxed
@given(unit_quats(), unit_quats())
def test_quaternion_product_is_matrix_product(p, q):
    Rp, Rq = A(g.quat_to_rot(tuple(p))), A(g.quat_to_rot(tuple(q)))
    assert close(A(g.quat_to_rot(tuple(np_qmul(p, q)))), Rp @ Rq, 1e-12)


@relaxed
@given(unit_quats())
def test_rot_to_quat_round_trip_is_canonical(q):
    r = np.array(g.rot_to_quat(g.quat_to_rot(tuple(q))))
    assert r[0] >= 0.0
    assert np.linalg.norm(r) == pytest.approx(1.0, abs=1e-14)
    canonical = q if q[0] > 0 else -q
    if abs(q[0]) > 1e-9:
        assert close(r, canonical, 1e-12)
    else:
        assert close(r, q, 1e-9) or close(r, -q, 1e-9)


@relaxed
@given(rotations())
def test_quat_to_rot_inverts_rot_to_quat(R):
    assert close(A(g.quat_to_rot(g.rot_to_quat(R))), A(R), 1e-12)


@relaxed
@given(unit_vectors())
def test_half_turn_quaternions(a):
    q = np.concatenate([[0.0], a])
    r = np.array(g.rot_to_quat(tuple(map(tuple, np_rodrigues(math.pi, a)))))
    assert close(r, q, 1e-12) or close(r, -q, 1e-12)


def test_quaternion_of_90_degree_yaw_points_body_forward_east():
    c = math.sqrt(0.5)
    R = g.quat_to_rot((c, 0.0, 0.0, c))
    assert close(g.matvec(R, (1.0, 0.0, 0.0)), (0.0, 1.0, 0.0))  # forward -> east
    assert close(g.matvec(R, (0.0, 1.0, 0.0)), (-1.0, 0.0, 0.0))  # right -> west
    assert close(g.rot_to_quat(((0.0, -1.0, 0.0), (1.0, 0.0, 0.0), (0.0, 0.0, 1.0))), (c, 0.0, 0.0, c))


def test_positive_roll_and_pitch_follow_frd_conventions():
    h = math.radians(30.0) / 2.0
    roll = g.quat_to_rot((math.cos(h), math.sin(h), 0.0, 0.0))
    pitch = g.quat_to_rot((math.cos(h), 0.0, math.sin(h), 0.0))
    assert g.matvec(roll, (0.0, 1.0, 0.0))[2] == pytest.approx(0.5)  # right wing down
    assert g.matvec(pitch, (1.0, 0.0, 0.0))[2] == pytest.approx(-0.5)  # nose up (NED z is down)


# --- Euler angles and yaw: numpy's elementary rotations are the oracle ---------------------------------------------


def np_rx(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def np_ry(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def np_rz(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def np_euler(roll: float, pitch: float, yaw: float) -> np.ndarray:
    return np_rz(yaw) @ np_ry(pitch) @ np_rx(roll)


def M(a: np.ndarray) -> g.Mat3:
    return tuple(tuple(float(v) for v in row) for row in a)  # type: ignore[return-value]


half_open = st.floats(-math.pi + 1e-6, math.pi, allow_nan=False)
inner_pitch = st.floats(-math.pi / 2 + 1e-3, math.pi / 2 - 1e-3, allow_nan=False)


@relaxed
@given(half_open, st.floats(-math.pi, math.pi), half_open)
def test_euler_to_rot_is_yaw_then_pitch_then_roll(roll, pitch, yaw):
    assert close(g.euler_to_rot(roll, pitch, yaw), np_euler(roll, pitch, yaw), 1e-15)


@relaxed
@given(half_open, inner_pitch, half_open)
def test_rot_to_euler_recovers_the_angles(roll, pitch, yaw):
    got = g.rot_to_euler(M(np_euler(roll, pitch, yaw)))
    wrapped = [math.remainder(a - b, 2.0 * math.pi) for a, b in zip(got, (roll, pitch, yaw), strict=True)]
    assert close(wrapped, (0.0, 0.0, 0.0), 1e-9)


@relaxed
@given(rotations())
def test_rot_to_euler_inverts_euler_to_rot_on_any_rotation(R):
    roll, pitch, yaw = g.rot_to_euler(R)
    assert -math.pi / 2 <= pitch <= math.pi / 2 and abs(roll) <= math.pi and abs(yaw) <= math.pi
    assert close(np_euler(roll, pitch, yaw), R, 1e-7)  # at worst 1e-8 from the gimbal-lock threshold


@pytest.mark.parametrize("pitch", [math.pi / 2, -math.pi / 2])
@pytest.mark.parametrize(("roll", "yaw"), [(0.0, 0.0), (0.4, 1.1), (-2.0, 2.9), (3.0, -0.3)])
def test_gimbal_lock_puts_the_turn_in_yaw(pitch, roll, yaw):
    R = M(np_euler(roll, pitch, yaw))
    got_roll, got_pitch, got_yaw = g.rot_to_euler(R)
    assert got_roll == 0.0 and got_pitch == pytest.approx(pitch, abs=1e-12)
    # Pitch up only yaw - roll is defined, pitch down only yaw + roll; the angles give the same rotation.
    turn = yaw - roll if pitch > 0 else yaw + roll
    assert math.remainder(got_yaw - turn, 2.0 * math.pi) == pytest.approx(0.0, abs=1e-12)
    assert close(np_euler(got_roll, got_pitch, got_yaw), R, 1e-12)


@pytest.mark.parametrize("eps", [1e-5, 1e-7, 1e-8, 1e-9, 1e-12])
@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_rot_to_euler_near_gimbal_lock_still_gives_the_rotation(eps, sign):
    R = M(np_euler(0.3, sign * (math.pi / 2 - eps), -1.2))
    assert close(np_euler(*g.rot_to_euler(R)), R, 3e-8)


def test_rot_to_euler_takes_rounding_past_vertical_and_keeps_nan():
    R = M(np_ry(math.pi / 2) * (1.0 + 1e-15))  # |R20| just above 1, which asin would refuse
    assert g.rot_to_euler(R)[1] == pytest.approx(math.pi / 2)
    nan = ((math.nan,) * 3,) * 3
    assert all(math.isnan(a) for a in g.rot_to_euler(nan))  # type: ignore[arg-type]


@relaxed
@given(rotations())
def test_rot_to_yaw_is_the_heading_of_the_nose(R):
    nose = A(R) @ np.array([1.0, 0.0, 0.0])
    if math.hypot(nose[0], nose[1]) > 1e-3:
        assert math.remainder(g.rot_to_yaw(R) - math.atan2(nose[1], nose[0]), 2.0 * math.pi) == pytest.approx(
            0.0, abs=1e-9
        )


@pytest.mark.parametrize("pitch", [math.pi / 2, -math.pi / 2])
def test_rot_to_yaw_of_a_vertical_nose_is_the_right_wing_less_90_degrees(pitch):
    R = np_euler(0.0, pitch, 0.8)
    wing = R @ np.array([0.0, 1.0, 0.0])
    assert g.rot_to_yaw(M(R)) == pytest.approx(math.atan2(wing[1], wing[0]) - math.pi / 2, abs=1e-12)


@relaxed
@given(half_open, st.tuples(finite, finite, finite))
def test_yaw_to_quat_turns_vectors_about_down(yaw, v):
    q = np.array(g.yaw_to_quat(yaw))
    assert np.linalg.norm(q) == pytest.approx(1.0, abs=1e-15) and q[0] >= 0.0
    assert close(np_qrotate(q, np.array(v)), np_rz(yaw) @ np.array(v), 1e-12)


def test_a_level_yaw_goes_round_through_every_helper():
    for yaw in np.linspace(-math.pi + 0.01, math.pi, 13):
        R = g.quat_to_rot(g.yaw_to_quat(yaw))
        assert g.rot_to_yaw(R) == pytest.approx(yaw, abs=1e-12)
        assert close(g.rot_to_euler(R), (0.0, 0.0, yaw), 1e-12)


def test_zero_quaternion_is_rejected():
    with pytest.raises(ValueError, match="zero norm"):
        g.quat_to_rot((0.0, 0.0, 0.0, 0.0))


# --- orthonormalize -----------------------------------------------------------------------------------------------


@relaxed
@given(rotations(), st.lists(st.floats(-1.0, 1.0), min_size=9, max_size=9), st.sampled_from([1e-9, 1e-5, 1e-3, 0.05]))
def test_orthonormalize_gives_the_nearest_rotation(R, noise, eps):
    M = A(R) + eps * np.array(noise).reshape(3, 3)
    U, _, Vt = np.linalg.svd(M)
    nearest = U @ Vt
    O = A(g.orthonormalize(tuple(map(tuple, M))))
    assert close(O, nearest, 1e-13)
    assert close(O.T @ O, np.eye(3), 1e-14)
    assert np.linalg.det(O) == pytest.approx(1.0, abs=1e-14)


@relaxed
@given(rotations())
def test_orthonormalize_keeps_rotations(R):
    assert close(A(g.orthonormalize(R)), A(R), 1e-15)


def test_orthonormalize_papers_case_ii_start_and_rejects_reflections():
    R0 = ((1.0, 0.0, 0.0), (0.0, -0.9995, -0.0314), (0.0, 0.0314, -0.9995))
    O = A(g.orthonormalize(R0))
    assert close(O.T @ O, np.eye(3), 1e-15)
    assert close(O, A(R0), 1e-5)
    with pytest.raises(ValueError, match="positive determinant"):
        g.orthonormalize(((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, -1.0)))


# --- attitude errors ----------------------------------------------------------------------------------------------


@relaxed
@given(rotations(), rotations())
def test_psi_and_e_R_match_their_definitions(R, Rd):
    E = A(Rd).T @ A(R)
    assert g.psi(R, Rd) == pytest.approx(0.5 * np.trace(np.eye(3) - E), abs=1e-12)
    assert close(g.e_R(R, Rd), 0.5 * np_vee(E - E.T), 1e-12)


@relaxed
@given(rotations(), rotvecs())
def test_psi_is_one_minus_cos_of_the_error_angle_and_e_R_is_sin_times_axis(Rd, wt):
    w, th = wt
    R = g.matmul(Rd, g.so3_exp(tuple(w)))  # R_d^T R = exp(hat(w))
    assert g.psi(R, Rd) == pytest.approx(1.0 - math.cos(th), abs=1e-12)
    assert close(g.e_R(R, Rd), math.sin(th) * (w / th if th > 0 else w), 1e-12)


def test_e_R_sign_on_an_asymmetric_case():
    # Vehicle yawed 30 degrees right of the desired heading: e_R points along +z (down), Psi = 1 - cos 30.
    R = g.so3_exp((0.0, 0.0, math.radians(30.0)))
    assert close(g.e_R(R, g.IDENTITY), (0.0, 0.0, 0.5))
    assert g.psi(R, g.IDENTITY) == pytest.approx(1.0 - math.cos(math.radians(30.0)))
    assert g.psi(g.so3_exp((math.pi, 0.0, 0.0)), g.IDENTITY) == pytest.approx(2.0)


@relaxed
@given(rotations(), vec3, rotations(), vec3)
def test_e_Omega_matches_its_definition(R, Om, Rd, Omd):
    expected = np.array(Om) - A(R).T @ A(Rd) @ np.array(Omd)
    assert close(g.e_Omega(R, Om, Rd, Omd), expected, 1e-11)


@relaxed
@given(rotations(), rotations(), st.tuples(*[st.floats(-3.0, 3.0)] * 3), st.tuples(*[st.floats(-3.0, 3.0)] * 3))
def test_error_kinematics_along_two_rotating_frames(R0, Rd0, Om, Omd):
    """``e_R' = C(R_d^T R) e_Omega`` and ``Psi' = e_R . e_Omega`` (CDC Prop. 1), by central differences along
    ``R(t) = R0 exp(t hat(Omega))`` and ``R_d(t) = R_d0 exp(t hat(Omega_d))``."""
    h = 1e-5

    def at(t):
        return g.matmul(R0, g.so3_exp(g.scale(t, Om))), g.matmul(Rd0, g.so3_exp(g.scale(t, Omd)))

    (Rp, Rdp), (Rm, Rdm) = at(h), at(-h)
    deR = (np.array(g.e_R(Rp, Rdp)) - np.array(g.e_R(Rm, Rdm))) / (2 * h)
    dpsi = (g.psi(Rp, Rdp) - g.psi(Rm, Rdm)) / (2 * h)
    E = A(Rd0).T @ A(R0)
    C = 0.5 * (np.trace(E.T) * np.eye(3) - E.T)
    eW = np.array(g.e_Omega(R0, Om, Rd0, Omd))
    assert close(deR, C @ eW, 1e-6)
    assert dpsi == pytest.approx(float(np.dot(g.e_R(R0, Rd0), eW)), abs=1e-6)


# --- the bound on C(R) = 1/2 (tr(R^T) I - R^T) (docs/derivations.md) ------------------------------------------------


def np_C(R: np.ndarray) -> np.ndarray:
    return 0.5 * (np.trace(R.T) * np.eye(3) - R.T)


@relaxed
@given(rotvecs())
def test_C_eigen_structure_and_norm_bound(wt):
    w, th = wt
    a = w / th if th > 0 else np.array([0.0, 0.0, 1.0])
    C = np_C(A(g.so3_exp(tuple(w))))
    c = math.cos(th)
    eig = np.sort(np.linalg.eigvalsh(C.T @ C))
    assert close(eig, np.sort([c * c, (1 + c) / 2, (1 + c) / 2]), 1e-12)
    assert np.linalg.norm(C, 2) <= 1.0 + 1e-12
    # Along the axis C scales by cos(theta); on the orthogonal plane it is cos(theta/2) times the rotation by theta/2.
    assert close(C @ a, c * a, 1e-12)
    u = np.cross(a, [1.0, 0.0, 0.0] if abs(a[0]) < 0.9 else [0.0, 1.0, 0.0])
    u /= np.linalg.norm(u)
    assert close(C @ u, math.cos(th / 2) * (np_rodrigues(th / 2, a) @ u), 1e-12)
