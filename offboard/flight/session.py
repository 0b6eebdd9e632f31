"""One flight from start to end: the link (to an autopilot, or to the built-in simulator started for it), the
recorder, the :class:`~offboard.flight.sequence.Flight`, and what the link counted, into one log.

``offboard fly`` and a campaign's flights both come through :func:`fly_plan`; the caller summarises the log.
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import signal
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from offboard.builtin_sim import BuiltinSimulator, InProcessSimulator
from offboard.flight.sequence import Flight, FlightError, FlightOptions, FlightResult, connect
from offboard.flight.status import Status
from offboard.link.forward import ForwardCounters
from offboard.link.transport import LinkError, MavlinkLink
from offboard.log.recorder import Recorder
from offboard.log.schema import EventKind
from offboard.plan.model import Plan
from offboard.vehicle import Vehicle


@dataclass(frozen=True, slots=True)
class SimulatorOptions:
    """The built-in simulator's set-up (:class:`~offboard.builtin_sim.BuiltinSimulator`): ``speed`` "1" or "max"
    (strict lockstep); ``faults`` the link faults as ``sitl-stub`` spells them without the dashes (``loss``,
    ``latency``, ``jitter``, ``duplicate``, ``reorder``, ``corrupt``: a value for both directions, or "UP,DOWN")."""

    speed: str = "1"
    seed: int = 0
    vehicle: Path | None = None
    instance: int | None = None
    perfect_state: bool = False
    faults: Mapping[str, str] = field(default_factory=dict)
    in_process: bool = False
    """In the app's own event loop (:class:`~offboard.builtin_sim.InProcessSimulator`) rather than a child
    process: the same flight, for less; lockstep flights (``offboard fly --speed max``, a campaign's)."""


@dataclass(frozen=True, slots=True)
class FlightSetup:
    """Everything about a flight but the plan and the log: where the autopilot is (``connect`` None: the built-in
    simulator with ``simulator``), the link's options, the flight's."""

    connect: str | None = None
    simulator: SimulatorOptions = field(default_factory=SimulatorOptions)
    options: FlightOptions = field(default_factory=FlightOptions)
    signing_key: bytes | None = None
    link_options: Mapping[str, Any] = field(default_factory=dict)
    """:class:`~offboard.link.transport.MavlinkLink`'s ``autopilot_system_id``, ``system_id``, ``forward``,
    ``lockstep``."""
    interrupts: bool = False
    """Ctrl-C and SIGTERM interrupt the flight (Hold, then Land): a command-line flight's, not a campaign's."""


async def fly_plan(
    plan: Plan,
    log_path: Path,
    setup: FlightSetup,
    *,
    plan_file: str | None = None,
    progress: Callable[[str], None] | None = None,
    status: Callable[[Status], None] | None = None,
    forwarded: dict[str, ForwardCounters] | None = None,
) -> FlightResult:
    """Fly ``plan`` as ``setup`` says, recorded to ``log_path``; ``forwarded`` gets each forward endpoint's live
    counters, final once the link is closed (what the vehicle sends while the simulator stops is still relayed, and
    counted); ``plan_file`` is attached to the log as it is. FlightError, SimulatorError or LinkError when the
    flight cannot start."""
    settings = {
        "vehicle": dataclasses.asdict(plan.vehicle),
        "controller": dataclasses.asdict(plan.controller),
        "limits": dataclasses.asdict(plan.limits),
    }
    with Recorder(log_path, plan=plan.name, plan_file=plan_file, settings=settings) as recorder:
        async with contextlib.AsyncExitStack() as stack:
            if setup.connect is not None:
                link, vehicle = await connect(
                    setup.connect, recorder, signing_key=setup.signing_key, progress=progress, **setup.link_options
                )
                stack.push_async_callback(link.close)
            else:
                link, vehicle = await _builtin(recorder, stack, setup)
            if forwarded is not None:
                forwarded.update({str(f.url): f.counters for f in link.forwards})
            flight = Flight(plan, vehicle, recorder, setup.options, progress=progress, status=status)
            loop = asyncio.get_running_loop()
            signals = (signal.SIGINT, signal.SIGTERM) if setup.interrupts else ()
            for sig in signals:
                loop.add_signal_handler(sig, flight.interrupt)
            try:
                return await flight.run()
            finally:
                for sig in signals:
                    loop.remove_signal_handler(sig)
                vehicle.close()
                recorder.event(
                    EventKind.COUNTERS,
                    "what the link and the telemetry counted",
                    link=link.counters.as_dict(),
                    telemetry=vehicle.telemetry.counters.as_dict(),
                )


async def _builtin(
    recorder: Recorder, stack: contextlib.AsyncExitStack, setup: FlightSetup
) -> tuple[MavlinkLink, Vehicle]:
    """Listen on a free loopback port first, then start the simulator sending there, as PX4 sends to 14540. At
    ``speed`` "max" the link steps the simulator (:mod:`offboard.link.lockstep`)."""
    sim_options = setup.simulator
    link = MavlinkLink(
        "udpin://127.0.0.1:0",
        on_frame=recorder.frame,
        signing_key=setup.signing_key,
        lockstep=sim_options.speed == "max",
        **setup.link_options,
    )
    await link.start()
    stack.push_async_callback(link.close)
    simulator = InProcessSimulator if sim_options.in_process else BuiltinSimulator
    sim = simulator(
        link.local_address[1],
        speed=sim_options.speed,
        seed=sim_options.seed,
        vehicle=sim_options.vehicle,
        signing_key=setup.signing_key,
        instance=sim_options.instance,
        perfect_state=sim_options.perfect_state,
        faults=sim_options.faults,
    )
    await sim.start()
    stack.push_async_callback(sim.stop)
    try:
        await link.wait_autopilot(10.0)
    except (TimeoutError, LinkError):
        raise FlightError("the built-in simulator started but sent no heartbeat within 10 s") from None
    return link, Vehicle(link)


__all__ = ["FlightSetup", "SimulatorOptions", "fly_plan"]
