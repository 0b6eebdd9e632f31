"""A campaign file (docs/campaigns.md) as data, and the flights it names.

Pure: :func:`parse_campaign` turns the TOML text into a frozen :class:`Campaign` (every problem one
:class:`CampaignError` line naming the file, the field and the value), and :func:`expand` turns that into the
ordered list of flights, each with a stable id and its parameters. The same campaign always expands to the same
list, so a journal of finished flights can be matched against it after a restart.
"""

from __future__ import annotations

import itertools
import math
import random
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Literal

from offboard.errors import OffboardError

Value = str | int | float


class CampaignError(OffboardError):
    """A campaign file that cannot be used (exit 2): one line naming the file, the field and the value."""


@dataclass(frozen=True, slots=True)
class AxisKind:
    """What an axis may take: ``kind`` "choice" (one of ``choices``), "float" or "int" (within [low, high]); its
    unit and meaning for the docs and messages."""

    kind: Literal["choice", "float", "int"]
    unit: str
    meaning: str
    low: float = -math.inf
    high: float = math.inf
    low_open: bool = False
    choices: tuple[str, ...] = ()


_SCALE = "factor on the simulated vehicle's"
AXES: dict[str, AxisKind] = {
    "output": AxisKind("choice", "", "setpoints sent to PX4", choices=("attitude", "rates")),
    "mass_scale": AxisKind("float", "", f"{_SCALE} mass (the plan keeps its own)", 0.0, low_open=True),
    "inertia_scale": AxisKind("float", "", f"{_SCALE} inertia", 0.0, low_open=True),
    "hover_thrust_scale": AxisKind(
        "float", "", f"{_SCALE} hover thrust: its rotors' thrust and torque divided by it", 0.0, low_open=True
    ),
    "drag_scale": AxisKind("float", "", f"{_SCALE} linear drag", 0.0),
    "rotor_time_constant_scale": AxisKind("float", "", f"{_SCALE} rotor time constant", 0.0, low_open=True),
    "wind_speed": AxisKind("float", "m/s", "constant wind, horizontal", 0.0),
    "wind_direction": AxisKind("float", "deg", "where the wind blows from, clockwise from north"),
    "gust_std": AxisKind("float", "m/s", "gust standard deviation per axis", 0.0),
    "gust_time_constant": AxisKind("float", "s", "gust correlation time", 0.0, low_open=True),
    "loss": AxisKind("float", "", "probability a datagram is lost, both directions", 0.0, 1.0),
    "latency": AxisKind("float", "ms", "one-way delay, both directions, simulated time", 0.0),
    "jitter": AxisKind("float", "ms", "extra one-way delay, both directions, uniform in [0, jitter)", 0.0),
    "k_x": AxisKind("float", "N/m", "position gain, all three axes", 0.0, low_open=True),
    "k_v": AxisKind("float", "N s/m", "velocity gain, all three axes", 0.0, low_open=True),
    "k_R": AxisKind("float", "N m", "attitude gain, all three axes", 0.0, low_open=True),
    "k_Omega": AxisKind("float", "N m s", "angular-rate gain, all three axes", 0.0, low_open=True),
    "k_i": AxisKind("float", "N/m", "integral gain, all three axes (0: off)", 0.0),
    "c_i": AxisKind("float", "1/s", "weight of the position error in the integral", 0.0),
    "i_max": AxisKind("float", "N", "largest integral force per axis", 0.0),
    "seed": AxisKind("int", "", "the simulator's random seed (noise, gusts, link faults)", 0),
}
GAIN_AXES = ("k_x", "k_v", "k_R", "k_Omega", "k_i", "c_i", "i_max")
"""The axes that are ``[controller]`` keys of a plan, spelled as there."""

_TOP_KEYS = ("name", "description", "plans", "vehicle", "sample", "count", "seed", "axes", "report")
_REPORT_KEYS = ("heatmap",)
_RANGE_KEYS = ("min", "max", "steps")


