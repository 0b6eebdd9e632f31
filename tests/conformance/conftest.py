"""The conformance suite: each test is written once against a backend and runs on ``stub`` (``sitl_stub`` with
PX4's warm-up) and on ``px4`` (the runtime ``OFFBOARD_PX4_SITL`` names, with PX4's stock parameters).

The expectations are PX4 v1.15 SIH's behaviour as a MAVLink client sees it on the onboard link; where PX4 varies
from run to run the test says by how much. Both backends run at :data:`SPEED` times real time, and every figure is
read from the vehicle's own timestamps, so the speed and the machine's load change how long the suite takes, not
what it measures (the stub runs at :data:`STUB_SPEED`). Each module boots one vehicle per backend (module scope),
scripts one session on it in a fixture,
and its tests assert on what the session saw.
"""

from __future__ import annotations

import contextlib
import os
import subprocess
import sys
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path

import pytest
from client import Client
from flight_helpers import stop_process
from px4_sitl import Runtime, free_instance, running_px4

SPEED = 2.0  # PX4's lockstep factor (the real-PX4 tier's)
STUB_SPEED = 4.0  # the stub keeps up at twice that, and the suite's stub half takes half the time
BACKENDS = ["stub", pytest.param("px4", marks=pytest.mark.px4)]
ROOT = Path(__file__).resolve().parents[2]


@dataclass
class Backend:
    name: str
    instance: int
    client: Client

    @property
    def system_id(self) -> int:
        return self.instance + 1


@contextlib.contextmanager
def _stub(instance: int, warmup: str) -> Iterator[None]:
    process = subprocess.Popen(
        [sys.executable, "-m", "sitl_stub", "--instance", str(instance), "--speed", f"{STUB_SPEED:g}",
         "--warmup", warmup, "--gcs-port", "0", "--parent-pid", str(os.getpid())],
        cwd=ROOT,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )  # fmt: skip
    try:
        yield
    finally:
        stop_process(process)


@contextlib.contextmanager
def booted(
    name: str, runtime: Runtime | None, folder: Path, params: Mapping[str, float] | None = None, warmup: str = "px4"
) -> Iterator[Backend]:
    """A freshly started backend on the first free instance (PX4 with ``params`` set from boot, the stub with
    ``warmup``) and a client connected to its onboard link; both stopped (the vehicle by its PID) on exit."""
    instance = free_instance()
    if runtime is None:
        vehicle = _stub(instance, warmup)
    else:
        vehicle = running_px4(runtime, folder, instance=instance, params=params, speed=SPEED)
    with vehicle:
        client = Client(14540 + instance, instance + 1)
        try:
            client.connect(wall_s=60.0)
            yield Backend(name, instance, client)
        finally:
            client.close()


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line(
        "markers",
        "xfail_on_stub(reason, strict=True): a difference from PX4 the stub keeps (docs/fidelity.md), an xfail",
    )


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """A known difference fails on the stub as expected, and fails the run the day it passes (strict), unless the
    stub's figure sits so near PX4's band that the machine's load can carry it in (``strict=False``)."""
    for item in items:
        marker = item.get_closest_marker("xfail_on_stub")
        if marker is not None and "[stub]" in item.nodeid:
            strict = marker.kwargs.get("strict", True)
            item.add_marker(pytest.mark.xfail(reason=marker.kwargs["reason"], strict=strict))


@pytest.fixture(scope="module", params=BACKENDS)
def backend(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> Iterator[Backend]:
    """The module's vehicle: PX4 with the module's ``PX4_PARAMS`` (default: stock), the stub with its
    ``STUB_WARMUP`` (default: PX4's)."""
    runtime = request.getfixturevalue("px4_runtime") if request.param == "px4" else None
    params = getattr(request.module, "PX4_PARAMS", None)
    warmup = getattr(request.module, "STUB_WARMUP", "px4")
    with booted(request.param, runtime, tmp_path_factory.mktemp(request.param), params, warmup) as b:
        yield b
