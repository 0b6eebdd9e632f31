"""What the app makes of the autopilot's estimate: settled or not, reset jumps, and the velocity bias against the
position's derivative; and the pipeline moving the reference with a reset."""

from __future__ import annotations

import math
import random

import pytest

from offboard.estimate import (
    PositionSample,
    SettleCriteria,
    VelocityBias,
    correct_velocity,
    heading_jump,
    position_jump,
    track_velocity_bias,
    unsettled,
)
from offboard.pipeline import ControlPipeline
from offboard.plan.toml_loader import parse_toml
from offboard.state import RigidBodyState

CRITERIA = SettleCriteria(window_s=3.0, horizontal_m=0.6, vertical_m=0.6, speed_m_s=0.6)


def _still(t0: float, t1: float, at=(0.0, 0.0, 0.0), hz: float = 30.0) -> list[PositionSample]:
    n = round((t1 - t0) * hz)
    return [PositionSample(t0 + i / hz, at, (0.0, 0.0, 0.0)) for i in range(n + 1)]


def test_a_still_estimate_is_settled_only_after_a_whole_window() -> None:
    assert unsettled([], CRITERIA) == "no position estimate yet"
    assert unsettled(_still(10.0, 12.0), CRITERIA) == "2.0 s of position estimate so far"
    assert unsettled(_still(10.0, 13.0), CRITERIA) is None


def test_a_drifting_or_jumping_estimate_is_not_settled_until_a_window_has_passed_since() -> None:
    # PX4 SIH before GPS fusion: the estimate runs away at metres per second, then resets close to the truth.
    drift = [PositionSample(10 + i / 30, (0.0, 1.5 * i / 30, 0.0), (0.0, 1.5, 0.0)) for i in range(91)]
    assert unsettled(drift, CRITERIA) == "the estimate moved 4.50 m horizontally in the last 3 s"
    after = drift + _still(13.04, 14.0)
    assert "horizontally" in (unsettled(after, CRITERIA) or "")
    assert unsettled(after + _still(14.0, 16.1), CRITERIA) is None
    rising = [PositionSample(i / 30, (0.0, 0.0, -0.3 * i / 30), (0.0, 0.0, -0.3)) for i in range(91)]
    assert unsettled(rising, CRITERIA) == "the estimate moved 0.90 m vertically in the last 3 s"
    fast = [PositionSample(i / 30, (0.0, 0.0, 0.0), (0.7, 0.0, 0.0)) for i in range(91)]
    assert unsettled(fast, CRITERIA) == "the estimated speed is 0.70 m/s"


def _state(t: float, x=(0.0, 0.0, 0.0), v=(0.0, 0.0, 0.0)) -> RigidBodyState:
    return RigidBodyState(t, x, v)


def test_a_reset_is_a_jump_no_flight_can_make_and_its_delta_is_what_flight_does_not_explain() -> None:
    a = _state(1.0, (0.0, 0.0, -2.0), (2.0, 0.0, 0.0))
    # 2 m/s for 20 ms is 4 cm: honest motion, with or without a little acceleration.
    assert position_jump(a, _state(1.02, (0.04, 0.0, -2.0), (2.0, 0.0, 0.0))) is None
    assert position_jump(a, _state(1.02, (0.045, 0.0, -2.0), (2.5, 0.0, 0.0))) is None
    delta = position_jump(a, _state(1.02, (0.04 + 0.74, -0.3, -2.0), (2.0, 0.0, 0.0)))
    assert delta == pytest.approx((0.74, -0.3, 0.0), abs=1e-9)
    assert position_jump(a, _state(1.0, (5.0, 0.0, 0.0))) is None  # no time passed: nothing to judge


def test_the_velocity_bias_filter_recovers_an_estimator_velocity_offset_and_leaves_a_true_one_alone() -> None:
    rng = random.Random(3)
    bias = (0.7, -0.4, 0.1)
    vb = vb_true = VelocityBias()
    t, x = 0.0, [0.0, 0.0, -1.5]
    for _ in range(300):  # 10 s of positions at 30 Hz, the vehicle weaving at up to 1 m/s
        v = (math.sin(t), 0.5 * math.cos(2 * t), 0.2 * math.sin(3 * t))
        dt = 1 / 30 + rng.uniform(-0.004, 0.004)  # pairing with a 250 Hz attitude stream jitters the times
        t += dt
        v_new = (math.sin(t), 0.5 * math.cos(2 * t), 0.2 * math.sin(3 * t))
        x = [x[i] + 0.5 * (v[i] + v_new[i]) * dt for i in range(3)]
        vb = track_velocity_bias(vb, _state(t, tuple(x), tuple(v_new[i] + bias[i] for i in range(3))))
        vb_true = track_velocity_bias(vb_true, _state(t, tuple(x), v_new))
    assert vb.bias == pytest.approx(tuple(-b for b in bias), abs=0.03)
    assert max(abs(b) for b in vb_true.bias) < 0.01
    corrected = correct_velocity(_state(t, tuple(x), (1.0 + bias[0], bias[1], bias[2])), vb)
    assert corrected.v == pytest.approx((1.0, 0.0, 0.0), abs=0.03)


