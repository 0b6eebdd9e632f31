"""Replaying a flight log: re-run the control pipeline on the recorded telemetry, and re-stream the vehicle's MAVLink.

Re-run (:func:`rerun`): the live flight ran :class:`~offboard.pipeline.ControlPipeline` once per state from the step
it started flying to the step the plan ended (or a failsafe stopped it). Those steps are in the log as a state
followed by the step's control output and setpoint (:func:`recorded_flight`), and the state decodes bit for bit, so
the same plan, origin and controller fed the same states in the same order give the same setpoints exactly: every
deviation is zero. A changed gain (:func:`with_gains`) or another plan shows how differently that controller would
have commanded the same flight (open loop: the recorded vehicle did not react to the new setpoints).

Re-stream (:func:`restream`): the datagrams the vehicle sent (``/mavlink/in``, exact bytes) are sent again at their
recorded receive times on the log's clock, scaled by a speed factor (:func:`restream_schedule`), so that a ground
station (QGroundControl) can watch an old flight.
"""

from __future__ import annotations

import asyncio
import dataclasses
import math
import socket
from collections.abc import Callable, Iterable, Iterator, Mapping
from dataclasses import dataclass
from typing import Any

from offboard.control.lee import ControlOutput, Gains
from offboard.control.setpoint import AttitudeSetpoint, RateSetpoint
from offboard.errors import OffboardError
from offboard.geometry import ZERO3, Mat3, Vec3, quat_angle, rot_to_quat
from offboard.link.url import LinkUrl
from offboard.log.reader import Attachment
from offboard.log.schema import (
    LEGACY_PLAN_STARTED,
    ControlRecord,
    EventKind,
    EventRecord,
    MavlinkRecord,
    Record,
    SetpointRecord,
    StateRecord,
)
from offboard.pipeline import ControlPipeline
from offboard.plan.errors import PlanError
from offboard.plan.model import Output, Plan
from offboard.plan.qgc import parse_qgc
from offboard.plan.sequencer import plan_origin
from offboard.plan.toml_loader import parse_toml
from offboard.state import RigidBodyState

PLAN_STARTED = (EventKind.PLAN_STARTED, LEGACY_PLAN_STARTED)
"""The flight's event at the first step that flies the plan (and its name in older logs); its fields ``origin``
(local NED of the plan's zero, m) and ``output`` (the ``--output`` override, or null) say how the pipeline was
built."""

GAIN_NAMES: tuple[str, ...] = tuple(f.name for f in dataclasses.fields(Gains))


class ReplayError(OffboardError):
    """The log cannot be replayed as asked; the message is one line for the user."""


def recorded_plan(attachments: Mapping[str, Attachment], log_name: str) -> Plan:
    """The plan the flight flew, parsed from the plan file the recorder attached (``*.toml`` or a QGroundControl
    ``*.plan``, converted around its planned home as ``offboard fly`` does); :class:`ReplayError` if there is none
    or it does not parse."""
    for name, attachment in attachments.items():
        suffix = name.rpartition(".")[2].lower()
        if suffix not in ("toml", "plan"):
            continue
        source = f"{log_name}: attached {name}"
        try:
            text = attachment.data.decode("utf-8")
            return parse_qgc(text, source) if suffix == "plan" else parse_toml(text, source)
        except UnicodeDecodeError as exc:
            raise ReplayError(f"{source}: not UTF-8 text (byte {exc.start})") from None
        except PlanError as exc:
            raise ReplayError(str(exc)) from None
    raise ReplayError(f"{log_name}: no flight plan attached to the log; give the plan with --plan PLAN")


# --- what the live flight did -----------------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class RecordedStep:
    """One control step of the live flight: the state the pipeline ran on, and what it computed and sent."""

    state: RigidBodyState
    control: ControlOutput
    setpoint: SetpointRecord


@dataclass(frozen=True, slots=True)
class RecordedFlight:
    """The flying part of a log: its first state (which fixed the plan's origin), the flight's plan-started event,
    and the steps that ran the pipeline, in recorded order."""

    first_state: RigidBodyState | None
    plan_started: EventRecord | None
    steps: tuple[RecordedStep, ...]


