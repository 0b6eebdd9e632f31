"""``offboard replay LOG``: the summary of a flight log, and on request a plot of it, a re-run of the controller on its
telemetry (also with changed gains or another plan), and a re-stream of its MAVLink to a ground station.

Exit codes: 0 done (also for a log a crash cut off: a warning says how much was recovered); 2 bad input (a missing,
empty or non-MCAP file, a bad option); 130 interrupted.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import math
import sys
import warnings
from pathlib import Path
from typing import TYPE_CHECKING

from offboard.cli import UserError
from offboard.link.url import LinkUrl, parse_url
from offboard.log.plot import new_figure, plot_flight
from offboard.log.reader import FlightLog, open_log
from offboard.log.schema import CONTROL, EVENTS, MAVLINK_IN, SETPOINT, STATE
from offboard.log.summary import summarize
from offboard.log.table import summary_table
from offboard.plan.load import load_plan
from offboard.plan.model import Plan
from offboard.replay import (
    GAIN_NAMES,
    ReplayError,
    RerunResult,
    parse_gain,
    recorded_flight,
    recorded_plan,
    rerun_flight,
    restream,
    restream_schedule,
    with_gains,
)

if TYPE_CHECKING:
    pass


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "replay",
        help="summarise, plot, re-run or re-stream a flight log",
        description="Print the summary of a flight log (the same one fly printed). --rerun feeds the recorded "
        "telemetry through the plan and controller again and compares the setpoints with the recorded ones; "
        "--gain/--plan do so with a changed controller. --to sends the vehicle's recorded MAVLink to a ground station.",
    )
    p.add_argument("log", metavar="LOG", type=Path, help="flight log (.mcap) written by offboard fly")
    p.add_argument("--summary", metavar="FILE.json", type=Path, help="also write the summary as JSON")
    p.add_argument("--plot", metavar="FILE.png", type=Path, help="plot position, errors, thrust and body rates")
    p.add_argument(
        "--rerun",
        action="store_true",
        help="re-run the plan and controller on the recorded telemetry and compare the setpoints with the recorded "
        "ones (adds 'rerun' to the summary)",
    )
    p.add_argument(
        "--gain",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help=f"re-run with a changed gain ({', '.join(GAIN_NAMES)}; one value for all axes or three, "
        "e.g. k_x=5 or k_R=0.3,0.3,0.2); repeatable; implies --rerun",
    )
    p.add_argument(
        "--plan",
        metavar="PLAN",
        help="re-run with this plan (its [controller] section included) instead of the one in the log; implies --rerun",
    )
    p.add_argument(
        "--to",
        metavar="URL",
        help="re-stream the vehicle's recorded MAVLink to a ground station: udpout://HOST:PORT (QGroundControl "
        "listens on udpout://127.0.0.1:14550) or udpin://HOST:PORT (wait for the ground station to call)",
    )
    p.add_argument(
        "--speed",
        default="1",
        metavar="X",
        help="re-stream speed: 1 = as recorded (default), 10 = ten times faster, max = as fast as possible",
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    url, speed = _stream_target(args.to, args.speed)
    gains = dict(_gain(text) for text in args.gain)
    other_plan = load_plan(args.plan) if args.plan is not None else None
    figure = new_figure(args.plot) if args.plot is not None else None
    if args.summary is not None and not args.summary.parent.is_dir():
        raise UserError(f"--summary {args.summary}: folder {args.summary.parent} does not exist")

    log = _open(args.log)
    summary = summarize(log)
    print(summary_table(summary))
    if args.rerun or gains or other_plan is not None:
        result = _rerun(log, other_plan, gains)
        summary["rerun"] = {**result.as_json(), "gains": gains, "plan_file": args.plan}
        print(_rerun_line(result, gains, args.plan))
    if figure is not None:
        plot_flight(log, figure, args.plot)
        print(f"plot: {args.plot}")
    if args.summary is not None:
        args.summary.write_text(json.dumps(summary, indent=2) + "\n")
    if url is not None:
        _restream(log, url, speed)
    return 0


def _stream_target(to: str | None, speed_text: str) -> tuple[LinkUrl | None, float]:
    if speed_text == "max":
        speed = math.inf
    else:
        try:
            speed = float(speed_text)
        except ValueError:
            speed = math.nan
        if not (math.isfinite(speed) and speed > 0.0):
            raise UserError(f"--speed {speed_text!r}: expected a positive number or max")
    if to is None:
        if speed != 1.0:
            raise UserError("--speed sets the pace of a re-stream: give --to URL as well")
        return None, speed
    try:
        return parse_url(to), speed
    except ValueError as exc:
        raise UserError(str(exc)) from None


def _gain(text: str) -> tuple[str, tuple[float, float, float]]:
    try:
        return parse_gain(text)
    except ValueError as exc:
        raise UserError(str(exc)) from None


def _open(path: Path) -> FlightLog:
    """The log, with a recovery warning (a log a crash cut off) as one line on stderr."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        log = open_log(path)
    for w in caught:
        print(f"offboard: warning: {w.message}", file=sys.stderr)
    return log


