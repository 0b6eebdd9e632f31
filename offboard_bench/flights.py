"""The bench's flights: the real ``offboard fly`` in a child process against the built-in simulator, its peak RSS,
a flight as a campaign's worker flies it (in this process, which has the app loaded already), and the plans they
fly (a short generated plan, and the helix and the circle shipped with this package)."""

from __future__ import annotations

import asyncio
import json
import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from importlib.resources import files
from pathlib import Path
from typing import Any

from offboard.log.reader import open_log
from offboard.log.schema import EVENTS, SETPOINT
from offboard_bench.report import FlyingPart, flying_part


class BenchError(Exception):
    """A measurement could not be made (a flight failed or hung); the message is one line."""


def helix_plan() -> str:
    """The text of ``flightplans/helix.toml`` (the fast flight of a full run), read as this package's data so that
    an installed wheel has it too (in a checkout ``offboard_bench/helix.toml`` is a link to the sample plan)."""
    return files("offboard_bench").joinpath("helix.toml").read_text()


def circle_plan() -> str:
    """The text of ``flightplans/circle.toml`` (the whole flight and the campaign flight of a full run), as
    :func:`helix_plan`."""
    return files("offboard_bench").joinpath("circle.toml").read_text()


def short_plan(hold_s: float) -> str:
    """A plan of a few seconds (take off to 1 m, hold ``hold_s``, end holding: no AUTO.LAND to wait for)."""
    return f"""name = "bench-short"
description = "offboard bench: take off to 1 m, hold {hold_s:g} s"

[[segment]]
mode = "takeoff"
altitude = 1.0
speed = 1.0

[[segment]]
mode = "hover"
until = {{ after = {hold_s:g} }}
"""


def fly_argv(plan: Path, speed: str, log: Path, summary: Path) -> list[str]:
    """The real ``offboard fly`` command, in a fresh interpreter, against the built-in simulator."""
    return [sys.executable, "-m", "offboard", "fly", str(plan), "--speed", speed, "--log", str(log), "--summary",
            str(summary)]  # fmt: skip


# Runs argv[2:] in a forked child and writes its ru_maxrss (KiB) to argv[1]. Why a launcher: Linux keeps a process's
# peak RSS across exec, and subprocess starts children with vfork, so a child of this (large) process would report
# our own RSS as its peak. Forked from this small interpreter, the app's figure is its own (and its simulator's,
# which it waits for and which is smaller).
_PEAK_RSS_LAUNCHER = """import os, sys
pid = os.fork()
if pid == 0:
    os.execv(sys.argv[2], sys.argv[2:])
_, status, usage = os.wait4(pid, 0)
with open(sys.argv[1], "w") as f:
    f.write(str(usage.ru_maxrss))
sys.exit(os.waitstatus_to_exitcode(status) % 256)
"""


@dataclass(frozen=True, slots=True)
class FlightRun:
    """One ``offboard fly`` run: its summary JSON, its log and the peak RSS of its process (MiB)."""

    summary: dict[str, Any]
    log: Path
    peak_rss_mb: float


def fly(plan: Path, speed: str, folder: Path, name: str, timeout_s: float) -> FlightRun:
    """Fly ``plan`` with ``offboard fly`` in a child process; BenchError unless it completes within ``timeout_s``.

    The peak RSS is the ``offboard fly`` process's ``ru_maxrss``: the larger of the app's and its simulator's."""
    log, summary, output, rss = (folder / f"{name}{ext}" for ext in (".mcap", ".json", ".out", ".rss"))
    argv = [sys.executable, "-c", _PEAK_RSS_LAUNCHER, str(rss), *fly_argv(plan, speed, log, summary)]
    what = f"offboard fly {plan.name} --speed {speed}"
    with open(output, "wb") as out:
        process = subprocess.Popen(argv, stdin=subprocess.DEVNULL, stdout=out, stderr=subprocess.STDOUT,
                                   start_new_session=True)  # fmt: skip
    try:
        returncode = process.wait(timeout_s)
    except subprocess.TimeoutExpired:
        os.killpg(process.pid, signal.SIGKILL)  # the launcher, the app and its simulator
        process.wait()
        last = _outcome(output.read_text(errors="replace"))
        raise BenchError(f"{what} did not finish within {timeout_s:g} s; its output ended: {last}") from None
    if returncode != 0 or not summary.exists():
        raise BenchError(f"{what} failed (exit {returncode}): {_outcome(output.read_text(errors='replace'))}")
    return FlightRun(json.loads(summary.read_text()), log, int(rss.read_text()) / 1024.0)


def _outcome(output: str) -> str:
    """The line of ``offboard fly``'s output that says how the flight ended (else its last line)."""
    lines = [line.strip() for line in output.splitlines() if line.strip()]
    for prefix in ("NOT completed:", "offboard: error:"):
        ends = [line for line in lines if line.startswith(prefix)]
        if ends:
            return ends[-1]
    return lines[-1] if lines else "no output"


def whole_flight(plan: Path, folder: Path, name: str, timeout_s: float) -> FlyingPart:
    """``offboard fly PLAN --speed max`` from the command's start to its exit (a fresh interpreter, the built-in
    simulator started, the whole flight from boot to disarm, the summary): the flight's vehicle seconds and the
    command's wall seconds."""
    started = time.perf_counter()
    run = fly(plan, "max", folder, name, timeout_s)
    return FlyingPart(run.summary["vehicle_time_s"], time.perf_counter() - started)


def campaign_flight(plan: Path, folder: Path, name: str) -> FlyingPart:
    """One flight as a campaign's worker flies it: the app already loaded in this process, the built-in simulator
    in this process's event loop (strict lockstep over loopback UDP), the whole flight, the log summarised. Vehicle
    and wall seconds; BenchError unless it completes."""
    from offboard.flight.session import FlightSetup, SimulatorOptions, fly_plan
    from offboard.log.summary import summarize
    from offboard.plan.load import load_plan

    log = folder / f"{name}.mcap"
    started = time.perf_counter()
    setup = FlightSetup(simulator=SimulatorOptions(speed="max", in_process=True))
    result = asyncio.run(fly_plan(load_plan(plan), log, setup))
    summary = summarize(open_log(log))
    wall = time.perf_counter() - started
    if not result.completed:
        raise BenchError(f"a campaign flight of {plan.name} failed: {result.reason}")
    return FlyingPart(summary["vehicle_time_s"], wall)


def fast_flight(run: FlightRun) -> FlyingPart:
    """The flying part of a lockstep flight, from its log."""
    return flying_part(open_log(run.log).records(SETPOINT, EVENTS))
