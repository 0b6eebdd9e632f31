"""The stub's parameters, named and typed as PX4's, and their MAVLink encoding.

Every parameter a PX4 v1.15 SITL with SIH's quadrotor has (``px4_params.csv``: the 905 it listed, with its values),
so that a ground station or a script finds the names it knows. The stub acts on three kinds of them: the
commander's (COM_*, MIS_*, MPC_* speeds, NAV_ACC_RAD, RTL_*), switches of the MAVLink side (MAV_FWDEXTSP,
SYS_FAILURE_EN), and the vehicle's (SIH_* airframe and rotors, MC_* and MPC_* gains, IMU_* filters), which are
fields of :class:`~sitl_stub.vehicle.VehicleConfig` (:data:`ACTED`). A vehicle parameter rebuilds the plant, so it
can only change while disarmed; the others act at once. Every other parameter keeps PX4's value, takes a new one and
answers with it, and changes nothing (docs/fidelity.md).

On the wire PX4 encodes parameters *bytewise*: PARAM_VALUE.param_value holds the raw 4 bytes of an INT32 or REAL32,
and PARAM_SET's bytes are stored as they come, read as the parameter's own type (``param_set(param, &value)``).
"""

from __future__ import annotations

import csv
import dataclasses
import importlib.resources
import math
import struct
import typing
from dataclasses import dataclass
from enum import IntEnum
from typing import Any

from sitl_stub.commander import Settings
from sitl_stub.vehicle import VehicleConfig

_INT = struct.Struct("<i")
_FLOAT = struct.Struct("<f")


class ParamType(IntEnum):
    """MAV_PARAM_TYPE of the parameters PX4 has."""

    INT32 = 6
    REAL32 = 9


@dataclass(frozen=True, slots=True)
class ParamSpec:
    """One parameter: its PX4 name, type, and what it sets: a commander Settings field, a VehicleConfig path such
    as ``("rate", "roll", "p")`` (where its boot value comes from), both, or neither (a default of its own)."""

    name: str
    type: ParamType
    setting: str | None = None
    vehicle: tuple[str, ...] | None = None
    default: float = 0.0


def _real(name: str, *, setting: str | None = None, vehicle: str | None = None, default: float = 0.0) -> ParamSpec:
    return ParamSpec(name, ParamType.REAL32, setting, tuple(vehicle.split(".")) if vehicle else None, default)


def _int(name: str, *, setting: str | None = None, default: int = 0) -> ParamSpec:
    return ParamSpec(name, ParamType.INT32, setting, None, float(default))


