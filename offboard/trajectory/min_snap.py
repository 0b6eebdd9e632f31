"""Minimum-snap piecewise polynomials through waypoints (Mellinger & Kumar 2011, as an equality-constrained QP).

Each segment is a 9th-order polynomial per axis. The QP minimises ``sum_i int ||x_d''''||^2 dt`` subject to:
the first point's position, velocity and acceleration (the given start state; a start at rest also fixes jerk and
snap to zero), rest at the last point (derivatives 1..4 zero), every interior waypoint passed at its knot time, and
continuity of derivatives 1..4 at every knot. Its KKT system is solved once with numpy when the trajectory is built;
sampling then evaluates plain float polynomials (a bisection for the segment and Horner's rule).

A moving start leaves jerk and snap at t = 0 to the optimiser: pinning them too makes the start's acceleration
persist for a time proportional to the segment times, so stretching the times to slow down speeds the trajectory
up and often no allocation meets the limits. ``blend_from(start, traj, 0.3)`` also matches a start's jerk and snap
(only those then differ, so the blend changes nothing else).

Time allocation under ``max_speed`` and ``max_accel``: each segment first gets the time of a rest-to-rest
trapezoidal speed profile over its length; then all times are scaled by ``max(peak_speed / max_speed,
sqrt(peak_accel / max_accel))`` (peaks sampled densely), which from rest lands exactly on the tighter limit because
the solution is self-similar in time. From a moving start the times are then stretched geometrically until the
limits hold and bisected back towards them; a start state that no stretching brings within the limits is refused.
"""

from __future__ import annotations

import math
from bisect import bisect_right
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from offboard.geometry import Vec3, norm, sub
from offboard.reference import TrajectoryPoint
from offboard.trajectory.base import require_positive

ORDER = 9
_NC = ORDER + 1
# Consecutive points closer than this are one point (e.g. a start state already on the first waypoint).
MERGE_DISTANCE = 1e-3
# Allocation aims this far inside the limits so that peaks between the dense samples stay within them.
LIMIT_MARGIN = 0.995
_SAMPLES_PER_SEGMENT = 200
STRETCH_STEP = 1.25


@dataclass(frozen=True, slots=True)
class MinimumSnap:
    """A built minimum-snap trajectory: ``knots[i]`` is the time at ``points[i]``; ``coeffs[i][axis]`` holds the
    coefficients of x_d and of its derivatives 1..4 on segment i, in powers of the time since ``knots[i]``
    (10 + 9 + 8 + 7 + 6 floats). Build it with :func:`minimum_snap`."""

    points: tuple[Vec3, ...]
    knots: tuple[float, ...]
    coeffs: tuple[tuple[tuple[float, ...], tuple[float, ...], tuple[float, ...]], ...]

    @property
    def duration(self) -> float:
        return self.knots[-1]

    def sample(self, t: float) -> TrajectoryPoint:
        knots = self.knots
        if t >= knots[-1]:
            return TrajectoryPoint(x=self.points[-1])
        if t <= 0.0:
            i, u = 0, 0.0
        else:
            i = bisect_right(knots, t) - 1
            u = t - knots[i]
        cx, cy, cz = self.coeffs[i]
        x0, v0, a0, j0, s0 = _horner(cx, u)
        x1, v1, a1, j1, s1 = _horner(cy, u)
        x2, v2, a2, j2, s2 = _horner(cz, u)
        return TrajectoryPoint((x0, x1, x2), (v0, v1, v2), (a0, a1, a2), (j0, j1, j2), (s0, s1, s2))


def _horner(c: tuple[float, ...], u: float) -> tuple[float, float, float, float, float]:
    # One unpacking of all 40 coefficients: slicing first would allocate on every sample.
    (
        p0, p1, p2, p3, p4, p5, p6, p7, p8, p9,
        v0, v1, v2, v3, v4, v5, v6, v7, v8,
        a0, a1, a2, a3, a4, a5, a6, a7,
        j0, j1, j2, j3, j4, j5, j6,
        s0, s1, s2, s3, s4, s5,
    ) = c  # fmt: skip
    return (
        p0 + u * (p1 + u * (p2 + u * (p3 + u * (p4 + u * (p5 + u * (p6 + u * (p7 + u * (p8 + u * p9)))))))),
        v0 + u * (v1 + u * (v2 + u * (v3 + u * (v4 + u * (v5 + u * (v6 + u * (v7 + u * v8))))))),
        a0 + u * (a1 + u * (a2 + u * (a3 + u * (a4 + u * (a5 + u * (a6 + u * a7)))))),
        j0 + u * (j1 + u * (j2 + u * (j3 + u * (j4 + u * (j5 + u * j6))))),
        s0 + u * (s1 + u * (s2 + u * (s3 + u * (s4 + u * s5)))),
    )


