"""``sitl-stub``: run the simulator on UDP until Ctrl-C or SIGTERM.

    sitl-stub [--instance N] [--port 14540+N] [--local-port 14580+N] [--gcs-port 14550] [--gcs-local-port 18570+N]
              [--speed 1|max|FACTOR] [--idle-speed FACTOR] [--vehicle FILE] [--seed N] [--warmup S|px4]
              [--failsafe-at T:hold|rtl|land] [--perfect-state] [--signing-key HEX | --signing-key-file FILE]
              [--parent-pid PID]
              [--loss P] [--latency MS] [--jitter MS] [--duplicate P] [--reorder P] [--corrupt P]

Like PX4 SITL's ``px4 -i N``: MAV_SYS_ID N + 1, the offboard link from UDP 14580+N to 127.0.0.1:14540+N, and the
ground-station link from 18570+N to 127.0.0.1:14550 (``--gcs-port 0``: none). ``--local-port 0`` takes a free port,
and then the ground-station link is off unless ``--gcs-port`` is given, and on a free port unless
``--gcs-local-port`` is: a launcher on free ports never binds or sends to PX4's fixed ones. Once the sockets are
bound it prints one line a program can parse, e.g. ``sitl-stub: udp 127.0.0.1:14580 -> 127.0.0.1:14540 gcs
127.0.0.1:18570 -> 127.0.0.1:14550 sysid 1`` (``gcs off`` without that link). On exit it prints what the link saw,
as ``sitl-stub: <what> name=value ...`` lines (``link``, ``sim``, and ``uplink``/``downlink`` with link faults). A
bad argument, vehicle file or key prints one line and exits 2; a port that cannot be bound exits 1; Ctrl-C or
SIGTERM stops it cleanly with exit 0.

``--warmup`` is the simulated time before the pre-arm checks pass (default 2 s; ``px4``: 36 s, as a v1.15 SIH SITL
took here). ``--failsafe-at T:KIND`` (repeatable) makes a PX4 failsafe switch the armed vehicle to Hold, Return or
Land at simulated time T s. ``--parent-pid PID`` ties the simulator to the process that started it: it exits within
a second of that process's death, however it dies (Linux: ``PR_SET_PDEATHSIG``; elsewhere, and as a check,
``getppid`` polling), and at once if PID is not its parent any more when it starts. The telemetry reports an
estimate with PX4 EKF2-like errors (the vehicle file's ``[estimator]``); ``--perfect-state`` reports the truth
instead, for tests of a controller alone (docs/simulator.md).

Each link-fault option is ``V`` for both directions or ``UP,DOWN`` (uplink: client to vehicle), drawn from
``--seed``; times are simulated milliseconds (docs/faults.md). The signing key is 64 hex digits; other users of the
machine can read a command line, so prefer ``--signing-key-file`` (a file holding the digits) outside a sandbox.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import ctypes
import dataclasses
import math
import os
import signal
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import NoReturn

from sitl_stub import __version__
from sitl_stub.clock import make_clock
from sitl_stub.commander import Mode
from sitl_stub.faults import DuplexFaults, faults_from_cli
from sitl_stub.signing import parse_key
from sitl_stub.simulator import REMOTE_HOST, Simulator
from sitl_stub.vehicle import VehicleConfig, VehicleFileError, load_vehicle

PROG = "sitl-stub"
PX4_WARMUP_S = 36.0
"""Simulated seconds a PX4 v1.15 SIH SITL took from boot to its pre-arm checks passing (33.5 and 37.7 s measured)."""
DEFAULT_WARMUP_S = 2.0
MAX_INSTANCE = 254  # MAV_SYS_ID = instance + 1 <= 255
_KEY_FILE_MAX = 4096
_PR_SET_PDEATHSIG = 1  # linux/prctl.h
_PARENT_POLL_S = 0.2
_FAILSAFE_KINDS = {"hold": Mode.AUTO_LOITER, "rtl": Mode.AUTO_RTL, "land": Mode.AUTO_LAND}
_FAULT_OPTIONS = (  # (option, faults_from_cli keyword, metavar, help)
    ("--loss", "loss", "P", "probability a datagram is lost"),
    ("--latency", "latency_ms", "MS", "one-way delay, simulated ms"),
    ("--jitter", "jitter_ms", "MS", "extra delay, uniform in [0, MS)"),
    ("--duplicate", "duplicate", "P", "probability a datagram arrives twice"),
    ("--reorder", "reorder", "P", "probability a datagram is overtaken by the next"),
    ("--corrupt", "corrupt", "P", "probability 1-3 bits of a datagram flip"),
)


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{PROG}: error: {message}\n")


def _port(text: str, lowest: int) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a port number: {text!r}") from None
    if not lowest <= value <= 65535:
        raise argparse.ArgumentTypeError(f"port must be {lowest}..65535, got {value}")
    return value


def _instance(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an instance number: {text!r}") from None
    if not 0 <= value <= MAX_INSTANCE:
        raise argparse.ArgumentTypeError(f"instance must be 0..{MAX_INSTANCE}, got {value}")
    return value


def _pid(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a process id: {text!r}") from None
    if value <= 1:
        raise argparse.ArgumentTypeError(f"process id must be > 1, got {value}")
    return value


def _speed(text: str) -> float | str:
    try:
        make_clock(text)
    except ValueError as e:
        raise argparse.ArgumentTypeError(str(e)) from None
    word = text.strip().lower()
    return word if word in ("max", "lockstep") else float(text)


def _factor(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not 0.0 < value < math.inf:
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {text}")
    return value


def _seconds(text: str, what: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{what}: not a number of seconds: {text!r}") from None
    if not 0.0 <= value < float("inf"):
        raise argparse.ArgumentTypeError(f"{what}: must be a finite number of seconds >= 0, got {text}")
    return value


def _warmup(text: str) -> float:
    return PX4_WARMUP_S if text.strip().lower() == "px4" else _seconds(text, "warm-up")


def _failsafe(text: str) -> tuple[float, Mode]:
    at, sep, kind = text.partition(":")
    mode = _FAILSAFE_KINDS.get(kind.strip().lower())
    if not sep or mode is None:
        raise argparse.ArgumentTypeError(f"expected T:{'|'.join(_FAILSAFE_KINDS)} (e.g. 12.5:rtl), got {text!r}")
    return _seconds(at, "failsafe time"), mode


def _signing_key(text: str) -> bytes:
    try:
        return parse_key(text)
    except ValueError as e:
        raise argparse.ArgumentTypeError(str(e)) from None  # never the text itself


def _key_file(path: str) -> bytes:
    try:
        with Path(path).open("rb") as f:
            raw = f.read(_KEY_FILE_MAX)  # a key is 64 digits: never read a device or a huge file whole
    except OSError as e:
        raise argparse.ArgumentTypeError(f"{path}: cannot read it ({e.strerror or e})") from None
    try:
        return parse_key(raw.decode("ascii", "replace"))
    except ValueError as e:
        raise argparse.ArgumentTypeError(f"{path}: {e}") from None


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog=PROG, description="A PX4-like quadrotor simulator speaking MAVLink on UDP.")
    parser.add_argument("--version", action="version", version=f"{PROG} {__version__}")
    parser.add_argument(
        "--instance",
        type=_instance,
        default=0,
        metavar="N",
        help="PX4 SITL instance: MAV_SYS_ID N+1 and the ports below shifted by N (default 0)",
    )
    parser.add_argument("--port", type=lambda s: _port(s, 1), help="client UDP port to send to (default 14540+N)")
    parser.add_argument(
        "--local-port",
        type=lambda s: _port(s, 0),
        help="UDP port the vehicle sends from and listens on; 0 = any free port (default 14580+N)",
    )
    parser.add_argument(
        "--gcs-port",
        type=lambda s: _port(s, 0),
        help="ground-station UDP port to send to; 0 = no ground-station link (default 14550, none with --local-port 0)",
    )
    parser.add_argument(
        "--gcs-local-port",
        type=lambda s: _port(s, 0),
        help="UDP port of the ground-station link; 0 = any free port (default 18570+N, free with --local-port 0)",
    )
    parser.add_argument(
        "--speed",
        type=_speed,
        default=1.0,
        help="real-time factor (> 0); 'max' for lockstep with a client that steps; 'lockstep' for strict lockstep, "
        "the client answering every tick from the first (default 1; see docs/simulator.md)",
    )
    parser.add_argument(
        "--idle-speed",
        type=_factor,
        default=1.0,
        metavar="FACTOR",
        help="with --speed max: the real-time factor while no client is stepping (default 1; see docs/simulator.md)",
    )
    parser.add_argument("--vehicle", metavar="FILE", help="vehicle TOML file (default: PX4's SIH quadrotor)")
    parser.add_argument("--seed", type=int, default=0, help="random seed of the simulation and link faults (default 0)")
    parser.add_argument(
        "--warmup",
        type=_warmup,
        default=DEFAULT_WARMUP_S,
        metavar="S|px4",
        help=f"simulated s before the pre-arm checks pass (default {DEFAULT_WARMUP_S:g}; px4 = {PX4_WARMUP_S:g})",
    )
    parser.add_argument(
        "--failsafe-at",
        type=_failsafe,
        action="append",
        default=[],
        metavar="T:KIND",
        help="at simulated time T s a failsafe switches the armed vehicle to KIND: hold, rtl or land (repeatable)",
    )
    parser.add_argument(
        "--perfect-state",
        action="store_true",
        help="report the true state, not an estimate with PX4 EKF2-like errors (the vehicle file's [estimator])",
    )
    parser.add_argument(
        "--parent-pid", type=_pid, metavar="PID", help="exit within a second of process PID (the parent) dying"
    )
    keys = parser.add_mutually_exclusive_group()
    keys.add_argument(
        "--signing-key", type=_signing_key, metavar="HEX", help="MAVLink 2 signing key, 64 hex digits (default: none)"
    )
    keys.add_argument(
        "--signing-key-file",
        dest="signing_key",
        type=_key_file,
        metavar="FILE",
        help="read the signing key (64 hex digits) from FILE",
    )
    faults = parser.add_argument_group("link faults", "each V (both directions) or UP,DOWN; default none")
    for option, dest, metavar, text in _FAULT_OPTIONS:
        faults.add_argument(option, dest=dest, metavar=metavar, default="0", help=text)
    return parser


@dataclasses.dataclass(frozen=True, slots=True)
class Ports:
    """Where the links send to and bind (``gcs`` None: no ground-station link)."""

    port: int
    local_port: int
    gcs: int | None
    gcs_local_port: int


def resolve_ports(
    instance: int, port: int | None, local_port: int | None, gcs_port: int | None, gcs_local_port: int | None
) -> Ports:
    """PX4 SITL's ports for ``instance``, overridden by what was given (None: not given). An ephemeral onboard port
    (``local_port`` 0) makes the ground-station link's defaults "none" and "any free port"."""
    ephemeral = local_port == 0
    gcs = (None if ephemeral else 14550) if gcs_port is None else gcs_port or None
    return Ports(
        14540 + instance if port is None else port,
        14580 + instance if local_port is None else local_port,
        gcs,
        (0 if ephemeral else 18570 + instance) if gcs_local_port is None else gcs_local_port,
    )


