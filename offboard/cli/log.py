"""``offboard log merge FLIGHT.mcap PX4.ulg -o MERGED.mcap``: PX4's own log (ULog) beside the flight log, on its
timeline, in one MCAP for Foxglove and ``offboard replay`` (see :mod:`offboard.log.ulog` and docs/logs.md).

Exit codes: 0 merged; 2 bad input (a missing, non-MCAP or non-ULog file, a truncated ULog, logs of different
flights, pyulog not installed), with one line on stderr naming the file.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from offboard.cli import UserError
from offboard.cli.replay import _open
from offboard.log.ulog import TRUTH, TRUTH_POSE, merge, read_ulog

_SUSPECT_M = 0.5  # the same flight on one clock matches to millimetres (the position's own age); metres do not


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "log",
        help="merge PX4's ULog into a flight log",
        description="Work on flight logs. merge: write a copy of a flight log with PX4's own topics (estimate, SIH "
        "ground truth, the setpoints PX4 used, actuator outputs, failsafe flags, ...) from its ULog on the "
        "flight's timeline.",
    )
    actions = parser.add_subparsers(dest="log_command", required=True, metavar="ACTION")
    m = actions.add_parser(
        "merge",
        help="add PX4's ULog topics and ground truth to a flight log",
        description="Write MERGED.mcap: everything of FLIGHT.mcap plus PX4's topics from PX4.ulg under /px4/..., "
        f"and SIH's ground truth as {TRUTH} (offboard.VehicleState) and {TRUTH_POSE} (for the 3-D panel). "
        "offboard replay MERGED.mcap then reports the position error against the truth too. Needs pyulog "
        "(pip install -e '.[px4]').",
    )
    m.add_argument("flight", metavar="FLIGHT.mcap", type=Path, help="flight log written by offboard fly")
    m.add_argument("ulog", metavar="PX4.ulg", type=Path, help="PX4's log of the same flight (its log/ folder)")
    m.add_argument("-o", "--output", metavar="MERGED.mcap", type=Path, required=True, help="merged log to write")
    m.set_defaults(func=_merge)


def _merge(args: argparse.Namespace) -> int:
    try:
        import pyulog  # noqa: F401  (only to say how to get it; offboard.log.ulog imports it when it reads)
    except ImportError:
        raise UserError("reading PX4's ULog needs pyulog, which is not installed: pip install -e '.[px4]'") from None
    out = args.output.resolve()
    for given in (args.flight, args.ulog):
        if out == given.resolve():
            raise UserError(f"-o {args.output}: is an input file; write the merged log to another file")
    flight = _open(args.flight)
    result = merge(flight, read_ulog(args.ulog), args.output)
    px4 = [(topic, n) for topic, n in result.channels if topic not in (TRUTH, TRUTH_POSE)]
    print(f"merged: {result.output}")
    print(f"flight: {result.flight_messages} messages from {args.flight}")
    print(
        f"px4: {len(px4)} topics, {sum(n for _, n in px4)} messages from {args.ulog} "
        f"(its clock ran at {1.0 / result.clock_rate:.3g}x the log's)"
    )
    if result.truth_frame is not None:
        print(f"truth: {result.truth_samples} samples in {result.truth_frame} ({TRUTH}, {TRUTH_POSE})")
    else:
        print("truth: none (no vehicle_local_position_groundtruth in the ULog: not a SIH flight)")
    if result.estimate_match_m is not None:
        print(
            "check: the flight's /vehicle/state position vs PX4's vehicle_local_position at the same vehicle "
            f"times: {result.estimate_match_m * 1e3:.1f} mm median"
        )
        if result.estimate_match_m > _SUSPECT_M:
            print(
                f"offboard: warning: {args.ulog}: PX4's position estimate differs from the flight's by "
                f"{result.estimate_match_m:.2f} m (median): the two logs may not be of the same flight",
                file=sys.stderr,
            )
    return 0


__all__ = ["register"]
