"""Flight plans written in TOML (docs/plans.md): text in, a validated :class:`~offboard.plan.model.Plan` out.

Every problem becomes one :class:`~offboard.plan.errors.PlanError` line naming the file, where in it and what is
wrong: a TOML syntax error with its line and column, an unknown key or mode (with the closest valid spelling), a
missing field, a value of the wrong type, a negative or non-finite number, or a switching condition that can never
hold. Users write degrees and degrees per second; the model holds radians.
"""

from __future__ import annotations

import difflib
import math
import re
import tomllib
from collections.abc import Iterable
from typing import Any, NoReturn

from offboard.control.lee import Gains
from offboard.control.thrust import ThrustModel
from offboard.geometry import Vec3
from offboard.plan.errors import PlanError
from offboard.plan.model import (
    OPEN_REFERENCES,
    SEGMENT_MODES,
    AttitudeHoldRef,
    BoxFence,
    CircleRef,
    ControllerSettings,
    CylinderFence,
    FigureEightRef,
    FlipRef,
    Geofence,
    Heading,
    HelixRef,
    HoverRef,
    IntegralSettings,
    LandRef,
    Limits,
    LineRef,
    LissajousRef,
    Plan,
    Reached,
    Reference,
    Segment,
    TakeoffRef,
    Until,
    VehicleSettings,
    VelocityRef,
    WaypointsRef,
    default_gains,
    default_integral,
    segment_label,
)

_MISSING: Any = object()
_SYNTAX = re.compile(r"^(?P<msg>.*) \(at (?:line (?P<line>\d+), column (?P<col>\d+)|end of document)\)$")

# Tolerances of a `reached = {}` that names none.
DEFAULT_POSITION_TOLERANCE = 0.2
DEFAULT_VELOCITY_TOLERANCE = 0.3
DEFAULT_ATTITUDE_TOLERANCE = math.radians(10.0)

_COMMON_KEYS = ("name", "mode", "until", "output", "on_timeout")
_MODE_KEYS: dict[str, tuple[str, ...]] = {
    "takeoff": ("altitude", "speed", "accel", "heading", "join"),
    "hover": ("at", "speed", "accel", "heading", "join"),
    "position": ("trajectory", "join"),
    "velocity": ("velocity", "ramp", "amplitude", "rate", "phase", "heading", "join"),
    "attitude": ("attitude", "thrust"),
    "land": ("method", "speed", "accel", "join"),
}
_TRAJECTORY_KEYS: dict[str, tuple[str, ...]] = {
    "line": ("to", "speed", "accel", "duration", "heading"),
    "waypoints": ("points", "speed", "accel", "heading"),
    "circle": ("radius", "rate", "speed", "center", "phase", "heading"),
    "helix": ("velocity", "cos_axis", "sin_axis", "rate", "center", "phase", "heading"),
    "figure8": ("length", "width", "period", "center", "heading"),
    "lissajous": ("amplitude", "rate", "phase", "center", "heading"),
}
_ATTITUDE_KEYS: dict[str, tuple[str, ...]] = {
    "flip": ("axis", "angle", "duration", "shape"),
    "hold": ("roll", "pitch", "yaw"),
}
_FLIP_AXES: dict[str, Vec3] = {"roll": (1.0, 0.0, 0.0), "pitch": (0.0, 1.0, 0.0), "yaw": (0.0, 0.0, 1.0)}


_TYPE_NAMES = {bool: "a boolean", str: "a string", list: "an array", dict: "a table"}


def _type_name(value: object) -> str:
    return _TYPE_NAMES.get(type(value), type(value).__name__)


def _suggest(word: str, options: Iterable[str]) -> str:
    options = list(options)
    close = difflib.get_close_matches(word, options, n=1, cutoff=0.6)
    if close:
        return f" (did you mean '{close[0]}'?)"
    return f" (expected one of: {', '.join(options)})"


