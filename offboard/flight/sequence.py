"""The flight's sequence: wait for a healthy vehicle, stream setpoints, OFFBOARD and arm, fly the plan, land, wait for
disarm; and what interrupts it.

The samples are pumped into the :class:`~offboard.flight.control_loop.ControlLoop`, which answers each one; the
sequence watches them for the settled estimate and the prestream, and for who has the vehicle. They come at the
autopilot's own rates while the flight waits, and at 250 Hz from the prestream on
(:data:`~offboard.vehicle.commands.CONTROL_STREAMS`).

Failsafes stop the setpoints at once and command Hold; so does an interrupt (Ctrl-C or SIGTERM), and a second one
commands Land.

Someone else taking the vehicle is final: when it leaves OFFBOARD (or, after the plan handed over to AUTO.LAND,
leaves AUTO.LAND) or is disarmed, and the app did not ask for it, a pilot, a ground station or one of PX4's own
failsafes has taken over. The app then stops its setpoints at once and never sends a mode, arm, land or hold
command again in that flight: it records who took over as far as MAVLink tells (the new mode, the autopilot's
STATUSTEXTs of the moment), says so in one line, and ends the flight as not completed. A change is only believed
once the heartbeat has shown the expected mode (and arming) since the app asked for it, so a heartbeat from just
before the app's own command is never taken for a take-over.
"""

from __future__ import annotations

import asyncio
import contextlib
from collections import deque
from collections.abc import Awaitable, Callable
from dataclasses import dataclass, field
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from offboard.errors import OffboardError
from offboard.estimate import PositionSample, SettleCriteria, unsettled
from offboard.flight.control_loop import ControlLoop, Ending, Progress
from offboard.flight.status import Status, StatusLine
from offboard.link.commands import CommandTimeout
from offboard.link.queue import DropOldestQueue
from offboard.link.telemetry import ControlSample
from offboard.link.transport import LinkError, MavlinkLink
from offboard.log.recorder import Recorder
from offboard.log.schema import EventKind
from offboard.plan.model import LandRef, Output, Plan
from offboard.vehicle import CONTROL_STREAMS, CommandRefused, StreamRequest, Vehicle, VehicleTimeout

DISCOVERY_TIMEOUT_S = 15.0
ARMABLE_TIMEOUT_S = 120.0
"""Seconds to wait for a vehicle that is armable with a settled estimate: PX4 v1.15 SITL needs 35-38 s of its own
clock from boot, and its lockstep clock runs at half speed or less on a loaded 2-core machine."""
PRESTREAM_S = 1.0  # vehicle seconds of setpoints before OFFBOARD (PX4 docs: "for at least a second")
STALE_AFTER_S = 0.5  # link-clock seconds without a sample while flying
LAND_TIMEOUT_S = 120.0
_WARNING = 4  # MAV_SEVERITY_WARNING: this or worse is worth a line while waiting
_TAKE_OVER_TEXTS_S = 3.0  # link-clock seconds of STATUSTEXT before a take-over that may say who or why
_POSITIONS_KEPT = 2048  # samples: more than a settle window holds at 250 Hz
_SETTLE_CHECK_EVERY = 10  # new position samples per settle test (a whole window's each time: 40 ms apart at 250 Hz)