@dataclass(frozen=True, slots=True)
class Axis:
    """One axis: ``values`` listed, or the range [``low``, ``high``] (``steps`` evenly spaced points, both ends
    included; a random sample without ``steps`` draws uniformly from the range)."""

    name: str
    values: tuple[Value, ...] = ()
    low: float = 0.0
    high: float = 0.0
    steps: int | None = None

    def points(self) -> tuple[Value, ...]:
        """The values a grid takes (a listed axis or a range with steps)."""
        if self.values:
            return self.values
        assert self.steps is not None  # parse_campaign refuses a grid over a range without steps
        if self.steps == 1:
            return (self.low,)
        span = self.high - self.low
        # Rounded so that 0.1 steps read 0.3, not 0.30000000000000004, in every table.
        return tuple(round(self.low + span * i / (self.steps - 1), 12) for i in range(self.steps))

    def draw(self, rng: random.Random) -> Value:
        """One random value: a listed value, a point of a stepped range, or uniform in the range (6 decimals)."""
        if self.values or self.steps is not None:
            return rng.choice(self.points())
        if AXES[self.name].kind == "int":
            return rng.randint(int(self.low), int(self.high))
        return round(rng.uniform(self.low, self.high), 6)


@dataclass(frozen=True, slots=True)
class Campaign:
    """A validated campaign. ``plans`` and ``vehicle`` are paths as written (relative to the campaign file's
    folder); ``seed`` seeds the random sample and is every flight's simulator seed unless ``seed`` is an axis."""

    name: str
    source: str
    plans: tuple[str, ...]
    axes: tuple[Axis, ...]
    sample: Literal["grid", "random"] = "grid"
    count: int = 0
    seed: int = 0
    vehicle: str | None = None
    description: str = ""
    heatmap: tuple[str, str] | None = None

    @property
    def parameters(self) -> tuple[str, ...]:
        """Every flight's parameter names, in column order: plan, the axes, seed."""
        names = ("plan", *(a.name for a in self.axes))
        return names if "seed" in names else (*names, "seed")

    @property
    def size(self) -> int:
        if self.sample == "random":
            return self.count
        return len(self.plans) * math.prod(len(a.points()) for a in self.axes)


@dataclass(frozen=True, slots=True)
class FlightSpec:
    """One flight of a campaign: its ``id`` (zero-padded index, so ids sort as the list does) and parameters."""

    id: str
    params: Mapping[str, Value]


