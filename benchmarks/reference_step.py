"""Cost of sampling the reference generators in CPython: ``python benchmarks/reference_step.py [--json]``.

Prints microseconds per ``sample(t)`` (median over repeats, after a warm-up) for a 10-waypoint minimum-snap
trajectory (the figure that matters: it runs once per control step), the same facing its velocity and entered
through a blend, and the closed-form generators; then milliseconds to build the minimum-snap trajectory (QP solve
and time allocation, done once per segment). Sample times cycle over the whole trajectory so every segment is hit.
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import timeit

from offboard.geometry import IDENTITY
from offboard.reference import TrajectoryPoint
from offboard.trajectory import Flip, YawRate, blend_from, cdc_helix, face_velocity, line
from offboard_bench.measure import cycling_sampler, minimum_snap_trajectory, per_call_s


def generators() -> dict[str, object]:
    snap = minimum_snap_trajectory()
    return {
        "minimum_snap": snap,
        "minimum_snap+face_velocity": face_velocity(snap),
        "minimum_snap+blend": blend_from(TrajectoryPoint(x=(0.3, 0.0, -2.0), v=(0.5, 0.0, 0.0)), snap, 2.0),
        "line": line((0.0, 0.0, 0.0), (10.0, 2.0, -3.0), duration=8.0),
        "cdc_helix+yaw_rate": YawRate(cdc_helix(20.0), 0.0, math.pi),
        "flip": Flip(IDENTITY, (0.0, 1.0, 0.0), 2.0 * math.pi, 1.0),
    }


def measure(number: int = 20_000, repeats: int = 7) -> dict[str, float]:
    """Median microseconds per sample of each generator, and milliseconds per minimum-snap build."""
    results = {}
    for name, traj in generators().items():
        runs = per_call_s(cycling_sampler(traj), number, repeats)
        results[f"{name}_us_per_sample"] = statistics.median(runs) * 1e6
    builds = timeit.repeat(minimum_snap_trajectory, number=5, repeat=repeats)
    results["minimum_snap_build_ms"] = statistics.median(builds) / 5 * 1e3
    return results


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true", help="print {name: figure}")
    parser.add_argument("--number", type=int, default=20_000, help="samples per repeat")
    parser.add_argument("--repeats", type=int, default=7)
    args = parser.parse_args()
    results = measure(args.number, args.repeats)
    if args.json:
        print(json.dumps({k: round(v, 3) for k, v in results.items()}))
    else:
        for name, value in results.items():
            unit = "ms/build" if name.endswith("_ms") else "us/sample"
            label = name.removesuffix("_us_per_sample").removesuffix("_ms")
            print(f"{label:<28} {value:8.2f} {unit}")


if __name__ == "__main__":
    main()