class FlightError(OffboardError):
    """The flight could not start or go on; the message is one line for the user."""

    exit_code = 1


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
        self.control = ControlLoop(
            plan,
            vehicle.setpoints,
            vehicle.telemetry,
            recorder,
            on_end=self._end,
            progress=self.progress,
            output=options.output,
            status=StatusLine(status) if status is not None else None,
        )
        self._outcome: asyncio.Future[tuple[Ending, str]] = asyncio.get_running_loop().create_future()
        self._prestream_done = asyncio.Event()
        self._interrupted: asyncio.Future[object] = asyncio.get_running_loop().create_future()
        self._prestream_from: float | None = None
        self._interrupts = 0
        self._land_task: asyncio.Future[None] | None = None
        self._last_mode: str | None = None
        self._last_armed: bool | None = None
        # Recent positions of the estimate, for the settle test before arming; the prestream starts once settled.
        self._positions: deque[PositionSample] = deque(maxlen=_POSITIONS_KEPT)
        self._settle_check = asyncio.Event()
        self._new_positions = 0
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
        pump_task = asyncio.create_task(self._pump(samples), name="offboard control loop")
        watch_task = asyncio.create_task(self._watch_vehicle(), name="offboard vehicle events")
        self.vehicle.link.start_stepping()  # a lockstep simulator's first tick waits for the flight to listen
        try:
            return await self._sequence()
        except (CommandRefused, CommandTimeout, VehicleTimeout, LinkError) as exc:
            return await self._aborted(str(exc))
        finally:
            for task in (pump_task, watch_task):
                task.cancel()
            await asyncio.gather(pump_task, watch_task, return_exceptions=True)
            samples.close()

    async def _sequence(self) -> FlightResult:
        telemetry, commands = self.vehicle.telemetry, self.vehicle.commands
        deadline = self.vehicle.link.timeout_clock() + self.options.armable_timeout_s
        self.progress("waiting for the vehicle to be healthy and armable")
        await telemetry.wait_armable(self.options.armable_timeout_s)
        self._report_refusals(await commands.request_telemetry())
        if not await self._until(self._wait_settled(deadline)):
            return await self._finish()
        # the EKF's origin, for the ground truth's frame (offboard.log.truth); valid once the estimate has settled
        await self._until(commands.request_message(mavlink.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN))
        if not await self._until(self._control_streams()):
            return await self._finish()
        self._ready = True
        await self._until(self._prestream_done.wait())
        if self._outcome.done():
            return await self._finish()
        self.progress("switching to OFFBOARD and arming")
        await self._until(commands.set_mode("OFFBOARD"))
        if not self._outcome.done():
            await self._until(commands.arm())
        if not self._outcome.done():
            self._expect("OFFBOARD")
            self.control.phase = "flying"
        return await self._finish()

    async def _control_streams(self) -> None:
        self._report_refusals(await self.vehicle.commands.request_telemetry(CONTROL_STREAMS))

    def _report_refusals(self, streams: tuple[StreamRequest, ...]) -> None:
        for s in streams:
            if s.result != "ACCEPTED":
                self.progress(f"autopilot answered {s.result} to {s.message} at {s.rate_hz:g} Hz")

    def _expect(self, mode: str | None) -> None:
        self._expected_mode, self._seen_expected, self._seen_armed = mode, False, False

    async def _wait_settled(self, deadline: float) -> None:
        """Until the position estimate has held still for a whole window (:func:`offboard.estimate.unsettled`), with
        the reason on the progress line when it changes; VehicleTimeout at ``deadline`` (the link's timeout clock)."""
        link = self.vehicle.link
        said = None
        while (why := unsettled(self._positions, self.options.settle)) is not None:
            kind = "".join(c for c in why if not (c.isdigit() or c == "."))
            if kind != said:  # one line per kind of reason, not per figure
                said = kind
                self.progress(f"waiting for the position estimate to settle: {why}")
            if link.timeout_clock() >= deadline:
                raise VehicleTimeout(
                    f"the position estimate did not settle within {self.options.armable_timeout_s:g} s: {why}"
                )
            self._settle_check.clear()
            with contextlib.suppress(TimeoutError):
                await link.wait_for(self._settle_check.wait(), max(deadline - link.timeout_clock(), 0.0))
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
        telemetry, commands = self.vehicle.telemetry, self.vehicle.commands
        if kind is Ending.TAKEN_OVER:
            return self._not_completed(reason)
        if kind is Ending.LAND:
            self.progress("plan done: landing with AUTO.LAND")
            return await self._auto_land()
        self._expect(None)
        if kind is Ending.DONE:
            if not telemetry.armed:
                return self._completed(f"{reason}: landed and disarmed")
            if telemetry.on_ground:
                self.progress("plan done: on the ground, disarming")
                with contextlib.suppress(CommandRefused):
                    await commands.disarm()
                return await self._landed()
            if isinstance(self.plan.segments[-1].reference, LandRef):
                # The controlled descent has reached the ground by the estimate, but PX4's land detector has not
                # said so yet (on SIH the height estimate can be 0.3 m off): PX4's own landing finishes it, with
                # its thrust ramp-down and disarm, rather than a Hold on (or just above) the ground.
                self.progress("plan done: not yet on the ground for the autopilot, finishing with AUTO.LAND")
                return await self._auto_land()
            await commands.hold()
            return self._completed("plan done: vehicle holding position")
        return await self._aborted(reason)

    async def _auto_land(self) -> FlightResult:
        """AUTO.LAND, watched for a take-over, until the vehicle disarms."""
        self._expect("AUTO.LAND")
        await self.vehicle.commands.land()
        return await self._landed()

    async def _landed(self) -> FlightResult:
        if await self._until(self.vehicle.telemetry.wait_disarmed(LAND_TIMEOUT_S), self._interrupted):
            return self._completed("landed and disarmed")
        if self.taken_over is not None:
            return self._not_completed(self.taken_over)
        return self._not_completed("interrupted while landing: the autopilot goes on landing")

    def _completed(self, reason: str) -> FlightResult:
        self.recorder.event(EventKind.PLAN_COMPLETED, reason)
        return FlightResult(True, reason, tuple(self.control.failsafes))

    def _not_completed(self, reason: str) -> FlightResult:
        self.recorder.event(EventKind.PLAN_ABORTED, reason, reason=reason)
        return FlightResult(False, reason, tuple(self.control.failsafes))

    async def _aborted(self, reason: str) -> FlightResult:
        """Not completed for ``reason``: the vehicle is left safe."""
        result = self._not_completed(reason)
        await self._make_safe()
        return result

    async def _make_safe(self) -> None:
        """Stop the setpoints and leave the vehicle in Hold (or landing, if interrupted twice) if it is armed, unless
        someone else has taken it."""
        self.control.phase = "passive"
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
        if not self._interrupted.done():
            self._interrupted.set_result(None)
        if self.taken_over is not None:
            return
        if self._interrupts == 1:
            self.progress("interrupted: holding position (interrupt again to land)")
            self._end(Ending.ABORT, "interrupted by the user")
        else:
            self.progress("interrupted again: landing")
            self.control.phase = "passive"
            self._land_task = asyncio.ensure_future(self._land_now())

    async def _land_now(self) -> None:
        with contextlib.suppress(CommandRefused, CommandTimeout, LinkError):
            await self.vehicle.commands.land()

    def _end(self, kind: Ending, reason: str) -> None:
        if not self._outcome.done():
            self._outcome.set_result((kind, reason))

    async def _watch_vehicle(self) -> None:
        """Mode, arming and STATUSTEXT into the log; a lost link ends the flight."""
        texts = self.vehicle.telemetry.status_texts()
        unsubscribe = self.vehicle.link.on_connection_change(self._on_connection)
        try:
            async for text in texts:
                self.recorder.event(EventKind.STATUSTEXT, text.text, severity=text.severity)
                if self.control.phase == "idle" and text.severity <= _WARNING:
                    self.progress(f"autopilot: {text.text}")  # its reasons while the flight waits to start
        finally:
            unsubscribe()
            texts.close()

    def _on_connection(self, connected: bool) -> None:
        if not connected:
            reason = f"link lost: no heartbeat from the autopilot on {self.vehicle.link.url} for 3 s"
            self.recorder.event(EventKind.LINK, reason)
            if self.control.phase == "flying":
                self.control.failsafe(reason)
            else:
                self._end(Ending.ABORT, reason)

    async def _pump(self, samples: DropOldestQueue[ControlSample]) -> None:
        """Each sample to the control loop as it comes; a flying plan without samples is a failsafe."""
        stale = self.options.stale_after_s
        while True:
            try:
                # asyncio.timeout, not wait_for: Python 3.11's wait_for can swallow a cancellation that races a
                # completed get(), and this loop must stop when the flight ends.
                async with asyncio.timeout(stale):
                    sample = await samples.get()
            except TimeoutError:
                if self.control.phase == "flying":
                    self.control.failsafe(f"stale telemetry: no attitude and position sample for {stale:g} s")
                continue
            self._note_vehicle_state(sample.state.t)
            idle = self.control.phase == "idle"
            self.control.on_sample(sample)
            if idle:
                self._note_idle_sample(sample)

    def _note_idle_sample(self, sample: ControlSample) -> None:
        """The settle window's positions, and the prestream's vehicle seconds once the flight is ready for it."""
        state = sample.state
        if not self._positions or self._positions[-1].t < sample.position_t:
            self._positions.append(PositionSample(sample.position_t, state.x, state.v))
            self._new_positions += 1
            if self._new_positions >= _SETTLE_CHECK_EVERY:
                self._new_positions = 0
                self._settle_check.set()
        if not self._ready:
            return
        if self._prestream_from is None:
            self._prestream_from = state.t
        if state.t - self._prestream_from >= self.options.prestream_s:
            self._prestream_done.set()

    def _note_vehicle_state(self, t: float) -> None:
        """Mode and arming changes into the log, at the vehicle time ``t`` of the sample that found them."""
        telemetry = self.vehicle.telemetry
        if telemetry.mode != self._last_mode and telemetry.mode is not None:
            self._last_mode = telemetry.mode
            self.recorder.event(EventKind.MODE, telemetry.mode, t=t, mode=telemetry.mode)
        if telemetry.heartbeat is not None and telemetry.armed != self._last_armed:
            self._last_armed = telemetry.armed
            self.recorder.event(EventKind.ARMED if telemetry.armed else EventKind.DISARMED, t=t)
        self._check_take_over()

    def _check_take_over(self) -> None:
        hb, expected = self.vehicle.telemetry.heartbeat, self._expected_mode
        if expected is None or hb is None or self.taken_over is not None:
            return
        self._seen_expected |= hb.mode == expected
        self._seen_armed |= hb.armed
        if expected == "OFFBOARD" and self._seen_armed and not hb.armed:
            if self.control.in_final_descent() and self.vehicle.telemetry.on_ground:
                # PX4 disarms a landed vehicle in any mode (COM_DISARM_LAND): the plan's descent is on the ground
                # before its estimate has reached the take-off height (on SIH the height estimate can be 0.3 m off).
                self.control.phase = "passive"
                self._end(Ending.DONE, "the descent touched down: the autopilot's land detector disarmed")
                return
            self._take_over("the autopilot was disarmed", hb.mode, hb.armed)
        elif self._seen_expected and hb.mode != expected:
            self._take_over(f"the autopilot left {expected} for {hb.mode}", hb.mode, hb.armed)

    def _take_over(self, what: str, mode: str, armed: bool) -> None:
        """Someone else has the vehicle: stop at once, command nothing from here, say who as far as MAVLink tells."""
        self.control.phase = "passive"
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


