"""The control loop without a socket: control samples in, SET_ATTITUDE_TARGETs out to a fake sender, every step into
a fake recorder; what the loop sends is checked against a pipeline of its own stepped on the same states."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest

from offboard.control.setpoint import AttitudeSetpoint
from offboard.flight.control_loop import ControlLoop, Ending
from offboard.flight.status import Status, StatusLine
from offboard.geometry import so3_exp
from offboard.link.telemetry import ControlSample
from offboard.log.schema import EventKind
from offboard.pipeline import ControlPipeline
from offboard.plan.load import load_plan
from offboard.plan.sequencer import plan_origin
from offboard.state import RigidBodyState

HOVER = load_plan(Path(__file__).resolve().parents[1] / "flightplans" / "hover.toml")
LATENCY_S = 0.25  # what the fake sender adds to the receive time: a binary fraction, so latencies compare exactly


@dataclass
class Sent:
    time_boot_ms: int
    q: tuple[float, ...]
    rates: tuple[float, ...]
    thrust: float
    type_mask: int


@dataclass
class FakeSetpoints:
    """Keeps what would have gone out; returns the send time as the sample's receive time plus LATENCY_S."""

    rx_time: float = 0.0
    sent: list[Sent] = field(default_factory=list)
    fail: Exception | None = None

    def send_attitude_target(self, time_boot_ms: int, q, rates, thrust: float, type_mask: int) -> float:
        if self.fail is not None:
            raise self.fail
        self.sent.append(Sent(time_boot_ms, tuple(q), tuple(rates), thrust, type_mask))
        return self.rx_time + LATENCY_S


@dataclass
class FakeTelemetry:
    on_ground: bool = False


@dataclass
class FakeRecorder:
    steps: list[tuple[RigidBodyState, dict[str, Any]]] = field(default_factory=list)
    events: list[tuple[str, str, dict[str, Any]]] = field(default_factory=list)

    def step(self, state: RigidBodyState, **fields: Any) -> None:
        self.steps.append((state, fields))

    def event(self, kind: str, text: str = "", **fields: Any) -> None:
        self.events.append((kind, text, fields))

    def kinds(self) -> list[str]:
        return [kind for kind, _, _ in self.events]


class Rig:
    def __init__(self, status: StatusLine | None = None) -> None:
        self.setpoints, self.telemetry, self.recorder = FakeSetpoints(), FakeTelemetry(), FakeRecorder()
        self.ends: list[tuple[Ending, str]] = []
        self.lines: list[str] = []
        self.loop = ControlLoop(
            HOVER,
            self.setpoints,  # type: ignore[arg-type]
            self.telemetry,  # type: ignore[arg-type]
            self.recorder,  # type: ignore[arg-type]
            on_end=lambda kind, reason: self.ends.append((kind, reason)),
            progress=self.lines.append,
            status=status,
        )

    def feed(self, state: RigidBodyState) -> None:
        rx_time = 1000.0 + state.t
        self.setpoints.rx_time = rx_time
        self.loop.on_sample(ControlSample(state, state.t, rx_time))


ON_GROUND = RigidBodyState(12.5, (0.3, -0.2, 0.05), R=so3_exp((0.0, 0.0, 0.7)))


def test_an_idle_sample_is_answered_with_level_current_heading_and_zero_thrust():
    rig = Rig()
    rig.feed(ON_GROUND)

    assert rig.setpoints.sent == [Sent(12_500, (math.cos(0.35), 0.0, 0.0, math.sin(0.35)), (0.0,) * 3, 0.0, 7)]
    [(state, fields)] = rig.recorder.steps
    assert state is ON_GROUND
    assert fields == {"setpoint": AttitudeSetpoint(rig.setpoints.sent[0].q, 0.0), "latency_s": LATENCY_S}
    assert rig.recorder.events == [] and rig.ends == [] and rig.loop.phase == "idle"


def test_a_flying_sample_sends_the_pipelines_setpoint_once_and_records_the_step():
    rig = Rig()
    rig.loop.phase = "flying"
    rig.feed(ON_GROUND)

    expected = ControlPipeline(HOVER, plan_origin(HOVER, ON_GROUND.x)).step(ON_GROUND)
    [sent] = rig.setpoints.sent
    assert sent.type_mask == expected.setpoint.TYPE_MASK == 7
    assert sent.q == pytest.approx(expected.setpoint.q, abs=1e-15)
    assert sent.thrust == pytest.approx(expected.setpoint.thrust, abs=1e-15) and 0.0 < sent.thrust < 1.0
    assert sent.time_boot_ms == 12_500

    assert rig.recorder.kinds() == [EventKind.PLAN_STARTED, EventKind.SEGMENT_START]
    assert rig.recorder.events[0][2]["origin"] == plan_origin(HOVER, ON_GROUND.x)
    [(state, fields)] = rig.recorder.steps
    assert state is ON_GROUND and fields["latency_s"] == LATENCY_S
    assert fields["setpoint"].thrust == sent.thrust and fields["segment"] == expected.sequence.name
    assert fields["control"].f == pytest.approx(expected.control.f, abs=1e-12)
    assert {"reference", "hover_thrust"} <= fields.keys()
    assert rig.lines == ["segment 1/3 'takeoff' (takeoff)"] and rig.ends == []


