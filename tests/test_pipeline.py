"""The control pipeline's hover-thrust estimation, closed loop on a simple vehicle model, and its state front end.

The model here is a point mass whose attitude follows the setpoint at once and whose collective reaches the motors
through a first-order lag: enough to check that the estimate the pipeline derives from states alone converges to
the vehicle's real hover thrust and holds its altitude, not a simulator (the end-to-end test flies sitl_stub).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import pytest

from offboard.control.setpoint import AttitudeSetpoint
from offboard.control.thrust import (
    IN_AIR_HEIGHT,
    MAX_SAMPLE_GAP,
    HoverThrustParams,
    HoverThrustTracker,
    ThrustModel,
    track,
)
from offboard.geometry import IDENTITY, Vec3, quat_to_rot, so3_exp
from offboard.pipeline import ControlPipeline, Step
from offboard.plan.errors import PlanError
from offboard.plan.model import Plan
from offboard.plan.toml_loader import parse_toml
from offboard.state import RigidBodyState

G = 9.81
DT = 0.004  # 250 Hz telemetry, as PX4's ATTITUDE_QUATERNION + LOCAL_POSITION_NED
MOTOR_TAU = 0.05  # SIH_T_TAU
SUBSTEPS = 4

HOVER_PLAN = """
name = "hover"
{vehicle}
[[segment]]
mode = "takeoff"
altitude = 1.5
speed = 0.5

[[segment]]
name = "hold"
mode = "hover"
until = {{ after = 20 }}
"""


def hover_plan(vehicle: str = "") -> Plan:
    return parse_toml(HOVER_PLAN.format(vehicle=vehicle), "test.toml")


@dataclass(frozen=True)
class Run:
    states: list[RigidBodyState]
    steps: list[Step]


def fly(plan: Plan, true_hover: float, seconds: float, *, drag: float = 1.0) -> Run:
    """Fly ``plan`` with a pipeline on a vehicle of the plan's mass whose real hover thrust is ``true_hover``."""
    mass = plan.vehicle.mass
    max_thrust = mass * G / true_hover
    x: Vec3 = (0.0, 0.0, 0.0)
    v: Vec3 = (0.0, 0.0, 0.0)
    R, u, t = IDENTITY, 0.0, 10.0
    pipeline = ControlPipeline(plan, x)
    run = Run([], [])
    for _ in range(round(seconds / DT)):
        state = RigidBodyState(t, x, v, R, (0.0, 0.0, 0.0))
        step = pipeline.step(state)
        run.states.append(state)
        run.steps.append(step)
        assert isinstance(step.setpoint, AttitudeSetpoint)
        R = quat_to_rot(step.setpoint.q)
        h = DT / SUBSTEPS
        for _ in range(SUBSTEPS):
            u += h / MOTOR_TAU * (step.setpoint.thrust - u)
            f = max_thrust * u / mass
            a = [-f * R[i][2] - drag / mass * v[i] for i in range(3)]
            a[2] += G
            v = tuple(v[i] + h * a[i] for i in range(3))  # type: ignore[assignment]
            x = tuple(x[i] + h * v[i] for i in range(3))  # type: ignore[assignment]
            if x[2] > 0.0:  # the ground
                x, v = (x[0], x[1], 0.0), (0.0, 0.0, min(v[2], 0.0))
        t += DT
    return run


@pytest.fixture(scope="module")
def heavy() -> Run:
    """The default plan (SIH's 0.49) on a vehicle that needs 0.64 to hover: 1.3 times the thrust."""
    return fly(hover_plan(), 0.64, 25.0)


@pytest.mark.slow
def test_the_estimate_converges_to_the_real_hover_thrust_and_holds_altitude(heavy: Run) -> None:
    last = heavy.steps[-1]
    assert last.hover_thrust.hover_thrust == pytest.approx(0.64, rel=3e-3)
    assert last.hover_thrust.estimate.valid and last.hover_thrust.in_air
    assert abs(last.control.e_x[2]) < 0.02
    assert abs(heavy.states[-1].x[2] + 1.5) < 0.02
    estimates = [s.hover_thrust.hover_thrust for s in heavy.steps]
    assert all(0.1 <= h <= 0.9 for h in estimates)  # PX4's bounds
    assert estimates[0] == 0.49  # starts from the plan's hover thrust


