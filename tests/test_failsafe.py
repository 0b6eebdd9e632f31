"""The app's failsafe policy of one control step (offboard.failsafe.check_step), without a socket: a real pipeline
step on a hover plan, checked against the plan's limits in the order the runner relies on."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import pytest

from offboard.failsafe import ON_GROUND_S, THRUST_SATURATION_S, StepContext, Watches, check_step
from offboard.geometry import so3_exp
from offboard.pipeline import ControlPipeline, Step
from offboard.plan.load import load_plan
from offboard.state import RigidBodyState

HOVER = load_plan(Path(__file__).resolve().parents[1] / "flightplans" / "hover.toml")
ORIGIN = (0.0, 0.0, 0.0)


def _step(state: RigidBodyState) -> Step:
    return ControlPipeline(HOVER, ORIGIN).step(state)


def _ctx(**changes) -> StepContext:
    ctx = StepContext(ORIGIN, HOVER.limits, max_thrust=20.0, plan_hover_thrust=0.49, on_ground=False)
    return dataclasses.replace(ctx, **changes)


def test_a_step_within_the_limits_flies_on():
    state = RigidBodyState(1.0, (0.0, 0.0, -0.2))
    watches, reason = check_step(Watches(), _step(state), state, _ctx())
    assert reason is None and watches == Watches()


def test_climbing_through_the_ceiling_is_named():
    state = RigidBodyState(1.0, (0.0, 0.0, -(HOVER.limits.max_altitude + 5.0)))
    _, reason = check_step(Watches(), _step(state), state, _ctx())
    assert reason is not None and "ceiling" in reason


def test_a_tilt_far_beyond_the_plan_is_named():
    state = RigidBodyState(1.0, (0.0, 0.0, -1.0), R=so3_exp((math.radians(80.0), 0.0, 0.0)))
    _, reason = check_step(Watches(), _step(state), state, _ctx())
    assert reason is not None and "tilt" in reason


def test_a_non_finite_output_comes_first():
    state = RigidBodyState(1.0, (0.0, 0.0, -0.2))
    step = _step(state)
    broken = dataclasses.replace(step, control=dataclasses.replace(step.control, f=math.nan))
    far = RigidBodyState(1.0, (0.0, 0.0, -(HOVER.limits.max_altitude + 5.0)))
    _, reason = check_step(Watches(), broken, far, _ctx())
    assert reason == "non-finite thrust f"


def test_thrust_saturation_must_last_before_it_is_a_reason():
    state = RigidBodyState(1.0, (0.0, 0.0, -0.2))
    step = _step(state)
    weak = _ctx(max_thrust=step.control.f / 2)  # the step asks for twice what the vehicle has
    watches, reason = check_step(Watches(), step, state, weak)
    assert reason is None and watches.thrust.since == 1.0
    later = dataclasses.replace(state, t=1.0 + THRUST_SATURATION_S + 0.01)
    _, reason = check_step(watches, step, later, weak)
    assert reason is not None and "thrust" in reason


def test_on_the_ground_while_the_plan_has_it_up_must_last_too():
    state = RigidBodyState(10.0, (0.0, 0.0, -1.5))
    step = _step(state)
    assert -step.sequence.reference.x[2] > 0.5, "the hover's reference is up"
    grounded = _ctx(on_ground=True)
    watches, reason = check_step(Watches(), step, state, grounded)
    assert reason is None and watches.ground.since == 10.0
    _, reason = check_step(watches, step, dataclasses.replace(state, t=10.0 + ON_GROUND_S + 0.01), grounded)
    assert reason is not None and "on the ground" in reason
    _, reason = check_step(watches, step, dataclasses.replace(state, t=10.0 + ON_GROUND_S + 0.01), _ctx())
    assert reason is None


@pytest.mark.parametrize("ratio", [0.3, 2.5])
def test_a_vehicle_that_does_not_respond_as_modelled_is_named(ratio):
    state = RigidBodyState(1.0, (0.0, 0.0, -1.0))
    step = _step(state)
    flying = dataclasses.replace(step, hover_thrust=dataclasses.replace(step.hover_thrust, in_air=True))
    _, reason = check_step(Watches(), flying, state, _ctx(plan_hover_thrust=step.hover_thrust.hover_thrust / ratio))
    assert reason is not None and "does not respond as modelled" in reason
