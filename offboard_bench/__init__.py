"""The bench: what the product costs on this machine, the figures of ``offboard bench`` (docs/performance.md).

It lives beside the product, not in it: ``offboard bench`` is a thin command over :func:`run_bench`, and the
scripts in ``benchmarks/`` time the same inputs in more detail. It ships in the same wheel (with the helix it flies
as package data), so the command runs wherever ``offboard`` is installed; RotorPy is optional (``offboard[bench]``).

Every figure is measured after a warm-up and repeated; the median and the best repeat are kept. "Best" is the lowest
time or the highest rate: on a shared machine the best repeat is the least disturbed one.

- ``controller_step_us``: one position-mode step of the geometric controller with its analytic Omega_c chain
  (:func:`~offboard.control.lee.position_control`) and the mapping of its output to SET_ATTITUDE_TARGET content
  (:func:`~offboard.control.setpoint.attitude_setpoint`), on a tilted, rotating vehicle away from its reference.
- ``reference_step_us``: one ``sample(t)`` of a 10-waypoint minimum-snap trajectory, times cycling over all of it.
- ``stub_physics_steps_per_s``: ``sitl_stub.plant.Plant.advance`` under an attitude command (what offboard flight
  sends): motors, forces, RK4 at 1 kHz, the rate loop at 500 Hz and the attitude loop at 250 Hz.
- ``fast_flight_realtime_factor``: a plan flown by ``python -m offboard fly PLAN --speed max`` against the built-in
  simulator in lockstep, vehicle seconds over wall seconds of the *flying part*
  (:func:`~offboard_bench.report.flying_part`).
- ``whole_flight_realtime_factor``: the whole ``offboard fly PLAN --speed max`` command (circle.toml in a full run),
  start to exit, against the flight's vehicle seconds: imports, the simulator's start, the waits for the pre-arm
  checks and the settled estimate, the flight, AUTO.LAND, the summary (:func:`~offboard_bench.flights.whole_flight`).
- ``campaign_flight_realtime_factor``: the same plan flown as a campaign's worker flies it, with the app already
  loaded (:func:`~offboard_bench.flights.campaign_flight`).
- ``loop_latency_ms``: the flight summary's telemetry receipt -> setpoint send percentiles, for a short plan flown in
  real time (``--speed 1``, 250 Hz).
- ``mcap_write_msgs_per_s``: messages per second of :class:`~offboard.log.recorder.Recorder` fed control steps as
  fast as it takes them, from opening the log to ``close()`` returning (everything encoded, compressed, fsynced);
  ``recorder_us_per_step``: that wall time over the control steps; ``mcap_write_msgs_per_controller_step``: the
  write rate times ``controller_step_us`` of the same run (messages written in the time of one controller step);
  ``replay_msgs_per_s``: typed records per second of :func:`~offboard.log.reader.open_log` reading that log back.
- ``peak_rss_mb``: peak resident set (MiB) of the fast flight's ``offboard fly`` process (``ru_maxrss``, see
  :func:`~offboard_bench.flights.fly`).
- With RotorPy installed, the same kind of work in RotorPy (``rotorpy_se3_update_us``, ``rotorpy_sim_realtime_factor``)
  and the ratios ``controller_speedup_vs_rotorpy``, ``fast_flight_speedup_vs_rotorpy``,
  ``whole_flight_speedup_vs_rotorpy`` and ``campaign_flight_speedup_vs_rotorpy`` (each flight paired with the RotorPy
  run after it); otherwise these are None.

Modules: :mod:`~offboard_bench.report` (pure: statistics, the flight figures from a log's records, the result
document and its table), :mod:`~offboard_bench.measure` (in-process measurements, clocks only),
:mod:`~offboard_bench.rotorpy_compare`, :mod:`~offboard_bench.flights` (child processes) and
:mod:`~offboard_bench.run` (:func:`run_bench`).
"""

from __future__ import annotations

from offboard_bench.flights import BenchError
from offboard_bench.report import format_table
from offboard_bench.run import FULL, QUICK, Settings, run_bench

__all__ = ["FULL", "QUICK", "BenchError", "Settings", "format_table", "run_bench"]