def recorded_flight(records: Iterable[Record]) -> RecordedFlight:
    """The control steps among the state, control, setpoint and event ``records`` of a log, in file order.

    A step is a state followed by a control output and then a setpoint before the next state: exactly the steps in
    which the flight flew the plan (an idle step before take-off records a setpoint but no control output).
    """
    first: RigidBodyState | None = None
    started: EventRecord | None = None
    state: RigidBodyState | None = None
    control: ControlOutput | None = None
    steps: list[RecordedStep] = []
    for record in records:
        match record:
            case StateRecord(state=s):
                state, control = s, None
                if first is None:
                    first = s
            case ControlRecord(control=c):
                control = c if state is not None else None
            case SetpointRecord():
                if control is not None and state is not None:
                    steps.append(RecordedStep(state, control, record))
                control = None
            case EventRecord(kind=kind) if kind in PLAN_STARTED and started is None:
                started = record
    return RecordedFlight(first, started, tuple(steps))


def flight_origin(plan: Plan, flight: RecordedFlight) -> Vec3:
    """Where the live flight put the plan's zero: the ``origin`` its plan-started event records, else the flight's
    rule, :func:`~offboard.plan.sequencer.plan_origin` of the first recorded state (the flight fixes the origin at
    its first sample, before it takes off; a log without states has no steps to re-run, and gets the local zero)."""
    if flight.plan_started is not None and "origin" in flight.plan_started.fields:
        x, y, z = flight.plan_started.fields["origin"]
        return (float(x), float(y), float(z))
    return plan_origin(plan, flight.first_state.x if flight.first_state is not None else ZERO3)


def flight_output(plan: Plan, flight: RecordedFlight) -> Output | None:
    """The ``--output`` override the live flight flew with (None: the plan's own outputs).

    Read from the plan-started event when it records it. Otherwise inferred from the setpoints: one kind of setpoint
    throughout, which the plan alone would not give, means an override. (A plan whose outputs vary but that was cut
    short while it flew its first kind looks the same; the event's ``output`` field removes the guess.)"""
    if flight.plan_started is not None and "output" in flight.plan_started.fields:
        output = flight.plan_started.fields["output"]
        return None if output is None else str(output)  # type: ignore[return-value]
    masks = {s.setpoint.type_mask for s in flight.steps}
    if len(masks) != 1:
        return None
    output: Output = "rates" if masks == {RateSetpoint.TYPE_MASK} else "attitude"
    planned = {plan.output_of(segment) for segment in plan.segments}
    return None if planned == {output} else output


# --- a changed controller -----------------------------------------------------------------------------------------


def parse_gain(text: str) -> tuple[str, Vec3]:
    """``"k_x=5"`` (all three axes) or ``"k_R=0.3,0.3,0.2"`` (per axis) -> (name, values); ValueError with one line
    otherwise."""
    name, sep, value = text.partition("=")
    name = name.strip()
    if not sep:
        raise ValueError(f"--gain {text!r}: expected NAME=VALUE, e.g. k_x=5 or k_R=0.3,0.3,0.2")
    if name not in GAIN_NAMES:
        raise ValueError(f"--gain {text!r}: unknown gain {name!r}; expected one of {', '.join(GAIN_NAMES)}")
    parts = value.split(",")
    try:
        numbers = [float(p) for p in parts]
    except ValueError:
        raise ValueError(f"--gain {text!r}: {value!r} is not a number or three comma-separated numbers") from None
    if len(numbers) not in (1, 3):
        raise ValueError(f"--gain {text!r}: give one value or three (one per body axis), not {len(numbers)}")
    if not all(math.isfinite(n) and n > 0.0 for n in numbers):
        raise ValueError(f"--gain {text!r}: gains must be positive finite numbers")
    x, y, z = numbers * 3 if len(numbers) == 1 else numbers
    return name, (x, y, z)


