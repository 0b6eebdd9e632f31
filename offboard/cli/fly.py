"""``offboard fly PLAN``: fly a plan against an autopilot (or the built-in simulator), log it, summarise it.

Exit codes: 0 the plan completed; 1 the flight was aborted or a failsafe fired; 2 bad input.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import sys
import time
from pathlib import Path
from typing import Any

from offboard.builtin_sim import SimulatorError
from offboard.cli import UserError
from offboard.flight.sequence import ARMABLE_TIMEOUT_S, FlightError, FlightOptions, FlightResult
from offboard.flight.session import FlightSetup, SimulatorOptions, fly_plan
from offboard.flight.status import Status
from offboard.link.forward import ForwardCounters
from offboard.link.signing import parse_key_hex, read_key_file
from offboard.link.transport import LinkError
from offboard.link.url import AnyUrl, SerialUrl, parse_link_url
from offboard.log.reader import open_log
from offboard.log.summary import summarize
from offboard.log.table import summary_table
from offboard.plan.feasibility import check_plan
from offboard.plan.load import load_plan
from offboard.plan.model import Plan


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "fly",
        help="fly a flight plan (against the built-in simulator unless --connect is given)",
        description="Fly PLAN with the geometric controller over MAVLink; record an MCAP log and print a summary.",
    )
    p.add_argument("plan", metavar="PLAN", help="flight plan (.toml or QGroundControl .plan)")
    p.add_argument(
        "--connect",
        metavar="URL",
        help="autopilot link as MAVSDK spells it: udpin://0.0.0.0:14540 (PX4 SITL's offboard link), "
        "udpout://HOST:PORT, tcpout://HOST:PORT, tcpin://0.0.0.0:PORT or serial:///dev/ttyACM0:921600; without "
        "it the built-in simulator is started on free loopback ports",
    )
    p.add_argument(
        "--forward",
        metavar="URL",
        action="append",
        default=[],
        help="relay a ground station through the link while flying, every frame both ways unchanged, e.g. "
        "udpout://GCS_HOST:14550 (QGroundControl) or udpin://0.0.0.0:14550; repeatable",
    )
    p.add_argument(
        "--sysid",
        metavar="N",
        help="with --connect: fly the autopilot with MAVLink system id N (1-255) among several on the link, "
        "and speak as system N; the others are ignored (default: the first autopilot heard)",
    )
    p.add_argument(
        "--instance",
        metavar="N",
        help="built-in simulator only: start it as PX4 SITL instance N (0-254), i.e. MAV_SYS_ID N+1, and fly "
        "system N+1; its ports stay free loopback ones, never PX4's 14540+N",
    )
    p.add_argument("--output", choices=("attitude", "rates"), help="setpoints to send (default: the plan's)")
    p.add_argument(
        "--speed",
        default="1",
        help="built-in simulator only: 1 = real time (default), max = lockstep, as fast as possible",
    )
    p.add_argument(
        "--lockstep",
        action="store_true",
        help="with --connect: the autopilot is a simulator in strict lockstep (sitl-stub --speed lockstep): answer "
        "its every tick and keep the app's time on its clock (the built-in simulator's --speed max does this)",
    )
    p.add_argument("--seed", type=int, default=0, help="built-in simulator only: random seed (default 0)")
    p.add_argument("--vehicle", metavar="FILE", type=Path, help="built-in simulator only: vehicle TOML file")
    p.add_argument(
        "--perfect-state",
        action="store_true",
        help="built-in simulator only: report the true state instead of its PX4 EKF2-like estimate (to measure the "
        "controller alone)",
    )
    p.add_argument("--log", metavar="FILE.mcap", type=Path, help="flight log (default: logs/PLAN-TIME.mcap)")
    p.add_argument("--summary", metavar="FILE.json", type=Path, help="also write the summary as JSON")
    keys = p.add_mutually_exclusive_group()
    keys.add_argument(
        "--signing-key",
        metavar="HEX",
        help="sign the link with MAVLink 2 signing (64 hex digits; other users can read a command line, so prefer "
        "--signing-key-file); unsigned or wrongly signed messages are then ignored",
    )
    keys.add_argument("--signing-key-file", metavar="FILE", help="read the signing key's hex digits from FILE")
    p.add_argument(
        "--armable-timeout",
        type=float,
        default=ARMABLE_TIMEOUT_S,
        metavar="S",
        help=f"how long to wait for the vehicle to be healthy and armable (default {ARMABLE_TIMEOUT_S:g} s; PX4 "
        "SITL needs 35-38 s, more on a loaded machine)",
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    plan = _load(args.plan)
    if args.connect is not None:
        _check_url(args.connect, "")
        if args.speed != "1" or args.vehicle is not None or args.perfect_state:
            raise UserError(
                "--speed, --vehicle and --perfect-state set up the built-in simulator: drop them with --connect"
            )
        if args.instance is not None:
            raise UserError("--instance sets up the built-in simulator: drop it with --connect (or use --sysid)")
    elif args.speed not in ("1", "max"):
        raise UserError(f"--speed must be 1 or max, got {args.speed!r}")
    instance = _instance(args.instance)
    if instance is not None and args.sysid is not None:
        raise UserError(f"--instance {instance} flies system {instance + 1} already: drop --sysid")
    if args.sysid is not None and args.connect is None:
        raise UserError("--sysid picks one vehicle among several on the --connect link: give --connect as well")
    if args.lockstep and args.connect is None:
        raise UserError("--lockstep is for a simulator given with --connect: the built-in one's is --speed max")
    forward = [_check_url(url, "--forward ") for url in args.forward]
    for i, url in enumerate(forward):
        if url in forward[:i]:
            raise UserError(f"--forward {url} is given twice")
    link_options = _link_options(_sysid(args.sysid) if instance is None else instance + 1, forward, args.lockstep)
    if args.vehicle is not None:
        _check_vehicle(args.vehicle)
    if not args.armable_timeout > 0:
        raise UserError("--armable-timeout must be a positive number of seconds")
    signing_key = _signing_key(args)
    simulator = SimulatorOptions(
        speed=args.speed,
        seed=args.seed,
        vehicle=args.vehicle,
        instance=instance,
        perfect_state=args.perfect_state,
        # In strict lockstep the app and the simulator take turns anyway: in one process the same flight costs
        # about a third less (docs/performance.md). In real time the simulator keeps a core of its own.
        in_process=args.speed == "max" and signing_key is None,
    )
    if args.summary is not None and not args.summary.parent.is_dir():
        raise UserError(f"{args.summary}: folder {args.summary.parent} does not exist")
    log_path = args.log or Path("logs") / f"{Path(args.plan).stem}-{time.strftime('%Y%m%d-%H%M%S')}.mcap"
    try:
        log_path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UserError(f"{log_path}: cannot create its folder: {exc.strerror or exc}") from None
    setup = FlightSetup(
        connect=args.connect,
        simulator=simulator,
        options=FlightOptions(output=args.output, armable_timeout_s=args.armable_timeout),
        signing_key=signing_key,
        link_options=link_options,
        interrupts=True,
    )
    forwarded: dict[str, ForwardCounters] = {}
    live = _LiveLine() if sys.stderr.isatty() else None
    flying = fly_plan(
        plan,
        log_path,
        setup,
        plan_file=args.plan,
        progress=live.event if live else _progress,
        status=live,
        forwarded=forwarded,
    )
    try:
        result = asyncio.run(flying)
    except (FlightError, SimulatorError, LinkError) as exc:  # the flight failed; its log (if any) is summarised below
        print(f"offboard: {exc}", file=sys.stderr)
        result = FlightResult(False, str(exc))
        if not log_path.exists():
            return 1
    summary = summarize(open_log(log_path))
    summary["forwarded"] = {url: counters.as_dict() for url, counters in forwarded.items()}
    print(summary_table(summary))
    for url, counts in summary["forwarded"].items():
        print(
            f"forwarded {url}: {counts['to_gcs_frames']} frames ({counts['to_gcs_bytes']} bytes) to it, "
            f"{counts['from_gcs_frames']} frames ({counts['from_gcs_bytes']} bytes) from it"
        )
    print(f"{'completed' if result.completed else 'NOT completed'}: {result.reason}")
    print(f"log: {log_path}")
    if args.summary is not None:
        args.summary.write_text(json.dumps(summary, indent=2) + "\n")
    return 0 if result.completed and not result.failsafes else 1


def _check_url(text: str, option: str) -> AnyUrl:
    """The link URL ``text`` (given with ``option``), refused in one line if it is malformed or names a serial
    device that is missing or not usable, before anything starts."""
    try:
        url = parse_link_url(text)
        if isinstance(url, SerialUrl):
            from offboard.link.serial_port import check_device  # pyserial is loaded only for a serial URL

            check_device(url)
    except (ValueError, LinkError) as exc:
        raise UserError(f"{option}{exc}") from None
    return url


def _sysid(text: str | None) -> int | None:
    if text is None:
        return None
    if not (text.isascii() and text.isdigit() and 1 <= int(text) <= 255):
        raise UserError(f"--sysid {text!r}: expected a MAVLink system id, 1-255")
    return int(text)


def _instance(text: str | None) -> int | None:
    """``--instance``: a PX4 SITL instance number, whose MAV_SYS_ID (N + 1) must be a system id (1-255)."""
    if text is None:
        return None
    if not (text.isascii() and text.isdigit() and int(text) <= 254):
        raise UserError(f"--instance {text!r}: expected a PX4 SITL instance number, 0-254")
    return int(text)


def _link_options(sysid: int | None, forward: list[AnyUrl], lockstep: bool) -> dict[str, Any]:
    """What ``offboard fly`` asks of the link beyond its URL (only what differs from the defaults). With ``--sysid``
    the app also speaks as that system: a companion computer is a component of its vehicle, and an ack the
    vehicle sends to its own companion names that system."""
    options: dict[str, Any] = {}
    if sysid is not None:
        options.update(autopilot_system_id=sysid, system_id=sysid)
    if forward:
        options["forward"] = forward
    if lockstep:
        options["lockstep"] = True
    return options


def _check_vehicle(path: Path) -> None:
    """Refuse a vehicle file the built-in simulator would refuse, before anything starts."""
    from sitl_stub.vehicle import VehicleFileError, load_vehicle

    try:
        load_vehicle(path)
    except VehicleFileError as exc:
        raise UserError(str(exc)) from None


def _signing_key(args: argparse.Namespace) -> bytes | None:
    if args.signing_key_file is not None:
        return read_key_file(args.signing_key_file)
    if args.signing_key is not None:
        return parse_key_hex(args.signing_key, "--signing-key")
    return None


def _load(path: str) -> Plan:
    plan = load_plan(path)
    check = check_plan(plan)
    if not check.ok:
        extra = f" (and {len(check.violations) - 1} more; see offboard plan check)" if len(check.violations) > 1 else ""
        raise UserError(f"{path}: refused before flight: {check.violations[0]}{extra}")
    return plan


def _progress(line: str) -> None:
    print(f"offboard: {line}", file=sys.stderr, flush=True)


class _LiveLine:
    """On a terminal: one status line rewritten in place, with event lines printed above it."""

    def __call__(self, s: Status) -> None:
        print(f"\r\033[K{s.line()}", end="", file=sys.stderr, flush=True)

    def event(self, line: str) -> None:
        print("\r\033[K", end="", file=sys.stderr)
        _progress(line)


__all__ = ["register", "run"]
