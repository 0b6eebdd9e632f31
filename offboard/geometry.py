"""Rotations and the attitude errors of Lee, Leok & McClamroch on plain floats.

Vectors are ``Vec3 = (x, y, z)`` tuples and matrices are ``Mat3`` tuples of three rows, so that the control step
runs on CPython floats: numpy costs 30-50x more per operation on 3x3 matrices (design note "Speed is designed in").
Quaternions are ``(w, x, y, z)`` (MAVLink order); ``R`` maps body FRD coordinates to world NED coordinates.
"""

from __future__ import annotations

import math

Vec3 = tuple[float, float, float]
Mat3 = tuple[Vec3, Vec3, Vec3]
Quat = tuple[float, float, float, float]

IDENTITY: Mat3 = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))
ZERO3: Vec3 = (0.0, 0.0, 0.0)
E3: Vec3 = (0.0, 0.0, 1.0)

# Enough for a badly scaled input; an almost-orthonormal one converges in two or three.
_POLAR_MAX_STEPS = 60
# cos(pitch) at or below which the nose is taken as straight up or down, where roll and yaw turn about one axis:
# dropping roll costs O(cos pitch), while atan2 of the O(cos pitch) entries costs O(1e-16 / cos pitch).
_GIMBAL_LOCK = 1e-8


def add(a: Vec3, b: Vec3) -> Vec3:
    return (a[0] + b[0], a[1] + b[1], a[2] + b[2])


def sub(a: Vec3, b: Vec3) -> Vec3:
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


def scale(s: float, a: Vec3) -> Vec3:
    return (s * a[0], s * a[1], s * a[2])


def dot(a: Vec3, b: Vec3) -> float:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def cross(a: Vec3, b: Vec3) -> Vec3:
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def norm(a: Vec3) -> float:
    return math.sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2])


def hat(x: Vec3) -> Mat3:
    """The skew matrix with ``hat(x) y = x × y``."""
    return ((0.0, -x[2], x[1]), (x[2], 0.0, -x[0]), (-x[1], x[0], 0.0))


def vee(S: Mat3) -> Vec3:
    """Inverse of :func:`hat`: ``vee(S) = (S32, S13, S21)``."""
    return (S[2][1], S[0][2], S[1][0])


def transpose(A: Mat3) -> Mat3:
    return ((A[0][0], A[1][0], A[2][0]), (A[0][1], A[1][1], A[2][1]), (A[0][2], A[1][2], A[2][2]))


def matmul(A: Mat3, B: Mat3) -> Mat3:
    b0, b1, b2 = B
    return tuple(  # type: ignore[return-value]
        (
            r[0] * b0[0] + r[1] * b1[0] + r[2] * b2[0],
            r[0] * b0[1] + r[1] * b1[1] + r[2] * b2[1],
            r[0] * b0[2] + r[1] * b1[2] + r[2] * b2[2],
        )
        for r in A
    )


def matvec(A: Mat3, x: Vec3) -> Vec3:
    return (dot(A[0], x), dot(A[1], x), dot(A[2], x))


def matTvec(A: Mat3, x: Vec3) -> Vec3:
    """``A^T x`` without forming the transpose."""
    return (
        A[0][0] * x[0] + A[1][0] * x[1] + A[2][0] * x[2],
        A[0][1] * x[0] + A[1][1] * x[1] + A[2][1] * x[2],
        A[0][2] * x[0] + A[1][2] * x[1] + A[2][2] * x[2],
    )


def from_columns(c0: Vec3, c1: Vec3, c2: Vec3) -> Mat3:
    return ((c0[0], c1[0], c2[0]), (c0[1], c1[1], c2[1]), (c0[2], c1[2], c2[2]))


def column(A: Mat3, j: int) -> Vec3:
    return (A[0][j], A[1][j], A[2][j])


def trace(A: Mat3) -> float:
    return A[0][0] + A[1][1] + A[2][2]


