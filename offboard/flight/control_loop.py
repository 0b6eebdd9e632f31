"""The control loop: what the app does with each control sample, synchronously, with no I/O but what it is given.

Control is event-driven: every fresh attitude + position sample gives one :meth:`ControlLoop.on_sample`, which in
the phase the flight is in

- ``idle`` (before the plan flies) answers with "level, current heading, zero thrust", so PX4 has a live offboard
  signal when OFFBOARD is asked for and the motors idle once armed;
- ``flying`` runs one :class:`~offboard.pipeline.ControlPipeline` step on the vehicle's clock, the failsafe checks
  of :func:`offboard.failsafe.check_step`, and sends one SET_ATTITUDE_TARGET unless a check failed;
- ``passive`` (after a failsafe, an interrupt, the hand-over to AUTO.LAND, or a take-over) sends nothing.

Every step is recorded, in the order the summary expects: state, segment events, reference, control, setpoint. When
samples stop, setpoints stop: an old setpoint is never re-sent, so PX4's own offboard-loss failsafe is never masked.
A failsafe stops the setpoints at once; how the plan's part ended goes to the sequence through ``on_end``.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Callable
from typing import Literal

from offboard.control.setpoint import AttitudeSetpoint
from offboard.failsafe import StepContext, Watches, check_step
from offboard.flight.status import StatusLine
from offboard.geometry import rot_to_yaw, yaw_to_quat
from offboard.link.telemetry import ControlSample
from offboard.log.recorder import Recorder
from offboard.log.schema import EventKind
from offboard.pipeline import ControlPipeline, Setpoint, Step
from offboard.plan.model import LandRef, Output, Plan
from offboard.plan.sequencer import plan_origin
from offboard.state import RigidBodyState
from offboard.vehicle.setpoints import Setpoints
from offboard.vehicle.telemetry import Telemetry

Phase = Literal["idle", "flying", "passive"]
Progress = Callable[[str], None]


class Ending(enum.StrEnum):
    """How the plan's part of a flight ended, which says what the app does next."""

    DONE = "done"  # the plan ran to its end: land and disarm if on the ground, else hold
    LAND = "land"  # the plan hands the vehicle to the autopilot's AUTO.LAND
    ABORT = "abort"  # a failsafe, the user or the plan stopped it: make the vehicle safe
    TAKEN_OVER = "taken over"  # someone else has the vehicle: command nothing more