def minimum_snap(
    waypoints: Sequence[Vec3],
    *,
    max_speed: float | None = None,
    max_accel: float | None = None,
    durations: Sequence[float] | None = None,
    start: TrajectoryPoint | None = None,
) -> MinimumSnap:
    """The minimum-snap trajectory through ``waypoints``, ending at rest on the last one.

    Without ``start`` it begins at rest on ``waypoints[0]``; with it, it begins at ``start.x`` with ``start``'s
    velocity and acceleration (jerk and snap are the optimiser's, see the module note), and ``waypoints[0]`` is the
    first point to reach (dropped if within 1 mm of ``start.x``). Segment times are ``durations`` (one per segment)
    if given, else allocated so that peak speed and acceleration just meet ``max_speed`` and ``max_accel``.
    Raises ValueError on bad input.
    """
    pts: list[Vec3] = [tuple(map(float, p)) for p in waypoints]  # type: ignore[misc]
    if start is not None:
        if pts and norm(sub(pts[0], start.x)) < MERGE_DISTANCE:
            pts = pts[1:]
        pts.insert(0, start.x)
    if len(pts) < 2:
        raise ValueError("minimum snap needs at least two distinct points")
    for k in range(1, len(pts)):
        if norm(sub(pts[k], pts[k - 1])) < MERGE_DISTANCE:
            raise ValueError(f"waypoint {k} repeats the one before it")
    P = np.array(pts)
    D0 = None if start is None else np.array((start.v, start.a))
    if durations is not None:
        T = np.array([float(d) for d in durations])
        if len(T) != len(pts) - 1:
            raise ValueError(f"durations has {len(T)} entries for {len(pts) - 1} segments")
        if not np.all(T > 0.0):
            raise ValueError("segment durations must be positive")
        return _build(pts, T, _solve(P, D0, T))
    if max_speed is None or max_accel is None:
        raise ValueError("minimum snap needs durations, or both max_speed and max_accel")
    require_positive("max_speed", max_speed)
    require_positive("max_accel", max_accel)
    if start is not None and norm(start.v) >= 0.95 * max_speed:
        raise ValueError(f"start speed {norm(start.v):.3g} m/s is not below max_speed {max_speed:.3g} m/s")
    if start is not None and norm(start.a) >= 0.95 * max_accel:
        raise ValueError(f"start acceleration {norm(start.a):.3g} m/s² is not below max_accel {max_accel:.3g} m/s²")
    T, C = _allocate(P, D0, max_speed, max_accel)
    return _build(pts, T, C)


def _trapezoid_time(distance: float, max_speed: float, max_accel: float) -> float:
    """Rest-to-rest time over ``distance`` with a trapezoidal speed profile."""
    if distance > max_speed * max_speed / max_accel:
        return distance / max_speed + max_speed / max_accel
    return 2.0 * math.sqrt(distance / max_accel)


def _allocate(
    P: np.ndarray, D0: np.ndarray | None, max_speed: float, max_accel: float
) -> tuple[np.ndarray, np.ndarray]:
    """Segment times meeting the limits, and the coefficients solved with them."""

    def ratio(C: np.ndarray, T: np.ndarray) -> float:
        speed, accel = _peaks(C, T)
        return max(speed / (LIMIT_MARGIN * max_speed), math.sqrt(accel / (LIMIT_MARGIN * max_accel)))

    T = np.array([_trapezoid_time(float(np.linalg.norm(d)), max_speed, max_accel) for d in np.diff(P, axis=0)])
    # From rest the solution is self-similar in time (speed ~ 1/k, acceleration ~ 1/k^2), so one scaling lands on
    # the tighter limit exactly.
    T = T * ratio(_solve(P, None, T), T)
    if D0 is None:
        return T, _solve(P, None, T)

    # A moving start breaks the self-similarity, and the reach of its acceleration grows with the segment times,
    # so stretching can make things worse: search a geometric grid outwards from the rest timing (longer
    # first), then bisect between the first feasible stretch and its infeasible neighbour nearer the rest timing.
    # A start moving away from the first waypoint may need the first segment alone longer (room to turn round):
    # the same search is repeated with it stretched further, a step at a time.
    grid = (*range(0, 17), *range(-1, -9, -1))
    for first in range(0, 9):
        base = T.copy()
        base[0] *= STRETCH_STEP**first

        def feasible(stretch: float, base: np.ndarray = base) -> bool:
            return ratio(_solve(P, D0, base * stretch), base * stretch) <= 1.0

        k = next((k for k in grid if feasible(STRETCH_STEP**k)), None)
        if k is not None:
            break
    else:
        raise ValueError(
            "no time allocation from this start state keeps within max_speed and max_accel "
            "(start at rest and use blend_from instead)"
        )
    T = base
    good = STRETCH_STEP**k
    if k != 0:
        bad = good / STRETCH_STEP if k > 0 else good * STRETCH_STEP
        for _ in range(10):
            mid = math.sqrt(good * bad)
            good, bad = (mid, bad) if feasible(mid) else (good, mid)
    return T * good, _solve(P, D0, T * good)