def test_a_reset_neither_moves_the_velocity_bias_nor_counts_as_motion() -> None:
    vb = VelocityBias()
    vb = track_velocity_bias(vb, _state(0.0))
    vb = track_velocity_bias(vb, _state(0.033, (3.0, 0.0, 0.0)))  # a 3 m jump in 33 ms: a reset
    assert vb.bias == (0.0, 0.0, 0.0)
    same = track_velocity_bias(vb, _state(0.037, (3.0, 0.0, 0.0)))  # the same position with a newer attitude
    assert same is vb


HOVER = """
name = "hold"
[[segment]]
name = "hold"
mode = "hover"
until = { after = 5.0 }
"""


def test_the_pipeline_moves_the_reference_with_a_reset_so_the_jump_is_not_commanded() -> None:
    plan = parse_toml(HOVER, "hold.toml")
    pipeline = ControlPipeline(plan, (0.0, 0.0, -1.0))
    before = pipeline.step(_state(0.0, (0.0, 0.0, -1.0)))
    assert before.reset is None
    after = pipeline.step(_state(0.02, (0.8, -0.5, -1.3)))  # the estimate jumps 0.99 m in 20 ms
    assert after.reset == pytest.approx((0.8, -0.5, -0.3), abs=1e-9)
    assert after.control.e_x == pytest.approx((0.0, 0.0, 0.0), abs=1e-9)  # no step in the error
    assert pipeline.sequencer.origin == pytest.approx((0.8, -0.5, -1.3), abs=1e-9)
    assert after.sequence.reference.x == pytest.approx((0.8, -0.5, -1.3), abs=1e-9)


def _yawed(t: float, yaw: float, rate: float = 0.0, x=(0.0, 0.0, -1.0)) -> RigidBodyState:
    c, s = math.cos(yaw), math.sin(yaw)
    return RigidBodyState(t, x, (0.0, 0.0, 0.0), ((c, -s, 0.0), (s, c, 0.0), (0.0, 0.0, 1.0)), (0.0, 0.0, rate))


def test_a_heading_reset_is_a_turn_the_yaw_rate_does_not_explain() -> None:
    a = _yawed(1.0, 0.3, rate=2.0)
    assert heading_jump(a, _yawed(1.02, 0.34, rate=2.0)) is None  # 2 rad/s for 20 ms
    assert heading_jump(a, _yawed(1.02, 0.34 + 0.25, rate=2.0)) == pytest.approx(0.25, abs=1e-9)
    assert heading_jump(_yawed(1.0, 3.1), _yawed(1.02, -3.1)) is None  # across ±pi is 0.08 rad, not 6.2
    tilted = RigidBodyState(1.02, (0.0, 0.0, -1.0), R=((0.5, 0.0, 0.866), (0.0, 1.0, 0.0), (-0.866, 0.0, 0.5)))
    assert heading_jump(a, tilted) is None  # a body tilted 60° (a flip) has no heading to judge


def test_the_pipeline_turns_the_heading_reference_with_a_heading_reset() -> None:
    plan = parse_toml(HOVER, "hold.toml")
    pipeline = ControlPipeline(plan, (0.0, 0.0, -1.0))
    before = pipeline.step(_yawed(0.0, 0.0))
    assert before.heading_reset is None
    after = pipeline.step(_yawed(0.02, 0.4))  # the heading estimate jumps 0.4 rad in 20 ms, no yaw rate
    assert after.heading_reset == pytest.approx(0.4, abs=1e-9)
    b1 = after.sequence.reference.b1
    assert math.atan2(b1[1], b1[0]) == pytest.approx(
        math.atan2(before.sequence.reference.b1[1], before.sequence.reference.b1[0]) + 0.4, abs=1e-9
    )
    assert after.control.e_R == pytest.approx((0.0, 0.0, 0.0), abs=1e-9)  # no commanded turn
    assert after.reset is None and pipeline.sequencer.origin == pytest.approx((0.0, 0.0, -1.0))
