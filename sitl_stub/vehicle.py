"""Vehicle description for the simulator: airframe, rotors, PX4-like inner-loop gains, loop rates, wind, and the
errors of the state estimate it reports.

Defaults are PX4's SIH quadrotor (``simulator_sih`` parameters) and PX4's multicopter controller defaults (MC_*,
MPC_*, IMU_*), so an unconfigured stub flies like a stock PX4 SIH SITL. Fields that mirror a PX4 parameter keep its
unit, which is why rate limits and tilt are in degrees (a user-facing edge); the controllers convert to radians.

A TOML vehicle file overrides any field: tables mirror the nested dataclasses (``[airframe]``, ``[rotors]``,
``[attitude]``, ``[rate.roll]`` …), see ``vehicles/*.toml``.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

Vec3 = tuple[float, float, float]

# Field metadata: the loader rejects negatives unless "signed", and zero too where "positive".
_POSITIVE = {"positive": True}
_SIGNED = {"signed": True}


class VehicleFileError(ValueError):
    """A vehicle file that cannot be used; the message is one line naming the file and the field."""


@dataclass(frozen=True, slots=True)
class Airframe:
    mass: float = field(default=1.0, metadata=_POSITIVE)  # SIH_MASS, kg
    inertia: Vec3 = field(default=(0.025, 0.025, 0.030), metadata=_POSITIVE)  # SIH_IXX/IYY/IZZ, kg m²
    linear_drag: float = 1.0  # SIH_KDV, N/(m/s) on the air-relative velocity
    angular_damping: float = 0.025  # SIH_KDW, N m/(rad/s)
    max_body_rate: float = field(default=6.0 * math.pi, metadata=_POSITIVE)  # SIH clamps each axis, rad/s
    ground_friction: float = 0.5  # Coulomb coefficient of the landing gear on the ground
    gravity: float = field(default=9.81, metadata=_POSITIVE)


@dataclass(frozen=True, slots=True)
class Rotors:
    """Four rotors in an X, numbered as PX4's quad X (0 front right, 1 rear left, 2 front left, 3 rear right)."""

    max_thrust: float = field(default=5.0, metadata=_POSITIVE)  # SIH_T_MAX per rotor, N
    max_torque: float = field(default=0.1, metadata=_POSITIVE)  # SIH_Q_MAX per rotor, N m
    arm_roll: float = field(default=0.2, metadata=_POSITIVE)  # SIH_L_ROLL: rotor offset along body y, m
    arm_pitch: float = field(default=0.2, metadata=_POSITIVE)  # SIH_L_PITCH: rotor offset along body x, m
    time_constant: float = field(default=0.05, metadata=_POSITIVE)  # SIH_T_TAU, s


@dataclass(frozen=True, slots=True)
class AttitudeGains:
    """mc_att_control defaults."""

    roll_p: float = 6.5  # MC_ROLL_P
    pitch_p: float = 6.5  # MC_PITCH_P
    yaw_p: float = 2.8  # MC_YAW_P
    yaw_weight: float = 0.4  # MC_YAW_WEIGHT, 0..1
    roll_rate_max: float = field(default=220.0, metadata=_POSITIVE)  # MC_ROLLRATE_MAX, deg/s
    pitch_rate_max: float = field(default=220.0, metadata=_POSITIVE)  # MC_PITCHRATE_MAX, deg/s
    yaw_rate_max: float = field(default=200.0, metadata=_POSITIVE)  # MC_YAWRATE_MAX, deg/s


@dataclass(frozen=True, slots=True)
class RateAxisGains:
    """One axis of mc_rate_control, ideal form: P, I and D are multiplied by K."""

    p: float = 0.15
    i: float = 0.2
    d: float = 0.003
    ff: float = 0.0
    k: float = 1.0
    int_lim: float = 0.3


@dataclass(frozen=True, slots=True)
class RateGains:
    roll: RateAxisGains = RateAxisGains()  # MC_ROLLRATE_*, MC_RR_INT_LIM
    pitch: RateAxisGains = RateAxisGains()  # MC_PITCHRATE_*, MC_PR_INT_LIM
    yaw: RateAxisGains = RateAxisGains(p=0.2, i=0.1, d=0.0)  # MC_YAWRATE_*, MC_YR_INT_LIM
    gyro_cutoff: float = field(default=40.0, metadata=_POSITIVE)  # IMU_GYRO_CUTOFF, Hz
    dgyro_cutoff: float = field(default=30.0, metadata=_POSITIVE)  # IMU_DGYRO_CUTOFF, Hz