class _Fields:
    """One TOML table being read: typed getters that raise PlanError naming the file, the table and the key, and a
    check that every key in the table is one the reader knows."""

    def __init__(self, source: str, where: str, data: dict[str, Any], allowed: Iterable[str], prefix: str = "") -> None:
        self.source, self.where, self.data, self.prefix = source, where, data, prefix
        allowed = tuple(allowed)
        for key in data:
            if key not in allowed:
                self.fail(f"unknown key '{prefix}{key}'{_suggest(key, allowed)}")

    def fail(self, message: str) -> NoReturn:
        where = f"{self.where}: " if self.where else ""
        raise PlanError(f"{self.source}: {where}{message}")

    def has(self, key: str) -> bool:
        return key in self.data

    def raw(self, key: str, default: Any = _MISSING) -> Any:
        return self._get(key, default)[1]

    def _get(self, key: str, default: Any) -> tuple[bool, Any]:
        """``(present, value)``; a missing key without a default is an error."""
        if key in self.data:
            return True, self.data[key]
        if default is _MISSING:
            self.fail(f"missing field '{self.prefix}{key}'")
        return False, default

    def _number_value(self, key: str, value: Any) -> float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            self.fail(f"{self.prefix}{key} must be a number, got {_type_name(value)} {value!r}")
        if not math.isfinite(value):
            self.fail(f"{self.prefix}{key} must be finite, got {value!r}")
        return float(value)

    def number(
        self,
        key: str,
        default: Any = _MISSING,
        *,
        positive: bool = False,
        nonneg: bool = False,
        below: float | None = None,
        unit: str = "",
    ) -> Any:
        present, value = self._get(key, default)
        if not present:
            return value
        x = self._number_value(key, value)
        if positive and not x > 0.0:
            self.fail(f"{self.prefix}{key} must be positive, got {value!r}")
        if nonneg and x < 0.0:
            self.fail(f"{self.prefix}{key} must not be negative, got {value!r}")
        if below is not None and not x < below:
            self.fail(f"{self.prefix}{key} must be below {below:g}{unit}, got {value!r}")
        return x

    def vector(self, key: str, n: int, default: Any = _MISSING, *, positive: bool = False, nonneg: bool = False) -> Any:
        present, value = self._get(key, default)
        if not present:
            return value
        if not isinstance(value, list) or len(value) != n:
            self.fail(f"{self.prefix}{key} must be an array of {n} numbers, got {_type_name(value)} {value!r}")
        out = tuple(self._number_value(key, v) for v in value)
        if positive and not all(v > 0.0 for v in out):
            self.fail(f"{self.prefix}{key} must be positive, got {value!r}")
        if nonneg and not all(v >= 0.0 for v in out):
            self.fail(f"{self.prefix}{key} must not be negative, got {value!r}")
        return out

    def vec3_or_scalar(self, key: str, default: Any = _MISSING, *, positive: bool = False, nonneg: bool = False) -> Any:
        present, value = self._get(key, default)
        if not present:
            return value
        if isinstance(value, list):
            return self.vector(key, 3, positive=positive, nonneg=nonneg)
        x = self.number(key, positive=positive, nonneg=nonneg)
        return (x, x, x)

    def string(self, key: str, choices: tuple[str, ...], default: Any = _MISSING) -> Any:
        present, value = self._get(key, default)
        if not present:
            return value
        if not isinstance(value, str):
            self.fail(f"{self.prefix}{key} must be a string, got {_type_name(value)} {value!r}")
        if value not in choices:
            self.fail(f"unknown {self.prefix}{key} '{value}'{_suggest(value, choices)}")
        return value

    def boolean(self, key: str, default: bool) -> bool:
        value = self.raw(key, default)
        if not isinstance(value, bool):
            self.fail(f"{self.prefix}{key} must be true or false, got {_type_name(value)} {value!r}")
        return value

    def table(self, key: str, default: Any = _MISSING) -> Any:
        present, value = self._get(key, default)
        if not present:
            return value
        if not isinstance(value, dict):
            self.fail(f"{self.prefix}{key} must be a table, got {_type_name(value)} {value!r}")
        return value

    def points(self, key: str) -> tuple[Vec3, ...]:
        value = self.raw(key)
        if not isinstance(value, list) or not value:
            self.fail(f"{self.prefix}{key} must be a non-empty array of [north, east, down] points, got {value!r}")
        return tuple(
            _Fields(self.source, self.where, {f"{key}[{i}]": p}, (f"{key}[{i}]",), self.prefix).vector(f"{key}[{i}]", 3)
            for i, p in enumerate(value)
        )

    def sub(self, key: str, data: dict[str, Any], allowed: Iterable[str]) -> _Fields:
        return _Fields(self.source, self.where, data, allowed, f"{self.prefix}{key}.")