def tie_to_parent(parent_pid: int) -> bool:
    """Ask Linux to SIGTERM this process when its parent dies, then check that ``parent_pid`` still is the parent
    (it may have died before the request, and then no signal ever comes). Without ``prctl`` only the check is done;
    :func:`_watch_parent` polls for the rest."""
    if sys.platform.startswith("linux"):
        with contextlib.suppress(OSError, AttributeError):
            ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, int(signal.SIGTERM), 0, 0, 0)
    return os.getppid() == parent_pid


async def _watch_parent(parent_pid: int, stop: asyncio.Event) -> None:
    """Stop once ``parent_pid`` is no longer the parent (an orphan is adopted by another process)."""
    while os.getppid() == parent_pid:
        await asyncio.sleep(_PARENT_POLL_S)
    stop.set()


def _line(what: str, counters: object) -> str:
    values = " ".join(f"{name}={value}" for name, value in dataclasses.asdict(counters).items())  # type: ignore[call-overload]
    return f"{PROG}: {what} {values}"


def _report(sim: Simulator) -> None:
    """What the link saw, on stdout (the first line stays the one a launcher parses)."""
    lines = [_line("link", sim.link_counters), _line("sim", sim.counters)]
    stats = sim.fault_stats
    if stats is not None:
        lines += [_line("uplink", stats[0]), _line("downlink", stats[1])]
    try:
        print("\n".join(lines), flush=True)
    except BrokenPipeError:  # nobody reads any more (the parent died): exit quietly all the same
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())


