"""The simulated vehicle: rigid body, rotors, wind and ground, driven by PX4-like inner loops.

The MAVLink endpoint and commander sit on top: they choose a command (what PX4's offboard or AUTO modes would feed
its controllers) and advance simulated time. Every physics step (``config.loops.physics``, 1 kHz by default) runs
motor lag, forces and one RK4 step; on their own ticks, with the state at the start of that step, run

* the position controller (100 Hz by default) for a :class:`PositionCommand`,
* the attitude loop (250 Hz) for an :class:`AttitudeCommand` or the position controller's output,
* the rate loop and allocation (500 Hz) for every armed command.

PX4's SIH steps at 200–250 Hz with forward Euler; these rates keep the loops at or above PX4's on this simulator
while the whole plant runs well beyond real time in CPython (see ``benchmarks/stub_physics.py``).
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass

from sitl_stub import quat
from sitl_stub.allocation import allocate, mixer_for
from sitl_stub.attitude_control import AttitudeController
from sitl_stub.environment import GustModel, presses_on_ground, slide, touch_down
from sitl_stub.position_control import PositionController, PositionControlState
from sitl_stub.rate_control import RateController, RateControlState
from sitl_stub.rigid_body import BodyState, MassProperties, step
from sitl_stub.rotors import STOPPED, Motors, lag_factor, motor_lag, wrench
from sitl_stub.vehicle import VehicleConfig

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]

_NAN = math.nan
_NAN3: Vec3 = (_NAN, _NAN, _NAN)
_NO_SAT = (False, False, False)


@dataclass(frozen=True, slots=True)
class AttitudeCommand:
    """SET_ATTITUDE_TARGET with type_mask 7: attitude ``q`` (w, x, y, z; body FRD -> NED) and collective 0..1.

    ``yaw_rate_ff`` (rad/s, about world z) is fed forward when finite.
    """

    q: Quat
    thrust: float
    yaw_rate_ff: float = _NAN

    def __post_init__(self) -> None:
        n = math.fsum(x * x for x in self.q)
        if not (math.isfinite(n) and n > 1e-12):
            raise ValueError(f"attitude setpoint must be a finite non-zero quaternion, got {self.q}")


@dataclass(frozen=True, slots=True)
class RateCommand:
    """SET_ATTITUDE_TARGET with type_mask 128: body rates (rad/s, FRD; NaN axis = hold measured) and collective."""

    rates: Vec3
    thrust: float


@dataclass(frozen=True, slots=True)
class PositionCommand:
    """A setpoint for the position controller in NED (PX4's ``trajectory_setpoint``: AUTO modes, or OFFBOARD's
    position targets): NaN position components are not controlled (their velocity is the target); velocity is
    feed-forward where the position is set (NaN = 0), and where neither is, the acceleration alone drives the axis.
    The acceleration is feed-forward (NaN = none). NaN yaw holds the heading found when position control began,
    turning it at ``yaw_rate`` (rad/s) when that is finite."""

    position: Vec3
    velocity: Vec3 = (0.0, 0.0, 0.0)
    yaw: float = _NAN
    acceleration: Vec3 = (_NAN, _NAN, _NAN)
    yaw_rate: float = _NAN


Command = AttitudeCommand | RateCommand | PositionCommand | None


def _clamp01(x: float) -> float:
    return min(1.0, max(0.0, x)) if x == x else 0.0


class Plant:
    """One simulated multicopter. ``None`` as a command means disarmed: motors stopped, integrators reset."""

    def __init__(self, config: VehicleConfig, seed: int = 0, initial_state: BodyState | None = None) -> None:
        self.config = config
        loops = config.loops
        self.physics_dt = 1.0 / loops.physics
        self._rate_div = round(loops.physics / loops.rate)
        self._att_div = round(loops.physics / loops.attitude)
        self._pos_div = round(loops.physics / loops.position)
        af = config.airframe
        self._mp = MassProperties(af.mass, af.inertia, af.gravity)
        self._att = AttitudeController.from_gains(config.attitude)
        self._rate = RateController.from_gains(config.rate, loops.physics / self._rate_div)
        self._pos = PositionController(config.position)
        self._pos_dt = self._pos_div * self.physics_dt
        self._mixer = mixer_for(config.rotors)
        self._alpha = lag_factor(config.rotors, self.physics_dt)
        self._rng = random.Random(seed)
        self._gusts = GustModel.for_wind(config.wind, self.physics_dt)
        self._gust = self._gusts.initial(config.wind, self._rng)

        state = initial_state or BodyState()
        self._on_ground = state.p[2] >= 0.0
        self._state = touch_down(state) if self._on_ground else state
        self._k = 0
        self._goal_t = 0.0
        self._accel_ned: Vec3 = (0.0, 0.0, 0.0) if self._on_ground else (0.0, 0.0, af.gravity)
        self._specific_force: Vec3 = (
            quat.rotate_inv(self._state.q, (0.0, 0.0, -af.gravity)) if self._on_ground else (0.0, 0.0, 0.0)
        )

        self._command: Command = None
        self._u: Motors = STOPPED
        self._u_cmd: Motors = STOPPED
        self._rate_state = RateControlState()
        self._pos_state = PositionControlState()
        self._pos_due = False
        self._held_yaw = 0.0
        self._sat_pos = _NO_SAT
        self._sat_neg = _NO_SAT
        self._att_sp_q: Quat = (0.0, 0.0, 0.0, 0.0)
        self._yaw_ff = _NAN
        self._rates_sp: Vec3 = (0.0, 0.0, 0.0)
        self._thrust_sp = 0.0

    # --- commands ------------------------------------------------------------------------------------------------
    def set_command(self, cmd: Command) -> None:
        """Take a new setpoint; it acts from the next tick of the loop it feeds."""
        previous = self._command
        self._command = cmd
        if cmd is None:
            self._u_cmd = STOPPED
            self._rate_state = RateControlState()
            self._pos_state = PositionControlState()
            self._sat_pos = self._sat_neg = _NO_SAT
            self._rates_sp = (0.0, 0.0, 0.0)
            self._thrust_sp = 0.0
        elif isinstance(cmd, AttitudeCommand):
            self._att_sp_q = quat.normalize(cmd.q)
            self._thrust_sp = _clamp01(cmd.thrust)
            self._yaw_ff = cmd.yaw_rate_ff
        elif isinstance(cmd, RateCommand):
            self._rates_sp = cmd.rates
            self._thrust_sp = _clamp01(cmd.thrust)
        elif isinstance(cmd, PositionCommand):
            if not isinstance(previous, PositionCommand):
                self._pos_state = PositionControlState()
                self._pos_due = True
            if cmd.yaw != cmd.yaw and not (isinstance(previous, PositionCommand) and previous.yaw != previous.yaw):
                self._held_yaw = quat.yaw_of(self._state.q)
        else:
            raise TypeError(f"not a plant command: {cmd!r}")

    # --- time ----------------------------------------------------------------------------------------------------
    def advance(self, duration: float) -> None:
        """Run the physics steps that fall within the next ``duration`` seconds (a remainder carries over)."""
        if not duration >= 0.0:
            raise ValueError(f"duration must be >= 0, got {duration}")
        self._goal_t += duration
        goal = math.floor(self._goal_t * self.config.loops.physics + 1e-6)
        while self._k < goal:
            self._step()

    def _step(self) -> None:
        k = self._k
        s = self._state
        cmd = self._command
        if cmd is not None:
            if isinstance(cmd, PositionCommand) and (self._pos_due or k % self._pos_div == 0):
                self._run_position(cmd)
            if k % self._att_div == 0 and not isinstance(cmd, RateCommand):
                self._rates_sp = self._att.update(s.q, self._att_sp_q, self._yaw_ff)
            if k % self._rate_div == 0:
                torque, self._rate_state = self._rate.update(
                    self._rate_state, s.w, self._rates_sp, self._on_ground, self._sat_pos, self._sat_neg
                )
                self._u_cmd, unallocated = allocate(self._mixer, torque, self._thrust_sp)
                self._sat_pos = (unallocated[0] > 1e-6, unallocated[1] > 1e-6, unallocated[2] > 1e-6)
                self._sat_neg = (unallocated[0] < -1e-6, unallocated[1] < -1e-6, unallocated[2] < -1e-6)
        self._u = motor_lag(self._u, self._u_cmd, self._alpha)
        self._physics(s)
        self._k = k + 1

    def _run_position(self, cmd: PositionCommand) -> None:
        self._pos_due = False
        s = self._state
        turning = cmd.yaw_rate == cmd.yaw_rate
        if cmd.yaw != cmd.yaw and turning:
            self._held_yaw = quat.wrap_pi(self._held_yaw + cmd.yaw_rate * self._pos_dt)
        yaw = self._held_yaw if cmd.yaw != cmd.yaw else cmd.yaw
        out, self._pos_state = self._pos.update(
            self._pos_state,
            s.p,
            s.v,
            self._accel_ned,
            cmd.position,
            cmd.velocity,
            yaw,
            self.hover_thrust,
            self._pos_dt,
            landed=self._on_ground,
            acceleration_sp=cmd.acceleration,
        )
        self._att_sp_q = out.q_sp
        self._thrust_sp = _clamp01(out.thrust)
        self._yaw_ff = cmd.yaw_rate if turning else _NAN

    def _physics(self, s: BodyState) -> None:
        af = self.config.airframe
        dt = self.physics_dt
        f_b, tau_b = wrench(self._u, self.config.rotors)
        w = s.w
        kdw = af.angular_damping
        torque = (tau_b[0] - kdw * w[0], tau_b[1] - kdw * w[1], tau_b[2] - kdw * w[2])
        wind = self.wind_ned
        kdv = af.linear_drag
        v = s.v
        drag = (kdv * (wind[0] - v[0]), kdv * (wind[1] - v[1]), kdv * (wind[2] - v[2]))
        new: BodyState | None = None
        if self._on_ground:
            thrust_ned = quat.rotate(s.q, f_b)
            net = (thrust_ned[0] + drag[0], thrust_ned[1] + drag[1], af.mass * af.gravity + thrust_ned[2] + drag[2])
            if presses_on_ground(net[2]):
                new = slide(s, net, af.mass, af.ground_friction, dt)
            else:
                self._on_ground = False
        if new is None:
            new = step(s, f_b, torque, self._mp, dt, drag)
            if new.p[2] > 0.0:
                new = touch_down(new)
                self._on_ground = True
        wmax = af.max_body_rate
        nw = new.w
        if abs(nw[0]) > wmax or abs(nw[1]) > wmax or abs(nw[2]) > wmax:
            nw = (min(wmax, max(-wmax, nw[0])), min(wmax, max(-wmax, nw[1])), min(wmax, max(-wmax, nw[2])))
            new = BodyState(new.p, new.v, new.q, nw)
        nv = new.v
        inv_dt = 1.0 / dt
        self._accel_ned = ((nv[0] - v[0]) * inv_dt, (nv[1] - v[1]) * inv_dt, (nv[2] - v[2]) * inv_dt)
        a = self._accel_ned
        self._specific_force = quat.rotate_inv(new.q, (a[0], a[1], a[2] - af.gravity))
        self._gust = self._gusts.step(self._gust, self._rng)
        self._state = new

    # --- observation ---------------------------------------------------------------------------------------------
    @property
    def t(self) -> float:
        """Simulated time in seconds (whole physics steps)."""
        return self._k * self.physics_dt

    @property
    def state(self) -> BodyState:
        return self._state

    @property
    def command(self) -> Command:
        return self._command

    @property
    def on_ground(self) -> bool:
        return self._on_ground

    @property
    def specific_force_frd(self) -> Vec3:
        """What an accelerometer reads (m/s², FRD): about (0, 0, −g) at rest, (0, 0, 0) in free fall."""
        return self._specific_force

    @property
    def acceleration_ned(self) -> Vec3:
        """Kinematic acceleration over the last physics step (m/s², NED)."""
        return self._accel_ned

    @property
    def motor_outputs(self) -> Motors:
        """Rotor outputs 0..1 after motor lag (PX4 quad-X order)."""
        return self._u

    @property
    def motor_commands(self) -> Motors:
        """Rotor commands 0..1 from the mixer, before motor lag (PX4 quad-X order): PX4's actuator outputs."""
        return self._u_cmd

    @property
    def attitude_setpoint_q(self) -> Quat:
        """Latest attitude setpoint (w, x, y, z); (0, 0, 0, 0) until there has been one, as PX4 reports."""
        return self._att_sp_q

    @property
    def rates_setpoint(self) -> Vec3:
        """Body-rate setpoint (rad/s) fed to the rate loop; NaN axes of a rate command are passed through."""
        return self._rates_sp

    @property
    def thrust_setpoint(self) -> float:
        """Normalised collective fed to the allocator (PX4 reports |thrust_body|)."""
        return self._thrust_sp

    @property
    def rate_integral(self) -> Vec3:
        """The rate loop's integrator (normalised torque): zero on the ground and after disarming."""
        return self._rate_state.integral

    @property
    def hover_thrust(self) -> float:
        return self.config.hover_thrust

    @property
    def wind_ned(self) -> Vec3:
        """Air velocity over the ground (m/s, NED): the constant wind plus the current gust."""
        c = self.config.wind.velocity
        g = self._gust
        return (c[0] + g[0], c[1] + g[1], c[2] + g[2])