def parse_toml(text: str, source: str) -> Plan:
    """Parse and validate a TOML flight plan; ``source`` (usually the file path) starts every error message."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        m = _SYNTAX.match(str(exc))
        if m is None:
            raise PlanError(f"{source}: TOML syntax error: {exc}") from None
        where = f"line {m['line']}, column {m['col']}" if m["line"] else "the end of the file"
        raise PlanError(f"{source}: TOML syntax error at {where}: {m['msg']}") from None
    return _plan(source, data)


def _plan(source: str, data: dict[str, Any]) -> Plan:
    top = _Fields(source, "", data, ("name", "description", "frame", "vehicle", "controller", "limits", "segment"))
    name = top.raw("name")
    if not isinstance(name, str) or not name.strip():
        top.fail(f"name must be a non-empty string, got {_type_name(name)} {name!r}")
    description = top.raw("description", "")
    if not isinstance(description, str):
        top.fail(f"description must be a string, got {_type_name(description)} {description!r}")
    frame = top.string("frame", ("relative", "local"), "relative")
    vehicle = _vehicle(_Fields(source, "[vehicle]", top.table("vehicle", {}), _VEHICLE_KEYS))
    controller = _controller(_Fields(source, "[controller]", top.table("controller", {}), _CONTROLLER_KEYS), vehicle)
    limits = _limits(_Fields(source, "[limits]", top.table("limits", {}), _LIMITS_KEYS))
    raw_segments = top.raw("segment")
    if isinstance(raw_segments, dict):
        top.fail("segment must be an array of tables: write [[segment]] for each segment")
    if not isinstance(raw_segments, list) or not raw_segments:
        top.fail("segment must be a non-empty array of tables ([[segment]])")
    segments = tuple(_segment(source, i, s, vehicle) for i, s in enumerate(raw_segments))
    for i, s in enumerate(segments[:-1]):
        if isinstance(s.reference, LandRef) and s.reference.method == "auto":
            raise PlanError(
                f"{source}: {segment_label(i + 1, segments[i + 1])}: comes after {segment_label(i, s)}, "
                "a land with method 'auto' (PX4 lands and the plan ends there), so it never flies"
            )
    return Plan(
        name=name,
        source=source,
        segments=segments,
        frame=frame,
        vehicle=vehicle,
        controller=controller,
        limits=limits,
        description=description,
    )


_VEHICLE_KEYS = (
    "mass",
    "inertia",
    "hover_thrust",
    "max_thrust",
    "thr_mdl_fac",
    "torque_arm",
    "yaw_torque_arm",
    "reversible_thrust",
    "drag",
    "estimate_hover_thrust",
)


def _vehicle(f: _Fields) -> VehicleSettings:
    d = VehicleSettings()
    mass = f.number("mass", d.mass, positive=True)
    curve = f.number("thr_mdl_fac", d.thrust.curve, nonneg=True)
    if curve > 1.0:
        f.fail(f"thr_mdl_fac must be between 0 and 1, got {f.raw('thr_mdl_fac')!r}")
    if f.has("hover_thrust") and f.has("max_thrust"):
        f.fail("give hover_thrust or max_thrust, not both (each fixes the other through the mass)")
    if f.has("max_thrust"):
        thrust = ThrustModel(f.number("max_thrust", positive=True), curve)
    else:
        hover = f.number("hover_thrust", d.hover_thrust, positive=True, below=1.0)
        thrust = ThrustModel.from_hover(mass, hover, d.g, curve)
    if thrust.max_thrust <= mass * d.g:
        f.fail(f"the maximum thrust {thrust.max_thrust:.1f} N does not lift the {mass:g} kg vehicle")
    return VehicleSettings(
        mass=mass,
        inertia=f.vector("inertia", 3, d.inertia, positive=True),
        thrust=thrust,
        torque_arm=f.number("torque_arm", d.torque_arm, positive=True),
        yaw_torque_arm=f.number("yaw_torque_arm", d.yaw_torque_arm, positive=True),
        reversible_thrust=f.boolean("reversible_thrust", d.reversible_thrust),
        drag=f.number("drag", d.drag, nonneg=True),
        estimate_hover_thrust=f.boolean("estimate_hover_thrust", not (f.has("hover_thrust") or f.has("max_thrust"))),
    )


_CONTROLLER_KEYS = ("output", "k_x", "k_v", "k_R", "k_Omega", "k_i", "c_i", "i_max")


def _controller(f: _Fields, vehicle: VehicleSettings) -> ControllerSettings:
    d = default_gains(vehicle.mass, vehicle.inertia)
    gains = Gains(
        f.vec3_or_scalar("k_x", d.k_x, positive=True),
        f.vec3_or_scalar("k_v", d.k_v, positive=True),
        f.vec3_or_scalar("k_R", d.k_R, positive=True),
        f.vec3_or_scalar("k_Omega", d.k_Omega, positive=True),
    )
    di = default_integral(vehicle.mass, vehicle.g)
    k_i = f.vec3_or_scalar("k_i", di.k_i, nonneg=True)
    integral = IntegralSettings(
        k_i, f.number("c_i", di.c1, nonneg=True), f.vec3_or_scalar("i_max", di.max_force, nonneg=True)
    )
    return ControllerSettings(
        gains=gains,
        output=f.string("output", ("attitude", "rates"), "attitude"),
        integral=integral if any(k > 0.0 for k in k_i) else None,
    )


_LIMITS_KEYS = (
    "max_speed",
    "max_accel",
    "max_tilt",
    "max_rate",
    "attitude_output_max_rate",
    "thrust_margin",
    "max_altitude",
    "min_altitude",
    "geofence",
)


def _limits(f: _Fields) -> Limits:
    d = Limits()
    tilt = f.number("max_tilt", math.degrees(d.max_tilt), positive=True, below=180.0, unit="°")
    rate = f.vec3_or_scalar("max_rate", tuple(map(math.degrees, d.max_rate)), positive=True)
    px4_rate = f.vec3_or_scalar(
        "attitude_output_max_rate", tuple(map(math.degrees, d.attitude_output_max_rate)), positive=True
    )
    limits = Limits(
        max_speed=f.number("max_speed", d.max_speed, positive=True),
        max_accel=f.number("max_accel", d.max_accel, positive=True),
        max_tilt=math.radians(tilt),
        max_rate=tuple(map(math.radians, rate)),  # type: ignore[arg-type]
        attitude_output_max_rate=tuple(map(math.radians, px4_rate)),  # type: ignore[arg-type]
        thrust_margin=f.number("thrust_margin", d.thrust_margin, nonneg=True, below=1.0),
        max_altitude=f.number("max_altitude", d.max_altitude, positive=True),
        min_altitude=f.number("min_altitude", d.min_altitude, nonneg=True),
        geofence=_geofence(f),
    )
    if limits.min_altitude >= limits.max_altitude:
        f.fail(f"min_altitude {limits.min_altitude:g} m must be below max_altitude {limits.max_altitude:g} m")
    return limits


def _geofence(f: _Fields) -> Geofence | None:
    table = f.table("geofence", None)
    if table is None:
        return None
    g = f.sub("geofence", table, ("radius", "center", "north", "east"))
    if g.has("radius"):
        if g.has("north") or g.has("east"):
            g.fail("geofence is either a cylinder (radius, center) or a box (north, east), not both")
        return CylinderFence(g.number("radius", positive=True), g.vector("center", 2, (0.0, 0.0)))
    if not (g.has("north") or g.has("east")):
        g.fail("geofence needs radius (a cylinder) or north and east (a box)")
    north, east = g.vector("north", 2), g.vector("east", 2)
    for key, (lo, hi) in (("north", north), ("east", east)):
        if not lo < hi:
            g.fail(f"geofence.{key} must be [min, max] with min < max, got {[lo, hi]!r}")
    return BoxFence(north, east)


def _segment(source: str, index: int, data: Any, vehicle: VehicleSettings) -> Segment:
    if not isinstance(data, dict):
        raise PlanError(f"{source}: {segment_label(index)}: must be a table, got {_type_name(data)} {data!r}")
    name = data.get("name", data.get("mode") if isinstance(data.get("mode"), str) else None)
    if "name" in data and (not isinstance(name, str) or not name):
        raise PlanError(f"{source}: {segment_label(index)}: name must be a non-empty string, got {name!r}")
    where = segment_label(index, name=name)

    def choice(key: str, choices: Iterable[str]) -> str:
        # Read one key alone first: the keys allowed in the rest of the table depend on it.
        return _Fields(source, where, {k: v for k, v in data.items() if k == key}, (key,)).string(key, tuple(choices))

    mode = choice("mode", SEGMENT_MODES)
    keys = _COMMON_KEYS + _MODE_KEYS[mode]
    if mode == "position":
        keys += _TRAJECTORY_KEYS[choice("trajectory", _TRAJECTORY_KEYS)]
    elif mode == "attitude":
        keys += _ATTITUDE_KEYS[choice("attitude", _ATTITUDE_KEYS)]
    f = _Fields(source, where, data, keys)
    reference = _REFERENCE_READERS[mode](f)
    land_auto = isinstance(reference, LandRef) and reference.method == "auto"
    if land_auto:
        for key in ("until", "join"):
            if f.has(key):
                f.fail(f"{key} does not apply to land with method 'auto' (PX4 lands on its own)")
    thrust = None
    if mode == "attitude":
        thrust = _thrust(f, vehicle)
    until = _until(f, mode, reference)
    return Segment(
        name=name,
        mode=mode,
        reference=reference,
        until=until,
        output=f.string("output", ("attitude", "rates"), None),
        thrust=thrust,
        join=f.number("join", None, positive=True),
        on_timeout=f.string("on_timeout", ("next", "abort"), "next"),
    )


def _heading(f: _Fields) -> Heading:
    value = f.raw("heading", None)
    if value is None:
        return Heading()
    if isinstance(value, str):
        kind = f.string("heading", ("hold", "velocity"))
        return Heading(kind)
    if isinstance(value, dict):
        h = f.sub("heading", value, ("rate", "start"))
        start = h.number("start", None)
        return Heading("rate", None if start is None else math.radians(start), math.radians(h.number("rate")))
    return Heading("fixed", math.radians(f.number("heading")))


def _point(f: _Fields, key: str, default: Any = _MISSING) -> Any:
    return f.vector(key, 3, default)


def _takeoff(f: _Fields) -> TakeoffRef:
    d = TakeoffRef(altitude=1.0)
    return TakeoffRef(
        altitude=f.number("altitude", positive=True),
        speed=f.number("speed", d.speed, positive=True),
        accel=f.number("accel", d.accel, positive=True),
        heading=_heading(f),
    )


def _hover(f: _Fields) -> HoverRef:
    return HoverRef(
        at=_point(f, "at", None),
        speed=f.number("speed", None, positive=True),
        accel=f.number("accel", None, positive=True),
        heading=_heading(f),
    )


def _position(f: _Fields) -> Reference:
    kind = f.raw("trajectory")
    heading = _heading(f)
    if kind == "line":
        return LineRef(
            to=_point(f, "to"),
            speed=f.number("speed", None, positive=True),
            accel=f.number("accel", None, positive=True),
            duration=f.number("duration", None, positive=True),
            heading=heading,
        )
    if kind == "waypoints":
        return WaypointsRef(
            points=f.points("points"),
            speed=f.number("speed", None, positive=True),
            accel=f.number("accel", None, positive=True),
            heading=heading,
        )
    if kind == "circle":
        radius = f.number("radius", positive=True)
        if f.has("rate") == f.has("speed"):
            f.fail("circle needs either rate (deg/s) or speed (m/s)")
        rate = math.radians(f.number("rate")) if f.has("rate") else f.number("speed") / radius
        if rate == 0.0:
            f.fail("circle rate must not be zero")
        return CircleRef(radius, rate, _point(f, "center", None), math.radians(f.number("phase", 0.0)), heading)
    if kind == "helix":
        return HelixRef(
            velocity=_point(f, "velocity", (0.0, 0.0, 0.0)),
            cos_axis=_point(f, "cos_axis"),
            sin_axis=_point(f, "sin_axis"),
            rate=math.radians(f.number("rate")),
            center=_point(f, "center", None),
            phase=math.radians(f.number("phase", 0.0)),
            heading=heading,
        )
    if kind == "figure8":
        return FigureEightRef(
            length=f.number("length", positive=True),
            width=f.number("width", nonneg=True),
            period=f.number("period", positive=True),
            center=_point(f, "center", None),
            heading=heading,
        )
    return LissajousRef(
        amplitude=_point(f, "amplitude"),
        omega=_radians3(f.vector("rate", 3)),
        phase=_radians3(f.vector("phase", 3, (0.0, 0.0, 0.0))),
        center=_point(f, "center", None),
        heading=heading,
    )


def _radians3(v: Vec3) -> Vec3:
    return (math.radians(v[0]), math.radians(v[1]), math.radians(v[2]))


def _velocity(f: _Fields) -> VelocityRef:
    return VelocityRef(
        velocity=f.vector("velocity", 3),
        ramp=f.vector("ramp", 3, (0.0, 0.0, 0.0)),
        amplitude=f.vector("amplitude", 3, (0.0, 0.0, 0.0)),
        omega=_radians3(f.vector("rate", 3, (0.0, 0.0, 0.0))),
        phase=_radians3(f.vector("phase", 3, (0.0, 0.0, 0.0))),
        heading=_heading(f),
    )


def _attitude(f: _Fields) -> Reference:
    if f.raw("attitude") == "hold":
        yaw = f.number("yaw", None)
        return AttitudeHoldRef(
            roll=math.radians(f.number("roll", 0.0)),
            pitch=math.radians(f.number("pitch", 0.0)),
            yaw=None if yaw is None else math.radians(yaw),
        )
    axis_raw = f.raw("axis")
    if isinstance(axis_raw, str):
        axis = _FLIP_AXES[f.string("axis", tuple(_FLIP_AXES))]
    else:
        axis = f.vector("axis", 3)
        if not any(axis):
            f.fail("axis must not be the zero vector")
    angle = f.number("angle", 360.0)
    if angle == 0.0:
        f.fail("angle must not be zero")
    return FlipRef(
        axis=axis,
        angle=math.radians(angle),
        duration=f.number("duration", positive=True),
        shape=f.string("shape", ("smooth", "constant_rate"), "smooth"),
    )


def _land(f: _Fields) -> LandRef:
    d = LandRef()
    method = f.string("method", ("auto", "descend"), d.method)
    if method == "auto":
        for key in ("speed", "accel"):
            if f.has(key):
                f.fail(f"{key} does not apply to land with method 'auto' (PX4 lands on its own)")
    return LandRef(
        method=method,
        speed=f.number("speed", d.speed, positive=True),
        accel=f.number("accel", d.accel, positive=True),
    )


_REFERENCE_READERS = {
    "takeoff": _takeoff,
    "hover": _hover,
    "position": _position,
    "velocity": _velocity,
    "attitude": _attitude,
    "land": _land,
}


def _thrust(f: _Fields, vehicle: VehicleSettings) -> float:
    value = f.raw("thrust", "hover")
    if value == "hover":
        return vehicle.weight
    if isinstance(value, str):
        f.fail(f'thrust must be a number of newtons or "hover", got {value!r}')
    thrust = f.number("thrust")
    if thrust < 0.0 and not vehicle.reversible_thrust:
        f.fail(f"thrust must not be negative, got {value!r} (set [vehicle] reversible_thrust = true if it can be)")
    return thrust


def _until(f: _Fields, mode: str, reference: Reference) -> Until:
    table = f.table("until", None)
    if table is None:
        return _default_until(f, reference)
    u = f.sub("until", table, ("after", "reached", "timeout"))
    after = u.number("after", None, positive=True)
    timeout = u.number("timeout", None, positive=True)
    reached_table = u.table("reached", None)
    if after is None and reached_table is None:
        u.fail("until needs after (seconds) or reached (tolerances), or both")
    if after is not None and timeout is not None and after > timeout:
        u.fail(f"until.after = {after:g} s comes after until.timeout = {timeout:g} s, so it can never happen")
    reached = None if reached_table is None else _reached(u.sub("reached", reached_table, _REACHED_KEYS), mode)
    if reached is not None and _is_open(reference):
        u.fail(f"until.reached can never hold: {_describe_open(reference)} never comes to rest (use until.after)")
    return Until(after=after, reached=reached, timeout=timeout)


_REACHED_KEYS = ("position", "velocity", "attitude")


def _reached(r: _Fields, mode: str) -> Reached:
    position = r.number("position", None, positive=True)
    velocity = r.number("velocity", None, positive=True)
    attitude = r.number("attitude", None, positive=True)
    if mode == "attitude" and position is not None:
        r.fail("until.reached.position does not apply to an attitude segment (its position is not controlled)")
    if mode == "velocity" and position is not None:
        r.fail("until.reached.position does not apply to a velocity segment (its position is not controlled)")
    if mode != "attitude" and attitude is not None:
        r.fail("until.reached.attitude applies to attitude segments only")
    if position is None and velocity is None and attitude is None:
        if mode == "attitude":
            return Reached(attitude=DEFAULT_ATTITUDE_TOLERANCE)
        if mode == "velocity":
            return Reached(velocity=DEFAULT_VELOCITY_TOLERANCE)
        return Reached(position=DEFAULT_POSITION_TOLERANCE, velocity=DEFAULT_VELOCITY_TOLERANCE)
    return Reached(position=position, velocity=velocity, attitude=None if attitude is None else math.radians(attitude))


def _is_open(reference: Reference) -> bool:
    return isinstance(reference, OPEN_REFERENCES) or (isinstance(reference, VelocityRef) and not reference.constant)


def _describe_open(reference: Reference) -> str:
    names = {CircleRef: "a circle", HelixRef: "a helix", FigureEightRef: "a figure 8", LissajousRef: "a lissajous"}
    return names.get(type(reference), "a changing velocity profile")


def _default_until(f: _Fields, reference: Reference) -> Until:
    """Segments that have a natural end get one; the others must say when to switch."""
    if isinstance(reference, TakeoffRef | LineRef | WaypointsRef) or (
        isinstance(reference, LandRef) and reference.method == "descend"
    ):
        return Until(reached=Reached(DEFAULT_POSITION_TOLERANCE, DEFAULT_VELOCITY_TOLERANCE))
    if isinstance(reference, FlipRef):
        return Until(after=reference.duration)
    if isinstance(reference, LandRef):
        return Until()
    f.fail("missing field 'until' (when to switch: e.g. until = { after = 10 })")


__all__ = [
    "DEFAULT_ATTITUDE_TOLERANCE",
    "DEFAULT_POSITION_TOLERANCE",
    "DEFAULT_VELOCITY_TOLERANCE",
    "parse_toml",
]