class ControlLoop:
    """One plan's control steps: ``setpoints`` takes what is sent, ``telemetry`` says whether the vehicle is on the
    ground, ``recorder`` logs every step, ``progress`` gets one-line news and ``on_end`` the plan's ending."""

    def __init__(
        self,
        plan: Plan,
        setpoints: Setpoints,
        telemetry: Telemetry,
        recorder: Recorder,
        *,
        on_end: Callable[[Ending, str], None],
        progress: Progress,
        output: Output | None = None,
        status: StatusLine | None = None,
    ) -> None:
        self.plan = plan
        self.phase: Phase = "idle"
        self.failsafes: list[str] = []
        self.pipeline: ControlPipeline | None = None
        self._setpoints = setpoints
        self._telemetry = telemetry
        self._recorder = recorder
        self._on_end = on_end
        self._progress = progress
        self._output = output  # overrides the plan's controller.output
        self._status = status
        self._watches = Watches()  # what the failsafe checks carry from step to step

    def on_sample(self, sample: ControlSample) -> None:
        """The step of one control sample: send what the phase asks for, then record it."""
        state = sample.state
        if self.phase == "idle":
            # Level, current heading, zero thrust: a live offboard signal for PX4 and idling motors once armed.
            setpoint = AttitudeSetpoint(yaw_to_quat(rot_to_yaw(state.R)), 0.0)
            self._recorder.step(state, setpoint=setpoint, latency_s=self._send(sample, setpoint))
        elif self.phase == "flying":
            try:
                self._fly(sample)
            except Exception as exc:  # any failure of a control step must end in Hold, logged with its cause
                self.failsafe(f"control step failed: {type(exc).__name__}: {exc}", state.t)
                self._recorder.step(state)
        else:
            self._recorder.step(state)

    def failsafe(self, reason: str, t: float | None = None) -> None:
        """Stop the setpoints at once, log ``reason`` (at vehicle time ``t``) and end the plan for a Hold."""
        if self.phase == "passive":
            return
        self.phase = "passive"
        self.failsafes.append(reason)
        self._recorder.event(EventKind.FAILSAFE, reason, t=t, reason=reason)
        self._progress(f"FAILSAFE: {reason}: stopping setpoints, commanding Hold")
        self._on_end(Ending.ABORT, f"failsafe: {reason}")

    def in_final_descent(self) -> bool:
        """The plan is in a land segment the app flies itself."""
        active = self.pipeline.sequencer.active if self.pipeline is not None else None
        return active is not None and isinstance(active.segment.reference, LandRef)

    def _send(self, sample: ControlSample, sp: Setpoint) -> float:
        """SET_ATTITUDE_TARGET of ``sp`` stamped with the sample's vehicle time; its latency from the sample (s)."""
        q = getattr(sp, "q", (1.0, 0.0, 0.0, 0.0))
        rates = getattr(sp, "rates", (0.0, 0.0, 0.0))
        sent = self._setpoints.send_attitude_target(round(sample.state.t * 1000.0), q, rates, sp.thrust, sp.TYPE_MASK)
        return sent - sample.rx_time

    def _fly(self, sample: ControlSample) -> None:
        state = sample.state
        if self.pipeline is None:
            # The origin is where the settled estimate has the vehicle as the plan starts, after arming.
            origin = plan_origin(self.plan, state.x)
            plan = self.plan if self._output is None else self.plan.with_output(self._output)
            self.pipeline = ControlPipeline(plan, origin)
            self._recorder.event(
                EventKind.PLAN_STARTED, "plan started", t=state.t, origin=origin, output=self._output, frame=plan.frame
            )
        step = self.pipeline.step(state)
        self._record_news(step, state.t)
        reason = self._check(step, state)
        if reason is not None:
            self.failsafe(reason, state.t)
            self._recorder.step(state)
            return
        seq, sp = step.sequence, step.setpoint
        latency = self._send(sample, sp)
        self._recorder.step(
            state,
            setpoint=sp,
            latency_s=latency,
            segment=seq.name,
            reference=seq.reference,
            control=step.control,
            hover_thrust=step.hover_thrust,
        )
        if self._status is not None:
            self._status.update(step, state.t, sp.thrust)
        if seq.action is not None:
            # The plan has ended (AUTO.LAND takes over, or it is done or aborted): no more setpoints from here.
            self.phase = "passive"
            self._on_end(Ending(seq.action), seq.why or seq.name)

    def _record_news(self, step: Step, t: float) -> None:
        """The step's segment starts and ends and estimate resets, as events (and lines for segment starts)."""
        seq = step.sequence
        for ev in seq.events:
            if ev.kind == "started":
                segment = self.plan.segments[ev.index]
                # A land handed to PX4's AUTO.LAND is flown by PX4: its errors are not the controller's.
                handed_over = isinstance(segment.reference, LandRef) and segment.reference.method == "auto"
                control = "px4" if handed_over else seq.mode
                self._recorder.event(
                    EventKind.SEGMENT_START, ev.name, t=ev.t, name=ev.name, mode=control, plan_mode=segment.mode
                )
                self._progress(f"segment {ev.index + 1}/{len(self.plan.segments)} '{ev.name}' ({segment.mode})")
            else:
                self._recorder.event(EventKind.SEGMENT_END, f"{ev.name}: {ev.reason}", t=ev.t, name=ev.name)
        if step.reset is not None or step.heading_reset is not None:
            d = step.reset or (0.0, 0.0, 0.0)
            turn = step.heading_reset or 0.0
            self._recorder.event(
                EventKind.ESTIMATE_RESET,
                f"the estimate jumped by ({d[0]:.2f}, {d[1]:.2f}, {d[2]:.2f}) m and {math.degrees(turn):.1f}°: "
                "the reference moves with it",
                t=t,
                delta=d,
                heading=turn,
            )

    def _check(self, step: Step, state: RigidBodyState) -> str | None:
        pipeline = self.pipeline
        assert pipeline is not None
        ctx = StepContext(
            origin=pipeline.sequencer.origin,
            limits=self.plan.limits,
            max_thrust=pipeline.thrust_model.max_thrust,
            plan_hover_thrust=pipeline.plan_hover_thrust,
            on_ground=self._telemetry.on_ground,
        )
        self._watches, reason = check_step(self._watches, step, state, ctx)
        return reason


__all__ = ["ControlLoop", "Ending", "Phase"]
