"""Shared by every tier. Its presence puts ``tests/`` on ``sys.path`` (pytest's rootdir-relative import), so the
helpers here (``flight_helpers``, ``fake_autopilot``, ``px4_sitl``) import by name from any tier's folder.

The tiers: ``tests/*.py`` are unit and stub tests, ``tests/px4/`` flies real PX4, ``tests/conformance/`` runs one
suite on the stub and on PX4. Tests that fly whole flights or run a simulator for seconds are marked ``slow``
(the modules in :data:`SLOW_MODULES`, the PX4 tier and the conformance suite, or a test's own mark), so

    python -m pytest -m "not slow"     # the fast tier: pure code, fakes and short stub sessions, under a minute

Tests run side by side, one pytest-xdist worker per core and one module per worker at a time (pyproject's
``-n auto --dist loadfile``), the longest modules first (:data:`LONG_FIRST`), except the real-PX4 tier: PX4's
estimator suffers on a loaded machine, so a run that may fly PX4 (``OFFBOARD_PX4_SITL`` set and a selection that
keeps ``px4`` tests) runs in one process (:func:`pytest_xdist_auto_num_workers`), and a PX4 test in a run of
several workers skips saying so.
"""

from __future__ import annotations

import os
import subprocess
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
from _pytest.mark.expression import Expression
from flight_helpers import stop_process
from px4_sitl import ENV_VAR, SKIP_REASON, Runtime, RuntimeNotFound, find_runtime

SLOW_MODULES = frozenset(
    {
        "test_app_signing",  # a signed flight
        "test_bench_smoke",
        "test_builtin_sim",
        "test_campaign_flights",
        "test_fleet",
        "test_fly_e2e",
        "test_fly_failsafes",
        "test_fly_faults",
        "test_fly_takeover",
        "test_fly_twin",
        "test_hover_estimator_flight",
        "test_link_stream",
        "test_replay",  # its fixtures fly
        "test_reproduce",
        "test_stub_mavsdk",
    }
)
"""Modules whose every test flies or runs a simulator for seconds of wall time."""

LONG_FIRST = (
    "test_fly_e2e.py",  # 13 flights, about 140 s
    "conformance/test_ground.py",  # the stub booting at 4x real time: mostly waiting, beside the flights
    "test_lockstep.py",
    "conformance/test_flight.py",
    "test_campaign_flights.py",
    "test_link_stream.py",
    "test_fly_faults.py",
    "test_fleet.py",
    "test_fly_twin.py",
    "test_bench_smoke.py",
    "test_fly_takeover.py",
    "test_stub_mavsdk.py",  # real time
)
"""The modules that take longest (under ``tests/``), in the order the workers take them up (``--dist loadfile``
with ``--no-loadscope-reorder``, pyproject's addopts), the rest after them in collection order: a long module
left for the end would run alone while the other workers idle, and the ones that mostly wait go beside ones that
keep the cores busy."""


def pytest_xdist_auto_num_workers(config: pytest.Config) -> int | None:
    """``-n auto``: one process when the run may fly PX4 (it runs alone), else xdist's own count (one per core)."""
    return 0 if os.environ.get(ENV_VAR) and _may_select_px4(config.option.markexpr) else None


def _may_select_px4(markexpr: str) -> bool:
    """Whether ``-m markexpr`` keeps tests marked ``px4`` (which are all ``slow``)."""
    if not markexpr:
        return True
    try:
        return bool(Expression.compile(markexpr).evaluate(lambda name, **_: name in {"px4", "slow"}))
    except Exception:  # an expression pytest itself will reject: no reason to start workers for it
        return True


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    for item in items:
        path = item.path
        if path.stem in SLOW_MODULES or {"px4", "conformance"} & set(path.parent.parts[-1:]):
            item.add_marker(pytest.mark.slow)
    here = Path(__file__).parent
    rank = {name: i for i, name in enumerate(LONG_FIRST)}

    def order(item: pytest.Item) -> int:
        return rank.get(item.path.relative_to(here).as_posix(), len(LONG_FIRST))

    items.sort(key=order)  # stable: each module's tests, and the other modules, keep their order


@pytest.fixture(scope="session")
def px4_runtime() -> Runtime:
    """The PX4 SITL runtime ``OFFBOARD_PX4_SITL`` names; the test skips (one line saying how to enable it) without
    the variable, and fails if it names no runtime."""
    spec = os.environ.get(ENV_VAR)
    if not spec:
        pytest.skip(SKIP_REASON)
    if int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1")) > 1:
        pytest.skip("real-PX4 tier: it runs alone, not beside other pytest-xdist workers: give -n auto or -n 0")
    try:
        return find_runtime(spec)
    except RuntimeNotFound as exc:
        pytest.fail(str(exc))


@pytest.fixture
def started() -> Iterator[Callable[[subprocess.Popen], subprocess.Popen]]:
    """Hands each process the test starts to ``started(process)``; when the test ends, passed or failed (an assert,
    a timeout, an exception), every one still running is stopped by its PID and its pipes are closed, so that a
    failing test leaves no app or simulator behind."""
    processes: list[subprocess.Popen] = []

    def take(process: subprocess.Popen) -> subprocess.Popen:
        processes.append(process)
        return process

    yield take
    for process in reversed(processes):  # the app before the simulator it flies
        stop_process(process)
        for stream in (process.stdin, process.stdout, process.stderr):
            if stream is not None:
                stream.close()
