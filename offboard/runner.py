"""The flight: wait for a healthy vehicle, stream setpoints, OFFBOARD and arm, fly the plan, land, wait for disarm.

Control is event-driven: every fresh attitude + position sample from the vehicle gives one
:class:`~offboard.pipeline.ControlPipeline` step on the vehicle's clock and one SET_ATTITUDE_TARGET. When samples
stop, setpoints stop: an old setpoint is never re-sent, so PX4's own offboard-loss failsafe is never masked.

Phases of the control loop:

- ``idle``: before the plan flies, each sample is answered with "level, current heading, zero thrust", so PX4 has a
  live offboard signal when OFFBOARD is asked for and the motors idle once armed;
- ``flying``: the plan;
- ``passive``: nothing is sent (after a failsafe, an interrupt, the hand-over to AUTO.LAND, or a take-over).

Failsafes (:mod:`offboard.failsafe`) stop the setpoints at once and command Hold; so does an interrupt (Ctrl-C or
SIGTERM), and a second one commands Land.

Someone else taking the vehicle is final: when it leaves OFFBOARD (or, after the plan handed over to AUTO.LAND,
leaves AUTO.LAND) or is disarmed, and the app did not ask for it, a pilot, a ground station or one of PX4's own
failsafes has taken over. The app then stops its setpoints at once and never sends a mode, arm, land or hold
command again in that flight: it records who took over as far as MAVLink tells (the new mode, the autopilot's
STATUSTEXTs of the moment), says so in one line, and ends the flight as not completed. A change is only believed
once the heartbeat has shown the expected mode (and arming) since the app asked for it, so a heartbeat from just
before the app's own command is never taken for a take-over.

Everything is recorded, in the order the summary expects: state, segment events, reference, control, setpoint.
"""

from __future__ import annotations

import asyncio
import contextlib
import enum
import math
from collections import deque
from collections.abc import Awaitable, Callable
from dataclasses import dataclass, field
from typing import Any, Literal

from pymavlink.dialects.v20 import common as mavlink

from offboard.control.setpoint import AttitudeSetpoint
from offboard.errors import OffboardError
from offboard.estimate import PositionSample, SettleCriteria, unsettled
from offboard.failsafe import StepContext, Watches, check_step
from offboard.geometry import Vec3, norm, rot_to_yaw, yaw_to_quat
from offboard.link.commands import CommandTimeout
from offboard.link.queue import DropOldestQueue
from offboard.link.telemetry import ControlSample
from offboard.link.transport import LinkError, MavlinkLink
from offboard.log.recorder import Recorder
from offboard.log.schema import EventKind
from offboard.pipeline import ControlPipeline, Step
from offboard.plan.model import LandRef, Output, Plan
from offboard.plan.sequencer import plan_origin
from offboard.state import RigidBodyState
from offboard.vehicle import CommandRefused, Vehicle, VehicleTimeout

Phase = Literal["idle", "flying", "passive"]

DISCOVERY_TIMEOUT_S = 15.0
ARMABLE_TIMEOUT_S = 120.0
"""Seconds to wait for a vehicle that is armable with a settled estimate: PX4 v1.15 SITL needs 35-38 s of its own
clock from boot, and its lockstep clock runs at half speed or less on a loaded 2-core machine."""
PRESTREAM_S = 1.0  # vehicle seconds of setpoints before OFFBOARD (PX4 docs: "for at least a second")
STALE_AFTER_S = 0.5  # link-clock seconds without a sample while flying
LAND_TIMEOUT_S = 120.0
FLUSH_EVERY_S = 1.0  # vehicle seconds: bounds the recorder's queue in lockstep runs
_WARNING = 4  # MAV_SEVERITY_WARNING: this or worse is worth a line while waiting
_TAKE_OVER_TEXTS_S = 3.0  # link-clock seconds of STATUSTEXT before a take-over that may say who or why
_POSITIONS_KEPT = 2048  # samples: more than a settle window holds at 250 Hz


class FlightError(OffboardError):
    """The flight could not start or go on; the message is one line for the user."""

    exit_code = 1


class Ending(enum.StrEnum):
    """How the plan's part of a flight ended, which says what the app does next."""

    DONE = "done"  # the plan ran to its end: land and disarm if on the ground, else hold
    LAND = "land"  # the plan hands the vehicle to the autopilot's AUTO.LAND
    ABORT = "abort"  # a failsafe, the user or the plan stopped it: make the vehicle safe
    TAKEN_OVER = "taken over"  # someone else has the vehicle: command nothing more


