"""What the flight recorder costs the control loop, and how fast a log reads back.

    python benchmarks/mcap_log.py [--steps N] [--rounds N] [--rate HZ]

Prints, for one control step's worth of records (two telemetry datagrams in, one datagram out, and one
``Recorder.step``: state, trajectory reference, control output, hover-thrust estimator, setpoint):
- the control loop's own cost per step (the recorder calls: stamp and enqueue), median / p99 / max;
- the writer thread's CPU per step (JSON, MCAP chunks, zstd, write, fsync), which runs off the loop;
- how late a periodic loop at HZ wakes up with and without a recorder busy behind it (the GIL contention);
- how much a loop that never idles (a lockstep simulation at full speed) slows down with a recorder;
- log size per minute of flight;
- reader throughput: raw MCAP messages/s, decoded JSON/s, typed records/s, and the time to summarise the flight.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from collections import deque
from collections.abc import Callable
from pathlib import Path

from offboard.log.reader import open_log
from offboard.log.recorder import Recorder
from offboard.log.schema import EventKind
from offboard.log.summary import summarize
from offboard_bench.measure import LoggedStep, logged_steps, record_step


def _percentiles_us(samples_ns: list[int]) -> str:
    ordered = sorted(samples_ns)
    p99 = ordered[int(0.99 * (len(ordered) - 1))]
    median = statistics.median(ordered)
    return f"median {median / 1e3:6.1f} µs, p99 {p99 / 1e3:6.1f} µs, max {ordered[-1] / 1e3:7.1f} µs"


def _plain_appends(queue: deque, step: LoggedStep) -> None:
    """The same eight records' enqueueing with no recorder behind it: a baseline for cold caches after a sleep."""
    now = time.monotonic()
    for item in (
        step.datagrams_in[0],
        step.datagrams_in[1],
        step.datagram_out,
        step.state,
        step.reference,
        step.control,
        step.hover_thrust,
        step.setpoint,
    ):
        queue.append((_plain_appends, round(now * 1e9), item))


def _paced(
    steps: list[LoggedStep], rate_hz: float, record: Callable[[LoggedStep], None] | None
) -> tuple[list[int], list[int]]:
    """Tick at ``rate_hz`` like a control loop woken by telemetry; per step, how late the loop woke (the GIL held
    by the writer thread shows here) and how long ``record`` took."""
    period = round(1e9 / rate_hz)
    late, cost = [], []
    deadline = time.perf_counter_ns() + period
    for step in steps:
        delay = deadline - time.perf_counter_ns()
        if delay > 0:
            time.sleep(delay / 1e9)
        woke = time.perf_counter_ns()
        late.append(max(0, woke - deadline))
        if record is not None:
            record(step)
            cost.append(time.perf_counter_ns() - woke)
        deadline += period
    return late, cost


def bench_control_loop(path: Path, steps: list[LoggedStep], rate_hz: float, rounds: int) -> None:
    """Alternate rounds without and with a recorder, so machine noise hits both alike."""
    late_without: list[int] = []
    late_with: list[int] = []
    cost: list[int] = []
    baseline: list[int] = []
    writer_cpu = 0.0
    for _ in range(rounds):
        queue: deque = deque()
        late, c = _paced(steps, rate_hz, lambda step, queue=queue: _plain_appends(queue, step))
        late_without += late
        baseline += c
        cpu0, main0 = time.process_time(), time.thread_time()
        with Recorder(path, plan="benchmark") as rec:
            late, c = _paced(steps, rate_hz, lambda step, rec=rec: record_step(rec, step))
            main_cpu = time.thread_time() - main0
        writer_cpu += time.process_time() - cpu0 - main_cpu
        late_with += late
        cost += c
    n = rounds * len(steps)
    print(f"{n} control steps at {rate_hz:.0f} Hz, one step = 8 records (2 datagrams in, 1 datagram out, state,")
    print("reference, control, hover thrust, setpoint):")
    print(f"  recorder calls in the loop, per step:  {_percentiles_us(cost)}")
    print(f"  (8 plain deque appends, same pacing):  {_percentiles_us(baseline)}")
    print(
        f"  writer thread CPU per step, off the loop (encode, MCAP, zstd, write, fsync): {writer_cpu / n * 1e6:.0f} µs"
    )
    print(f"  loop wake-up lateness, no recorder:    {_percentiles_us(late_without)}")
    print(f"  loop wake-up lateness, with recorder:  {_percentiles_us(late_with)}")