def parse_campaign(text: str, source: str) -> Campaign:
    """Parse and validate a campaign file's text; ``source`` (its path) starts every error message."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise CampaignError(f"{source}: TOML syntax error: {exc}") from None
    fail = _Fail(source)
    fail.unknown("", data, _TOP_KEYS)
    name = data.get("name", source.rsplit("/", 1)[-1].removesuffix(".toml"))
    if not isinstance(name, str) or not name.strip() or "/" in name:
        fail("name", name, "must be a non-empty string without '/'")
    description = data.get("description", "")
    if not isinstance(description, str):
        fail("description", description, "must be a string")
    plans = data.get("plans")
    if not isinstance(plans, list) or not plans or not all(isinstance(p, str) and p for p in plans):
        fail("plans", plans, "must be a non-empty array of plan file paths")
    if len(set(plans)) != len(plans):
        fail("plans", plans, "names a plan twice")
    vehicle = data.get("vehicle")
    if vehicle is not None and (not isinstance(vehicle, str) or not vehicle):
        fail("vehicle", vehicle, "must be a simulator vehicle file path")
    sample = data.get("sample", "grid")
    if sample not in ("grid", "random"):
        fail("sample", sample, "must be 'grid' or 'random'")
    seed = data.get("seed", 0)
    if not _is_int(seed) or seed < 0:
        fail("seed", seed, "must be a non-negative integer")
    count = data.get("count")
    if sample == "random":
        if not _is_int(count) or count < 1:
            fail("count", count, "must be a positive integer (the size of the random sample)")
    elif count is not None:
        fail("count", count, "applies to sample = 'random' only (a grid's size is the product of its axes)")
    raw_axes = data.get("axes", {})
    if not isinstance(raw_axes, dict):
        fail("axes", raw_axes, "must be a table")
    fail.unknown("axes.", raw_axes, tuple(AXES))
    axes = tuple(_axis(fail, name, value, sample) for name, value in raw_axes.items())
    campaign = Campaign(
        name=name,
        source=source,
        plans=tuple(plans),
        axes=axes,
        sample=sample,
        count=count or 0,
        seed=seed,
        vehicle=vehicle,
        description=description,
        heatmap=_heatmap(fail, data.get("report", {}), axes),
    )
    if campaign.size == 0:
        fail("axes", raw_axes, "make an empty grid")
    return campaign


def expand(campaign: Campaign) -> list[FlightSpec]:
    """Every flight of ``campaign``, in order: a grid varies the last axis fastest (plans outermost); a random
    sample draws each flight's axes in file order from one generator seeded with the campaign's ``seed``."""
    plan_axis = Axis("plan", values=campaign.plans)
    axes = (plan_axis, *campaign.axes)
    if campaign.sample == "grid":
        combos = list(itertools.product(*(a.points() for a in axes)))
    else:
        rng = random.Random(campaign.seed)
        combos = [tuple(a.draw(rng) for a in axes) for _ in range(campaign.count)]
    width = max(4, len(str(len(combos) - 1)))
    flights = []
    for i, combo in enumerate(combos):
        params: dict[str, Value] = dict(zip((a.name for a in axes), combo, strict=True))
        params.setdefault("seed", campaign.seed)
        flights.append(FlightSpec(f"{i:0{width}d}", params))
    return flights


class _Fail:
    """Raises the one-line errors of one campaign file."""

    def __init__(self, source: str) -> None:
        self.source = source

    def __call__(self, field: str, value: Any, problem: str) -> Any:
        raise CampaignError(f"{self.source}: {field} = {_show(value)}: {problem}")

    def unknown(self, prefix: str, table: dict[str, Any], allowed: tuple[str, ...]) -> None:
        for key in table:
            if key not in allowed:
                raise CampaignError(
                    f"{self.source}: unknown key '{prefix}{key}' (expected one of: {', '.join(allowed)})"
                )


def _axis(fail: _Fail, name: str, raw: Any, sample: str) -> Axis:
    field = f"axes.{name}"
    kind = AXES[name]
    if isinstance(raw, list):
        if not raw:
            fail(field, raw, "must list at least one value")
        values = tuple(_value(fail, field, kind, v) for v in raw)
        if len(set(values)) != len(values):
            fail(field, raw, "lists a value twice")
        return Axis(name, values=values)
    if not isinstance(raw, dict):
        fail(field, raw, "must be an array of values or a range table {min, max, steps}")
    if kind.kind == "choice":
        fail(field, raw, f"takes an array of {', '.join(map(repr, kind.choices))}, not a range")
    fail.unknown(f"{field}.", raw, _RANGE_KEYS)
    for key in ("min", "max"):
        if key not in raw:
            fail(field, raw, f"a range needs '{key}'")
    low, high = (_value(fail, f"{field}.{key}", kind, raw[key]) for key in ("min", "max"))
    if not low < high:
        fail(field, raw, "needs min < max")
    steps = raw.get("steps")
    if steps is not None and (not _is_int(steps) or steps < 2):
        fail(f"{field}.steps", steps, "must be an integer, at least 2")
    if steps is None and sample == "grid":
        fail(field, raw, "a grid over a range needs 'steps' (or list the values)")
    if steps is not None and kind.kind == "int":
        fail(field, raw, "an integer range takes no 'steps' (list the values instead)")
    return Axis(name, low=float(low), high=float(high), steps=steps)


def _value(fail: _Fail, field: str, kind: AxisKind, value: Any) -> Value:
    if kind.kind == "choice":
        if value not in kind.choices:
            fail(field, value, f"must be one of {', '.join(map(repr, kind.choices))}")
        return value
    if kind.kind == "int":
        if not _is_int(value):
            fail(field, value, "must be an integer")
    elif isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        fail(field, value, "must be a finite number")
    unit = f" {kind.unit}" if kind.unit else ""
    if value < kind.low or (kind.low_open and value == kind.low):
        fail(field, value, f"must be {'above' if kind.low_open else 'at least'} {kind.low:g}{unit}")
    if value > kind.high:
        fail(field, value, f"must be at most {kind.high:g}{unit}")
    return value if kind.kind == "int" else float(value)


def _heatmap(fail: _Fail, report: Any, axes: tuple[Axis, ...]) -> tuple[str, str] | None:
    """The two axes of the report's heat map: ``[report] heatmap``, else the first two axes with several values."""
    if not isinstance(report, dict):
        fail("report", report, "must be a table")
    fail.unknown("report.", report, _REPORT_KEYS)
    varied = [a.name for a in axes if len(a.values) != 1]
    if "heatmap" not in report:
        return (varied[0], varied[1]) if len(varied) >= 2 else None
    pair = report["heatmap"]
    if not (isinstance(pair, list) and len(pair) == 2 and pair[0] != pair[1] and all(p in varied for p in pair)):
        fail("report.heatmap", pair, f"must name two different varied axes of [axes] ({', '.join(varied)})")
    return (pair[0], pair[1])


def _is_int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _show(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


__all__ = [
    "AXES",
    "GAIN_AXES",
    "Axis",
    "AxisKind",
    "Campaign",
    "CampaignError",
    "FlightSpec",
    "expand",
    "parse_campaign",
]