@dataclass(frozen=True, slots=True)
class FlightOptions:
    output: Output | None = None  # overrides the plan's controller.output
    armable_timeout_s: float = ARMABLE_TIMEOUT_S  # for pre-arm checks and a settled estimate together
    settle: SettleCriteria = field(default_factory=SettleCriteria)
    stale_after_s: float = STALE_AFTER_S
    prestream_s: float = PRESTREAM_S


@dataclass(frozen=True, slots=True)
class FlightResult:
    completed: bool
    reason: str  # what ended the flight, for the user
    failsafes: tuple[str, ...] = ()


Progress = Callable[[str], None]
STATUS_PERIOD_S = 0.2  # vehicle seconds between live status updates


@dataclass(frozen=True, slots=True)
class Status:
    """A live view of the flight for a progress line: segment, times (s), position error (m), thrust (0..1)."""

    segment: str
    t: float
    segment_time: float
    position_error: float
    thrust: float


class Flight:
    """One plan flown on one vehicle, recorded to one log. ``await Flight(...).run()``."""

    def __init__(
        self,
        plan: Plan,
        vehicle: Vehicle,
        recorder: Recorder,
        options: FlightOptions = FlightOptions(),
        progress: Progress | None = None,
        status: Callable[[Status], None] | None = None,
    ) -> None:
        self.plan = plan
        self.vehicle = vehicle
        self.recorder = recorder
        self.options = options
        self.progress = progress or (lambda _line: None)
        self.status = status
        self._last_status_t = -math.inf
        self.phase: Phase = "idle"
        self.failsafes: list[str] = []
        self.pipeline: ControlPipeline | None = None
        self.origin: Vec3 | None = None
        self._outcome: asyncio.Future[tuple[Ending, str]] = asyncio.get_running_loop().create_future()
        self._prestream_done = asyncio.Event()
        self._interrupted: asyncio.Future[object] = asyncio.get_running_loop().create_future()
        self._prestream_from: float | None = None
        self._watches = Watches()  # what the failsafe checks carry from step to step
        self._interrupts = 0
        self._land_task: asyncio.Future[None] | None = None
        self._last_flush_t = -math.inf
        self._last_mode: str | None = None
        self._last_armed: bool | None = None
        # Recent positions of the estimate, for the settle test before arming; the prestream starts once settled.
        self._positions: deque[PositionSample] = deque(maxlen=_POSITIONS_KEPT)
        self._settle_check = asyncio.Event()
        self._ready = False
        # Take-over watch: the mode the app expects (None when it expects nothing), whether the heartbeat has shown
        # it and arming since, and what happened once someone else took the vehicle.
        self._expected_mode: str | None = None
        self._seen_expected = False
        self._seen_armed = False
        self.taken_over: str | None = None

    # -- the sequence ---------------------------------------------------------------------------------------------

    async def run(self) -> FlightResult:
        samples = self.vehicle.telemetry.samples()
        loop_task = asyncio.create_task(self._control_loop(samples), name="offboard control loop")
        watch_task = asyncio.create_task(self._watch_vehicle(), name="offboard vehicle events")
        try:
            return await self._sequence()
        except (CommandRefused, CommandTimeout, VehicleTimeout, LinkError) as exc:
            reason = str(exc)
            self.recorder.event(EventKind.PLAN_ABORTED, reason, reason=reason)
            await self._make_safe()
            return FlightResult(False, reason, tuple(self.failsafes))
        finally:
            for task in (loop_task, watch_task):
                task.cancel()
            await asyncio.gather(loop_task, watch_task, return_exceptions=True)
            samples.close()

    async def _sequence(self) -> FlightResult:
        v = self.vehicle
        deadline = asyncio.get_running_loop().time() + self.options.armable_timeout_s
        self.progress("waiting for the vehicle to be healthy and armable")
        await v.telemetry.wait_armable(self.options.armable_timeout_s)
        streams = await v.commands.request_telemetry()
        for s in streams:
            if s.result != "ACCEPTED":
                self.progress(f"autopilot answered {s.result} to {s.message} at {s.rate_hz:g} Hz")
        if not await self._until(self._wait_settled(deadline)):
            return await self._finish()
        # the EKF's origin, for the ground truth's frame (offboard.log.truth); valid once the estimate has settled
        await self._until(v.commands.request_message(mavlink.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN))
        self._ready = True
        await self._until(self._prestream_done.wait())
        if self._outcome.done():
            return await self._finish()
        self.progress("switching to OFFBOARD and arming")
        await self._until(v.commands.set_mode("OFFBOARD"))
        if not self._outcome.done():
            await self._until(v.commands.arm())
        if not self._outcome.done():
            self._expect("OFFBOARD")
            self.phase = "flying"
        return await self._finish()

    def _expect(self, mode: str | None) -> None:
        self._expected_mode, self._seen_expected, self._seen_armed = mode, False, False

    async def _wait_settled(self, deadline: float) -> None:
        """Until the position estimate has held still for a whole window (:func:`offboard.estimate.unsettled`), with
        the reason on the progress line when it changes; VehicleTimeout at ``deadline`` (event-loop time)."""
        loop = asyncio.get_running_loop()
        said = None
        while (why := unsettled(self._positions, self.options.settle)) is not None:
            kind = "".join(c for c in why if not (c.isdigit() or c == "."))
            if kind != said:  # one line per kind of reason, not per figure
                said = kind
                self.progress(f"waiting for the position estimate to settle: {why}")
            if loop.time() >= deadline:
                raise VehicleTimeout(
                    f"the position estimate did not settle within {self.options.armable_timeout_s:g} s: {why}"
                )
            self._settle_check.clear()
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(self._settle_check.wait(), max(deadline - loop.time(), 0.0))
        self.recorder.event(EventKind.ESTIMATE_SETTLED, "the position estimate has settled")
        self.progress("the position estimate has settled")

    async def _until(self, awaitable: Awaitable[object], stop: asyncio.Future[object] | None = None) -> bool:
        """Await ``awaitable`` unless ``stop`` (default: the flight's outcome) comes first; False if it did."""
        stop = stop if stop is not None else self._outcome
        task = asyncio.ensure_future(awaitable)
        done, _ = await asyncio.wait((task, stop), return_when=asyncio.FIRST_COMPLETED)
        if task in done:
            task.result()
            return True
        task.cancel()
        with contextlib.suppress(asyncio.CancelledError, Exception):
            await task
        return False

    async def _finish(self) -> FlightResult:
        kind, reason = await self._outcome
        v = self.vehicle
        if kind is Ending.TAKEN_OVER:
            self.recorder.event(EventKind.PLAN_ABORTED, reason, reason=reason)
            return FlightResult(False, reason, tuple(self.failsafes))
        if kind is Ending.LAND:
            self.progress("plan done: landing with AUTO.LAND")
            self._expect("AUTO.LAND")
            await v.commands.land()
            return await self._landed()
        self._expect(None)
        if kind is Ending.DONE:
            if not v.telemetry.armed:
                return self._completed(f"{reason}: landed and disarmed")
            if v.telemetry.extended_sys_state is not None and v.telemetry.extended_sys_state.landed == "ON_GROUND":
                self.progress("plan done: on the ground, disarming")
                with contextlib.suppress(CommandRefused):
                    await v.commands.disarm()
                return await self._landed()
            if isinstance(self.plan.segments[-1].reference, LandRef):
                # The controlled descent has reached the ground by the estimate, but PX4's land detector has not
                # said so yet (on SIH the height estimate can be 0.3 m off): PX4's own landing finishes it, with
                # its thrust ramp-down and disarm, rather than a Hold on (or just above) the ground.
                self.progress("plan done: not yet on the ground for the autopilot, finishing with AUTO.LAND")
                self._expect("AUTO.LAND")
                await v.commands.land()
                return await self._landed()
            await v.commands.hold()
            return self._completed("plan done: vehicle holding position")
        self.recorder.event(EventKind.PLAN_ABORTED, reason, reason=reason)
        await self._make_safe()
        return FlightResult(False, reason, tuple(self.failsafes))

    async def _landed(self) -> FlightResult:
        if await self._until(self.vehicle.telemetry.wait_disarmed(LAND_TIMEOUT_S), self._interrupted):
            return self._completed("landed and disarmed")
        if self.taken_over is not None:
            self.recorder.event(EventKind.PLAN_ABORTED, self.taken_over, reason=self.taken_over)
            return FlightResult(False, self.taken_over, tuple(self.failsafes))
        reason = "interrupted while landing: the autopilot goes on landing"
        self.recorder.event(EventKind.PLAN_ABORTED, reason, reason=reason)
        return FlightResult(False, reason, tuple(self.failsafes))

    def _completed(self, reason: str) -> FlightResult:
        self.recorder.event(EventKind.PLAN_COMPLETED, reason)
        return FlightResult(True, reason, tuple(self.failsafes))

    async def _make_safe(self) -> None:
        """Stop the setpoints and leave the vehicle in Hold (or landing, if interrupted twice) if it is armed, unless
        someone else has taken it."""
        self.phase = "passive"
        self._expect(None)
        if not self.vehicle.telemetry.armed or self.taken_over is not None:
            return
        with contextlib.suppress(CommandRefused, CommandTimeout, LinkError):
            if self._interrupts >= 2:
                await self.vehicle.commands.land()
            else:
                await self.vehicle.commands.hold()

    # -- outside events -------------------------------------------------------------------------------------------

    def interrupt(self) -> None:
        """Ctrl-C or SIGTERM: the first stops the plan and holds; a second one lands. Once someone else has taken
        the vehicle, an interrupt only ends the app's waiting: it commands nothing."""
        self._interrupts += 1
        if self.taken_over is not None:
            if not self._interrupted.done():
                self._interrupted.set_result(None)
            return
        if not self._interrupted.done():
            self._interrupted.set_result(None)
        if self._interrupts == 1:
            self.progress("interrupted: holding position (interrupt again to land)")
            self._end(Ending.ABORT, "interrupted by the user")
        else:
            self.progress("interrupted again: landing")
            self.phase = "passive"
            self._land_task = asyncio.ensure_future(self._land_now())

    async def _land_now(self) -> None:
        with contextlib.suppress(CommandRefused, CommandTimeout, LinkError):
            await self.vehicle.commands.land()

    def _end(self, kind: Ending, reason: str) -> None:
        if not self._outcome.done():
            self._outcome.set_result((kind, reason))

    def _failsafe(self, reason: str, t: float | None = None) -> None:
        if self.phase == "passive":
            return
        self.phase = "passive"
        self.failsafes.append(reason)
        self.recorder.event(EventKind.FAILSAFE, reason, t=t, reason=reason)
        self.progress(f"FAILSAFE: {reason}: stopping setpoints, commanding Hold")
        self._end(Ending.ABORT, f"failsafe: {reason}")

    async def _watch_vehicle(self) -> None:
        """Mode, arming and STATUSTEXT into the log; a lost link ends the flight."""
        texts = self.vehicle.telemetry.status_texts()
        link = self.vehicle.link
        unsubscribe = link.on_connection_change(self._on_connection)
        try:
            async for text in texts:
                self.recorder.event(EventKind.STATUSTEXT, text.text, severity=text.severity)
                if self.phase == "idle" and text.severity <= _WARNING:
                    self.progress(f"autopilot: {text.text}")  # its reasons while the flight waits to start
        finally:
            unsubscribe()
            texts.close()

    def _on_connection(self, connected: bool) -> None:
        if not connected:
            reason = f"link lost: no heartbeat from the autopilot on {self.vehicle.link.url} for 3 s"
            self.recorder.event(EventKind.LINK, reason)
            if self.phase == "flying":
                self._failsafe(reason)
            else:
                self._end(Ending.ABORT, reason)

    def _note_vehicle_state(self, t: float) -> None:
        """Mode and arming changes into the log, at the vehicle time ``t`` of the sample that found them."""
        v = self.vehicle
        if v.telemetry.mode != self._last_mode and v.telemetry.mode is not None:
            self._last_mode = v.telemetry.mode
            self.recorder.event(EventKind.MODE, v.telemetry.mode, t=t, mode=v.telemetry.mode)
        if v.telemetry.heartbeat is not None and v.telemetry.armed != self._last_armed:
            self._last_armed = v.telemetry.armed
            self.recorder.event(EventKind.ARMED if v.telemetry.armed else EventKind.DISARMED, t=t)
        self._check_take_over()

    def _check_take_over(self) -> None:
        hb, expected = self.vehicle.telemetry.heartbeat, self._expected_mode
        if expected is None or hb is None or self.taken_over is not None:
            return
        self._seen_expected |= hb.mode == expected
        self._seen_armed |= hb.armed
        if expected == "OFFBOARD" and self._seen_armed and not hb.armed:
            if self._descent_landed():
                # PX4 disarms a landed vehicle in any mode (COM_DISARM_LAND): the plan's descent is on the ground
                # before its estimate has reached the take-off height (on SIH the height estimate can be 0.3 m off).
                self.phase = "passive"
                self._end(Ending.DONE, "the descent touched down: the autopilot's land detector disarmed")
                return
            self._take_over("the autopilot was disarmed", hb.mode, hb.armed)
        elif self._seen_expected and hb.mode != expected:
            self._take_over(f"the autopilot left {expected} for {hb.mode}", hb.mode, hb.armed)

    def _descent_landed(self) -> bool:
        """The plan is in its final descent (a land segment flown by the app) and the autopilot says on ground."""
        pipeline, ess = self.pipeline, self.vehicle.telemetry.extended_sys_state
        active = pipeline.sequencer.active if pipeline is not None else None
        return (
            active is not None
            and isinstance(active.segment.reference, LandRef)
            and ess is not None
            and ess.landed == "ON_GROUND"
        )

    def _take_over(self, what: str, mode: str, armed: bool) -> None:
        """Someone else has the vehicle: stop at once, command nothing from here, say who as far as MAVLink tells."""
        self.phase = "passive"
        self._expect(None)
        line = f"{what}: control stays with the pilot"
        self.taken_over = line
        link = self.vehicle.link
        since = link.now() - _TAKE_OVER_TEXTS_S
        recent = [t.text for t in self.vehicle.telemetry.status_log if t.rx_time >= since]
        commands = [
            f"{c.message} from system {c.system} component {c.component} through {f.url}"
            for f in link.forwards
            if (c := f.last_command) is not None and c.at >= since
        ]
        self.recorder.event(
            EventKind.HANDED_OVER, line, mode=mode, armed=armed, statustexts=recent, commands_seen=commands
        )
        said = [f"the autopilot said: {'; '.join(recent)}"] if recent else []
        said += [f"just before: {'; '.join(commands)}"] if commands else []
        self.progress(line + (f" ({'; '.join(said)})" if said else ""))
        if not self._interrupted.done():
            self._interrupted.set_result(None)  # ends a wait for landing: it is not the app's any more
        self._end(Ending.TAKEN_OVER, line)

    # -- the control loop -----------------------------------------------------------------------------------------

    async def _control_loop(self, samples: DropOldestQueue[ControlSample]) -> None:
        stale = self.options.stale_after_s
        while True:
            try:
                # asyncio.timeout, not wait_for: Python 3.11's wait_for can swallow a cancellation that races a
                # completed get(), and this loop must stop when the flight ends.
                async with asyncio.timeout(stale):
                    sample = await samples.get()
            except TimeoutError:
                if self.phase == "flying":
                    self._failsafe(f"stale telemetry: no attitude and position sample for {stale:g} s")
                continue
            self._on_sample(sample)

    def _on_sample(self, sample: ControlSample) -> None:
        state = sample.state
        self._note_vehicle_state(state.t)
        if self.phase == "idle":
            self._idle_setpoint(sample)
        elif self.phase == "flying":
            try:
                self._fly_step(sample)
            except Exception as exc:  # any failure of a control step must end in Hold, logged with its cause
                self._failsafe(f"control step failed: {type(exc).__name__}: {exc}", state.t)
                self.recorder.step(state)
        else:
            self.recorder.step(state)
        if state.t - self._last_flush_t >= FLUSH_EVERY_S:
            # After the setpoint is out, so the checkpoint never delays it: in lockstep the simulator computes the
            # next tick meanwhile. It also bounds the recorder's backlog when the loop outruns the writer.
            self._last_flush_t = state.t
            self.recorder.flush()

    def _idle_setpoint(self, sample: ControlSample) -> None:
        state = sample.state
        if not self._positions or self._positions[-1].t < sample.position_t:
            self._positions.append(PositionSample(sample.position_t, state.x, state.v))
            self._settle_check.set()
        q = yaw_to_quat(rot_to_yaw(state.R))
        setpoint = AttitudeSetpoint(q, 0.0)
        sent = self.vehicle.setpoints.send_attitude_target(_ms(state.t), q, (0.0, 0.0, 0.0), 0.0, setpoint.TYPE_MASK)
        self.recorder.step(state, setpoint=setpoint, latency_s=sent - sample.rx_time)
        if not self._ready:
            return
        if self._prestream_from is None:
            self._prestream_from = state.t
        if state.t - self._prestream_from >= self.options.prestream_s:
            self._prestream_done.set()

    def _fly_step(self, sample: ControlSample) -> None:
        state = sample.state
        if self.pipeline is None:
            # The origin is where the settled estimate has the vehicle as the plan starts, after arming.
            self.origin = plan_origin(self.plan, state.x)
            plan = self.plan
            if self.options.output is not None:
                plan = plan.with_output(self.options.output)
            self.pipeline = ControlPipeline(plan, self.origin)
            self.recorder.event(
                EventKind.PLAN_STARTED, "plan started", t=state.t, origin=self.origin, output=self.options.output
            )
        step = self.pipeline.step(state)
        seq = step.sequence
        for ev in seq.events:
            if ev.kind == "started":
                segment = self.plan.segments[ev.index]
                # A land handed to PX4's AUTO.LAND is flown by PX4: its errors are not the controller's.
                handed_over = isinstance(segment.reference, LandRef) and segment.reference.method == "auto"
                control = "px4" if handed_over else seq.mode
                self.recorder.event(
                    EventKind.SEGMENT_START, ev.name, t=ev.t, name=ev.name, mode=control, plan_mode=segment.mode
                )
                self.progress(f"segment {ev.index + 1}/{len(self.plan.segments)} '{ev.name}' ({segment.mode})")
            else:
                self.recorder.event(EventKind.SEGMENT_END, f"{ev.name}: {ev.reason}", t=ev.t, name=ev.name)
        if step.reset is not None or step.heading_reset is not None:
            d = step.reset or (0.0, 0.0, 0.0)
            turn = step.heading_reset or 0.0
            self.recorder.event(
                EventKind.ESTIMATE_RESET,
                f"the estimate jumped by ({d[0]:.2f}, {d[1]:.2f}, {d[2]:.2f}) m and {math.degrees(turn):.1f}°: "
                "the reference moves with it",
                t=state.t,
                delta=d,
                heading=turn,
            )
        reason = self._check(step, state)
        if reason is not None:
            self._failsafe(reason, state.t)
            self.recorder.step(state)
            return
        sp = step.setpoint
        q = getattr(sp, "q", (1.0, 0.0, 0.0, 0.0))
        rates = getattr(sp, "rates", (0.0, 0.0, 0.0))
        sent = self.vehicle.setpoints.send_attitude_target(_ms(state.t), q, rates, sp.thrust, sp.TYPE_MASK)
        self.recorder.step(
            state,
            setpoint=sp,
            latency_s=sent - sample.rx_time,
            segment=seq.name,
            reference=seq.reference,
            control=step.control,
            hover_thrust=step.hover_thrust,
        )
        if self.status is not None and state.t - self._last_status_t >= STATUS_PERIOD_S:
            self._last_status_t = state.t
            error = norm(step.control.e_x) if seq.mode == "position" else math.nan
            self.status(Status(seq.name, state.t, seq.segment_time, error, sp.thrust))
        if seq.action is not None:
            # The plan has ended (AUTO.LAND takes over, or it is done or aborted): no more setpoints from here.
            self.phase = "passive"
            self._end(Ending(seq.action), seq.why or seq.name)

    def _check(self, step: Step, state: RigidBodyState) -> str | None:
        pipeline, ess = self.pipeline, self.vehicle.telemetry.extended_sys_state
        assert pipeline is not None
        ctx = StepContext(
            origin=pipeline.sequencer.origin,
            limits=self.plan.limits,
            max_thrust=pipeline.thrust_model.max_thrust,
            plan_hover_thrust=pipeline.plan_hover_thrust,
            on_ground=ess is not None and ess.landed == "ON_GROUND",
        )
        self._watches, reason = check_step(self._watches, step, state, ctx)
        return reason


def _ms(t: float) -> int:
    return round(t * 1000.0)


async def connect(
    url: str,
    recorder: Recorder,
    timeout: float = DISCOVERY_TIMEOUT_S,
    *,
    signing_key: bytes | None = None,
    **link_options: Any,
) -> tuple[MavlinkLink, Vehicle]:
    """Open the link (signed with ``signing_key`` if given; ``link_options`` go to :class:`MavlinkLink`:
    ``autopilot_system_id``, ``system_id``, ``forward``), find the autopilot, and wrap it in a Vehicle (FlightError
    with the cause otherwise)."""
    link = MavlinkLink(url, on_frame=recorder.frame, signing_key=signing_key, **link_options)
    try:
        await link.start()
    except LinkError as exc:
        raise FlightError(str(exc)) from None  # "cannot open URL: cause", naming the URL already
    try:
        await link.wait_autopilot(timeout)
    except LinkError:
        await link.close()
        raise FlightError(f"no autopilot heartbeat on {url} within {timeout:g} s: {link.heard()}") from None
    return link, Vehicle(link)


__all__ = ["Flight", "FlightError", "FlightOptions", "FlightResult", "Status", "connect"]
