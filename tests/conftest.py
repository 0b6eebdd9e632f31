"""Shared by every tier. Its presence puts ``tests/`` on ``sys.path`` (pytest's rootdir-relative import), so the
helpers here (``flight_helpers``, ``fake_autopilot``, ``px4_sitl``) import by name from any tier's folder.

The tiers: ``tests/*.py`` are unit and stub tests, ``tests/px4/`` flies real PX4, ``tests/conformance/`` runs one
suite on the stub and on PX4. Tests that fly whole flights or run a simulator for seconds are marked ``slow``
(the modules in :data:`SLOW_MODULES`, the PX4 tier and the conformance suite, or a test's own mark), so

    python -m pytest -m "not slow"     # the fast tier: pure code, fakes and short stub sessions, under a minute
"""

from __future__ import annotations

import os
import subprocess
from collections.abc import Callable, Iterator

import pytest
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


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    for item in items:
        path = item.path
        if path.stem in SLOW_MODULES or {"px4", "conformance"} & set(path.parent.parts[-1:]):
            item.add_marker(pytest.mark.slow)


@pytest.fixture(scope="session")
def px4_runtime() -> Runtime:
    """The PX4 SITL runtime ``OFFBOARD_PX4_SITL`` names; the test skips (one line saying how to enable it) without
    the variable, and fails if it names no runtime."""
    spec = os.environ.get(ENV_VAR)
    if not spec:
        pytest.skip(SKIP_REASON)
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