def _spin(seconds: float) -> None:
    end = time.perf_counter() + seconds
    while time.perf_counter() < end:
        pass


def bench_busy_loop(path: Path, steps: list[LoggedStep], work_s: float) -> None:
    """A loop that never idles (a lockstep simulation at full speed): each step spins ``work_s`` for the physics
    and controller, then records. The recorder competes for the GIL here; how much does it slow the flight?"""
    t0 = time.perf_counter()
    for _ in steps:
        _spin(work_s)
    bare = time.perf_counter() - t0
    t0 = time.perf_counter()
    with Recorder(path, plan="benchmark") as rec:
        for step in steps:
            _spin(work_s)
            record_step(rec, step)
        t_closing = time.perf_counter()
    done = time.perf_counter()
    print(f"busy loop, {work_s * 1e6:.0f} µs of work per step, {len(steps)} steps:")
    print(f"  {len(steps) / bare:6.0f} steps/s without a recorder, {len(steps) / (done - t0):6.0f} steps/s with one")
    print(f"  (close() drained the backlog in {(done - t_closing) * 1e3:.0f} ms)")


def bench_reader(path: Path, steps: list[LoggedStep], rate_hz: float) -> None:
    with Recorder(path, plan="benchmark") as rec:
        rec.event(EventKind.SEGMENT_START, "circle", name="circle", mode="position")
        for step in steps:
            record_step(rec, step)
        rec.event(EventKind.PLAN_COMPLETED, "done")
    flight_s = len(steps) / rate_hz
    print(f"log size: {path.stat().st_size / flight_s * 60 / 1e6:.1f} MB per minute of flight at {rate_hz:.0f} Hz")

    t0 = time.perf_counter()
    log = open_log(path)
    print(f"open_log: {(time.perf_counter() - t0) * 1e3:.1f} ms for {log.message_count} messages")

    def rate(label: str, count_messages) -> None:
        t0 = time.perf_counter()
        n = count_messages()
        dt = time.perf_counter() - t0
        print(f"{label:34s} {n / dt:9.0f} msg/s ({n} in {dt:.2f} s)")

    rate("reader, raw MCAP messages:", lambda: sum(1 for _ in log.messages()))
    rate("reader, decoded JSON:", lambda: sum(1 for m in log.messages() if m.json() is not None))
    rate("reader, typed records:", lambda: sum(1 for _ in log.records()))
    t0 = time.perf_counter()
    summary = summarize(log)
    print(
        f"summarize: {(time.perf_counter() - t0):.2f} s for a {flight_s:.0f} s flight"
        f" ({summary['setpoints_sent']} setpoints)"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=500, help="control steps per round (default 500)")
    parser.add_argument("--rounds", type=int, default=4, help="rounds with and without a recorder (default 4)")
    parser.add_argument("--rate", type=float, default=250.0, help="control rate, Hz (default 250)")
    args = parser.parse_args()
    steps = logged_steps(args.steps, args.rate)
    with tempfile.TemporaryDirectory() as tmp:
        bench_control_loop(Path(tmp) / "loop.mcap", steps, args.rate, args.rounds)
        bench_busy_loop(Path(tmp) / "busy.mcap", logged_steps(10_000, args.rate), 100e-6)
        bench_reader(Path(tmp) / "read.mcap", logged_steps(int(60 * args.rate), args.rate), args.rate)


if __name__ == "__main__":
    main()
