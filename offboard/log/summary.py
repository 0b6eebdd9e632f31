"""The flight summary (docs/logs.md), computed from what a log recorded: ``fly`` and ``replay`` both call
:func:`summarize`, so a live flight and its replay report the same numbers.

Definitions (docs/logs.md has the event contract the flight follows):

- Segments are delimited by events: ``segment_start`` (fields ``name``, ``mode``) opens one, and the next
  ``segment_start``, a ``segment_end``, ``plan_completed`` or ``plan_aborted`` closes it; a segment still open at
  the end of the log closes at the last state. ``duration_s`` is the vehicle time between its two events.
- Position error: at each trajectory reference recorded inside a ``position`` segment, |x - x_d| between the
  state recorded just before it (the state of the same control step) and the reference. Segments in other modes
  have ``null`` errors; the top-level RMS and max are over all position segments together.
- ``vehicle_time_s``: first to last recorded state, vehicle clock. ``wall_time_s``: first to last message, host
  clock.
- A segment's ``mean_thrust``: the mean normalised thrust of the setpoints sent in it (``null`` with none), the
  figure to hold against the vehicle's hover thrust in a hover.
- ``setpoints_sent``: setpoint records; ``setpoint_rate_hz``: (n - 1) over the vehicle time from the first to the
  last, i.e. the rate the autopilot saw (``null`` with fewer than two).
- ``loop_latency_ms``: percentiles of the recorded telemetry receive -> setpoint send times (linear interpolation).
- ``completed``: a ``plan_completed`` event and no ``plan_aborted``. ``failsafes``: every ``failsafe`` event.
- ``counters``: the fields of the last ``counters`` event (``link``: what the link read, sent and dropped;
  ``telemetry``: the samples the vehicle made and the messages it rejected), or null in a log without one.
- Against ground truth, when the log has it (``offboard log merge`` puts SIH's truth on ``/px4/truth``; without
  that, the simulator's HIL_STATE_QUATERNION in the received datagrams, :mod:`offboard.log.truth`):
  ``rms_position_error_truth_m`` and ``max_position_error_truth_m``, top level and per segment, over the same
  references as the position error, with the truth position linearly interpolated at the vehicle time of the state
  recorded just before each (samples outside the truth's time span are left out). A relative plan (the default: its
  zero is where the vehicle stood as it started) is placed where the vehicle truly stood: the references are shifted
  by the truth's position minus the estimate's at the ``plan_started`` event, so the figures say how the vehicle
  really flew the plan, not how far the estimator's global origin is from SIH's (PX4 takes its origin's altitude
  from a GPS fix as its estimate initialises, measured up to 1.1 m off on SIH, and keeps it). A ``local`` plan is
  compared as it is. ``estimate_error_vs_truth_at_start_m``: that shift reversed, the estimate minus the truth at
  the plan's start (NED, m; null if the plan did not start inside the truth's time span). The keys are absent
  without truth, so a plain flight log's summary has exactly the documented keys.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from offboard.log.reader import FlightLog
from offboard.log.schema import (
    EVENTS,
    MAVLINK_IN,
    POSITION_MODE,
    REFERENCE_TRAJECTORY,
    SETPOINT,
    STATE,
    EventKind,
    EventRecord,
    Record,
    ReferenceRecord,
    SetpointRecord,
    StateRecord,
)
from offboard.log.truth import TruthDatagrams
from offboard.log.ulog import TruthTrack, read_truth
from offboard.reference import TrajectoryPoint

SUMMARY_KEYS = (
    "completed",
    "plan",
    "vehicle_time_s",
    "wall_time_s",
    "rms_position_error_m",
    "max_position_error_m",
    "segments",
    "setpoints_sent",
    "setpoint_rate_hz",
    "loop_latency_ms",
    "failsafes",
    "counters",
    "log",
)
_SEGMENT_CLOSERS = (EventKind.SEGMENT_START, EventKind.SEGMENT_END, EventKind.PLAN_COMPLETED, EventKind.PLAN_ABORTED)


@dataclass(slots=True)
class _Segment:
    name: str
    mode: str
    t_start: float
    t_end: float | None = None
    squared_errors: list[float] = field(default_factory=list)
    # (vehicle time of the state, x_d) of each error sample, kept only when there is a truth to compare with
    samples: list[tuple[float, float, float, float]] = field(default_factory=list)
    truth_squared_errors: list[float] = field(default_factory=list)
    thrust_sum: float = 0.0
    thrust_count: int = 0

    def as_json(self, t_last: float, truth: bool) -> dict[str, Any]:
        end = self.t_end if self.t_end is not None else t_last
        position = self.mode == POSITION_MODE
        rms, peak = _rms_max(self.squared_errors) if position else (None, None)
        out = {
            "name": self.name,
            "mode": self.mode,
            "duration_s": max(0.0, end - self.t_start),
            "rms_position_error_m": rms,
            "max_position_error_m": peak,
            "mean_thrust": self.thrust_sum / self.thrust_count if self.thrust_count else None,
        }
        if truth:
            rms, peak = _rms_max(self.truth_squared_errors) if position else (None, None)
            out["rms_position_error_truth_m"], out["max_position_error_truth_m"] = rms, peak
        return out


def _rms_max(squared: list[float]) -> tuple[float | None, float | None]:
    if not squared:
        return None, None
    e2 = np.asarray(squared)
    return float(np.sqrt(e2.mean())), float(np.sqrt(e2.max()))


def _finite_or(value: float, fallback: float) -> float:
    return value if math.isfinite(value) else fallback


def _truth_squared_errors(
    truth: TruthTrack, samples: list[tuple[float, float, float, float]], shift: np.ndarray
) -> list[float]:
    """|x_true(t) - (x_d + shift)|^2 of each (t, x_d) sample inside the truth's time span."""
    if not samples:
        return []
    s = np.asarray(samples)
    x, inside = truth.at(s[:, 0])
    return np.sum((x[inside] - s[inside, 1:] - shift) ** 2, axis=1).tolist()