def test_without_the_estimate_the_heavier_vehicle_sags(heavy: Run) -> None:
    plan = hover_plan("[vehicle]\nhover_thrust = 0.49\n[controller]\nk_i = 0")
    assert plan.controller.integral is None
    fixed = fly(plan, 0.64, 25.0)
    sag = fixed.steps[-1].control.e_x[2]
    # k_x e_z must make up the missing thrust, (0.64 / 0.49 - 1) of the weight the plan believes in: that far below.
    k_x = plan.controller.gains.k_x[2]
    missing = (0.64 / 0.49 - 1.0) * plan.vehicle.mass * plan.vehicle.g
    assert sag == pytest.approx(missing / k_x, rel=0.1)
    assert sag > 20 * abs(heavy.steps[-1].control.e_x[2])
    # The estimate is still computed (and logged) from the states, only not applied.
    assert fixed.steps[-1].hover_thrust.hover_thrust == pytest.approx(0.64, rel=1e-2)


@pytest.mark.slow
def test_the_integral_makes_up_the_missing_thrust_up_to_its_bound() -> None:
    """With the default integral (at most 0.3 m g) and no estimate: 0.306 m g is missing, so the integral saturates
    and k_x e_z makes up only the 0.006 m g beyond its bound; a smaller deficit (0.58 instead of 0.64, 0.18 m g) is
    worked off to nothing."""
    plan = hover_plan("[vehicle]\nhover_thrust = 0.49")
    integral = plan.controller.integral
    assert integral is not None
    weight = plan.vehicle.mass * plan.vehicle.g
    k_x = plan.controller.gains.k_x[2]
    saturated = fly(plan, 0.64, 25.0).steps[-1]
    missing = (0.64 / 0.49 - 1.0) * weight
    assert saturated.control.e_x[2] == pytest.approx((missing - integral.max_force[2]) / k_x, rel=0.1)
    assert saturated.integral[2] == pytest.approx(-integral.max_force[2])  # pushing up, NED
    within = fly(plan, 0.58, 25.0).steps[-1]
    assert abs(within.control.e_x[2]) < 0.005
    assert within.integral[2] == pytest.approx(-(0.58 / 0.49 - 1.0) * weight, rel=0.05)


@pytest.mark.slow
def test_the_estimate_maps_thrust_and_a_given_hover_thrust_does_not_move(heavy: Run) -> None:
    pipeline = ControlPipeline(hover_plan(), (0.0, 0.0, 0.0))
    assert pipeline.estimated
    for state, old in zip(heavy.states, heavy.steps, strict=True):
        step = pipeline.step(state)
        assert pipeline.thrust_model == ThrustModel.from_estimate(step.hover_thrust.estimate, 1.0, G)
        assert step.setpoint == old.setpoint
    fixed = ControlPipeline(hover_plan("[vehicle]\nhover_thrust = 0.49"), (0.0, 0.0, 0.0))
    assert not fixed.estimated
    for state in heavy.states[:2000]:
        fixed.step(state)
    assert fixed.thrust_model == fixed.plan.vehicle.thrust
    given = ThrustModel(30.0)
    explicit = ControlPipeline(hover_plan(), (0.0, 0.0, 0.0), thrust_model=given)
    assert not explicit.estimated
    explicit.step(heavy.states[0])
    assert explicit.thrust_model is given


@pytest.mark.slow
def test_a_rerun_on_the_recorded_states_reproduces_the_estimate_bit_for_bit(heavy: Run) -> None:
    pipeline = ControlPipeline(hover_plan(), (0.0, 0.0, 0.0))
    rerun = [pipeline.step(s) for s in heavy.states]
    assert [s.hover_thrust for s in rerun] == [s.hover_thrust for s in heavy.steps]
    assert [s.setpoint for s in rerun] == [s.setpoint for s in heavy.steps]


@pytest.mark.slow
def test_a_lighter_vehicle_is_learned_too() -> None:
    run = fly(hover_plan(), 0.35, 25.0)
    assert run.steps[-1].hover_thrust.hover_thrust == pytest.approx(0.35, rel=3e-3)
    assert abs(run.steps[-1].control.e_x[2]) < 0.02


