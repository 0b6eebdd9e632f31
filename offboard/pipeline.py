"""One control step of a plan, from a vehicle state to the setpoint to send: sequencer -> controller -> setpoint.

This is the whole data path between telemetry and SET_ATTITUDE_TARGET, with no I/O: the flight's control
loop (:mod:`offboard.flight.control_loop`) calls it on every fresh sample and ``offboard replay --rerun`` calls the
very same code on recorded samples, so an unchanged controller reproduces its setpoints exactly.

The hover-thrust estimator (:class:`~offboard.control.thrust.HoverThrustTracker`, PX4's filter) runs on every step,
fed from the states and the pipeline's own previous thrust command only, so a re-run reproduces it too. When the
plan asks for it (``VehicleSettings.estimate_hover_thrust``, the default unless the plan gives the thrust), the
controller's newtons are mapped to PX4's collective through the model the estimate implies
(:meth:`~offboard.control.thrust.ThrustModel.from_estimate`), so a vehicle heavier or weaker than the plan says
still holds its altitude; otherwise the estimate is only logged. A pipeline is one flight, one arm cycle: the flight
builds a fresh one (a fresh estimate, PX4's reset on disarm) for every flight.

The integral action of the plan (``ControllerSettings.integral``, Goodarzi, Lee & Lee 2013) is integrated here, on
the vehicle clock, while the vehicle is in the air (the ground holds a vehicle that is still on it, and an
integrator would only wind up against it) and in the translational modes; attitude segments hold it. Position
resets of the estimate (:func:`offboard.estimate.position_jump`) move the reference with them
(:meth:`~offboard.plan.sequencer.Sequencer.shift`) and the hover-thrust filter's ground with it. Both are functions
of the state sequence alone, so ``replay --rerun`` reproduces them. So is the velocity the controller uses: the
estimate's, less its disagreement with the position estimate's derivative
(:class:`offboard.estimate.VelocityBias`), which PX4 SIH shows at up to 0.8 m/s.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from offboard.control.lee import ControlOutput, Integral, attitude_control, position_control, velocity_control
from offboard.control.setpoint import AttitudeSetpoint, RateSetpoint, attitude_setpoint, rate_setpoint
from offboard.control.thrust import HoverThrustParams, HoverThrustTracker, ThrustModel, track
from offboard.estimate import VelocityBias, correct_velocity, heading_jump, position_jump, track_velocity_bias
from offboard.geometry import ZERO3, Vec3
from offboard.plan.model import Plan
from offboard.plan.sequencer import Sequencer, SequencerOutput
from offboard.reference import AttitudePoint, TrajectoryPoint
from offboard.state import RigidBodyState

Setpoint = AttitudeSetpoint | RateSetpoint

_MAX_INTEGRATION_STEP_S = 0.1  # a longer gap between states (lost telemetry) is not integrated across


@dataclass(frozen=True, slots=True)
class Step:
    """Everything one control step decided: the plan's reference, the controller's internals, the setpoint, and the
    hover-thrust estimator after this step's state (the estimate this step's thrust was mapped with, if applied)."""

    sequence: SequencerOutput
    control: ControlOutput
    setpoint: Setpoint
    hover_thrust: HoverThrustTracker
    reset: Vec3 | None = None  # the position reset found at this step's state, if any (NED m)
    heading_reset: float | None = None  # the heading reset found at this step's state, if any (rad about NED z)
    integral: Vec3 = ZERO3  # the force the integral asked for, -k_i e_i in A (N, NED: negative z pushes up)


class ControlPipeline:
    """Flies ``plan`` from ``origin`` (local NED of the plan's zero): call :meth:`step` with each fresh state.

    ``thrust_model`` maps the controller's newtons to PX4's collective: by default the plan's vehicle settings, or
    the hover-thrust estimate's model when the plan asks for it; a model given here is used as it is. The attribute
    ``thrust_model`` is the model of the latest step.
    """

    def __init__(self, plan: Plan, origin: Vec3, thrust_model: ThrustModel | None = None) -> None:
        self.plan = plan
        self.sequencer = Sequencer(plan, origin)
        vehicle = plan.vehicle
        self.thrust_model = thrust_model or vehicle.thrust
        self.estimated = thrust_model is None and vehicle.estimate_hover_thrust
        self._vehicle = plan.vehicle.params()
        self._gains = plan.controller.gains
        # The filter starts from the plan's hover thrust, in the relative thrust it works in (F / max_thrust).
        self.plan_hover_thrust = vehicle.weight / vehicle.max_thrust
        self._hover_params = HoverThrustParams(hover_thrust=self.plan_hover_thrust, g=vehicle.g)
        self._drag_per_mass = self._vehicle.drag / self._vehicle.mass
        self._tracker: HoverThrustTracker | None = None
        self._last_thrust = math.nan  # relative collective of the previous setpoint
        self._integral = plan.controller.integral
        self._e_i: Vec3 = ZERO3
        self._previous: RigidBodyState | None = None
        self._velocity_bias = VelocityBias()
        self._last_mode: str | None = None
        # The plan's tilt limit bounds the commanded thrust direction too (lee._limit_tilt), not only the reference.
        self._max_tilt = plan.limits.max_tilt

    def step(self, state: RigidBodyState) -> Step:
        reset, heading_reset = self._find_resets(state)
        raw = state
        self._velocity_bias = track_velocity_bias(self._velocity_bias, raw)
        state = correct_velocity(raw, self._velocity_bias)
        # The hover-thrust filter differentiates the velocity: a slowly varying bias does not matter to it, the
        # correction's own variation would.
        tracker = self._track(raw)
        if self.estimated:
            self.thrust_model = ThrustModel.from_estimate(
                tracker.estimate, self._vehicle.mass, self._vehicle.g, self.thrust_model.curve
            )
        seq = self.sequencer.step(state)
        ref = seq.reference
        if seq.mode == "attitude":
            assert isinstance(ref, AttitudePoint) and seq.thrust is not None
            out = attitude_control(state, ref, seq.thrust, self._vehicle, self._gains)
        else:
            assert isinstance(ref, TrajectoryPoint)
            law = position_control if seq.mode == "position" else velocity_control
            integral = self._integrate(state, ref, seq.mode == "position", tracker.in_air)
            out = law(state, ref, self._vehicle, self._gains, integral, self._max_tilt)
        if seq.output == "rates":
            setpoint: Setpoint = rate_setpoint(out, state, self.thrust_model)
        else:
            setpoint = attitude_setpoint(out, self.thrust_model)
        self._last_thrust = self.thrust_model.relative(setpoint.thrust)
        self._previous, self._last_mode = raw, seq.mode
        force = ZERO3
        if self._integral is not None:
            force = tuple(-k * e for k, e in zip(self._integral.k_i, self._e_i, strict=True))  # type: ignore[assignment]
        return Step(seq, out, setpoint, tracker, reset, heading_reset, force)

    def _find_resets(self, state: RigidBodyState) -> tuple[Vec3 | None, float | None]:
        previous = self._previous
        if previous is None:
            return None, None
        # Attitude segments (flips) turn the body fast about every axis: the heading is judged in the others only.
        heading = heading_jump(previous, state) if self._last_mode != "attitude" else None
        delta = None if previous.x == state.x else position_jump(previous, state)
        if delta is not None or heading is not None:
            self.sequencer.shift(delta or ZERO3, heading or 0.0)
        if delta is not None and self._tracker is not None:
            # The filter's notion of "in the air" is a height above the ground it started on, which moved too.
            self._tracker = dataclasses.replace(self._tracker, ground_z=self._tracker.ground_z + delta[2])
        return delta, heading

    def _integrate(self, state: RigidBodyState, ref: TrajectoryPoint, position: bool, in_air: bool) -> Integral | None:
        """The integral for this step: ``e_i += (e_v + c1 e_x) dt`` since the previous step, clamped to its bound."""
        settings = self._integral
        if settings is None:
            return None
        c1, bound = settings.c1, settings.bound
        previous = self._previous
        dt = state.t - previous.t if previous is not None else 0.0
        running = in_air and 0.0 < dt <= _MAX_INTEGRATION_STEP_S
        e_i = []
        live = []
        for i in range(3):
            e = self._e_i[i]
            if running:
                e_x = state.x[i] - ref.x[i] if position else 0.0
                e += (state.v[i] - ref.v[i] + c1 * e_x) * dt
                e = min(max(e, -bound[i]), bound[i])
            e_i.append(e)
            live.append(running and abs(e) < bound[i])
        self._e_i = (e_i[0], e_i[1], e_i[2])
        return Integral(self._e_i, settings.k_i, c1, (live[0], live[1], live[2]))

    def _track(self, state: RigidBodyState) -> HoverThrustTracker:
        if self._tracker is None:
            self._tracker = HoverThrustTracker.start(state, self._hover_params)
        else:
            self._tracker = track(
                self._tracker, state, self._last_thrust, drag_per_mass=self._drag_per_mass, params=self._hover_params
            )
        return self._tracker


__all__ = ["ControlPipeline", "Setpoint", "Step"]