def with_gains(plan: Plan, gains: Mapping[str, Vec3]) -> Plan:
    """``plan`` with some controller gains replaced (names from :data:`GAIN_NAMES`)."""
    if not gains:
        return plan
    controller = dataclasses.replace(plan.controller, gains=dataclasses.replace(plan.controller.gains, **gains))
    return dataclasses.replace(plan, controller=controller)


# --- re-run ---------------------------------------------------------------------------------------------------------


def _rot_angle(a: Mat3, b: Mat3) -> float:
    return 0.0 if a == b else quat_angle(rot_to_quat(a), rot_to_quat(b))


@dataclass(frozen=True, slots=True)
class RerunResult:
    """How the re-run setpoints differ from the recorded ones.

    ``max_thrust_deviation`` is in normalised collective (0..1). ``max_attitude_deviation_rad`` is the angle between
    the recorded and re-run commanded attitudes: the setpoint's quaternion for attitude setpoints, the controller's
    ``R_c`` for rate setpoints (which carry no attitude). ``max_body_rate_deviation_rad_s`` is the largest difference
    of a rate setpoint's body rates (0 with attitude setpoints). ``max_moment_deviation_nm`` compares the
    controller's moment ``M``, which no setpoint carries (PX4's own attitude loop makes the moment): it is where a
    change of ``k_R`` or ``k_Omega`` shows. ``type_mask_mismatches`` counts steps that sent the other kind of
    setpoint; ``first_deviation_t`` is the vehicle time of the first step whose setpoint or moment differs at all;
    ``stopped`` says why the re-run ended before the recorded steps did (a control step raised), else None.
    """

    setpoints_compared: int
    max_thrust_deviation: float | None
    max_attitude_deviation_rad: float | None
    max_body_rate_deviation_rad_s: float | None
    max_moment_deviation_nm: float | None
    type_mask_mismatches: int
    first_deviation_t: float | None
    stopped: str | None = None

    @property
    def identical(self) -> bool:
        """Every setpoint and moment as recorded."""
        return self.setpoints_compared > 0 and self.first_deviation_t is None and self.stopped is None

    def as_json(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


def rerun(plan: Plan, origin: Vec3, steps: Iterable[RecordedStep]) -> RerunResult:
    """Feed the recorded states of ``steps`` through a fresh pipeline for ``plan`` flown from ``origin`` and compare
    each setpoint with the recorded one (the plan's outputs must already carry any ``--output`` override)."""
    pipeline = ControlPipeline(plan, origin)
    n = mismatches = 0
    thrust = attitude = rates = moment = 0.0
    first: float | None = None
    stopped: str | None = None
    for step in steps:
        try:
            new = pipeline.step(step.state)
        except Exception as exc:  # a changed controller may fail where the live one did not: report, do not crash
            stopped = f"control step at t={step.state.t:.3f} s failed: {type(exc).__name__}: {exc}"
            break
        old, sp = step.setpoint, new.setpoint
        n += 1
        d_thrust = abs(sp.thrust - old.thrust)
        d_rates = 0.0
        if isinstance(sp, AttitudeSetpoint):
            d_attitude = quat_angle(sp.q, old.q)
        else:
            d_attitude = _rot_angle(new.control.R_c, step.control.R_c)
            d_rates = max(abs(a - b) for a, b in zip(sp.rates, old.body_rates, strict=True))
        d_moment = max(abs(a - b) for a, b in zip(new.control.M, step.control.M, strict=True))
        mismatch = old.type_mask != sp.TYPE_MASK
        mismatches += mismatch
        thrust, attitude, rates = max(thrust, d_thrust), max(attitude, d_attitude), max(rates, d_rates)
        moment = max(moment, d_moment)
        if first is None and (mismatch or d_thrust or d_attitude or d_rates or d_moment):
            first = step.state.t
    if n == 0:
        return RerunResult(0, None, None, None, None, 0, None, stopped)
    return RerunResult(n, thrust, attitude, rates, moment, mismatches, first, stopped)


def replay_plan(plan: Plan, flight: RecordedFlight) -> Plan:
    """``plan`` as the live flight's pipeline flew it: with the ``--output`` override it flew with, if any."""
    output = flight_output(plan, flight)
    return plan if output is None else plan.with_output(output)


def rerun_flight(plan: Plan, flight: RecordedFlight) -> RerunResult:
    """:func:`rerun` of ``flight``'s steps with ``plan`` (the recorded one, or a changed one) built as the live
    flight built it: the same ``--output`` override and origin."""
    plan = replay_plan(plan, flight)
    return rerun(plan, flight_origin(plan, flight), flight.steps)


# --- re-stream ------------------------------------------------------------------------------------------------------


def restream_schedule(datagrams: Iterable[MavlinkRecord], speed: float) -> Iterator[tuple[float, bytes]]:
    """(due time in s after the first datagram, bytes) of each datagram: its log-time offset divided by ``speed``
    (``math.inf``: all due at once)."""
    t0: int | None = None
    for d in datagrams:
        if t0 is None:
            t0 = d.log_time_ns
        yield (d.log_time_ns - t0) * 1e-9 / speed, d.data


@dataclass(frozen=True, slots=True)
class RestreamResult:
    datagrams: int
    bytes: int
    duration_s: float  # from the first send to the last, on the event loop's clock
    destination: tuple[str, int]


class _Listener(asyncio.DatagramProtocol):
    """Learns the ground station's address from the first datagram it sends (udpin); ignores everything else."""

    def __init__(self) -> None:
        self.peer: asyncio.Future[tuple[str, int]] = asyncio.get_running_loop().create_future()

    def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
        if not self.peer.done():
            self.peer.set_result(addr[:2])

    def error_received(self, exc: Exception) -> None:
        """Nobody listening yet (ICMP port unreachable): the stream goes on, as a radio link would."""


async def restream(
    schedule: Iterable[tuple[float, bytes]],
    url: LinkUrl,
    *,
    on_listening: Callable[[tuple[str, int]], None] | None = None,
) -> RestreamResult:
    """Send each ``(due_s, data)`` of ``schedule`` as one datagram, ``due_s`` after the first.

    ``udpout://HOST:PORT`` sends to HOST:PORT from an ephemeral port. ``udpin://HOST:PORT`` binds there, calls
    ``on_listening`` with the bound address, and waits for a ground station to speak before sending to it. Raises
    :class:`ReplayError` if the address cannot be resolved or bound.
    """
    loop = asyncio.get_running_loop()
    try:
        if url.mode == "udpin":
            transport, listener = await loop.create_datagram_endpoint(
                _Listener, local_addr=(url.host, url.port), family=socket.AF_INET
            )
        else:
            infos = await loop.getaddrinfo(url.host, url.port, family=socket.AF_INET, type=socket.SOCK_DGRAM)
            transport, listener = await loop.create_datagram_endpoint(
                _Listener, local_addr=("0.0.0.0", 0), family=socket.AF_INET
            )
    except OSError as exc:
        raise ReplayError(f"{url}: cannot open: {exc.strerror or exc}") from None
    try:
        if url.mode == "udpin":
            if on_listening is not None:
                on_listening(transport.get_extra_info("sockname")[:2])
            destination = await listener.peer
        else:
            destination = infos[0][4][:2]
        count = size = 0
        start = last = loop.time()
        for due, data in schedule:
            # Yield even when late (or at speed max): a receiver on this event loop must get to read its socket.
            await asyncio.sleep(max(0.0, start + due - loop.time()))
            transport.sendto(data, destination)
            count += 1
            size += len(data)
            last = loop.time()
        return RestreamResult(count, size, last - start, destination)
    finally:
        transport.close()


__all__ = [
    "GAIN_NAMES",
    "PLAN_STARTED",
    "RecordedFlight",
    "RecordedStep",
    "ReplayError",
    "RerunResult",
    "RestreamResult",
    "flight_origin",
    "flight_output",
    "parse_gain",
    "recorded_flight",
    "recorded_plan",
    "replay_plan",
    "rerun",
    "rerun_flight",
    "restream",
    "restream_schedule",
    "with_gains",
]
