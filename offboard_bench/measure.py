"""The in-process measurements of the bench (clocks only, no child processes): the controller and reference steps,
the stub's physics, the flight recorder's write and the log's replay, and the fixed inputs they run on. The
``benchmarks/`` scripts time the same inputs in more detail."""

from __future__ import annotations

import math
import time
import timeit
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from offboard.control.lee import LEE2010_GAINS, LEE2010_VEHICLE, ControlOutput, position_control
from offboard.control.setpoint import AttitudeSetpoint, attitude_setpoint
from offboard.control.thrust import HoverThrustTracker, ThrustModel, track
from offboard.geometry import so3_exp
from offboard.log.reader import open_log
from offboard.log.recorder import Recorder
from offboard.reference import TrajectoryPoint
from offboard.state import RigidBodyState
from offboard.trajectory import MinimumSnap, minimum_snap
from sitl_stub import quat
from sitl_stub.plant import AttitudeCommand, Command, Plant
from sitl_stub.rigid_body import BodyState
from sitl_stub.vehicle import VehicleConfig


def per_call_s(call: Callable[[], object], number: int, repeats: int) -> list[float]:
    """Seconds per call in each of ``repeats`` runs of ``number`` calls, after a warm-up of ``number // 10`` calls
    (which lets the specialising interpreter settle)."""
    return per_call_s_in_turns([(call, number)], repeats)[0]