def ready_line(sim: Simulator) -> str:
    """The first line on stdout, once the sockets are bound."""
    gcs = "off"
    if sim.gcs_port is not None:
        gcs = f"{REMOTE_HOST}:{sim.gcs_local_port} -> {REMOTE_HOST}:{sim.gcs_port}"
    return f"{PROG}: udp {REMOTE_HOST}:{sim.local_port} -> {REMOTE_HOST}:{sim.port} gcs {gcs} sysid {sim.sysid}"


async def _serve(sim: Simulator, parent_pid: int | None) -> None:
    loop = asyncio.get_running_loop()
    stop = asyncio.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, stop.set)
    try:
        await sim.start()
    except OSError as e:
        print(f"{PROG}: cannot bind UDP {e.filename}: {e.strerror or e}", file=sys.stderr)
        raise SystemExit(1) from None
    print(ready_line(sim), flush=True)
    runner = asyncio.ensure_future(sim.wait())
    stopper = asyncio.ensure_future(stop.wait())
    watcher = None if parent_pid is None else asyncio.ensure_future(_watch_parent(parent_pid, stop))
    try:
        await asyncio.wait({runner, stopper}, return_when=asyncio.FIRST_COMPLETED)
    finally:
        stopper.cancel()
        if watcher is not None:
            watcher.cancel()
        await sim.stop()
        _report(sim)
        if runner.done():
            runner.result()  # a failure of the simulation itself is a bug: let it show


