"""A flight plan as data: vehicle and controller settings, limits, and an ordered list of segments.

A complex maneuver is a concatenation of flight modes with conditions for switching between them (arXiv:1003.2005,
"complex maneuvers"). Each :class:`Segment` has a *mode* (what the user asked for: takeoff, hover, position,
velocity, attitude, land), a *reference* (the parameters of its generator, in plan coordinates) and a switching
condition :class:`Until`. Generators are built only when a segment starts, from the vehicle's state then
(``offboard.plan.build``), so that position and velocity are continuous at every switch.

Plan coordinates are NED metres. With ``frame = "relative"`` (the default) they are relative to where the vehicle
stands when the plan starts (NED axes, not rotated with the vehicle), so ``z = -2`` is two metres above the
take-off point; with ``frame = "local"`` they are PX4's local NED coordinates as they are. Angles are radians here;
the TOML loader converts the degrees users write.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Literal

from offboard.control.lee import Gains, VehicleParams
from offboard.control.thrust import GRAVITY, SIH_THRUST_MODEL, ThrustModel
from offboard.geometry import Vec3

SegmentMode = Literal["takeoff", "hover", "position", "velocity", "attitude", "land"]
ControlMode = Literal["position", "velocity", "attitude"]
Output = Literal["attitude", "rates"]
Frame = Literal["relative", "local"]

SEGMENT_MODES: tuple[SegmentMode, ...] = ("takeoff", "hover", "position", "velocity", "attitude", "land")
CONTROL_MODE: dict[SegmentMode, ControlMode] = {
    "takeoff": "position",
    "hover": "position",
    "position": "position",
    "velocity": "velocity",
    "attitude": "attitude",
    "land": "position",
}

# PX4's SIH quadrotor, the default vehicle of the project (docs/simulator.md): 1 kg, J = diag(0.025, 0.025, 0.030),
# four 5 N rotors on 0.2 m moment arms, rotor drag torque 0.1 N m at 5 N (SIH_Q_MAX / SIH_T_MAX = 0.02 m), linear
# drag 1 N per m/s (SIH_KDV).
SIH_INERTIA: Vec3 = (0.025, 0.025, 0.030)
SIH_TORQUE_ARM = 0.2
SIH_YAW_TORQUE_ARM = 0.02
SIH_DRAG = 1.0

# Lee, Leok & McClamroch's example vehicle and gains, used to scale the default gains to another vehicle.
_PAPER_INERTIA: Vec3 = (0.0820, 0.0845, 0.1377)
_PAPER_K_R = 8.81
_PAPER_K_OMEGA = 2.54


@dataclass(frozen=True, slots=True)
class VehicleSettings:
    """The vehicle as the plan sees it.

    ``thrust`` maps newtons to PX4's normalised collective (hover thrust and THR_MDL_FAC); its ``max_thrust`` is the
    total thrust at full collective. ``torque_arm`` (m) is the roll/pitch torque per newton of thrust moved from one
    side of the vehicle to the other and ``yaw_torque_arm`` (m) the rotor drag torque per newton of thrust: with
    them the feasibility check bounds the torque available at a given collective thrust ``f`` by
    ``arm * min(f, max_thrust - f)`` (a quad's rotors cannot push below zero or above their maximum; with reversible
    rotors ``arm * (max_thrust - |f|)``).
    ``reversible_thrust`` allows negative thrust (the papers' model; no ordinary quadrotor).
    ``drag`` (N per m/s) is the linear drag coefficient: the air pushes with ``-drag v`` (PX4 SIH's SIH_KDV; 0 for
    the papers' drag-free model). The controller feeds ``drag v_d`` forward and differentiates along the model with
    drag (offboard.control.lee).
    ``estimate_hover_thrust``: map thrust through PX4's online hover-thrust estimate (started from ``thrust``'s hover
    thrust) instead of ``thrust`` as it is (offboard.pipeline); the TOML loader turns it off when the plan gives
    ``hover_thrust`` or ``max_thrust``. ``thrust`` still bounds the plan's feasibility check.
    """

    mass: float = 1.0
    inertia: Vec3 = SIH_INERTIA
    thrust: ThrustModel = SIH_THRUST_MODEL
    torque_arm: float = SIH_TORQUE_ARM
    yaw_torque_arm: float = SIH_YAW_TORQUE_ARM
    reversible_thrust: bool = False
    g: float = GRAVITY
    drag: float = SIH_DRAG
    estimate_hover_thrust: bool = True

    @property
    def max_thrust(self) -> float:
        return self.thrust.max_thrust

    @property
    def weight(self) -> float:
        return self.mass * self.g

    @property
    def hover_thrust(self) -> float:
        """The normalised collective that holds the vehicle's weight."""
        return self.thrust.hover_thrust(self.mass, self.g)

    def params(self) -> VehicleParams:
        return VehicleParams(mass=self.mass, inertia=self.inertia, g=self.g, drag=self.drag)

    def torque_capacity(self, f: float) -> Vec3:
        """The largest torque (N m) about each body axis at total thrust ``f`` (N): thrust moved between rotors
        that each stay within [0, max/4] (or [-max/4, max/4] when reversible)."""
        room = self.max_thrust - abs(f) if self.reversible_thrust else min(f, self.max_thrust - f)
        room = max(room, 0.0)
        return (self.torque_arm * room, self.torque_arm * room, self.yaw_torque_arm * room)


def default_gains(mass: float, inertia: Vec3) -> Gains:
    """Gains for a vehicle of ``mass`` and ``inertia`` when the plan gives none.

    Translation: ``k_x = 4 m``, ``k_v = 2.8 m``, i.e. ``e_x'' + 2.8 e_x' + 4 e_x = 0`` (natural frequency 2 rad/s,
    damping 0.7; with the drag feed-forward a drag ``d`` only adds ``d/m`` to the damping term). That is above
    PX4's own horizontal position loop (``k_x`` = MPC_XY_P MPC_XY_VEL_P_ACC = 1.7 m, ``k_v`` = MPC_XY_VEL_P_ACC =
    1.8 m) and below the papers' ``k_x = 16 m, k_v = 5.6 m`` (4 rad/s), chosen on real PX4 v1.15 SITL (SIH):

    - Inner-loop margin. PX4's attitude loop (MC_ROLL_P = 6.5 rad/s) on its rate loop and 50 ms rotors follows
      the commanded attitude with about 0.1-0.15 s of lag, and the link adds 5-20 ms. Translational gains of
      3 rad/s (``k_x = 9 m``, ``k_v = 4.2 m``) left so little margin that body-rate output oscillated and
      diverged on PX4 (tilt failsafes in the circle at takeoff and mid-circle; ``k_x = 6 m`` too), while
      ``sitl_stub``, whose inner loops respond faster than PX4's, flew them. At 2 rad/s every sample plan flies
      on PX4 in both outputs (hover 11 cm RMS, circle with rates 11 cm, figure-8 12 cm, helix 11 cm against PX4's
      estimate; docs/px4.md).
    - Tracking. The error the attitude lag leaves grows as the gains fall: on the stub the circle holds 0.9 cm
      RMS here and 0.7 cm at ``k_x = 9 m``, the figure-8 0.4 cm and 0.2 cm.
    - Noise. Estimate noise goes straight into the tilt: 0.1 m/s of velocity error tilts the thrust by
      ``k_v 0.1 / (m g)`` = 1.6°, 1 cm of position error by 0.2°; PX4 SIH's velocity estimate is off by up to
      0.6 m/s at times (the pipeline removes that bias against the position's derivative, see
      offboard.estimate).

    Attitude: the papers' ``k_R = 8.81``, ``k_Omega = 2.54`` scaled per axis by ``J / J_paper``, which keeps their
    closed loop ``J e_Omega' = -k_R e_R - k_Omega e_Omega`` (arXiv eq. 11) unchanged. They shape the moment ``M``,
    which PX4 does not take: its own attitude and rate loops turn the setpoint into torque.
    """
    k_R = tuple(_PAPER_K_R * j / jp for j, jp in zip(inertia, _PAPER_INERTIA, strict=True))
    k_Omega = tuple(_PAPER_K_OMEGA * j / jp for j, jp in zip(inertia, _PAPER_INERTIA, strict=True))
    k_x, k_v = 4.0 * mass, 2.8 * mass
    return Gains((k_x, k_x, k_x), (k_v, k_v, k_v), k_R, k_Omega)  # type: ignore[arg-type]


@dataclass(frozen=True, slots=True)
class IntegralSettings:
    """Bounded integral action on the translational error (:class:`offboard.control.lee.Integral`, Goodarzi, Lee &
    Lee 2013): gain ``k_i`` (N/m per axis, 0 turns an axis off), weight ``c1`` (1/s) of the position error in the
    integrand ``e_v + c1 e_x``, and the largest force the integral may add, ``max_force`` (N per axis)."""

    k_i: Vec3
    c1: float
    max_force: Vec3

    @property
    def bound(self) -> Vec3:
        """The bound of ``e_i`` (m) per axis: ``max_force / k_i`` (0 on an axis that is off)."""
        return tuple(f / k if k > 0.0 else 0.0 for f, k in zip(self.max_force, self.k_i, strict=True))  # type: ignore[return-value]


def default_integral(mass: float, g: float = 9.81) -> IntegralSettings:
    """``k_i = 1.5 m``, ``c1 = 1 /s``, at most ``0.3 m g`` per axis.

    With the default ``k_x = 4 m``, ``k_v = 2.8 m`` the error dynamics per unit mass become
    ``s³ + 2.8 s² + (4 + k_i/m) s + c1 k_i/m``: poles at -1.24 ± 1.78j (the PD pair, a little stiffer) and -0.32,
    so a constant disturbance (a hover thrust off by 20 %, wind on the drag, a biased estimate) is worked off with a
    3 s time constant. 0.3 m g covers a hover-thrust error of 30 % on its own; beyond that the flight is better
    ended by a failsafe than held by an integrator."""
    force = 0.3 * mass * g
    k = 1.5 * mass
    return IntegralSettings((k, k, k), 1.0, (force, force, force))


@dataclass(frozen=True, slots=True)
class ControllerSettings:
    """Gains of the geometric controller and what is sent to PX4: ``"attitude"`` (quaternion + thrust) or
    ``"rates"`` (body rates + thrust). ``integral`` is the bounded integral action, None for the papers' law
    without it."""

    gains: Gains = field(default_factory=lambda: default_gains(1.0, SIH_INERTIA))
    output: Output = "attitude"
    integral: IntegralSettings | None = field(default_factory=lambda: default_integral(1.0))


@dataclass(frozen=True, slots=True)
class CylinderFence:
    """Stay within ``radius`` metres (horizontally) of ``center`` (north, east; plan coordinates)."""

    radius: float
    center: tuple[float, float] = (0.0, 0.0)

    def excess(self, north: float, east: float) -> float:
        """How far (m) the point is outside the fence; zero or negative inside."""
        return math.hypot(north - self.center[0], east - self.center[1]) - self.radius

    def describe(self) -> str:
        return f"the {self.radius:g} m geofence radius"


@dataclass(frozen=True, slots=True)
class BoxFence:
    """Stay within ``north`` = (min, max) and ``east`` = (min, max) metres (plan coordinates)."""

    north: tuple[float, float]
    east: tuple[float, float]

    def excess(self, north: float, east: float) -> float:
        """How far (m) the point is outside the fence (the larger of the two axes); zero or negative inside."""
        (n0, n1), (e0, e1) = self.north, self.east
        return max(n0 - north, north - n1, e0 - east, east - e1)

    def describe(self) -> str:
        (n0, n1), (e0, e1) = self.north, self.east
        return f"the geofence box (north {n0:g}..{n1:g} m, east {e0:g}..{e1:g} m)"


Geofence = CylinderFence | BoxFence


@dataclass(frozen=True, slots=True)
class Limits:
    """What the feasibility check holds every segment's nominal reference to (SI units, radians).

    ``max_tilt`` applies to the translational modes (takeoff, hover, position, velocity, land); attitude segments
    tilt as far as they are told and are checked for body rate, torque and thrust instead. ``max_rate`` is per body
    axis; ``attitude_output_max_rate`` is what PX4's attitude controller clamps its rate command to (MC_ROLLRATE_MAX,
    MC_PITCHRATE_MAX, MC_YAWRATE_MAX), so an attitude segment flown with ``output = "attitude"`` must stay below it.
    ``thrust_margin`` is the fraction of the maximum thrust kept free for feedback in the translational modes.
    Altitudes are metres above the plan origin (up positive); ``min_altitude`` does not apply to takeoff and land.
    """

    max_speed: float = 5.0
    max_accel: float = 5.0
    max_tilt: float = math.radians(35.0)
    max_rate: Vec3 = (math.radians(720.0),) * 3  # type: ignore[assignment]
    attitude_output_max_rate: Vec3 = (math.radians(220.0), math.radians(220.0), math.radians(200.0))
    thrust_margin: float = 0.2
    max_altitude: float = 30.0
    min_altitude: float = 0.0
    geofence: Geofence | None = None


@dataclass(frozen=True, slots=True)
class Heading:
    """How a translational segment points the vehicle (b1d).

    ``"hold"``: keep the yaw the vehicle has when the segment starts; ``"fixed"``: turn to ``yaw``;
    ``"velocity"``: face the direction of travel; ``"rate"``: turn at ``rate`` rad/s from ``yaw`` (from the current
    yaw when ``yaw`` is None).
    """

    kind: Literal["hold", "fixed", "velocity", "rate"] = "hold"
    yaw: float | None = None
    rate: float = 0.0


HOLD_HEADING = Heading()


# References: what each segment tracks. Positions are plan coordinates; a position left out means "where the vehicle
# is when the segment starts" (so a circle without a centre is flown through the vehicle's position).


@dataclass(frozen=True, slots=True)
class TakeoffRef:
    """Climb straight up to ``altitude`` m above the plan origin at up to ``speed`` m/s (PX4's MPC_TKO_SPEED) and
    ``accel`` m/s²."""

    altitude: float
    speed: float = 1.5
    accel: float = 1.0
    heading: Heading = HOLD_HEADING


@dataclass(frozen=True, slots=True)
class HoverRef:
    """Hold ``at`` (or the position at the switch), moving there at up to ``speed`` and ``accel``."""

    at: Vec3 | None = None
    speed: float | None = None
    accel: float | None = None
    heading: Heading = HOLD_HEADING


@dataclass(frozen=True, slots=True)
class LineRef:
    """A straight move to ``to``, rest to rest on a minimum-snap profile, in ``duration`` s or as fast as
    ``speed`` and ``accel`` allow."""

    to: Vec3
    speed: float | None = None
    accel: float | None = None
    duration: float | None = None
    heading: Heading = HOLD_HEADING


@dataclass(frozen=True, slots=True)
class WaypointsRef:
    """Minimum snap from the switch state through ``points``, ending at rest on the last one."""

    points: tuple[Vec3, ...]
    speed: float | None = None
    accel: float | None = None
    heading: Heading = HOLD_HEADING


@dataclass(frozen=True, slots=True)
class CircleRef:
    """A horizontal circle of ``radius`` m at ``rate`` rad/s (positive clockwise seen from above), passing ``phase``
    rad from north of ``center`` at t = 0; without ``center`` the vehicle's position is that point."""

    radius: float
    rate: float
    center: Vec3 | None = None
    phase: float = 0.0
    heading: Heading = HOLD_HEADING


@dataclass(frozen=True, slots=True)
class HelixRef:
    """``x_d = center + velocity t + cos_axis cos(rate t + phase) + sin_axis sin(rate t + phase)``; without
    ``center`` it is shifted so that x_d(0) is the vehicle's position (CDC 2010 Case I is velocity = [0.4, 0, 0],
    cos_axis = [0, 0, 0.6], sin_axis = [0, 0.4, 0], rate = pi)."""

    velocity: Vec3
    cos_axis: Vec3
    sin_axis: Vec3
    rate: float
    center: Vec3 | None = None
    phase: float = 0.0
    heading: Heading = HOLD_HEADING


@dataclass(frozen=True, slots=True)
class FigureEightRef:
    """A horizontal figure 8, ``length`` m along north and ``width`` m along east, one loop per ``period`` s,
    crossing ``center`` (or the vehicle's position) at t = 0."""

    length: float
    width: float
    period: float
    center: Vec3 | None = None
    heading: Heading = HOLD_HEADING


@dataclass(frozen=True, slots=True)
class LissajousRef:
    """Per axis ``center + amplitude sin(omega t + phase)`` (omega, phase in rad/s, rad); without ``center``, shifted
    to start at the vehicle's position."""

    amplitude: Vec3
    omega: Vec3
    phase: Vec3 = (0.0, 0.0, 0.0)
    center: Vec3 | None = None
    heading: Heading = HOLD_HEADING


@dataclass(frozen=True, slots=True)
class VelocityRef:
    """Velocity mode: ``v_d(t) = velocity + ramp t + amplitude sin(omega t + phase)`` per axis (arXiv Case III's
    first mode is velocity = [1, 0, -0.1], ramp = [0.5, 0, 0], amplitude = [0, 0.2, 0], omega = [0, 2 pi, 0])."""

    velocity: Vec3
    ramp: Vec3 = (0.0, 0.0, 0.0)
    amplitude: Vec3 = (0.0, 0.0, 0.0)
    omega: Vec3 = (0.0, 0.0, 0.0)
    phase: Vec3 = (0.0, 0.0, 0.0)
    heading: Heading = HOLD_HEADING

    @property
    def constant(self) -> bool:
        return not any(self.ramp) and not any(self.amplitude)


@dataclass(frozen=True, slots=True)
class FlipRef:
    """Rotate ``angle`` rad about the body ``axis`` from the attitude at the switch in ``duration`` s;
    ``shape`` is ``"smooth"`` (rates start and end at zero) or ``"constant_rate"`` (as in the arXiv example)."""

    axis: Vec3
    angle: float
    duration: float
    shape: Literal["smooth", "constant_rate"] = "smooth"


@dataclass(frozen=True, slots=True)
class AttitudeHoldRef:
    """Hold roll, pitch (rad) and ``yaw`` (rad, or the yaw at the switch when None)."""

    roll: float = 0.0
    pitch: float = 0.0
    yaw: float | None = None


@dataclass(frozen=True, slots=True)
class LandRef:
    """``"auto"``: hand the vehicle to PX4's AUTO.LAND; ``"descend"``: descend in position mode at up to ``speed``
    m/s to the plan origin's altitude, then the plan is done."""

    method: Literal["auto", "descend"] = "auto"
    speed: float = 0.5
    accel: float = 1.0


TranslationRef = (
    TakeoffRef | HoverRef | LineRef | WaypointsRef | CircleRef | HelixRef | FigureEightRef | LissajousRef | LandRef
)
Reference = TranslationRef | VelocityRef | FlipRef | AttitudeHoldRef

# References that never come to rest: "reached" can never hold on them.
OPEN_REFERENCES = (CircleRef, HelixRef, FigureEightRef, LissajousRef)


@dataclass(frozen=True, slots=True)
class Reached:
    """The reference has settled and the vehicle is within these tolerances of it: position (m), velocity (m/s),
    attitude (rad). ``None`` is not checked."""

    position: float | None = None
    velocity: float | None = None
    attitude: float | None = None


@dataclass(frozen=True, slots=True)
class Until:
    """End the segment at the first of: ``after`` seconds, ``reached``, or ``timeout`` seconds. ``timeout=None``
    is resolved when the segment is built: ``after`` when only ``after`` is given, else the time the reference
    settles plus :data:`DEFAULT_SETTLE_TIMEOUT`."""

    after: float | None = None
    reached: Reached | None = None
    timeout: float | None = None


DEFAULT_SETTLE_TIMEOUT = 10.0


@dataclass(frozen=True, slots=True)
class Segment:
    """One flight mode of the plan.

    ``join`` is the blend time (s) from the vehicle's state into the reference (default chosen from the mismatch);
    ``thrust`` (N) is the collective thrust of an attitude segment; ``output`` overrides the controller's output
    for this segment; ``on_timeout`` is ``"next"`` (go on with the next segment) or ``"abort"`` (end the plan).
    """

    name: str
    mode: SegmentMode
    reference: Reference
    until: Until
    output: Output | None = None
    thrust: float | None = None
    join: float | None = None
    on_timeout: Literal["next", "abort"] = "next"

    @property
    def control(self) -> ControlMode:
        return CONTROL_MODE[self.mode]


@dataclass(frozen=True, slots=True)
class GeoPoint:
    """Latitude and longitude (degrees) and altitude above mean sea level (m)."""

    lat: float
    lon: float
    alt: float


@dataclass(frozen=True, slots=True)
class Plan:
    """A validated flight plan. ``source`` names the file in messages; ``home`` is the geographic origin of a plan
    imported from QGroundControl (None for TOML plans)."""

    name: str
    source: str
    segments: tuple[Segment, ...]
    frame: Frame = "relative"
    vehicle: VehicleSettings = field(default_factory=VehicleSettings)
    controller: ControllerSettings = field(default_factory=ControllerSettings)
    limits: Limits = field(default_factory=Limits)
    description: str = ""
    home: GeoPoint | None = None

    def output_of(self, segment: Segment) -> Output:
        return segment.output or self.controller.output

    def with_output(self, output: Output) -> Plan:
        """The same plan with every segment sending ``output`` (the ``fly --output`` override)."""
        segments = tuple(replace(s, output=None) for s in self.segments)
        return replace(self, segments=segments, controller=replace(self.controller, output=output))


def segment_label(index: int, segment: Segment | None = None, name: str | None = None) -> str:
    """``"segment 'circle' (#3)"``: how messages name a segment (``index`` counts from 0, the label from 1)."""
    label = segment.name if segment is not None else name
    return f"segment '{label}' (#{index + 1})" if label else f"segment #{index + 1}"


__all__ = [
    "CONTROL_MODE",
    "DEFAULT_SETTLE_TIMEOUT",
    "HOLD_HEADING",
    "OPEN_REFERENCES",
    "SEGMENT_MODES",
    "SIH_DRAG",
    "SIH_INERTIA",
    "AttitudeHoldRef",
    "BoxFence",
    "CircleRef",
    "ControlMode",
    "ControllerSettings",
    "CylinderFence",
    "FigureEightRef",
    "FlipRef",
    "Frame",
    "GeoPoint",
    "Geofence",
    "Heading",
    "HelixRef",
    "HoverRef",
    "IntegralSettings",
    "LandRef",
    "Limits",
    "LineRef",
    "LissajousRef",
    "Output",
    "Plan",
    "Reached",
    "Reference",
    "Segment",
    "SegmentMode",
    "TakeoffRef",
    "TranslationRef",
    "Until",
    "VehicleSettings",
    "VelocityRef",
    "WaypointsRef",
    "default_gains",
    "default_integral",
    "segment_label",
]