def test_a_failing_check_is_a_failsafe_and_nothing_is_sent():
    rig = Rig()
    rig.loop.phase = "flying"
    rig.feed(ON_GROUND)
    tilted = RigidBodyState(12.504, ON_GROUND.x, R=so3_exp((math.radians(80.0), 0.0, 0.0)))
    rig.feed(tilted)

    assert len(rig.setpoints.sent) == 1  # the first sample's only
    assert rig.loop.phase == "passive"
    [reason] = rig.loop.failsafes
    assert "tilt" in reason
    assert rig.recorder.events[-1] == (EventKind.FAILSAFE, reason, {"t": tilted.t, "reason": reason})
    assert rig.recorder.steps[-1] == (tilted, {})  # the state alone: no setpoint went out
    assert rig.ends == [(Ending.ABORT, f"failsafe: {reason}")]
    assert rig.lines[-1] == f"FAILSAFE: {reason}: stopping setpoints, commanding Hold"


def test_a_step_that_raises_is_a_failsafe_with_its_cause():
    rig = Rig()
    rig.loop.phase = "flying"
    rig.setpoints.fail = ValueError("SET_ATTITUDE_TARGET with non-finite values")
    rig.feed(ON_GROUND)

    assert rig.loop.failsafes == ["control step failed: ValueError: SET_ATTITUDE_TARGET with non-finite values"]
    assert rig.recorder.steps == [(ON_GROUND, {})] and rig.loop.phase == "passive"


@pytest.mark.parametrize("on_ground", [True, False])
def test_the_ground_the_autopilot_reports_reaches_the_checks(on_ground):
    # A vehicle that stays on the ground while the takeoff's reference climbs: a failsafe only if the autopilot's land
    # detector says so.
    rig = Rig()
    rig.loop.phase = "flying"
    rig.telemetry.on_ground = on_ground
    for k in range(2000):  # 8 s
        rig.feed(RigidBodyState(ON_GROUND.t + 0.004 * k, ON_GROUND.x))
    if on_ground:
        [reason] = rig.loop.failsafes
        assert reason.startswith("the autopilot says the vehicle is on the ground while the plan has it")
    else:
        assert rig.loop.failsafes == [] and len(rig.setpoints.sent) == 2000


def test_a_passive_loop_sends_nothing_and_records_the_state():
    rig = Rig()
    rig.loop.phase = "passive"
    rig.feed(ON_GROUND)
    assert rig.setpoints.sent == [] and rig.recorder.steps == [(ON_GROUND, {})] and rig.recorder.events == []


def test_a_repeated_failsafe_is_not_news():
    rig = Rig()
    rig.loop.phase = "flying"
    rig.loop.failsafe("stale telemetry: no attitude and position sample for 0.5 s")
    rig.loop.failsafe("link lost")
    assert rig.loop.failsafes == ["stale telemetry: no attitude and position sample for 0.5 s"]
    assert len(rig.ends) == 1 and rig.recorder.kinds() == [EventKind.FAILSAFE]


def test_the_status_line_shows_a_flying_step_a_few_times_a_second():
    shown: list[Status] = []
    rig = Rig(StatusLine(shown.append, period_s=0.2))
    rig.loop.phase = "flying"
    for k in range(250):  # one vehicle second at 250 Hz
        rig.feed(RigidBodyState(ON_GROUND.t + 0.004 * k, ON_GROUND.x))
    assert len(shown) == 5
    first = shown[0]
    assert (first.segment, first.t, first.thrust) == ("takeoff", ON_GROUND.t, rig.setpoints.sent[0].thrust)
    assert first.position_error == pytest.approx(0.0, abs=1e-9)  # the plan starts where the vehicle is
    assert first.line().startswith("  takeoff          t   12.50 s  seg   0.00 s  |e_x|    0.0 cm  thrust 0.")


def test_a_status_without_a_position_error_shows_a_dash():
    assert "|e_x|       -   thrust 0.500" in Status("flip", 1.0, 0.5, math.nan, 0.5).line()