def _rerun(log: FlightLog, other_plan: Plan | None, gains: dict[str, tuple[float, float, float]]) -> RerunResult:
    plan = other_plan if other_plan is not None else recorded_plan(log.attachments, str(log.path))
    flight = recorded_flight(log.records(STATE, CONTROL, SETPOINT, EVENTS))
    return rerun_flight(with_gains(plan, gains), flight)


def _rerun_line(r: RerunResult, gains: dict[str, tuple[float, float, float]], plan_file: str | None) -> str:
    changes = [f"{k}={','.join(f'{v:g}' for v in (v3[:1] if len(set(v3)) == 1 else v3))}" for k, v3 in gains.items()]
    if plan_file is not None:
        changes.append(f"plan {plan_file}")
    label = f"rerun ({', '.join(changes)})" if changes else "rerun"
    if r.setpoints_compared == 0:
        return f"{label}: no control steps in the log to compare" + (f"; stopped: {r.stopped}" if r.stopped else "")
    line = f"{label}: {r.setpoints_compared} setpoints compared with the recorded ones: "
    if r.first_deviation_t is None:
        line += "identical"
    else:
        attitude = r.max_attitude_deviation_rad or 0.0
        line += (
            f"max deviation thrust {r.max_thrust_deviation:.4g}, attitude {attitude:.4g} rad "
            f"({math.degrees(attitude):.3g}°), body rates {r.max_body_rate_deviation_rad_s:.4g} rad/s, "
            f"moment {r.max_moment_deviation_nm:.4g} N m (not sent); first difference at t={r.first_deviation_t:.3f} s"
        )
        if r.type_mask_mismatches:
            line += f"; {r.type_mask_mismatches} of another setpoint type"
        if not changes:
            line += " (the controller no longer reproduces this log)"
    if r.stopped:
        line += f"; stopped early: {r.stopped}"
    return line


def _restream(log: FlightLog, url: LinkUrl, speed: float) -> None:
    info = log.channels.get(MAVLINK_IN)
    if info is None or info.message_count == 0:
        raise ReplayError(f"{log.path}: no received MAVLink in the log to re-stream")
    pace = "as fast as possible" if math.isinf(speed) else f"at {speed:g}x"
    print(f"offboard: re-streaming {info.message_count} datagrams to {url} {pace}", file=sys.stderr, flush=True)

    def listening(address: tuple[str, int]) -> None:
        print(f"offboard: waiting for a ground station on {address[0]}:{address[1]}", file=sys.stderr, flush=True)

    schedule = restream_schedule(log.records(MAVLINK_IN), speed)
    result = asyncio.run(restream(schedule, url, on_listening=listening))  # type: ignore[arg-type]
    host, port = result.destination
    print(
        f"re-streamed {result.datagrams} datagrams ({result.bytes} bytes) to {host}:{port} in {result.duration_s:.2f} s"
    )


__all__ = ["register", "run"]