def test_a_climb_against_drag_is_not_mistaken_for_a_lighter_vehicle() -> None:
    # Without the drag term the climb at 0.5 m/s would look like 0.5 m/s^2 of extra lift: ~5 % of hover thrust.
    run = fly(hover_plan(), 0.49, 6.0, drag=1.0)
    climbing = [s for s, st in zip(run.steps, run.states, strict=True) if st.v[2] < -0.4 and s.hover_thrust.in_air]
    assert len(climbing) > 100
    assert all(abs(s.hover_thrust.hover_thrust - 0.49) < 0.01 for s in climbing)


# --- the plan says whether to estimate --------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("vehicle", "estimated"),
    [
        ("", True),
        ("[vehicle]\nmass = 1.3", True),
        ("[vehicle]\nhover_thrust = 0.6", False),
        ("[vehicle]\nmax_thrust = 25.0", False),
        ("[vehicle]\nhover_thrust = 0.6\nestimate_hover_thrust = true", True),
        ("[vehicle]\nestimate_hover_thrust = false", False),
    ],
)
def test_the_plan_estimates_unless_it_gives_the_thrust(vehicle: str, estimated: bool) -> None:
    plan = hover_plan(vehicle)
    assert plan.vehicle.estimate_hover_thrust is estimated
    assert ControlPipeline(plan, (0.0, 0.0, 0.0)).estimated is estimated


def test_the_estimate_starts_from_the_plans_hover_thrust() -> None:
    plan = hover_plan("[vehicle]\nhover_thrust = 0.6\nestimate_hover_thrust = true")
    step = ControlPipeline(plan, (0.0, 0.0, 0.0)).step(RigidBodyState(1.0))
    assert step.hover_thrust.hover_thrust == pytest.approx(0.6, rel=1e-12)


def test_a_bad_estimate_flag_is_one_line_naming_it() -> None:
    with pytest.raises(PlanError, match=r"test.toml.*estimate_hover_thrust must be true or false"):
        hover_plan('[vehicle]\nestimate_hover_thrust = "yes"')


# --- the tracker: the estimator fed from states -----------------------------------------------------------------

PARAMS = HoverThrustParams(hover_thrust=0.5)
TRUE_HOVER = 0.6


def _hovering(t: float, z: float = -1.0, v_z: float = 0.0, R=IDENTITY) -> RigidBodyState:
    return RigidBodyState(t, (0.0, 0.0, z), (0.0, 0.0, v_z), R, (0.0, 0.0, 0.0))


def _tracker(t: float = 0.0) -> HoverThrustTracker:
    """A tracker whose flight started on the ground (z = 0), now in the air at 1 m."""
    return replace(HoverThrustTracker.start(_hovering(t, z=0.0), PARAMS), t=t, in_air=True)


def _hold(tracker: HoverThrustTracker, thrust: float, seconds: float, R=IDENTITY) -> HoverThrustTracker:
    """States of a vehicle that does not accelerate under ``thrust``, every DT."""
    t = tracker.t
    for _ in range(round(seconds / DT)):
        t += DT
        tracker = track(tracker, _hovering(t, R=R), thrust, params=PARAMS)
    return tracker


def test_the_first_state_starts_from_the_reset_estimate_and_a_hover_prior() -> None:
    tr = HoverThrustTracker.start(_hovering(3.0, z=-0.2, v_z=0.1), PARAMS)
    assert (tr.hover_thrust, tr.estimate.hover_thrust_var) == (0.5, pytest.approx(0.1**2))
    assert (tr.ground_z, tr.t, tr.v_z, tr.accel_z, tr.thrust_z, tr.in_air) == (-0.2, 3.0, 0.1, 0.0, 0.5, False)


def test_steady_hover_at_a_thrust_is_learned_as_the_hover_thrust() -> None:
    tr = _hold(_tracker(), TRUE_HOVER, 5.0)
    assert tr.hover_thrust == pytest.approx(TRUE_HOVER, abs=1e-3)
    assert tr.estimate.valid


