"""Simulator speed: ``python benchmarks/stub_physics.py [--json]``.

Prints physics steps per second of ``rigid_body.step`` alone and of the whole ``Plant`` (motor lag, forces, ground,
gusts and the inner loops at their default rates) in each command mode, best of several repeats (the machine is
shared, so the best run is the least disturbed one). The plant target is 20,000 steps/s; ``offboard bench`` reports
``plant_attitude`` (the command offboard flight gives) as its median and best.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from collections.abc import Callable

from offboard_bench.measure import attitude_command, plant_steps_per_s
from sitl_stub import quat
from sitl_stub.plant import Command, Plant, PositionCommand, RateCommand
from sitl_stub.rigid_body import BodyState, MassProperties, step
from sitl_stub.vehicle import VehicleConfig, Wind

REPEATS = 5
SIM_SECONDS = 2.0


def rigid_body_rate() -> float:
    mp = MassProperties(1.0, (0.025, 0.025, 0.030))
    n = 20_000
    best = math.inf
    for _ in range(REPEATS):
        s = BodyState(p=(0.0, 0.0, -10.0), q=quat.from_euler(0.1, -0.2, 0.3), w=(0.5, -0.3, 0.2))
        t0 = time.perf_counter()
        for _ in range(n):
            s = step(s, (0.0, 0.0, -9.0), (0.01, -0.02, 0.003), mp, 0.001, (0.1, 0.0, -0.2))
        best = min(best, time.perf_counter() - t0)
    return n / best


def plant_rate(make_command: Callable[[Plant], Command], gusts: bool) -> float:
    config = VehicleConfig()
    if gusts:
        config = VehicleConfig(wind=Wind(velocity=(2.0, 1.0, 0.0), gust_std=1.0))
    return max(plant_steps_per_s(make_command, config, SIM_SECONDS, REPEATS))


CASES: dict[str, tuple[Callable[[Plant], Command], bool]] = {
    "plant_attitude": (attitude_command, False),
    "plant_rates": (lambda p: RateCommand((0.3, math.nan, -0.2), p.hover_thrust), False),
    "plant_position": (lambda p: PositionCommand((3.0, -2.0, -45.0)), False),
    "plant_position_gusts": (lambda p: PositionCommand((3.0, -2.0, -45.0)), True),
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true", help="print one JSON object instead of a table")
    args = parser.parse_args()
    results = {"rigid_body_step": rigid_body_rate()}
    results.update({name: plant_rate(make, gusts) for name, (make, gusts) in CASES.items()})
    if args.json:
        print(json.dumps({k: round(v) for k, v in results.items()}))
        return
    loops = VehicleConfig().loops
    print(
        f"physics {loops.physics:g} Hz, rate loop {loops.rate:g} Hz, attitude {loops.attitude:g} Hz, "
        f"position {loops.position:g} Hz"
    )
    for name, rate in results.items():
        print(f"{name:22s} {rate:10,.0f} steps/s  ({1e6 / rate:6.1f} us/step, {rate / loops.physics:5.1f}x real time)")


if __name__ == "__main__":
    main()