ACTED: tuple[ParamSpec, ...] = (
    _real("COM_DISARM_LAND", setting="disarm_land"),
    _real("COM_DISARM_PRFLT", setting="disarm_preflight"),
    _int("COM_OBL_RC_ACT", setting="offboard_loss_action"),
    _real("COM_OF_LOSS_T", setting="offboard_loss_timeout"),
    _real("IMU_DGYRO_CUTOFF", vehicle="rate.dgyro_cutoff"),
    _real("IMU_GYRO_CUTOFF", vehicle="rate.gyro_cutoff"),
    _int("MAV_FWDEXTSP", default=1),
    _int("MAV_SYS_ID", default=1),  # the vehicle's system id; as on PX4, a new value would act after a reboot
    _real("MC_PITCHRATE_D", vehicle="rate.pitch.d"),
    _real("MC_PITCHRATE_FF", vehicle="rate.pitch.ff"),
    _real("MC_PITCHRATE_I", vehicle="rate.pitch.i"),
    _real("MC_PITCHRATE_K", vehicle="rate.pitch.k"),
    _real("MC_PITCHRATE_MAX", vehicle="attitude.pitch_rate_max"),
    _real("MC_PITCHRATE_P", vehicle="rate.pitch.p"),
    _real("MC_PITCH_P", vehicle="attitude.pitch_p"),
    _real("MC_PR_INT_LIM", vehicle="rate.pitch.int_lim"),
    _real("MC_ROLLRATE_D", vehicle="rate.roll.d"),
    _real("MC_ROLLRATE_FF", vehicle="rate.roll.ff"),
    _real("MC_ROLLRATE_I", vehicle="rate.roll.i"),
    _real("MC_ROLLRATE_K", vehicle="rate.roll.k"),
    _real("MC_ROLLRATE_MAX", vehicle="attitude.roll_rate_max"),
    _real("MC_ROLLRATE_P", vehicle="rate.roll.p"),
    _real("MC_ROLL_P", vehicle="attitude.roll_p"),
    _real("MC_RR_INT_LIM", vehicle="rate.roll.int_lim"),
    _real("MC_YAWRATE_D", vehicle="rate.yaw.d"),
    _real("MC_YAWRATE_FF", vehicle="rate.yaw.ff"),
    _real("MC_YAWRATE_I", vehicle="rate.yaw.i"),
    _real("MC_YAWRATE_K", vehicle="rate.yaw.k"),
    _real("MC_YAWRATE_MAX", vehicle="attitude.yaw_rate_max"),
    _real("MC_YAWRATE_P", vehicle="rate.yaw.p"),
    _real("MC_YAW_P", vehicle="attitude.yaw_p"),
    _real("MC_YAW_WEIGHT", vehicle="attitude.yaw_weight"),
    _real("MC_YR_INT_LIM", vehicle="rate.yaw.int_lim"),
    _real("MIS_TAKEOFF_ALT", setting="takeoff_altitude"),
    _real("MPC_LAND_ALT1", setting="land_alt1"),
    _real("MPC_LAND_ALT2", setting="land_alt2"),
    _real("MPC_LAND_ALT3", setting="land_alt3"),
    _real("MPC_LAND_CRWL", setting="land_crawl"),
    _real("MPC_LAND_SPEED", setting="land_speed", vehicle="position.land_speed"),
    _real("MPC_THR_HOVER", setting="manual_thrust"),
    _real("MPC_THR_MAX", vehicle="position.thrust_max"),
    _real("MPC_THR_MIN", vehicle="position.thrust_min"),
    _real("MPC_THR_XY_MARG", vehicle="position.thrust_xy_margin"),
    _real("MPC_TILTMAX_AIR", vehicle="position.tilt_max"),
    _real("MPC_TKO_SPEED", setting="takeoff_speed", vehicle="position.takeoff_speed"),
    _real("MPC_XY_CRUISE", setting="cruise_speed"),
    _real("MPC_XY_P", vehicle="position.xy_p"),
    _real("MPC_XY_VEL_D_ACC", vehicle="position.xy_vel_d"),
    _real("MPC_XY_VEL_I_ACC", vehicle="position.xy_vel_i"),
    _real("MPC_XY_VEL_MAX", vehicle="position.xy_vel_max"),
    _real("MPC_XY_VEL_P_ACC", vehicle="position.xy_vel_p"),
    _real("MPC_Z_P", vehicle="position.z_p"),
    _real("MPC_Z_VEL_D_ACC", vehicle="position.z_vel_d"),
    _real("MPC_Z_VEL_I_ACC", vehicle="position.z_vel_i"),
    _real("MPC_Z_VEL_MAX_DN", setting="descent_speed_max", vehicle="position.z_vel_max_down"),
    _real("MPC_Z_VEL_MAX_UP", vehicle="position.z_vel_max_up"),
    _real("MPC_Z_VEL_P_ACC", vehicle="position.z_vel_p"),
    _real("MPC_Z_V_AUTO_UP", setting="auto_climb_speed"),
    _real("NAV_ACC_RAD", setting="acceptance_radius"),
    _int("RTL_CONE_ANG", setting="rtl_cone_angle"),
    _real("RTL_MIN_DIST", setting="rtl_min_dist"),
    _real("RTL_RETURN_ALT", setting="rtl_return_altitude"),
    _real("SIH_IXX", vehicle="airframe.inertia.0"),
    _real("SIH_IYY", vehicle="airframe.inertia.1"),
    _real("SIH_IZZ", vehicle="airframe.inertia.2"),
    _real("SIH_KDV", vehicle="airframe.linear_drag"),
    _real("SIH_KDW", vehicle="airframe.angular_damping"),
    _real("SIH_L_PITCH", vehicle="rotors.arm_pitch"),
    _real("SIH_L_ROLL", vehicle="rotors.arm_roll"),
    _real("SIH_MASS", vehicle="airframe.mass"),
    _real("SIH_Q_MAX", vehicle="rotors.max_torque"),
    _real("SIH_T_MAX", vehicle="rotors.max_thrust"),
    _real("SIH_T_TAU", vehicle="rotors.time_constant"),
    _int("SYS_FAILURE_EN", default=0),
)
"""The parameters the stub acts on; their values come from the vehicle and the commander's settings."""

PX4_TABLE = "px4_params.csv"
"""PX4 v1.15 SITL's parameters (SIH quadrotor, airframe 10040, real time, stock): name, MAV_PARAM_TYPE, value, as
PARAM_REQUEST_LIST gave them."""


def px4_specs() -> tuple[ParamSpec, ...]:
    """The parameters of :data:`PX4_TABLE`, each with PX4's value as its default."""
    text = importlib.resources.files("sitl_stub").joinpath(PX4_TABLE).read_text(encoding="ascii")
    rows = csv.reader(line for line in text.splitlines() if line and not line.startswith("#"))
    return tuple(ParamSpec(name, ParamType(int(kind)), default=float(value)) for name, kind, value in rows)


