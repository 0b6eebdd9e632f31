"""Cost of one geometric-controller step in CPython, per mode: ``python benchmarks/controller_step.py [--json]``.

Prints microseconds per call (median over repeats, after a warm-up) for the position mode (with the full analytic
Omega_c chain), the velocity mode and the attitude mode, on the tilted, rotating vehicle away from its reference of
``offboard bench`` (``offboard_bench.measure.STATE``), so that no branch is trivial. ``offboard bench`` reports the
position mode together with the setpoint mapping.
"""

from __future__ import annotations

import argparse
import json
import statistics
from collections.abc import Callable

from offboard.control.lee import LEE2010_GAINS, LEE2010_VEHICLE, attitude_control, position_control, velocity_control
from offboard.geometry import so3_exp
from offboard.reference import AttitudePoint
from offboard_bench.measure import STATE, TRAJECTORY, per_call_s

ATTITUDE = AttitudePoint(so3_exp((0.0, 1.2, 0.0)), (0.0, 6.283, 0.0), (0.0, 0.5, 0.0))

MODES: dict[str, Callable[[], object]] = {
    "position": lambda: position_control(STATE, TRAJECTORY, LEE2010_VEHICLE, LEE2010_GAINS),
    "velocity": lambda: velocity_control(STATE, TRAJECTORY, LEE2010_VEHICLE, LEE2010_GAINS),
    "attitude": lambda: attitude_control(STATE, ATTITUDE, 42.0, LEE2010_VEHICLE, LEE2010_GAINS),
}


def measure(number: int = 20_000, repeats: int = 7) -> dict[str, float]:
    """Median microseconds per call of each mode."""
    return {name: statistics.median(per_call_s(call, number, repeats)) * 1e6 for name, call in MODES.items()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true", help="print {mode: microseconds per step}")
    parser.add_argument("--number", type=int, default=20_000, help="calls per repeat")
    parser.add_argument("--repeats", type=int, default=7)
    args = parser.parse_args()
    results = measure(args.number, args.repeats)
    if args.json:
        print(json.dumps({f"{k}_us_per_step": round(v, 3) for k, v in results.items()}))
    else:
        for name, us in results.items():
            print(f"{name:<9} {us:7.2f} us/step")


if __name__ == "__main__":
    main()
