"""Quaternion and frame helpers for the simulator, on plain float tuples.

Written independently of ``offboard.geometry`` on purpose (the stub must not share the app's math). Quaternions are
``(w, x, y, z)`` and rotate body FRD coordinates into world NED: ``rotate(q, v) = R(q) v``. Euler angles are the
aerospace ZYX sequence (yaw, then pitch, then roll), so a positive roll puts the right side down.
"""

from __future__ import annotations

import math

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]
Mat3 = tuple[Vec3, Vec3, Vec3]

IDENTITY: Quat = (1.0, 0.0, 0.0, 0.0)


def mul(a: Quat, b: Quat) -> Quat:
    """Hamilton product ``a ⊗ b`` (apply ``b`` first, then ``a``, when both map body to world)."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    )


def conj(q: Quat) -> Quat:
    """The inverse of a unit quaternion."""
    return (q[0], -q[1], -q[2], -q[3])


def normalize(q: Quat) -> Quat:
    n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    return (q[0] / n, q[1] / n, q[2] / n, q[3] / n)


def canonical(q: Quat) -> Quat:
    """The one of ``±q`` with a non-negative scalar part (both describe the same rotation)."""
    return (-q[0], -q[1], -q[2], -q[3]) if q[0] < 0.0 else q


def rotate(q: Quat, v: Vec3) -> Vec3:
    """``R(q) v``: body coordinates to world coordinates."""
    qw, qx, qy, qz = q
    tx = 2.0 * (qy * v[2] - qz * v[1])
    ty = 2.0 * (qz * v[0] - qx * v[2])
    tz = 2.0 * (qx * v[1] - qy * v[0])
    return (
        v[0] + qw * tx + qy * tz - qz * ty,
        v[1] + qw * ty + qz * tx - qx * tz,
        v[2] + qw * tz + qx * ty - qy * tx,
    )


def rotate_inv(q: Quat, v: Vec3) -> Vec3:
    """``R(q)ᵀ v``: world coordinates to body coordinates."""
    return rotate((q[0], -q[1], -q[2], -q[3]), v)


def dcm_z(q: Quat) -> Vec3:
    """The third column of ``R(q)``: the body z (down) axis in world coordinates."""
    qw, qx, qy, qz = q
    return (2.0 * (qw * qy + qx * qz), 2.0 * (qy * qz - qw * qx), qw * qw - qx * qx - qy * qy + qz * qz)


def to_matrix(q: Quat) -> Mat3:
    """``R(q)`` as three rows."""
    qw, qx, qy, qz = q
    return (
        (1.0 - 2.0 * (qy * qy + qz * qz), 2.0 * (qx * qy - qw * qz), 2.0 * (qx * qz + qw * qy)),
        (2.0 * (qx * qy + qw * qz), 1.0 - 2.0 * (qx * qx + qz * qz), 2.0 * (qy * qz - qw * qx)),
        (2.0 * (qx * qz - qw * qy), 2.0 * (qy * qz + qw * qx), 1.0 - 2.0 * (qx * qx + qy * qy)),
    )


def from_matrix(R: Mat3) -> Quat:
    """Unit quaternion of a rotation matrix (Shepperd's method: branch on the largest diagonal term)."""
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = R
    tr = r00 + r11 + r22
    if tr > 0.0:
        s = 2.0 * math.sqrt(tr + 1.0)
        q = (0.25 * s, (r21 - r12) / s, (r02 - r20) / s, (r10 - r01) / s)
    elif r00 > r11 and r00 > r22:
        s = 2.0 * math.sqrt(1.0 + r00 - r11 - r22)
        q = ((r21 - r12) / s, 0.25 * s, (r01 + r10) / s, (r02 + r20) / s)
    elif r11 > r22:
        s = 2.0 * math.sqrt(1.0 + r11 - r00 - r22)
        q = ((r02 - r20) / s, (r01 + r10) / s, 0.25 * s, (r12 + r21) / s)
    else:
        s = 2.0 * math.sqrt(1.0 + r22 - r00 - r11)
        q = ((r10 - r01) / s, (r02 + r20) / s, (r12 + r21) / s, 0.25 * s)
    return normalize(canonical(q))


def from_euler(roll: float, pitch: float, yaw: float) -> Quat:
    """ZYX Euler angles (rad) to a quaternion."""
    cr, sr = math.cos(0.5 * roll), math.sin(0.5 * roll)
    cp, sp = math.cos(0.5 * pitch), math.sin(0.5 * pitch)
    cy, sy = math.cos(0.5 * yaw), math.sin(0.5 * yaw)
    return (
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    )


def to_euler(q: Quat) -> Vec3:
    """ZYX Euler angles ``(roll, pitch, yaw)`` in radians."""
    qw, qx, qy, qz = q
    roll = math.atan2(2.0 * (qw * qx + qy * qz), 1.0 - 2.0 * (qx * qx + qy * qy))
    pitch = math.asin(max(-1.0, min(1.0, 2.0 * (qw * qy - qz * qx))))
    yaw = math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
    return (roll, pitch, yaw)


def yaw_of(q: Quat) -> float:
    qw, qx, qy, qz = q
    return math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))


def from_two_vectors(src: Vec3, dst: Vec3) -> Quat:
    """The shortest rotation taking direction ``src`` onto ``dst`` (PX4 ``Quaternion(src, dst)``, half-way form)."""
    cx = src[1] * dst[2] - src[2] * dst[1]
    cy = src[2] * dst[0] - src[0] * dst[2]
    cz = src[0] * dst[1] - src[1] * dst[0]
    d = src[0] * dst[0] + src[1] * dst[1] + src[2] * dst[2]
    if cx * cx + cy * cy + cz * cz < 1e-10 and d < 0.0:
        # opposite vectors: turn by π about any axis normal to src, the one least aligned with it
        ax, ay, az = abs(src[0]), abs(src[1]), abs(src[2])
        if ax < ay:
            pick = (1.0, 0.0, 0.0) if ax < az else (0.0, 0.0, 1.0)
        else:
            pick = (0.0, 1.0, 0.0) if ay < az else (0.0, 0.0, 1.0)
        cx = src[1] * pick[2] - src[2] * pick[1]
        cy = src[2] * pick[0] - src[0] * pick[2]
        cz = src[0] * pick[1] - src[1] * pick[0]
        return normalize((0.0, cx, cy, cz))
    w = d + math.sqrt((src[0] ** 2 + src[1] ** 2 + src[2] ** 2) * (dst[0] ** 2 + dst[1] ** 2 + dst[2] ** 2))
    return normalize((w, cx, cy, cz))


def from_yaw(yaw: float) -> Quat:
    return (math.cos(0.5 * yaw), 0.0, 0.0, math.sin(0.5 * yaw))


def wrap_pi(angle: float) -> float:
    """``angle`` (rad) in [-π, π)."""
    return (angle + math.pi) % (2.0 * math.pi) - math.pi