@dataclass(frozen=True, slots=True)
class _PlanStart:
    """Where the estimate had the vehicle as the plan started (vehicle time ``t``), and whether the plan is placed
    there (a relative plan: its zero is that point)."""

    t: float
    x: tuple[float, float, float]
    relative: bool


def _start_error(truth: TruthTrack, start: _PlanStart | None) -> np.ndarray | None:
    """The estimate minus the truth at the plan's start (NED, m), None without a start inside the truth."""
    if start is None:
        return None
    x, inside = truth.at(np.array([start.t]))
    return np.asarray(start.x) - x[0] if inside[0] else None


def summarize_records(
    records: Iterable[Record],
    *,
    plan: str,
    log: str,
    wall_time_s: float,
    truth: TruthTrack | Callable[[], TruthTrack | None] | None = None,
) -> dict[str, Any]:
    """The summary of the state, trajectory reference, setpoint and event records of one flight, in file order;
    with ``truth`` also the position errors against it (a callable: the truth found in ``records`` once they are
    read, or None)."""
    segments: list[_Segment] = []
    current: _Segment | None = None
    x: tuple[float, float, float] | None = None
    t_first = t_last = math.nan
    setpoint_times: list[float] = []
    latencies_s: list[float] = []
    failsafes: list[dict[str, Any]] = []
    counters: dict[str, Any] | None = None
    completed = aborted = False
    start: _PlanStart | None = None
    for record in records:
        match record:
            case StateRecord(state=state):
                x = state.x
                t_last = state.t
                if math.isnan(t_first):
                    t_first = state.t
            case ReferenceRecord(point=TrajectoryPoint() as point):
                if current is not None and current.mode == POSITION_MODE and x is not None:
                    xd = point.x
                    current.squared_errors.append((x[0] - xd[0]) ** 2 + (x[1] - xd[1]) ** 2 + (x[2] - xd[2]) ** 2)
                    if truth is not None:  # the samples the truth is compared at
                        current.samples.append((t_last, *xd))
            case SetpointRecord(t=t, thrust=thrust, latency_s=latency):
                setpoint_times.append(t)
                if current is not None and math.isfinite(thrust):
                    current.thrust_sum += thrust
                    current.thrust_count += 1
                if math.isfinite(latency):
                    latencies_s.append(latency)
            case EventRecord(t=t, kind=kind, text=text, fields=fields):
                t = _finite_or(t, _finite_or(t_last, 0.0))
                if kind in _SEGMENT_CLOSERS and current is not None:
                    current.t_end = t
                    current = None
                if kind == EventKind.SEGMENT_START:
                    current = _Segment(str(fields["name"]), str(fields["mode"]), t)
                    segments.append(current)
                elif kind == EventKind.PLAN_STARTED and start is None:
                    relative = fields.get("frame") == "relative"
                    # a relative plan's origin is the estimate at its start; else the last state before the event
                    at = fields.get("origin") if relative else x
                    if at is not None:
                        start = _PlanStart(t, tuple(map(float, at)), relative)  # type: ignore[arg-type]
                elif kind == EventKind.PLAN_COMPLETED:
                    completed = True
                elif kind == EventKind.PLAN_ABORTED:
                    aborted = True
                elif kind == EventKind.FAILSAFE:
                    failsafes.append({"vehicle_time_s": t, "reason": fields.get("reason"), "text": text})
                elif kind == EventKind.COUNTERS:
                    counters = dict(fields)

    if callable(truth):
        truth = truth()
    t_end = _finite_or(t_last, 0.0)
    all_squared = [e2 for s in segments if s.mode == POSITION_MODE for e2 in s.squared_errors]
    rms, peak = _rms_max(all_squared)
    errors: dict[str, Any] = {"rms_position_error_m": rms, "max_position_error_m": peak}
    if truth is not None:
        start_error = _start_error(truth, start)
        shift = -start_error if start_error is not None and start is not None and start.relative else np.zeros(3)
        for s in segments:
            s.truth_squared_errors = _truth_squared_errors(truth, s.samples, shift)
        truth_squared = [e2 for s in segments if s.mode == POSITION_MODE for e2 in s.truth_squared_errors]
        errors["rms_position_error_truth_m"], errors["max_position_error_truth_m"] = _rms_max(truth_squared)
        errors["estimate_error_vs_truth_at_start_m"] = start_error.tolist() if start_error is not None else None
    n = len(setpoint_times)
    span = setpoint_times[-1] - setpoint_times[0] if n >= 2 else 0.0
    if latencies_s:
        p50, p99 = np.percentile(np.asarray(latencies_s) * 1e3, [50.0, 99.0])
        latency = {"p50": float(p50), "p99": float(p99), "max": max(latencies_s) * 1e3}
    else:
        latency = {"p50": None, "p99": None, "max": None}
    return {
        "completed": completed and not aborted,
        "plan": plan,
        "vehicle_time_s": t_end - t_first if math.isfinite(t_first) else 0.0,
        "wall_time_s": wall_time_s,
        **errors,
        "segments": [s.as_json(t_end, truth is not None) for s in segments],
        "setpoints_sent": n,
        "setpoint_rate_hz": (n - 1) / span if span > 0.0 else None,
        "loop_latency_ms": latency,
        "failsafes": failsafes,
        "counters": counters,
        "log": log,
    }


def summarize(log: FlightLog) -> dict[str, Any]:
    """The summary JSON of a flight log (complete or recovered), keys as in docs/logs.md, plus the errors against
    ground truth when the log has it (a merged log: ``offboard log merge``)."""
    channels = (STATE, REFERENCE_TRAJECTORY, SETPOINT, EVENTS)
    truth: TruthTrack | Callable[[], TruthTrack | None] | None = read_truth(log)
    records: Iterable[Record]
    if truth is None and log.channels.get(MAVLINK_IN) is not None:
        # the simulator's truth is in the received datagrams: picked out in the same pass (one read of the log)
        found = TruthDatagrams()
        records, truth = found.through(log.records(*channels, MAVLINK_IN)), found.track
    else:
        records = log.records(*channels)
    return summarize_records(records, plan=log.plan, log=str(log.path), wall_time_s=log.duration_s, truth=truth)


__all__ = ["SUMMARY_KEYS", "summarize", "summarize_records"]
