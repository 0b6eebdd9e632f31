"""One whole bench run: its settings (full or quick), the machine's description and :func:`run_bench`, which makes
every measurement of :mod:`offboard_bench.measure`, :mod:`offboard_bench.flights` and, when RotorPy is installed,
:mod:`offboard_bench.rotorpy_compare`, and returns the result document of :mod:`offboard_bench.report`."""

from __future__ import annotations

import os
import platform
import statistics
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from offboard_bench.flights import (
    campaign_flight,
    circle_plan,
    fast_flight,
    fly,
    helix_plan,
    short_plan,
    whole_flight,
)
from offboard_bench.measure import (
    attitude_command,
    controller_step,
    cycling_sampler,
    logged_steps,
    minimum_snap_trajectory,
    per_call_s,
    per_call_s_in_turns,
    plant_steps_per_s,
    recorder_runs,
    replay_records_per_s,
)
from offboard_bench.report import Figure, cpu_model, cpu_pressure_some_avg60, paired_ratio, product, result_document
from offboard_bench.rotorpy_compare import rotorpy_se3_update, rotorpy_sim_realtime_factor, rotorpy_version
from sitl_stub.vehicle import VehicleConfig


@dataclass(frozen=True, slots=True)
class Settings:
    """How much of each measurement a run does."""

    quick: bool
    calls: int  # calls per repeat of a micro-benchmark
    repeats: int  # repeats of every in-process figure
    physics_s: float  # simulated seconds per plant repeat
    log_steps: int  # control steps per MCAP repeat
    fast_flights: int  # lockstep flights of the fast-flight plan
    warmup_flights: int  # lockstep flights of the short plan before them
    latency_hold_s: float  # hover time of the real-time latency flight
    rotorpy_calls: int  # calls of SE3Control.update per repeat
    rotorpy_sim_s: float  # simulated seconds per RotorPy simulator run (one after each fast flight)
    flight_timeout_s: float


FULL = Settings(
    quick=False,
    calls=20_000,
    repeats=7,
    physics_s=4.0,
    log_steps=5_000,
    fast_flights=3,
    warmup_flights=1,
    latency_hold_s=10.0,
    rotorpy_calls=3_000,
    rotorpy_sim_s=4.0,
    flight_timeout_s=180.0,
)
QUICK = Settings(
    quick=True,
    calls=2_000,
    repeats=3,
    physics_s=0.5,
    log_steps=1_500,
    fast_flights=1,
    warmup_flights=0,
    latency_hold_s=0.5,
    rotorpy_calls=200,
    rotorpy_sim_s=0.5,
    flight_timeout_s=90.0,
)

Progress = Callable[[str], None]


def machine_info() -> dict[str, Any]:
    """nproc, CPU model, Python, OS, and how busy the machine is now (load average, CPU pressure)."""
    return {
        "nproc": os.cpu_count(),
        "cpu": cpu_model(_read("/proc/cpuinfo")),
        "python": platform.python_version(),
        "implementation": platform.python_implementation(),
        "platform": platform.platform(),
        "loadavg": list(os.getloadavg()),
        "cpu_pressure_some_avg60": cpu_pressure_some_avg60(_read("/proc/pressure/cpu")),
    }


def _read(path: str) -> str:
    try:
        return Path(path).read_text()
    except OSError:
        return ""


