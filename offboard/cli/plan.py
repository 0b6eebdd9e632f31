"""``offboard plan check PLAN`` and ``offboard plan show PLAN [--plot FILE.png]``: validate a flight plan before
anything flies, and look at it.

Both load the plan (TOML or QGroundControl ``.plan``), fly it nominally (``offboard.plan.feasibility``) and print
one row per segment: how it ends, its nominal duration and its peak speed, acceleration, tilt, thrust and (attitude
segments) body rate. Exit 0 when the plan is valid and within the vehicle's limits, 2 otherwise, with one line on
stderr naming the file, the segment and the figure that breaks the limit.
"""

from __future__ import annotations

import argparse
import math

from offboard.cli import UserError
from offboard.plan import PlanCheck, check_plan, load_plan


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "plan",
        help="check or show a flight plan",
        description="Validate a flight plan against the vehicle's limits before anything flies (check), or print "
        "its segments and plot its path (show). Exit 0 if the plan is valid, 2 if not.",
    )
    actions = parser.add_subparsers(dest="plan_command", required=True, metavar="ACTION")
    check = actions.add_parser("check", help="validate a plan against the vehicle's limits (exit 0 valid, 2 not)")
    check.add_argument("plan", metavar="PLAN", help="flight plan (.toml or QGroundControl .plan)")
    check.set_defaults(func=_check)
    show = actions.add_parser("show", help="print a plan's segments and plot its path")
    show.add_argument("plan", metavar="PLAN", help="flight plan (.toml or QGroundControl .plan)")
    show.add_argument("--plot", metavar="FILE.png", help="write top and side views of the path and its speed")
    show.set_defaults(func=_show)


def _checked(path: str) -> PlanCheck:
    return check_plan(load_plan(path))


def _refuse_if_infeasible(result: PlanCheck) -> int:
    if result.ok:
        return 0
    more = len(result.violations) - 1
    extra = f" (and {more} more problem{'s' if more > 1 else ''})" if more else ""
    raise UserError(f"{result.plan.source}: {result.violations[0]}{extra}")


def _check(args: argparse.Namespace) -> int:
    result = _checked(args.plan)
    print(format_table(result))
    return _refuse_if_infeasible(result)


def _show(args: argparse.Namespace) -> int:
    result = _checked(args.plan)
    print(format_table(result))
    plan = result.plan
    v, lim = plan.vehicle, plan.limits
    print(
        f"vehicle: {v.mass:g} kg, max thrust {v.max_thrust:.1f} N (hover {v.hover_thrust:.3f}), "
        f"output {plan.controller.output}, frame {plan.frame}"
    )
    fence = lim.geofence.describe() if lim.geofence else "no horizontal geofence"
    print(
        f"limits: {lim.max_speed:g} m/s, {lim.max_accel:g} m/s², tilt {math.degrees(lim.max_tilt):g}°, "
        f"altitude {lim.min_altitude:g}..{lim.max_altitude:g} m, {fence}"
    )
    if args.plot:
        from offboard.plan.plot import plot_plan

        try:
            plot_plan(result, args.plot)
        except OSError as exc:
            raise UserError(f"{args.plot}: cannot write the plot: {exc.strerror or exc}") from None
        print(f"plot: {args.plot}")
    return _refuse_if_infeasible(result)


def format_table(result: PlanCheck) -> str:
    """The segments of a checked plan as a fixed-width table (SI units, degrees)."""
    plan = result.plan
    status = "feasible" if result.ok else "NOT feasible"
    lines = [
        f"{plan.name} ({plan.source}): {len(plan.segments)} segments, {result.duration:.1f} s nominal, {status}",
        f"{'#':>3}  {'segment':<20} {'mode':<9} {'ends by':<9} {'time s':>7} {'speed m/s':>9} {'accel m/s²':>10} "
        f"{'tilt °':>7} {'thrust N':>8} {'rate °/s':>8}",
    ]
    for s in result.segments:
        rate = f"{math.degrees(s.peak_rate):8.0f}" if s.peak_rate is not None else f"{'-':>8}"
        lines.append(
            f"{s.index + 1:>3}  {s.name[:20]:<20} {s.mode:<9} {s.ends_by:<9} {s.duration:7.1f} {s.peak_speed:9.2f} "
            f"{s.peak_accel:10.2f} {math.degrees(s.peak_tilt):7.1f} {s.peak_thrust:8.1f} {rate}"
        )
    if len(result.segments) < len(plan.segments):
        lines.append(f"  (segments {len(result.segments) + 1}.. not checked: see the error)")
    return "\n".join(lines)
