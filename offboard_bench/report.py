"""The pure parts of the bench: statistics over repeats, the flight figures from a log's records, the result document
(``offboard bench --json``) and its table, and the machine's description from /proc texts. No clocks, no I/O."""

from __future__ import annotations

import statistics
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from offboard.log.schema import EventKind, EventRecord, Record, SetpointRecord

ENABLE_ROTORPY = "pip install 'offboard[bench]'  (or: pip install rotorpy)"


# --- pure: statistics ------------------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class Figure:
    """One figure over its repeats: the median and the best (lowest time or highest rate) repeat."""

    median: float
    best: float

    @classmethod
    def of(cls, samples: Sequence[float], *, higher_is_better: bool) -> Figure:
        if not samples:
            raise ValueError("a figure needs at least one sample")
        return cls(statistics.median(samples), max(samples) if higher_is_better else min(samples))

    def scaled(self, factor: float) -> Figure:
        return Figure(self.median * factor, self.best * factor)


def paired_ratio(numerators: Sequence[float], denominators: Sequence[float], *, higher_is_better: bool) -> Figure:
    """The ratio of two figures measured in turns (sample i of each in the same stretch of time, so that a change
    in the machine's load hits both): the median of the per-turn ratios, and the ratio of the two best samples
    (``higher_is_better`` says which sample is best, as in :meth:`Figure.of`, for both)."""
    ratios = [n / d for n, d in zip(numerators, denominators, strict=True)]
    best_n = Figure.of(numerators, higher_is_better=higher_is_better).best
    best_d = Figure.of(denominators, higher_is_better=higher_is_better).best
    return Figure(statistics.median(ratios), best_n / best_d)


def product(a: Figure, b: Figure, factor: float = 1.0) -> Figure:
    """``a * b * factor`` of two figures measured one after the other in the same run: the product of the medians,
    and of the two best repeats (each the least disturbed), e.g. a rate times a time per call."""
    return Figure(a.median * b.median * factor, a.best * b.best * factor)


# --- pure: the flight figures from a log ------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class FlyingPart:
    """The part of a flight in which the app steps the simulator: vehicle and wall (log) seconds."""

    vehicle_s: float
    wall_s: float

    @property
    def realtime_factor(self) -> float:
        return self.vehicle_s / self.wall_s


def flying_part(records: Iterable[Record]) -> FlyingPart:
    """From the plan's first ``segment_start`` event to the last setpoint, on the vehicle clock and on the log's
    host clock.

    Left out: the process and simulator start, the wait for an armable vehicle and the pre-stream of idle setpoints
    (before), and the hand-over to AUTO.LAND (after): once the app stops answering, the lockstep simulator waits its
    grace (1 s) and runs on in real time, so the landing measures the simulator's clock, not the app."""
    start: EventRecord | None = None
    last: SetpointRecord | None = None
    for record in records:
        if isinstance(record, EventRecord) and record.kind == EventKind.SEGMENT_START and start is None:
            start = record
        elif isinstance(record, SetpointRecord) and start is not None:
            last = record
    if start is None or last is None or last.log_time_ns <= start.log_time_ns:
        raise ValueError("the log has no setpoints after a segment start: the plan never flew")
    return FlyingPart(last.t - start.t, (last.log_time_ns - start.log_time_ns) * 1e-9)


# --- pure: the result document and its table --------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class Row:
    """A figure of the table: its JSON key, what it is, its unit and how many decimals to print."""

    key: str
    label: str
    unit: str
    decimals: int


ROWS: tuple[Row, ...] = (
    Row("controller_step_us", "controller step (position mode + setpoint)", "µs", 2),
    Row("reference_step_us", "reference step (minimum-snap sample)", "µs", 2),
    Row("stub_physics_steps_per_s", "stub physics (Plant.advance, 1 kHz)", "steps/s", 0),
    Row("fast_flight_realtime_factor", "fast flight, lockstep (flying part)", "× real time", 2),
    Row("whole_flight_realtime_factor", "whole flight, start to exit (offboard fly)", "× real time", 2),
    Row("campaign_flight_realtime_factor", "campaign flight (worker, app loaded)", "× real time", 2),
    Row("peak_rss_mb", "peak RSS of the fast flight's app", "MiB", 1),
    Row("mcap_write_msgs_per_s", "MCAP write (Recorder, open to close)", "msgs/s", 0),
    Row("recorder_us_per_step", "Recorder per control step (open to close)", "µs", 1),
    Row("mcap_write_msgs_per_controller_step", "MCAP write per controller step", "msgs", 2),
    Row("replay_msgs_per_s", "replay (open_log typed records)", "records/s", 0),
    Row("rotorpy_se3_update_us", "RotorPy SE3Control.update", "µs", 1),
    Row("rotorpy_sim_realtime_factor", "RotorPy simulator (250 Hz)", "× real time", 2),
    Row("controller_speedup_vs_rotorpy", "controller speed-up vs RotorPy", "×", 1),
    Row("fast_flight_speedup_vs_rotorpy", "fast flight speed-up vs RotorPy sim", "×", 1),
    Row("whole_flight_speedup_vs_rotorpy", "whole flight speed-up vs RotorPy sim", "×", 1),
    Row("campaign_flight_speedup_vs_rotorpy", "campaign flight speed-up vs RotorPy sim", "×", 1),
)
LATENCY_KEYS = ("p50", "p99", "max")


