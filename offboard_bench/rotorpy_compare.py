"""RotorPy doing the same kind of work as :mod:`offboard_bench.measure` (the optional ``bench`` extra): its
geometric controller on the same numbers as ours, and its simulator flying a circle like the helix. RotorPy is
imported inside the functions, so that the bench runs without it."""

from __future__ import annotations

import importlib.util
import math
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from offboard.geometry import rot_to_quat
from offboard_bench.measure import STATE, TRAJECTORY


def rotorpy_version() -> str | None:
    """RotorPy's version if it is installed (the optional ``bench`` extra), else None."""
    if importlib.util.find_spec("rotorpy") is None:
        return None
    from importlib.metadata import version

    return version("rotorpy")


def rotorpy_inputs() -> tuple[dict[str, Any], dict[str, Any]]:
    """:data:`STATE` and :data:`TRAJECTORY` as RotorPy's ``state`` and ``flat_output`` (numpy arrays, quaternion
    x, y, z, w, heading as yaw and yaw rate), for ``SE3Control.update`` on the same numbers as our controller."""
    w, qx, qy, qz = rot_to_quat(STATE.R)
    b1, b1_dot = TRAJECTORY.b1, TRAJECTORY.b1_dot
    yaw_dot = (b1[0] * b1_dot[1] - b1[1] * b1_dot[0]) / (b1[0] ** 2 + b1[1] ** 2)
    state = {
        "x": np.array(STATE.x),
        "v": np.array(STATE.v),
        "q": np.array((qx, qy, qz, w)),
        "w": np.array(STATE.Omega),
    }
    flat = {
        "x": np.array(TRAJECTORY.x),
        "x_dot": np.array(TRAJECTORY.v),
        "x_ddot": np.array(TRAJECTORY.a),
        "x_dddot": np.array(TRAJECTORY.j),
        "x_ddddot": np.array(TRAJECTORY.s),
        "yaw": math.atan2(b1[1], b1[0]),
        "yaw_dot": yaw_dot,
    }
    return state, flat


def rotorpy_se3_update() -> Callable[[], object]:
    """A call of ``SE3Control.update`` (RotorPy's geometric controller, with the PX4 SIH quadrotor's parameters) on
    the numbers of :func:`controller_step`."""
    from rotorpy.controllers.quadrotor_control import SE3Control
    from rotorpy.vehicles.px4_sihsim_quadx_params import quad_params

    update = SE3Control(quad_params).update
    state, flat = rotorpy_inputs()
    return lambda: update(STATE.t, state, flat)


def rotorpy_sim_realtime_factor(seconds: float) -> float:
    """Simulated seconds per wall second of RotorPy's ``Environment.run``: SE3Control at 250 Hz (our control rate)
    on the PX4 SIH quadrotor flying a 3-D circle (0.4/0.4/0.6 m, 0.5 Hz, like the helix), its default IMU and
    motion-capture sensors, no wind."""
    from rotorpy.controllers.quadrotor_control import SE3Control
    from rotorpy.environments import Environment
    from rotorpy.trajectories.circular_traj import ThreeDCircularTraj
    from rotorpy.vehicles.multirotor import Multirotor
    from rotorpy.vehicles.px4_sihsim_quadx_params import quad_params

    trajectory = ThreeDCircularTraj(radius=np.array([0.4, 0.4, 0.6]), freq=np.array([0.5, 0.5, 0.5]))
    env = Environment(Multirotor(quad_params), SE3Control(quad_params), trajectory, sim_rate=250)
    t0 = time.perf_counter()
    result = env.run(t_final=seconds, terminate=False)
    return float(result["time"][-1]) / (time.perf_counter() - t0)
