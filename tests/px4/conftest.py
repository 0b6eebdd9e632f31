"""The real-PX4 tier: fixtures that start PX4 SITL (SIH) for one test and stop it by PID, and a report of the
figures each flight measured, printed at the end of the run.

Without ``OFFBOARD_PX4_SITL`` every test here skips with one line saying how to enable the tier; CI sets it and
fails when the tier was skipped (``.ci/run``).
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest
from px4_sitl import SOUND_ESTIMATE_PARAMS, TIER_SPEED, Px4, Runtime, running_px4

# (test, figure, value) rows for the end-of-run report
REPORT: list[tuple[str, str, str]] = []


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    here = Path(__file__).parent
    for item in items:
        if here in Path(item.fspath).parents:
            item.add_marker(pytest.mark.px4)


@pytest.fixture
def px4(px4_runtime: Runtime, tmp_path: Path) -> Iterator[Px4]:
    """A fresh PX4 SITL for this test (its own work folder, the first free instance) with the EKF2 parameters that
    make SIH's estimate sound (:data:`px4_sitl.SOUND_ESTIMATE_PARAMS`) at :data:`TIER_SPEED`, stopped by PID."""
    with running_px4(px4_runtime, tmp_path / "px4", params=SOUND_ESTIMATE_PARAMS, speed=TIER_SPEED) as sitl:
        yield sitl


@pytest.fixture
def report(request: pytest.FixtureRequest):
    """``report(figure, value)`` adds a line to the tier's end-of-run table."""

    def add(figure: str, value: str) -> None:
        REPORT.append((request.node.name, figure, value))

    return add


def pytest_terminal_summary(terminalreporter: pytest.TerminalReporter) -> None:
    if not REPORT:
        return
    terminalreporter.section("real PX4 SITL: figures measured")
    width = max(len(t) for t, _, _ in REPORT)
    for test, figure, value in REPORT:
        terminalreporter.write_line(f"{test:<{width}}  {figure}: {value}")