@dataclass(frozen=True, slots=True)
class PositionGains:
    """mc_pos_control defaults (the commander's AUTO modes use them)."""

    xy_p: float = 0.95  # MPC_XY_P
    z_p: float = 1.0  # MPC_Z_P
    xy_vel_p: float = 1.8  # MPC_XY_VEL_P_ACC
    xy_vel_i: float = 0.4  # MPC_XY_VEL_I_ACC
    xy_vel_d: float = 0.2  # MPC_XY_VEL_D_ACC
    z_vel_p: float = 4.0  # MPC_Z_VEL_P_ACC
    z_vel_i: float = 2.0  # MPC_Z_VEL_I_ACC
    z_vel_d: float = 0.0  # MPC_Z_VEL_D_ACC
    xy_vel_max: float = 12.0  # MPC_XY_VEL_MAX, m/s
    z_vel_max_up: float = 3.0  # MPC_Z_VEL_MAX_UP, m/s
    z_vel_max_down: float = 1.5  # MPC_Z_VEL_MAX_DN, m/s
    tilt_max: float = 45.0  # MPC_TILTMAX_AIR, deg
    thrust_min: float = 0.12  # MPC_THR_MIN
    thrust_max: float = 1.0  # MPC_THR_MAX
    thrust_xy_margin: float = 0.3  # MPC_THR_XY_MARG
    land_speed: float = 0.7  # MPC_LAND_SPEED, m/s
    takeoff_speed: float = 1.5  # MPC_TKO_SPEED, m/s


@dataclass(frozen=True, slots=True)
class LoopRates:
    """Simulation and controller rates (Hz); every loop rate must divide the physics rate."""

    physics: float = field(default=1000.0, metadata=_POSITIVE)
    rate: float = field(default=500.0, metadata=_POSITIVE)
    attitude: float = field(default=250.0, metadata=_POSITIVE)
    position: float = field(default=100.0, metadata=_POSITIVE)


@dataclass(frozen=True, slots=True)
class Wind:
    """Constant wind plus gusts: a first-order Gauss-Markov process per axis with this std and correlation time."""

    velocity: Vec3 = field(default=(0.0, 0.0, 0.0), metadata=_SIGNED)  # NED, m/s
    gust_std: float = 0.0  # m/s per axis
    gust_time_constant: float = field(default=2.0, metadata=_POSITIVE)  # s


@dataclass(frozen=True, slots=True)
class Estimator:
    """What PX4's EKF2 makes of the truth, as the telemetry reports it (:mod:`sitl_stub.estimator`); on by default.
    ``enabled = false`` (or ``sitl-stub --perfect-state``) reports the truth. Values fitted to a PX4 v1.15 SIH SITL
    (the PX4 tier's EKF2 parameters) hovering, its estimate against SIH's ground truth (docs/simulator.md)."""

    enabled: bool = True
    startup_offset_std: Vec3 = (5.0, 5.0, 1.0)  # m per NED axis: the estimate before GPS fusion (reset at warm-up end)
    position_error_std: Vec3 = (0.05, 0.075, 0.035)  # m per NED axis: the position error, Gauss-Markov
    position_error_time_constant: float = field(default=1.3, metadata=_POSITIVE)  # s
    velocity_error_std: Vec3 = (0.065, 0.15, 0.078)  # m/s per NED axis: the velocity error, apart from the position's
    velocity_error_time_constant: float = field(default=0.9, metadata=_POSITIVE)  # s
    position_noise_std: float = 0.001  # m per axis, white per tick
    velocity_noise_std: float = 0.003  # m/s per axis, white per tick
    vertical_bias_std: float = 0.16  # m: the slow wander of the height estimate (Gauss-Markov)
    vertical_bias_time_constant: float = field(default=20.0, metadata=_POSITIVE)  # s