def _merged(table: tuple[ParamSpec, ...], acted: tuple[ParamSpec, ...]) -> tuple[ParamSpec, ...]:
    by_name = {spec.name: spec for spec in table} | {spec.name: spec for spec in acted}
    return tuple(by_name[name] for name in sorted(by_name))


SPECS: tuple[ParamSpec, ...] = _merged(px4_specs(), ACTED)
"""Every parameter, in PX4's order (sorted by name); the index is PARAM_VALUE.param_index."""

_INDEX = {spec.name: i for i, spec in enumerate(SPECS)}


def _get_path(obj: Any, path: tuple[str, ...]) -> float:
    for part in path:
        obj = obj[int(part)] if part.isdigit() else getattr(obj, part)
    return float(obj)


def _set_path(obj: Any, path: tuple[str, ...], value: float) -> Any:
    head, rest = path[0], path[1:]
    if head.isdigit():
        items = list(obj)
        items[int(head)] = value
        return tuple(items)
    inner = getattr(obj, head)
    return dataclasses.replace(obj, **{head: _set_path(inner, rest, value) if rest else value})


def encode_value(value: float, kind: ParamType) -> float:
    """PARAM_VALUE.param_value for ``value``: an INT32's bytes reinterpreted as a float (bytewise)."""
    return _FLOAT.unpack(_INT.pack(int(value)))[0] if kind is ParamType.INT32 else value


def decode_value(raw: float, kind: ParamType) -> float:
    """The value PARAM_SET's float carries for a parameter of type ``kind`` (bytewise)."""
    return float(_INT.unpack(_FLOAT.pack(raw))[0]) if kind is ParamType.INT32 else _FLOAT.unpack(_FLOAT.pack(raw))[0]


@dataclass(frozen=True, slots=True)
class Params:
    """Current values, in :data:`SPECS` order, and what they configure."""

    values: tuple[float, ...]

    @staticmethod
    def defaults(vehicle: VehicleConfig, settings: Settings) -> Params:
        """The values a vehicle and commander settings imply (the stub's boot parameters)."""
        values = []
        for spec in SPECS:
            if spec.vehicle is not None:
                values.append(_get_path(vehicle, spec.vehicle))
            elif spec.setting is not None:
                values.append(float(getattr(settings, spec.setting)))
            else:
                values.append(spec.default)
        return Params(tuple(values))

    def with_sysid(self, sysid: int) -> Params:
        return self.with_value(_INDEX["MAV_SYS_ID"], float(sysid))

    def __len__(self) -> int:
        return len(self.values)

    def index(self, name: str) -> int | None:
        return _INDEX.get(name)

    def get(self, name: str) -> float:
        return self.values[_INDEX[name]]

    def with_value(self, index: int, value: float) -> Params:
        values = list(self.values)
        values[index] = value
        return Params(tuple(values))

    def settings(self, base: Settings) -> Settings:
        """``base`` with the commander parameters' values."""
        changes = {}
        for spec, value in zip(SPECS, self.values, strict=True):
            if spec.setting is not None:
                changes[spec.setting] = int(value) if spec.type is ParamType.INT32 else value
        return dataclasses.replace(base, **changes)

    def vehicle(self, base: VehicleConfig) -> VehicleConfig:
        """``base`` with the vehicle parameters' values."""
        config = base
        for spec, value in zip(SPECS, self.values, strict=True):
            if spec.vehicle is not None and _get_path(config, spec.vehicle) != value:
                config = _set_path(config, spec.vehicle, value)
        return config


def invalid_reason(spec: ParamSpec, value: float) -> str | None:
    """Why ``value`` cannot be taken for ``spec``, or None. Vehicle values obey the vehicle file's rules (field
    metadata: no negatives unless "signed", no zero where "positive")."""
    if not math.isfinite(value):
        return "not a finite number"
    if spec.vehicle is None:
        return None
    meta = _vehicle_field(spec.vehicle).metadata
    if value < 0.0 and not meta.get("signed"):
        return "must not be negative"
    if value == 0.0 and meta.get("positive"):
        return "must be positive"
    return None


def _vehicle_field(path: tuple[str, ...]) -> dataclasses.Field:
    cls: Any = VehicleConfig
    found = None
    for part in path:
        if part.isdigit():
            break
        found = next(f for f in dataclasses.fields(cls) if f.name == part)
        cls = typing.get_type_hints(cls)[part]
    assert found is not None
    return found