def run_bench(settings: Settings, progress: Progress = lambda _line: None) -> dict[str, Any]:
    """Measure every figure (see :mod:`offboard_bench`) and return :func:`~offboard_bench.report.result_document`."""
    started = time.monotonic()
    before = machine_info()
    s = settings
    figures: dict[str, Figure | None] = {}

    rotorpy = rotorpy_version()
    if rotorpy is None:
        progress("controller step")
        ours = per_call_s(controller_step, s.calls, s.repeats)
    else:
        progress("controller step and RotorPy SE3Control.update, in turns")
        pair = [(controller_step, s.calls), (rotorpy_se3_update(), s.rotorpy_calls)]
        ours, theirs = per_call_s_in_turns(pair, s.repeats)
        figures["rotorpy_se3_update_us"] = _time_us(theirs)
        figures["controller_speedup_vs_rotorpy"] = paired_ratio(theirs, ours, higher_is_better=False)
    controller = figures["controller_step_us"] = _time_us(ours)
    progress("reference step")
    sampler = cycling_sampler(minimum_snap_trajectory())
    figures["reference_step_us"] = _time_us(per_call_s(sampler, s.calls, s.repeats))
    progress("stub physics")
    rates = plant_steps_per_s(attitude_command, VehicleConfig(), s.physics_s, s.repeats)
    figures["stub_physics_steps_per_s"] = Figure.of(rates, higher_is_better=True)

    with tempfile.TemporaryDirectory(prefix="offboard-bench-") as tmp:
        folder = Path(tmp)
        progress("MCAP write and replay")
        log = folder / "write.mcap"
        writes = recorder_runs(log, logged_steps(s.log_steps, 250.0), s.repeats)
        write_rate = Figure.of([w.msgs_per_s for w in writes], higher_is_better=True)
        figures["mcap_write_msgs_per_s"] = write_rate
        figures["recorder_us_per_step"] = Figure.of([w.us_per_step for w in writes], higher_is_better=False)
        # Messages the recorder writes in the time of one controller step: both figures slow down alike on a
        # slower or busier machine, so the ratio says more than either across machines.
        per_step = product(write_rate, controller, 1e-6)
        figures["mcap_write_msgs_per_controller_step"] = per_step
        figures["replay_msgs_per_s"] = Figure.of(replay_records_per_s(log, s.repeats), higher_is_better=True)

        short = folder / "short.toml"
        short.write_text(short_plan(1.0))
        for i in range(s.warmup_flights):
            progress("warm-up flight (short plan, lockstep)")
            fly(short, "max", folder, f"warmup-{i}", s.flight_timeout_s)
        if s.quick:
            plan, plan_label = short, "short plan (take off to 1 m, hold 1 s)"
        else:
            plan, plan_label = folder / "helix.toml", "helix (flightplans/helix.toml)"
            plan.write_text(helix_plan())
        if rotorpy is not None:
            progress("warm-up of the RotorPy simulator")
            rotorpy_sim_realtime_factor(s.rotorpy_sim_s)
        parts, rss, sim_factors = [], [], []
        for i in range(s.fast_flights):
            progress(f"fast flight {i + 1}/{s.fast_flights}: {plan_label}, lockstep")
            run = fly(plan, "max", folder, f"fast-{i}", s.flight_timeout_s)
            parts.append(fast_flight(run))
            rss.append(run.peak_rss_mb)
            if rotorpy is not None:
                progress(f"RotorPy simulator {i + 1}/{s.fast_flights}")
                sim_factors.append(rotorpy_sim_realtime_factor(s.rotorpy_sim_s))
        factors = [p.realtime_factor for p in parts]
        figures["fast_flight_realtime_factor"] = Figure.of(factors, higher_is_better=True)
        figures["peak_rss_mb"] = Figure.of(rss, higher_is_better=False)
        if sim_factors:
            figures["rotorpy_sim_realtime_factor"] = Figure.of(sim_factors, higher_is_better=True)
            figures["fast_flight_speedup_vs_rotorpy"] = paired_ratio(factors, sim_factors, higher_is_better=True)

        if s.quick:
            whole_plan, whole_label = short, plan_label
        else:
            whole_plan, whole_label = folder / "circle.toml", "circle (flightplans/circle.toml)"
            whole_plan.write_text(circle_plan())
        wholes, campaigns, sim_pairs = [], [], []
        for i in range(s.fast_flights):
            progress(f"whole flight {i + 1}/{s.fast_flights}: offboard fly {whole_label} --speed max")
            wholes.append(whole_flight(whole_plan, folder, f"whole-{i}", s.flight_timeout_s).realtime_factor)
            progress(f"campaign flight {i + 1}/{s.fast_flights}: {whole_label}")
            campaigns.append(campaign_flight(whole_plan, folder, f"campaign-{i}").realtime_factor)
            if rotorpy is not None:
                progress(f"RotorPy simulator {i + 1}/{s.fast_flights} (beside the whole and campaign flights)")
                sim_pairs.append(rotorpy_sim_realtime_factor(s.rotorpy_sim_s))
        figures["whole_flight_realtime_factor"] = Figure.of(wholes, higher_is_better=True)
        figures["campaign_flight_realtime_factor"] = Figure.of(campaigns, higher_is_better=True)
        if sim_pairs:
            figures["whole_flight_speedup_vs_rotorpy"] = paired_ratio(wholes, sim_pairs, higher_is_better=True)
            figures["campaign_flight_speedup_vs_rotorpy"] = paired_ratio(campaigns, sim_pairs, higher_is_better=True)

        progress("latency flight in real time")
        latency_plan = folder / "latency.toml"
        latency_plan.write_text(short_plan(s.latency_hold_s))
        latency = fly(latency_plan, "1", folder, "latency", s.flight_timeout_s).summary

    after = machine_info()
    machine = {k: v for k, v in after.items() if k != "loadavg"}
    machine["loadavg_start"], machine["loadavg_end"] = before["loadavg"], after["loadavg"]
    run_info = {
        "quick": s.quick,
        "repeats": s.repeats,
        "fast_flight_plan": plan_label,
        "fast_flights": s.fast_flights,
        "fast_flight_vehicle_s": statistics.median(p.vehicle_s for p in parts),
        "fast_flight_wall_s": statistics.median(p.wall_s for p in parts),
        "whole_flight_plan": whole_label,
        "latency_flight_s": latency["vehicle_time_s"],
        "latency_setpoints": latency["setpoints_sent"],
        "rotorpy": rotorpy,
        "wall_time_s": time.monotonic() - started,
    }
    return result_document(figures, latency["loop_latency_ms"], run_info, machine)


def _time_us(seconds: Sequence[float]) -> Figure:
    return Figure.of(seconds, higher_is_better=False).scaled(1e6)


__all__ = ["FULL", "QUICK", "Progress", "Settings", "machine_info", "run_bench"]