@dataclass(frozen=True, slots=True)
class Target:
    """The issue's goal for a figure (reported, never asserted): ``figure <= bound`` or ``figure >= bound``."""

    key: str
    bound: float
    at_most: bool

    def met(self, value: float | None) -> bool | None:
        if value is None:
            return None
        return value <= self.bound if self.at_most else value >= self.bound

    def text(self) -> str:
        return f"{'≤' if self.at_most else '≥'} {self.bound:,.6g}"


TARGETS: tuple[Target, ...] = (
    Target("controller_step_us", 20.0, at_most=True),
    Target("controller_speedup_vs_rotorpy", 25.0, at_most=False),
    Target("stub_physics_steps_per_s", 20_000.0, at_most=False),
    Target("fast_flight_realtime_factor", 10.0, at_most=False),
    Target("loop_latency_ms.p99", 2.0, at_most=True),
    Target("mcap_write_msgs_per_s", 150_000.0, at_most=False),
    Target("recorder_us_per_step", 40.0, at_most=True),
    Target("mcap_write_msgs_per_controller_step", 1.7, at_most=False),
    Target("replay_msgs_per_s", 150_000.0, at_most=False),
    Target("whole_flight_realtime_factor", 10.0, at_most=False),
    Target("campaign_flight_realtime_factor", 25.0, at_most=False),
    Target("whole_flight_speedup_vs_rotorpy", 6.0, at_most=False),
    Target("campaign_flight_speedup_vs_rotorpy", 15.0, at_most=False),
)


def result_document(
    figures: Mapping[str, Figure | None],
    loop_latency_ms: Mapping[str, float],
    run: Mapping[str, Any],
    machine: Mapping[str, Any],
) -> dict[str, Any]:
    """The ``--json`` document: every key of :data:`ROWS` (the median; None where not measured), ``loop_latency_ms``
    {p50, p99, max}, ``best`` (the best repeat of each figure), ``targets`` (bound and whether it was met), ``run``
    (settings and details) and ``machine``."""
    doc: dict[str, Any] = {}
    for row in ROWS:
        figure = figures.get(row.key)
        doc[row.key] = None if figure is None else figure.median
    doc["loop_latency_ms"] = {k: loop_latency_ms[k] for k in LATENCY_KEYS}
    doc["best"] = {row.key: (None if (f := figures.get(row.key)) is None else f.best) for row in ROWS}
    doc["targets"] = {
        t.key: {"bound": t.bound, "at_most": t.at_most, "met": t.met(_lookup(doc, t.key))} for t in TARGETS
    }
    doc["run"] = dict(run)
    doc["machine"] = dict(machine)
    return doc


def _lookup(doc: Mapping[str, Any], dotted: str) -> float | None:
    value: Any = doc
    for part in dotted.split("."):
        value = value[part]
    return value


def format_table(doc: Mapping[str, Any]) -> str:
    """The document as a table for a terminal: median, best, target and whether it was met."""
    targets = {t.key: t for t in TARGETS}
    lines = [f"{'figure':<44}{'median':>14}{'best':>14}  {'unit':<12}{'target':<12}"]
    lines.append("-" * len(lines[0]))
    for row in ROWS:
        median, best = doc[row.key], doc["best"][row.key]
        if median is None:
            continue
        target = targets.get(row.key)
        lines.append(_line(row.label, _num(median, row.decimals), _num(best, row.decimals), row.unit, target, median))
    lat = doc["loop_latency_ms"]
    for k in LATENCY_KEYS:
        target = targets.get(f"loop_latency_ms.{k}")
        lines.append(_line(f"loop latency {k}, 250 Hz in real time", _num(lat[k], 3), "", "ms", target, lat[k]))
    if doc["rotorpy_se3_update_us"] is None:
        lines.append(f"RotorPy comparison: RotorPy is not installed; to enable it: {ENABLE_ROTORPY}")
    run, machine = doc["run"], doc["machine"]
    kind = "quick" if run["quick"] else "full"
    lines.append(
        f"{kind} run in {run['wall_time_s']:.0f} s: fast flight {run['fast_flight_plan']} x{run['fast_flights']},"
        f" latency flight {run['latency_flight_s']:.1f} s in real time;"
        f" {machine['nproc']} cores, {machine['cpu']}, Python {machine['python']},"
        f" load {machine['loadavg_start'][0]:.2f} -> {machine['loadavg_end'][0]:.2f}"
    )
    return "\n".join(lines)


def _num(value: float, decimals: int) -> str:
    return f"{value:,.{decimals}f}"


def _line(label: str, median: str, best: str, unit: str, target: Target | None, value: float) -> str:
    verdict = "" if target is None else f"{target.text():<12}{'met' if target.met(value) else 'MISSED'}"
    return f"{label:<44}{median:>14}{best:>14}  {unit:<12}{verdict}".rstrip()


def cpu_model(cpuinfo: str) -> str:
    """The first ``model name`` of /proc/cpuinfo text ("unknown" without one)."""
    for line in cpuinfo.splitlines():
        key, _, value = line.partition(":")
        if key.strip() == "model name":
            return value.strip()
    return "unknown"


def cpu_pressure_some_avg60(pressure: str) -> float | None:
    """PSI's ``some avg60`` (% of time some task waited for a CPU) from /proc/pressure/cpu text."""
    for line in pressure.splitlines():
        fields = line.split()
        if fields and fields[0] == "some":
            for field in fields[1:]:
                name, _, value = field.partition("=")
                if name == "avg60":
                    return float(value)
    return None
