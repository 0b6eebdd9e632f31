"""Where a campaign's flights run: a local process pool (one flight per task), or a Ray cluster.

Each worker process flies one flight at a time, and each flight starts its own simulator child, which exits
within a second of its worker (``--parent-pid``); a worker dies with its parent. Workers ignore SIGINT: on Ctrl-C
(or any exception in the caller) the pool kills its workers by PID, the simulators follow, and only the finished
flights, already in the journal, remain. The processes are started with ``spawn``, never ``fork`` (the caller may
have threads, and each flight runs its own asyncio loop and subprocesses) nor ``forkserver``: a worker must be the
campaign's own child to die with it. A forkserver's worker outlives a SIGKILLed campaign (measured): it holds the
write end of the pool's call queue, so it never reads the end of it, and its parent, the forkserver, waits for it.
"""

from __future__ import annotations

import contextlib
import logging
import multiprocessing
import os
import signal
from collections.abc import Iterator, Sequence
from concurrent.futures import Future, ProcessPoolExecutor, as_completed
from typing import Any

from offboard.campaign.results import error_row
from offboard.campaign.worker import FlightTask, run_flight, start_worker
from offboard.errors import OffboardError


class RayError(OffboardError):
    """Ray is not installed, or the cluster cannot be reached (exit 1)."""

    exit_code = 1


def run_local(tasks: Sequence[FlightTask], workers: int) -> Iterator[dict[str, Any]]:
    """Fly ``tasks`` on ``workers`` processes; each flight's row as it finishes."""
    context = multiprocessing.get_context("spawn")
    pids = context.SimpleQueue()
    executor = ProcessPoolExecutor(max_workers=workers, mp_context=context, initializer=_start_worker, initargs=(pids,))
    try:
        futures: dict[Future[dict[str, Any]], FlightTask] = {executor.submit(run_flight, t): t for t in tasks}
        for future in as_completed(futures):
            yield _row(futures[future], future)
    except BaseException:  # Ctrl-C, a kill turned into SystemExit, the caller stopping early
        executor.shutdown(wait=False, cancel_futures=True)
        _kill(pids)
        raise
    executor.shutdown()


def run_ray(tasks: Sequence[FlightTask], address: str) -> Iterator[dict[str, Any]]:
    """Fly each task as a Ray task on the cluster at ``address`` ("auto": the local one); rows as they finish.
    The flights' logs are written where the tasks run: on one machine, where a local run puts them."""
    try:
        import ray
    except ImportError:
        raise RayError("--ray needs Ray: pip install 'offboard[ray]'") from None
    try:
        ray.init(address=address, log_to_driver=False, logging_level=logging.WARNING)
    except (ConnectionError, RuntimeError, ValueError) as exc:
        raise RayError(f"--ray {address}: cannot connect: {exc}") from None
    try:
        remote = ray.remote(num_cpus=1, max_retries=0)(run_flight)
        pending = {remote.remote(t): t for t in tasks}
        try:
            while pending:
                done, _ = ray.wait(list(pending), num_returns=1)
                task = pending.pop(done[0])
                try:
                    yield ray.get(done[0])
                except Exception as exc:  # the task's own failure: that flight's error row
                    yield error_row(task.id, task.params, f"Ray task failed: {exc}".splitlines()[0])
        except BaseException:
            for ref in pending:
                ray.cancel(ref, force=True)
            raise
    finally:
        ray.shutdown()


def _row(task: FlightTask, future: Future[dict[str, Any]]) -> dict[str, Any]:
    """The flight's row; a worker that raised (a bug, a log that cannot be read) gives that flight's error row."""
    try:
        return future.result()
    except Exception as exc:
        return error_row(task.id, task.params, f"{type(exc).__name__}: {exc}".splitlines()[0])


def _start_worker(pids: Any) -> None:
    start_worker()
    pids.put(os.getpid())


def _kill(pids: Any) -> None:
    while not pids.empty():
        pid = pids.get()
        with contextlib.suppress(ProcessLookupError):  # it had finished already
            os.kill(pid, signal.SIGKILL)


__all__ = ["RayError", "run_local", "run_ray"]
