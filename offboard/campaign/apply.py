"""A flight's parameters applied: to the plan (output, controller gains), to the simulated vehicle (a vehicle TOML
for ``sitl-stub --vehicle``: mass, inertia, hover thrust, drag, rotor lag, wind and gusts) and to the link (the
simulator's faults). Pure.

The plan's own ``[vehicle]`` (what the app believes) is never touched, so a perturbation of the simulated vehicle
is a model error the controller must live with. ``hover_thrust_scale`` s divides every rotor's maximum thrust and
torque by s: the collective that holds the (possibly scaled) weight becomes s times what it was, while the plan
still believes the old value.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from typing import Any

from offboard.campaign.spec import GAIN_AXES, Value
from offboard.plan.model import ControllerSettings, Plan, default_integral
from sitl_stub.vehicle import VehicleConfig

FAULT_AXES = ("loss", "latency", "jitter")
_GAIN_FIELDS = ("k_x", "k_v", "k_R", "k_Omega")  # of Gains; the other gain axes are the integral's


def plan_for(plan: Plan, params: Mapping[str, Value]) -> Plan:
    """``plan`` with the flight's output and controller gains."""
    if "output" in params:
        plan = plan.with_output(str(params["output"]))  # type: ignore[arg-type]
    return dataclasses.replace(plan, controller=controller_for(plan, params))


def controller_for(plan: Plan, params: Mapping[str, Value]) -> ControllerSettings:
    """The plan's controller settings with the gains in ``params`` (each a scalar for all three axes). The
    integral terms start from the plan's integral action, or the default one if the plan has none; ``k_i`` 0
    turns it off."""
    controller = plan.controller
    triple = {k: (float(params[k]),) * 3 for k in GAIN_AXES if k in params}
    gains = dataclasses.replace(controller.gains, **{k: v for k, v in triple.items() if k in _GAIN_FIELDS})
    integral = controller.integral
    if any(k in params for k in ("k_i", "c_i", "i_max")):
        base = integral or default_integral(plan.vehicle.mass, plan.vehicle.g)
        integral = dataclasses.replace(
            base,
            k_i=triple.get("k_i", base.k_i),
            c1=float(params.get("c_i", base.c1)),
            max_force=triple.get("i_max", base.max_force),
        )
        if not any(k > 0.0 for k in integral.k_i):
            integral = None
    return dataclasses.replace(controller, gains=gains, integral=integral)


def vehicle_for(base: VehicleConfig, params: Mapping[str, Value]) -> VehicleConfig:
    """The simulated vehicle of one flight: ``base`` with the flight's scales and wind."""
    scale = {k: float(params.get(f"{k}_scale", 1.0)) for k in ("mass", "inertia", "hover_thrust", "drag")}
    tau = float(params.get("rotor_time_constant_scale", 1.0))
    a, r, w = base.airframe, base.rotors, base.wind
    speed = float(params.get("wind_speed", 0.0))
    heading = math.radians(float(params.get("wind_direction", 0.0)))
    # Wind from the north (0°) blows towards the south: the air moves along -(cos, sin) of where it comes from.
    velocity = (-speed * math.cos(heading), -speed * math.sin(heading), 0.0) if "wind_speed" in params else w.velocity
    return dataclasses.replace(
        base,
        airframe=dataclasses.replace(
            a,
            mass=a.mass * scale["mass"],
            inertia=tuple(j * scale["inertia"] for j in a.inertia),  # type: ignore[arg-type]
            linear_drag=a.linear_drag * scale["drag"],
        ),
        rotors=dataclasses.replace(
            r,
            max_thrust=r.max_thrust / scale["hover_thrust"],
            max_torque=r.max_torque / scale["hover_thrust"],
            time_constant=r.time_constant * tau,
        ),
        wind=dataclasses.replace(
            w,
            velocity=velocity,
            gust_std=float(params.get("gust_std", w.gust_std)),
            gust_time_constant=float(params.get("gust_time_constant", w.gust_time_constant)),
        ),
    )


def vehicle_toml(config: VehicleConfig) -> str:
    """``config`` as a complete vehicle file (every field, so that the file alone gives the same vehicle)."""
    lines: list[str] = []
    _toml_table(dataclasses.asdict(config), "", lines)
    return "\n".join(lines) + "\n"


def faults_for(params: Mapping[str, Value]) -> dict[str, str]:
    """The simulator's link faults (``sitl-stub --loss/--latency/--jitter``), each the same both ways (telemetry
    sampled at T is acted on at T + 2 latency + 4 ms, docs/faults.md), values spelled exactly."""
    return {key: repr(float(params[key])) for key in FAULT_AXES if key in params}


def _toml_table(table: Mapping[str, Any], name: str, lines: list[str]) -> None:
    if name:
        lines.append(f"\n[{name}]")
    subtables = {k: v for k, v in table.items() if isinstance(v, dict)}
    for key, value in table.items():
        if key not in subtables:
            lines.append(f"{key} = {toml_value(value)}")
    for key, value in subtables.items():
        _toml_table(value, f"{name}.{key}" if name else key, lines)


def toml_value(value: Any) -> str:
    """A TOML literal for a boolean, string, number or array of them."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, list | tuple):
        return "[" + ", ".join(toml_value(v) for v in value) + "]"
    return repr(value)  # int, or a float that round-trips exactly


__all__ = ["FAULT_AXES", "controller_for", "faults_for", "plan_for", "toml_value", "vehicle_for", "vehicle_toml"]