def _deriv_row(r: int, tau: float) -> np.ndarray:
    """Row giving the r-th tau-derivative of sum_k c_k tau^k at ``tau``."""
    row = np.zeros(_NC)
    for k in range(r, _NC):
        row[k] = math.perm(k, r) * tau ** (k - r)
    return row


def _snap_cost() -> np.ndarray:
    """``Q`` with ``c^T Q c = int_0^1 (d^4/dtau^4 sum c_k tau^k)^2 dtau``."""
    Q = np.zeros((_NC, _NC))
    for i in range(4, _NC):
        for k in range(4, _NC):
            Q[i, k] = math.perm(i, 4) * math.perm(k, 4) / (i + k - 7)
    return Q


_Q = _snap_cost()
_AT0 = np.array([_deriv_row(r, 0.0) for r in range(5)])
_AT1 = np.array([_deriv_row(r, 1.0) for r in range(5)])
_V1 = np.array([_deriv_row(1, x) for x in np.linspace(0.0, 1.0, _SAMPLES_PER_SEGMENT)])
_V2 = np.array([_deriv_row(2, x) for x in np.linspace(0.0, 1.0, _SAMPLES_PER_SEGMENT)])


def _solve(P: np.ndarray, D0: np.ndarray | None, T: np.ndarray) -> np.ndarray:
    """Coefficients ``C[segment, axis, k]`` in normalised time tau = (t - t_i)/T_i. ``D0`` holds the start velocity
    and acceleration; None starts at rest with zero jerk and snap as well."""
    n = len(T)
    # Work in time units of the mean segment so that the powers of T_i in the constraints stay near 1.
    lam = float(np.mean(T))
    Ts = T / lam
    nv = n * _NC
    rows: list[np.ndarray] = []
    rhs: list[np.ndarray] = []

    def constraint(entries: list[tuple[int, np.ndarray]], value: np.ndarray) -> None:
        row = np.zeros(nv)
        for seg, coeffs in entries:
            row[seg * _NC : (seg + 1) * _NC] += coeffs
        rows.append(row)
        rhs.append(value)

    zero = np.zeros(3)
    constraint([(0, _AT0[0])], P[0])
    for r in range(1, 5 if D0 is None else 3):
        constraint([(0, _AT0[r] / Ts[0] ** r)], zero if D0 is None else D0[r - 1] * lam**r)
    for i in range(1, n):
        constraint([(i - 1, _AT1[0])], P[i])
        constraint([(i, _AT0[0])], P[i])
        for r in range(1, 5):
            constraint([(i - 1, _AT1[r] / Ts[i - 1] ** r), (i, -_AT0[r] / Ts[i] ** r)], zero)
    constraint([(n - 1, _AT1[0])], P[n])
    for r in range(1, 5):
        constraint([(n - 1, _AT1[r])], zero)
    A = np.array(rows)
    H = np.zeros((nv, nv))
    for i in range(n):
        H[i * _NC : (i + 1) * _NC, i * _NC : (i + 1) * _NC] = _Q / Ts[i] ** 7
    m = len(rows)
    K = np.block([[2.0 * H, A.T], [A, np.zeros((m, m))]])
    b = np.vstack([np.zeros((nv, 3)), np.array(rhs)])
    sol = np.linalg.solve(K, b)
    return sol[:nv].reshape(n, _NC, 3).transpose(0, 2, 1)


def _peaks(C: np.ndarray, T: np.ndarray) -> tuple[float, float]:
    """Peak speed and acceleration, sampled densely on every segment."""
    speed = accel = 0.0
    for i in range(len(T)):
        v = _V1 @ C[i].T / T[i]
        a = _V2 @ C[i].T / T[i] ** 2
        speed = max(speed, float(np.max(np.linalg.norm(v, axis=1))))
        accel = max(accel, float(np.max(np.linalg.norm(a, axis=1))))
    return speed, accel


def _build(pts: list[Vec3], T: np.ndarray, C: np.ndarray) -> MinimumSnap:
    knots = (0.0, *(float(x) for x in np.cumsum(T)))
    segments = []
    for i, Ti in enumerate(T):
        # Coefficients in seconds since the knot, then those of each derivative (k (k-1) ... c_k u^(k-r)).
        scale = Ti ** -np.arange(_NC, dtype=float)
        axes = []
        for axis in range(3):
            a = C[i, axis] * scale
            flat: list[float] = []
            for r in range(5):
                flat.extend(float(math.perm(k, r) * a[k]) for k in range(r, _NC))
            axes.append(tuple(flat))
        segments.append(tuple(axes))
    return MinimumSnap(tuple(pts), knots, tuple(segments))  # type: ignore[arg-type]


__all__ = ["MinimumSnap", "minimum_snap"]