def so3_exp(w: Vec3) -> Mat3:
    """Rodrigues' formula: the rotation by angle ``|w|`` about ``w/|w|``."""
    th = norm(w)
    if th < 1e-8:
        a, b = 1.0 - th * th / 6.0, 0.5 - th * th / 24.0
    else:
        a, b = math.sin(th) / th, (1.0 - math.cos(th)) / (th * th)
    x, y, z = w
    return (
        (1.0 - b * (y * y + z * z), b * x * y - a * z, b * x * z + a * y),
        (b * x * y + a * z, 1.0 - b * (x * x + z * z), b * y * z - a * x),
        (b * x * z - a * y, b * y * z + a * x, 1.0 - b * (x * x + y * y)),
    )


def so3_log(R: Mat3) -> Vec3:
    """The rotation vector of ``R`` (angle in [0, pi]); robust at 180 degrees through the quaternion."""
    w, x, y, z = rot_to_quat(R)
    s = math.sqrt(x * x + y * y + z * z)
    if s < 1e-12:
        return ZERO3
    th = 2.0 * math.atan2(s, w)
    return (th * x / s, th * y / s, th * z / s)


def quat_to_rot(q: Quat) -> Mat3:
    """Rotation matrix (body FRD -> world NED) of a quaternion ``(w, x, y, z)``; normalises it first."""
    w, x, y, z = q
    n = w * w + x * x + y * y + z * z
    if not n > 0.0:
        raise ValueError("quaternion has zero norm")
    s = 2.0 / n
    return (
        (1.0 - s * (y * y + z * z), s * (x * y - w * z), s * (x * z + w * y)),
        (s * (x * y + w * z), 1.0 - s * (x * x + z * z), s * (y * z - w * x)),
        (s * (x * z - w * y), s * (y * z + w * x), 1.0 - s * (x * x + y * y)),
    )


def rot_to_quat(R: Mat3) -> Quat:
    """Unit quaternion ``(w, x, y, z)`` with ``w >= 0`` of a rotation matrix (Shepperd's method, stable at 180°)."""
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = R
    tr = r00 + r11 + r22
    if tr >= r00 and tr >= r11 and tr >= r22:
        s = 2.0 * math.sqrt(max(1.0 + tr, 0.0))
        q = (0.25 * s, (r21 - r12) / s, (r02 - r20) / s, (r10 - r01) / s)
    elif r00 >= r11 and r00 >= r22:
        s = 2.0 * math.sqrt(max(1.0 + r00 - r11 - r22, 0.0))
        q = ((r21 - r12) / s, 0.25 * s, (r01 + r10) / s, (r02 + r20) / s)
    elif r11 >= r22:
        s = 2.0 * math.sqrt(max(1.0 + r11 - r00 - r22, 0.0))
        q = ((r02 - r20) / s, (r01 + r10) / s, 0.25 * s, (r12 + r21) / s)
    else:
        s = 2.0 * math.sqrt(max(1.0 + r22 - r00 - r11, 0.0))
        q = ((r10 - r01) / s, (r02 + r20) / s, (r12 + r21) / s, 0.25 * s)
    n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    if q[0] < 0.0:
        n = -n
    return (q[0] / n, q[1] / n, q[2] / n, q[3] / n)


def euler_to_rot(roll: float, pitch: float, yaw: float) -> Mat3:
    """``Rz(yaw) Ry(pitch) Rx(roll)``: the rotation (body FRD -> world NED) of ZYX Tait-Bryan angles (rad), the
    aerospace roll, pitch and yaw."""
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    return (
        (cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr),
        (sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr),
        (-sp, cp * sr, cp * cr),
    )


def rot_to_euler(R: Mat3) -> Vec3:
    """ZYX Tait-Bryan angles ``(roll, pitch, yaw)`` (rad) of ``R`` (body FRD -> world NED), the inverse of
    :func:`euler_to_rot`: pitch in [-pi/2, pi/2], roll and yaw in [-pi, pi], the angles a pilot reads.

    With the nose straight up or down (gimbal lock) only yaw - roll (pitch up) or yaw + roll (down) is defined: roll
    is 0 and yaw is :func:`rot_to_yaw`'s. NaN entries give NaN angles, not numbers.
    """
    cos_pitch = math.hypot(R[0][0], R[1][0])
    # atan2 rather than asin(-R20): asin loses half the digits near +-90 degrees, where its slope is infinite.
    pitch = math.atan2(-R[2][0], cos_pitch)
    roll = math.atan2(R[2][1], R[2][2]) if not cos_pitch <= _GIMBAL_LOCK else 0.0
    return (roll, pitch, rot_to_yaw(R))