@dataclass(frozen=True, slots=True)
class VehicleConfig:
    name: str = "sih_quadx"
    airframe: Airframe = Airframe()
    rotors: Rotors = Rotors()
    attitude: AttitudeGains = AttitudeGains()
    rate: RateGains = RateGains()
    position: PositionGains = PositionGains()
    loops: LoopRates = LoopRates()
    wind: Wind = Wind()
    estimator: Estimator = Estimator()

    @property
    def hover_thrust(self) -> float:
        """Normalised collective that balances gravity: ``m g / (4 T_max)`` with the linear SIH thrust model."""
        return self.airframe.mass * self.airframe.gravity / (4.0 * self.rotors.max_thrust)


def load_vehicle(path: str | Path) -> VehicleConfig:
    """Read a TOML vehicle file over the defaults; any problem raises :class:`VehicleFileError` (one line)."""
    path = Path(path)
    try:
        with path.open("rb") as f:
            data = tomllib.load(f)
    except OSError as e:
        raise VehicleFileError(f"{path}: cannot read: {e.strerror or e}") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
        raise VehicleFileError(f"{path}: not valid TOML: {e}") from None
    config = _build(VehicleConfig, data, VehicleConfig(), path, "")
    _check_consistency(config, path)
    return config


def _build(cls: type, data: dict[str, Any], base: Any, path: Path, prefix: str) -> Any:
    hints = typing.get_type_hints(cls)
    known = {f.name: f for f in dataclasses.fields(cls)}
    changes: dict[str, Any] = {}
    for key, value in data.items():
        name = f"{prefix}{key}"
        if key not in known:
            raise VehicleFileError(f"{path}: {name}: unknown key (expected one of {', '.join(known)})")
        hint = hints[key]
        current = getattr(base, key)
        if dataclasses.is_dataclass(hint):
            if not isinstance(value, dict):
                raise VehicleFileError(f"{path}: {name}: expected a table")
            changes[key] = _build(hint, value, current, path, f"{name}.")
        else:
            changes[key] = _leaf(hint, value, known[key].metadata, path, name)
    return dataclasses.replace(base, **changes)


def _leaf(hint: Any, value: Any, meta: Any, path: Path, name: str) -> Any:
    if hint is bool:
        if not isinstance(value, bool):
            raise VehicleFileError(f"{path}: {name}: expected true or false, got {type(value).__name__}")
        return value
    if hint is str:
        if not isinstance(value, str) or not value:
            raise VehicleFileError(f"{path}: {name}: expected a non-empty string")
        return value
    if hint is float:
        return _number(value, meta, path, name)
    if hint == Vec3:
        if not isinstance(value, list) or len(value) != 3:
            raise VehicleFileError(f"{path}: {name}: expected an array of 3 numbers")
        return tuple(_number(v, meta, path, name) for v in value)
    raise TypeError(f"no TOML reader for field type {hint!r}")  # a new field type needs a branch here


def _number(value: Any, meta: Any, path: Path, name: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise VehicleFileError(f"{path}: {name}: expected a number, got {type(value).__name__}")
    x = float(value)
    if not math.isfinite(x):
        raise VehicleFileError(f"{path}: {name}: must be finite, got {x}")
    if x < 0.0 and not meta.get("signed"):
        raise VehicleFileError(f"{path}: {name}: must not be negative, got {x}")
    if x == 0.0 and meta.get("positive"):
        raise VehicleFileError(f"{path}: {name}: must be positive, got {x}")
    return x


def _check_consistency(config: VehicleConfig, path: Path) -> None:
    loops = config.loops
    for loop in ("rate", "attitude", "position"):
        ratio = loops.physics / getattr(loops, loop)
        if ratio < 1.0 - 1e-9 or abs(ratio - round(ratio)) > 1e-6:
            raise VehicleFileError(f"{path}: loops.{loop}: must divide loops.physics ({loops.physics:g} Hz)")
    if config.attitude.yaw_weight > 1.0:
        raise VehicleFileError(f"{path}: attitude.yaw_weight: must be within 0..1")
    pos = config.position
    if not pos.thrust_min < pos.thrust_max <= 1.0:
        raise VehicleFileError(f"{path}: position.thrust_max: need thrust_min < thrust_max <= 1")
    if not pos.tilt_max < 90.0:
        raise VehicleFileError(f"{path}: position.tilt_max: must be below 90 deg")
    if config.hover_thrust >= pos.thrust_max:
        raise VehicleFileError(f"{path}: rotors.max_thrust: the rotors cannot lift airframe.mass")