def per_call_s_in_turns(calls: Sequence[tuple[Callable[[], object], int]], repeats: int) -> list[list[float]]:
    """:func:`per_call_s` of several ``(call, number)`` measured in turns (a run of each, then the next round), so
    that a machine whose load changes during the measurement disturbs them alike: figures to compare."""
    for call, number in calls:
        timeit.timeit(call, number=max(1, number // 10))
    samples: list[list[float]] = [[] for _ in calls]
    for _ in range(repeats):
        for runs, (call, number) in zip(samples, calls, strict=True):
            runs.append(timeit.timeit(call, number=number) / number)
    return samples


# A tilted, rotating vehicle away from its reference, so that no branch of the controller is trivial.
STATE = RigidBodyState(0.7, (0.3, -0.2, -1.1), (0.4, 0.1, -0.2), so3_exp((0.2, -0.3, 0.9)), (0.5, -0.4, 1.2))
TRAJECTORY = TrajectoryPoint(
    x=(0.28, 0.32, -1.0),
    v=(0.4, -0.38, -1.5),
    a=(0.0, -3.2, 1.1),
    j=(0.0, 3.7, 10.0),
    s=(0.0, 31.0, -10.0),
    b1=(-0.59, 0.81, 0.0),
    b1_dot=(-2.5, -1.8, 0.0),
    b1_ddot=(5.8, -8.0, 0.0),
)
THRUST = ThrustModel.from_hover(LEE2010_VEHICLE.mass, 0.5)


def controller_step() -> AttitudeSetpoint:
    """What one control step of the app computes in position mode: the control law and the setpoint."""
    out: ControlOutput = position_control(STATE, TRAJECTORY, LEE2010_VEHICLE, LEE2010_GAINS)
    return attitude_setpoint(out, THRUST)


WAYPOINTS = (
    (0.0, 0.0, -2.0),
    (5.0, 0.0, -2.5),
    (8.0, 4.0, -3.0),
    (5.0, 8.0, -3.0),
    (0.0, 8.0, -2.0),
    (-3.0, 4.0, -2.0),
    (0.0, 1.0, -4.0),
    (4.0, 2.0, -4.0),
    (6.0, 6.0, -3.0),
    (1.0, 5.0, -2.0),
)


def minimum_snap_trajectory() -> MinimumSnap:
    """The 10-waypoint minimum-snap trajectory the reference figure samples."""
    return minimum_snap(WAYPOINTS, max_speed=3.0, max_accel=2.0)


def cycling_sampler(trajectory: Any, n: int = 1000) -> Callable[[], object]:
    """A call that samples the next of ``n`` times spread over ``trajectory`` (plain floats, as the runner uses)."""
    duration = trajectory.duration
    times = [float(duration * (k + 0.5) / n) for k in range(n)]
    sample = trajectory.sample
    k = 0

    def call() -> object:
        nonlocal k
        k = (k + 1) % n
        return sample(times[k])

    return call


def plant_steps_per_s(
    make_command: Callable[[Plant], Command], config: VehicleConfig, seconds: float, repeats: int
) -> list[float]:
    """Physics steps per second of ``Plant.advance(seconds)`` in each repeat, a fresh plant 50 m up each time (one
    warm-up repeat first)."""
    rates = []
    for _ in range(repeats + 1):
        plant = Plant(config, seed=1, initial_state=BodyState(p=(0.0, 0.0, -50.0)))
        plant.set_command(make_command(plant))
        t0 = time.perf_counter()
        plant.advance(seconds)
        rates.append(seconds * config.loops.physics / (time.perf_counter() - t0))
    return rates[1:]


def attitude_command(plant: Plant) -> AttitudeCommand:
    """A tilted, turned attitude at hover thrust: the command offboard flight gives the stub."""
    return AttitudeCommand(quat.from_euler(0.2, -0.1, 0.5), plant.hover_thrust)


@dataclass(frozen=True, slots=True)
class LoggedStep:
    """What the recorder gets in one control step of a flight: two telemetry datagrams in, the state, the
    trajectory reference, the controller's output, the hover-thrust estimator, the setpoint sent and its datagram."""

    datagrams_in: tuple[bytes, bytes]
    state: RigidBodyState
    reference: TrajectoryPoint
    control: ControlOutput
    hover_thrust: HoverThrustTracker
    setpoint: AttitudeSetpoint
    datagram_out: bytes


def logged_steps(n: int, rate_hz: float) -> list[LoggedStep]:
    """A circle flown at ``rate_hz``: realistic numbers (no zeros that print short) and real MAVLink bytes."""
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    app = mavlink.MAVLink(None, srcSystem=1, srcComponent=191)
    steps = []
    tracker: HoverThrustTracker | None = None
    for i in range(n):
        t = i / rate_hz
        c, s = math.cos(0.5 * t), math.sin(0.5 * t)
        x = (2.0 * c + 0.0123, 2.0 * s - 0.0456, -1.5 + 0.001 * s)
        v = (-s, c, 0.0005 * c)
        R = so3_exp((0.02 * s, -0.03 * c, 0.5 * t))
        Omega = (0.011 * c, -0.017 * s, 0.5)
        q = (0.99, 0.01 * s, 0.02 * c, 0.1)
        state = RigidBodyState(t, x, v, R, Omega)
        att = mavlink.MAVLink_attitude_quaternion_message(int(t * 1e3), *q, *Omega, [0.0, 0.0, 0.0, 0.0]).pack(mav)
        pos = mavlink.MAVLink_local_position_ned_message(int(t * 1e3), *x, *v).pack(mav)
        out = mavlink.MAVLink_set_attitude_target_message(int(t * 1e3), 1, 1, 7, q, 0.0, 0.0, 0.0, 0.52).pack(app)
        ref = TrajectoryPoint((2.0 * c, 2.0 * s, -1.5), v, (-0.5 * c, -0.5 * s, 0.0), (0.25 * s, -0.25 * c, 0.0))
        err = (0.0123, -0.0456, 0.001 * s)
        control = ControlOutput(10.3 + 0.1 * s, (0.01, -0.02, 0.003), R, Omega, (0.001, 0.002, 0.0), err, err,
                                 (0.001, 0.002, 0.003), (0.01, 0.02, 0.03), 1.2e-5)  # fmt: skip
        # The estimator as a flight runs it (the default unless the plan gives the thrust): a fresh filter, then fed.
        tracker = HoverThrustTracker.start(state) if tracker is None else track(tracker, state, 0.52)
        steps.append(LoggedStep((att, pos), state, ref, control, tracker, AttitudeSetpoint(q, 0.52), out))
    return steps


def record_step(rec: Recorder, step: LoggedStep) -> None:
    """The recorder calls of one control step of the flight runner: two datagrams in, the datagram out, and the
    rest of the step in one :meth:`~offboard.log.recorder.Recorder.step` (after the setpoint is out, as the runner
    calls it)."""
    now = time.monotonic()
    rec.mavlink_in(now, step.datagrams_in[0])
    rec.mavlink_in(now, step.datagrams_in[1])
    rec.mavlink_out(now, step.datagram_out)
    rec.step(step.state, setpoint=step.setpoint, latency_s=0.0008, segment="circle", reference=step.reference,
             control=step.control, hover_thrust=step.hover_thrust)  # fmt: skip


@dataclass(frozen=True, slots=True)
class RecorderRun:
    """A Recorder fed control steps as fast as it takes them: the steps, the messages in the file, and the wall
    seconds from opening it to ``close()`` returning (everything encoded, compressed, written, fsynced)."""

    steps: int
    messages: int
    seconds: float

    @property
    def msgs_per_s(self) -> float:
        return self.messages / self.seconds

    @property
    def us_per_step(self) -> float:
        """What the recorder costs a control step, open to close: its whole wall time over the steps."""
        return self.seconds / self.steps * 1e6


def recorder_runs(path: Path, steps: Sequence[LoggedStep], repeats: int) -> list[RecorderRun]:
    """A Recorder writing ``steps`` into ``path``, open to closed, per repeat (one warm-up repeat first). ``path``
    holds the last log written."""
    runs = []
    for _ in range(repeats + 1):
        t0 = time.perf_counter()
        with Recorder(path, plan="bench") as rec:
            for step in steps:
                record_step(rec, step)
        elapsed = time.perf_counter() - t0
        runs.append(RecorderRun(len(steps), open_log(path).message_count, elapsed))
    return runs[1:]


def replay_records_per_s(path: Path, repeats: int) -> list[float]:
    """Typed records per second of opening ``path`` and reading every record, per repeat (one warm-up first)."""
    rates = []
    for _ in range(repeats + 1):
        t0 = time.perf_counter()
        n = sum(1 for _ in open_log(path).records())
        rates.append(n / (time.perf_counter() - t0))
    return rates[1:]