class ArgumentsError(ValueError):
    """Arguments that build no simulator; the message is one line."""


def simulator_from_args(args: argparse.Namespace) -> Simulator:
    """The simulator ``args`` (this command's parsed arguments) describe. ArgumentsError for bad fault values,
    VehicleFileError for a vehicle file that cannot be used."""
    try:
        faults: DuplexFaults = faults_from_cli(**{dest: getattr(args, dest) for _, dest, _, _ in _FAULT_OPTIONS})
    except ValueError as e:
        raise ArgumentsError(str(e)) from None
    ports = resolve_ports(args.instance, args.port, args.local_port, args.gcs_port, args.gcs_local_port)
    vehicle = VehicleConfig() if args.vehicle is None else load_vehicle(args.vehicle)
    if args.perfect_state:
        vehicle = dataclasses.replace(vehicle, estimator=dataclasses.replace(vehicle.estimator, enabled=False))
    return Simulator(
        port=ports.port,
        local_port=ports.local_port,
        speed=args.speed,
        idle_speed=args.idle_speed,
        vehicle=vehicle,
        seed=args.seed,
        signing_key=args.signing_key,
        faults=faults,
        sysid=args.instance + 1,
        gcs_port=ports.gcs,
        gcs_local_port=ports.gcs_local_port,
        warmup=args.warmup,
        failsafes=args.failsafe_at,
    )


def simulator_from_argv(argv: Sequence[str]) -> Simulator:
    """The simulator ``sitl-stub ARGV`` would run, to run in the caller's own event loop (``--parent-pid`` has no
    meaning there). ArgumentsError (or VehicleFileError) for anything the command would refuse."""
    try:
        args = build_parser().parse_args(argv)  # a refusal is printed to stderr, as the command prints it
    except SystemExit:
        raise ArgumentsError(f"{PROG} refused its arguments: {' '.join(argv)}") from None
    return simulator_from_args(args)


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.parent_pid is not None and not tie_to_parent(args.parent_pid):
        print(f"{PROG}: parent process {args.parent_pid} is gone", file=sys.stderr)
        return 1
    try:
        sim = simulator_from_args(args)
    except VehicleFileError as e:
        print(f"{PROG}: {e}", file=sys.stderr)
        return 2
    except ArgumentsError as e:
        parser.error(str(e))
    asyncio.run(_serve(sim, args.parent_pid))
    return 0