def test_a_tilted_hover_projects_the_thrust_on_the_vertical() -> None:
    R = so3_exp((math.radians(30.0), 0.0, 0.0))
    tr = _hold(_tracker(), TRUE_HOVER / R[2][2], 5.0, R=R)
    assert tr.hover_thrust == pytest.approx(TRUE_HOVER, abs=1e-3)


def test_on_the_ground_nothing_is_fused() -> None:
    tr = HoverThrustTracker.start(_hovering(0.0, z=0.0), PARAMS)
    t = 0.0
    for _ in range(500):
        t += DT
        tr = track(tr, _hovering(t, z=-0.5 * IN_AIR_HEIGHT), 0.2, params=PARAMS)
    assert not tr.in_air
    assert tr.estimate == HoverThrustTracker.start(_hovering(0.0), PARAMS).estimate
    tr = track(tr, _hovering(t + DT, z=-1.5 * IN_AIR_HEIGHT), 0.2, params=PARAMS)
    # in the air it fuses at once: holding still at 0.2 moves the estimate from 0.5 towards 0.2
    assert tr.in_air and 0.2 < tr.estimate.hover_thrust < 0.5


def test_a_repeated_or_too_close_state_is_skipped() -> None:
    tr = _hold(_tracker(), TRUE_HOVER, 0.1)
    assert track(tr, _hovering(tr.t), 0.9, params=PARAMS) is tr
    assert track(tr, _hovering(tr.t + 0.0015, v_z=1.0), 0.9, params=PARAMS) is tr
    later = track(tr, _hovering(tr.t + 0.003), TRUE_HOVER, params=PARAMS)
    assert later.t == tr.t + 0.003 and later.estimate != tr.estimate


@pytest.mark.parametrize("dt", [MAX_SAMPLE_GAP + 0.01, 5.0, -0.2])
def test_a_gap_or_a_clock_going_back_restarts_without_fusing(dt: float) -> None:
    tr = _hold(_tracker(), TRUE_HOVER, 1.0)
    # Across the gap the velocity changed by 3 m/s: no acceleration may be made of that.
    after = track(tr, _hovering(tr.t + dt, v_z=3.0), TRUE_HOVER, params=PARAMS)
    assert after.estimate == tr.estimate
    assert (after.t, after.v_z, after.accel_z, after.thrust_z) == (tr.t + dt, 3.0, 0.0, tr.hover_thrust)
    resumed = _hold(replace(after, v_z=0.0), TRUE_HOVER, 4.0)
    assert resumed.hover_thrust == pytest.approx(TRUE_HOVER, abs=1e-3)


def test_non_finite_velocity_restarts_without_fusing() -> None:
    tr = _hold(_tracker(), TRUE_HOVER, 1.0)
    bad = track(tr, _hovering(tr.t + DT, v_z=math.nan), TRUE_HOVER, params=PARAMS)
    assert bad.estimate == tr.estimate
    good = track(bad, _hovering(bad.t + DT), TRUE_HOVER, params=PARAMS)
    assert good.estimate == tr.estimate and good.v_z == 0.0  # one more state to have a difference again
    assert _hold(good, TRUE_HOVER, 0.1).estimate != tr.estimate


def test_the_estimate_is_bounded_whatever_the_states_say() -> None:
    # Falling at 1 g with full thrust: no hover thrust explains it, the filter stops at PX4's 0.9, and the thrust
    # model built from it is that of a vehicle hovering at 0.9 (1 kg: 9.81 N / 0.9 at full thrust).
    tr, t, v_z = _tracker(), 0.0, 0.0
    for _ in range(2000):
        t, v_z = t + DT, v_z + G * DT
        tr = track(tr, _hovering(t, v_z=v_z), 1.0, params=PARAMS)
    assert (PARAMS.hover_min, PARAMS.hover_max) == (0.1, 0.9)
    assert tr.hover_thrust == PARAMS.hover_max
    assert ThrustModel.from_estimate(tr.estimate, 1.0, G).max_thrust == pytest.approx(G / PARAMS.hover_max)
    # Holding still at 0.05, less than any hover thrust it may believe in: it stops at PX4's 0.1.
    assert _hold(_tracker(), 0.05, 8.0).hover_thrust == PARAMS.hover_min
