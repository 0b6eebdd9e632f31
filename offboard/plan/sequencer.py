"""The plan's state machine, one control step at a time: which segment is flying, its reference, and when to switch.

Pure logic for the flight's control loop: it is constructed from a validated :class:`~offboard.plan.model.Plan` and the
local NED position of the plan origin, and :meth:`Sequencer.step` is called with every fresh vehicle state. All
timing is on the vehicle's clock (``state.t``); there is no I/O and no randomness, so a logged flight replays to the
same outputs.

- The first step starts segment 0. Each step then evaluates the active segment's switching condition on the state:
  ``reached`` (the reference has settled and the vehicle is within the tolerances of it), ``after`` (its duration),
  ``timeout``; on the first that holds (in that order of precedence) the segment ends and the next is built from
  this very state, so its reference starts at the vehicle's position and velocity (``offboard.plan.build``), and
  with the acceleration the previous reference had, so that the feed-forward is continuous as well.
- The plan ends with an action for the flight: ``"land"`` when a land segment with method "auto" starts (send
  AUTO.LAND), ``"done"`` after the last segment (after a "descend" land the vehicle is on the ground),
  ``"abort"`` when a segment with ``on_timeout = "abort"`` times out or a segment's reference cannot be built.
  From then on every step returns that action with a position hold where the vehicle can stop.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Literal

from offboard.geometry import ZERO3, Vec3, add, euler_to_rot, matmul, matvec, norm, psi, sub
from offboard.plan.build import BuiltSegment, build_hold, build_segment
from offboard.plan.model import ControlMode, Output, Plan
from offboard.reference import AttitudePoint, TrajectoryPoint
from offboard.state import RigidBodyState

Action = Literal["land", "done", "abort"]
EndReason = Literal["duration", "reached", "timeout"]


@dataclass(frozen=True, slots=True)
class SegmentEvent:
    """A segment ``"started"`` or ``"ended"`` (with ``reason``) at vehicle time ``t``."""

    kind: Literal["started", "ended"]
    index: int
    name: str
    t: float
    reason: EndReason | None = None


@dataclass(frozen=True, slots=True)
class SequencerOutput:
    """What to fly at vehicle time ``t``.

    ``index``/``name`` are the active segment's (``len(plan.segments)`` and the action's name once the plan has
    ended); ``mode`` is the controller mode; ``reference`` is a TrajectoryPoint (position and velocity modes) or an
    AttitudePoint (attitude mode); ``thrust`` is the collective thrust in newtons for attitude mode (None otherwise);
    ``output`` is what to send PX4 (attitude or rates); ``events`` are this step's segment starts and ends;
    ``action`` is None while the plan flies; ``why`` says, as a sentence for the user, why the plan ended.
    """

    t: float
    index: int
    name: str
    mode: ControlMode
    segment_time: float
    reference: TrajectoryPoint | AttitudePoint
    output: Output
    thrust: float | None
    events: tuple[SegmentEvent, ...]
    action: Action | None = None
    why: str | None = None


def plan_origin(plan: Plan, start_position: Vec3) -> Vec3:
    """Where plan coordinates are zero in local NED: the vehicle's position at the start of a relative plan, the
    local origin for ``frame = "local"``."""
    return start_position if plan.frame == "relative" else (0.0, 0.0, 0.0)


class Sequencer:
    """Steps through ``plan`` from the origin ``origin`` (local NED, see :func:`plan_origin`)."""

    def __init__(self, plan: Plan, origin: Vec3) -> None:
        self.plan = plan
        self.origin = origin
        self._active: BuiltSegment | None = None
        self._t0 = 0.0
        self._action: Action | None = None
        self._why: str | None = None
        self._last: TrajectoryPoint | AttitudePoint | None = None
        self._shift: Vec3 = ZERO3  # estimate resets since the active segment was built (it was built before them)
        self._heading_shift = 0.0  # rad about NED z, likewise

    @property
    def active(self) -> BuiltSegment | None:
        """The segment being flown (the final hold once the plan has ended)."""
        return self._active

    @property
    def finished(self) -> bool:
        return self._action is not None

    @property
    def action(self) -> Action | None:
        return self._action

    def shift(self, delta: Vec3, heading: float = 0.0) -> None:
        """The estimate jumped by ``delta`` (a position reset, NED m) and turned by ``heading`` (a heading reset,
        rad about NED z): move the plan origin and the active reference's position with the first, and turn the
        active reference's heading (or attitude) with the second, as PX4's position controller moves its setpoints
        by a reset's delta, so that the jump is never commanded as a step. Segments built later start from the
        state, in the estimate's new frame; a heading the plan gives is taken in that frame."""
        self.origin = add(self.origin, delta)
        self._shift = add(self._shift, delta)
        self._heading_shift += heading

    def step(self, state: RigidBodyState) -> SequencerOutput:
        events: list[SegmentEvent] = []
        active = self._active
        if active is None:
            self._start(0, state, events)
        elif self._action is None:
            reason = self._switch(active, state.t - self._t0, state)
            if reason is not None:
                events.append(SegmentEvent("ended", active.index, active.segment.name, state.t, reason))
                if reason == "timeout" and active.segment.on_timeout == "abort":
                    why = f"segment '{active.segment.name}' timed out after {active.timeout:g} s (on_timeout = abort)"
                    self._finish("abort", state, why)
                elif active.index + 1 < len(self.plan.segments):
                    self._start(active.index + 1, state, events)
                else:
                    self._finish("done", state, "the plan ran to its end")
        return self._output(state, tuple(events))

    def _switch(self, b: BuiltSegment, tau: float, state: RigidBodyState) -> EndReason | None:
        until = b.segment.until
        if until.reached is not None and tau >= b.settle_time and self._within(b, state):
            return "reached"
        if until.after is not None and tau >= until.after:
            return "duration"
        if tau >= b.timeout:
            return "timeout"
        return None

    def _within(self, b: BuiltSegment, state: RigidBodyState) -> bool:
        tol, target = b.segment.until.reached, b.target
        assert tol is not None and target is not None
        if isinstance(target, AttitudePoint):
            angle = math.acos(max(-1.0, min(1.0, 1.0 - psi(state.R, target.R))))
            return tol.attitude is None or angle <= tol.attitude
        if tol.position is not None and norm(sub(sub(state.x, self._shift), target.x)) > tol.position:
            return False
        return tol.velocity is None or norm(sub(state.v, target.v)) <= tol.velocity

    def _start_accel(self) -> Vec3:
        # Attitude segments leave the translation to the thrust: the next reference starts without feed-forward.
        return self._last.a if isinstance(self._last, TrajectoryPoint) else (0.0, 0.0, 0.0)

    def _start(self, index: int, state: RigidBodyState, events: list[SegmentEvent]) -> None:
        try:
            built = build_segment(self.plan, index, self._join_state(state), self.origin, self._start_accel())
        except ValueError as exc:
            name = self.plan.segments[index].name
            self._finish("abort", state, f"segment '{name}' cannot be flown from the vehicle's state: {exc}")
            return
        self._active, self._t0, self._shift, self._heading_shift = built, state.t, ZERO3, 0.0
        events.append(SegmentEvent("started", index, built.segment.name, state.t))
        if built.hands_over:
            self._finish("land", state, f"segment '{built.segment.name}' hands the vehicle to the autopilot's landing")

    def _join_state(self, state: RigidBodyState) -> RigidBodyState:
        """Where the next segment starts: where the reference is, after a translational segment. Starting it from
        the vehicle instead would carry the tracking error, and the estimate's noise and bias, into the next
        reference: on PX4 SIH a figure-8 left at 2.1 m/s by the estimate (1.5 m/s by the reference) stopped 1 m
        further out, beyond its geofence. A velocity segment's position is no reference, so there only its
        velocity is taken; attitude comes from the vehicle."""
        last, active = self._last, self._active
        if active is None or not isinstance(last, TrajectoryPoint) or active.control == "attitude":
            return state
        x = state.x if active.control == "velocity" else last.x
        return RigidBodyState(state.t, x, last.v, state.R, state.Omega)

    def _finish(self, action: Action, state: RigidBodyState, why: str) -> None:
        self._active, self._t0 = build_hold(self.plan, state, self._start_accel()), state.t
        self._shift, self._heading_shift = ZERO3, 0.0
        self._action, self._why = action, why

    def _output(self, state: RigidBodyState, events: tuple[SegmentEvent, ...]) -> SequencerOutput:
        b = self._active
        assert b is not None
        tau = max(state.t - self._t0, 0.0)
        ref = _shifted(b.sample(tau), self._shift, self._heading_shift)
        self._last = ref
        finished = self._action is not None
        return SequencerOutput(
            t=state.t,
            index=b.index,
            name=self._action if finished else b.segment.name,  # type: ignore[arg-type]
            mode=b.control,
            segment_time=tau,
            reference=ref,
            output=b.output,
            thrust=b.thrust,
            events=events,
            action=self._action,
            why=self._why,
        )


def _shifted(ref: TrajectoryPoint | AttitudePoint, delta: Vec3, heading: float) -> TrajectoryPoint | AttitudePoint:
    """``ref`` moved by ``delta`` and turned by ``heading`` about NED z (positions are not turned: PX4 turns only
    its yaw setpoint on a heading reset)."""
    if heading:
        Rz = euler_to_rot(0.0, 0.0, heading)
        if isinstance(ref, AttitudePoint):
            return dataclasses.replace(ref, R=matmul(Rz, ref.R))
        ref = dataclasses.replace(
            ref, b1=matvec(Rz, ref.b1), b1_dot=matvec(Rz, ref.b1_dot), b1_ddot=matvec(Rz, ref.b1_ddot)
        )
    if delta != ZERO3 and isinstance(ref, TrajectoryPoint):
        ref = dataclasses.replace(ref, x=add(ref.x, delta))
    return ref


__all__ = ["Action", "EndReason", "SegmentEvent", "Sequencer", "SequencerOutput", "plan_origin"]