def rot_to_yaw(R: Mat3) -> float:
    """The yaw (rad, about world NED z) of ``R`` (body FRD -> NED): the heading of the nose ``R e1`` in the
    horizontal plane, or with the nose straight up or down that of the right wing ``R e2`` less 90 degrees."""
    if not math.hypot(R[0][0], R[1][0]) <= _GIMBAL_LOCK:
        return math.atan2(R[1][0], R[0][0])
    return math.atan2(-R[0][1], R[1][1])


def yaw_to_quat(yaw: float) -> Quat:
    """The yaw-only attitude ``(w, x, y, z)``, level with its nose at ``yaw`` (rad) about world NED z."""
    return (math.cos(0.5 * yaw), 0.0, 0.0, math.sin(0.5 * yaw))


def quat_angle(a: Quat, b: Quat) -> float:
    """The rotation angle (rad, 0..pi) between two attitudes given as unit quaternions; exactly 0 for equal ones.

    ``2 atan2(|v|, |w|)`` of ``conj(a) b``, which stays accurate near zero where ``acos`` of the dot product cannot.
    """
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    w = aw * bw + ax * bx + ay * by + az * bz
    vx = aw * bx - bw * ax - (ay * bz - az * by)
    vy = aw * by - bw * ay - (az * bx - ax * bz)
    vz = aw * bz - bw * az - (ax * by - ay * bx)
    return 2.0 * math.atan2(math.sqrt(vx * vx + vy * vy + vz * vz), abs(w))


def orthonormalize(R: Mat3) -> Mat3:
    """The rotation nearest to ``R`` in the Frobenius norm: its orthogonal polar factor.

    Newton's iteration ``X <- (X + X^-T) / 2`` (Higham 1986) converges to it quadratically near a rotation, so an
    almost-orthonormal ``R`` takes two or three steps. ``X^-T`` is the cofactor matrix over the determinant, whose
    rows are the cross products of the rows of ``X``. (A round trip through the quaternion is only O(error) close.)
    """
    X = R
    for _ in range(_POLAR_MAX_STEPS):
        r0, r1, r2 = X
        c0, c1, c2 = cross(r1, r2), cross(r2, r0), cross(r0, r1)
        det = dot(r0, c0)
        if not det > 0.0:
            raise ValueError("orthonormalize needs a matrix with a positive determinant")
        k = 0.5 / det
        Y: Mat3 = (
            (0.5 * r0[0] + k * c0[0], 0.5 * r0[1] + k * c0[1], 0.5 * r0[2] + k * c0[2]),
            (0.5 * r1[0] + k * c1[0], 0.5 * r1[1] + k * c1[1], 0.5 * r1[2] + k * c1[2]),
            (0.5 * r2[0] + k * c2[0], 0.5 * r2[1] + k * c2[1], 0.5 * r2[2] + k * c2[2]),
        )
        step = max(abs(Y[i][j] - X[i][j]) for i in range(3) for j in range(3))
        X = Y
        if step < 1e-15:
            break
    return X


def psi(R: Mat3, Rd: Mat3) -> float:
    """Attitude error function ``Psi = 1/2 tr(I - R_d^T R)`` (CDC eq. 9); equals ``1 - cos(angle)``."""
    # tr(Rd^T R) is the elementwise product sum of Rd and R.
    t = dot(Rd[0], R[0]) + dot(Rd[1], R[1]) + dot(Rd[2], R[2])
    return 0.5 * (3.0 - t)


def e_R(R: Mat3, Rd: Mat3) -> Vec3:
    """Attitude error ``e_R = 1/2 vee(R_d^T R - R^T R_d)`` (CDC eq. 10)."""
    A = matmul(transpose(Rd), R)
    return (0.5 * (A[2][1] - A[1][2]), 0.5 * (A[0][2] - A[2][0]), 0.5 * (A[1][0] - A[0][1]))


def e_Omega(R: Mat3, Omega: Vec3, Rd: Mat3, Omega_d: Vec3) -> Vec3:
    """Angular-velocity error ``e_Omega = Omega - R^T R_d Omega_d`` (CDC eq. 11)."""
    return sub(Omega, matTvec(R, matvec(Rd, Omega_d)))