async def connect(
    url: str,
    recorder: Recorder,
    timeout: float = DISCOVERY_TIMEOUT_S,
    *,
    signing_key: bytes | None = None,
    progress: Callable[[str], None] | None = None,
    **link_options: Any,
) -> tuple[MavlinkLink, Vehicle]:
    """Open the link (signed with ``signing_key`` if given; ``link_options`` go to :class:`MavlinkLink`:
    ``autopilot_system_id``, ``system_id``, ``forward``, ``lockstep``), say so to ``progress``, find the autopilot,
    and wrap it in a Vehicle (FlightError with the cause otherwise)."""
    link = MavlinkLink(url, on_frame=recorder.frame, signing_key=signing_key, **link_options)
    try:
        await link.start()
    except LinkError as exc:
        raise FlightError(str(exc)) from None  # "cannot open URL: cause", naming the URL already
    if progress is not None:
        progress(f"link open on {url}: waiting up to {timeout:g} s for an autopilot's heartbeat")
    try:
        await link.wait_autopilot(timeout)
    except LinkError:
        await link.close()
        raise FlightError(f"no autopilot heartbeat on {url} within {timeout:g} s: {link.heard()}") from None
    return link, Vehicle(link)


__all__ = ["ARMABLE_TIMEOUT_S", "Flight", "FlightError", "FlightOptions", "FlightResult", "connect"]
