"""One campaign flight, run where a worker runs it (a pool process, a Ray task): the plan and the simulated vehicle
with the flight's parameters, the built-in simulator in strict lockstep in the worker's own event loop (the same
flight as a child process would fly, for less), the log summarised into the flight's row.

A flight that fails its plan (not completed, a failsafe) is a result like any other; a flight that cannot be run
at all (the simulator did not start, the link failed) gives an error row instead of raising, so one bad flight
never stops the campaign.
"""

from __future__ import annotations

import asyncio
import os
import signal
import tempfile
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from offboard.campaign.apply import faults_for, plan_for, vehicle_for, vehicle_toml
from offboard.campaign.results import error_row, flight_row
from offboard.campaign.spec import Value
from offboard.errors import OffboardError
from offboard.flight.sequence import FlightOptions
from offboard.flight.session import FlightSetup, SimulatorOptions, fly_plan
from offboard.log.reader import open_log
from offboard.log.summary import summarize
from offboard.plan.load import load_plan


@dataclass(frozen=True, slots=True)
class FlightTask:
    """What a worker needs for one flight (picklable): the plan file and the base vehicle file (absolute paths;
    None: the simulator's default vehicle), and where to write the log."""

    id: str
    params: Mapping[str, Value]
    plan_path: str
    vehicle_path: str | None
    log_path: str


def run_flight(task: FlightTask) -> dict[str, Any]:
    """Fly ``task`` and return its row (:func:`~offboard.campaign.results.flight_row`, or an error row)."""
    from sitl_stub.vehicle import VehicleConfig, load_vehicle

    params = dict(task.params)
    base = load_vehicle(task.vehicle_path) if task.vehicle_path else VehicleConfig()
    plan = plan_for(load_plan(task.plan_path), params)
    log_path = Path(task.log_path)
    # Written beside its final name and renamed once summarised, so a log named <id>.mcap is always whole, and a
    # worker left over from a killed run never writes into the log of the run that resumed it.
    partial = log_path.with_name(f".{log_path.name}.{os.getpid()}.part")
    with tempfile.TemporaryDirectory(prefix="offboard-campaign-") as tmp:
        vehicle_file = Path(tmp) / "vehicle.toml"
        vehicle_file.write_text(vehicle_toml(vehicle_for(base, params)), encoding="utf-8")
        setup = FlightSetup(
            simulator=SimulatorOptions(
                speed="max", seed=int(params["seed"]), vehicle=vehicle_file, faults=faults_for(params), in_process=True
            ),
            options=FlightOptions(),
        )
        try:
            result = asyncio.run(fly_plan(plan, partial, setup, plan_file=task.plan_path))
        except OffboardError as exc:  # FlightError, SimulatorError, LinkError: the flight could not run
            partial.unlink(missing_ok=True)
            return error_row(task.id, params, str(exc))
    summary = summarize(open_log(partial))
    os.replace(partial, log_path)
    return flight_row(task.id, params, summary, result.completed, result.reason)


def start_worker() -> None:
    """A pool process's start: it dies with its parent, the campaign (then its flight's simulator dies with it),
    and it ignores SIGINT, so that Ctrl-C reaches the campaign alone, which stops the workers itself."""
    from sitl_stub.cli import tie_to_parent

    tie_to_parent(os.getppid())
    signal.signal(signal.SIGINT, signal.SIG_IGN)


__all__ = ["FlightTask", "run_flight", "start_worker"]
