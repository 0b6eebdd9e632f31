"""No orphans: the built-in simulator dies with the app that started it, however the app dies.

A real parent process starts the simulator through :class:`offboard.builtin_sim.BuiltinSimulator`, as ``offboard
fly`` does, and is then killed with SIGKILL (no handler, no finaliser runs). The simulator must be gone within a
second, found by polling its PID with a bounded deadline. Every process is stopped by PID in a finaliser.
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
EXIT_WITHIN_S = 1.0
START_TIMEOUT_S = 30.0

PARENT = """
import asyncio, socket, sys
from offboard.builtin_sim import BuiltinSimulator

async def main():
    app = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    app.bind(("127.0.0.1", 0))
    async with BuiltinSimulator(app.getsockname()[1], speed="max") as sim:
        print(sim.process.pid, flush=True)
        await asyncio.Event().wait()

asyncio.run(main())
"""


def alive(pid: int) -> bool:
    """Whether ``pid`` runs (a zombie has exited: only its parent has not reaped it yet)."""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (FileNotFoundError, ProcessLookupError, IndexError):
        return False
    return state != "Z"


def gone_within(pid: int, seconds: float) -> bool:
    deadline = time.monotonic() + seconds
    while alive(pid):
        if time.monotonic() > deadline:
            return False
        time.sleep(0.01)
    return True


@contextlib.contextmanager
def killed_at_exit(pids: list[int]) -> Iterator[list[int]]:
    """Whatever happens, SIGKILL every PID collected here (those still alive)."""
    try:
        yield pids
    finally:
        for pid in pids:
            if alive(pid):
                with contextlib.suppress(ProcessLookupError):
                    os.kill(pid, signal.SIGKILL)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
@pytest.mark.parametrize("how", [signal.SIGKILL, signal.SIGTERM])
def test_the_builtin_simulator_dies_with_its_parent(how):
    parent = subprocess.Popen(
        [sys.executable, "-c", PARENT], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT
    )
    with killed_at_exit([parent.pid]) as pids:
        try:
            line = parent.stdout.readline()  # the simulator's PID, once it is up
            sim = int(line)
        except ValueError:
            parent.kill()
            pytest.fail(f"the parent did not start the simulator: {line!r} {parent.communicate(timeout=10)[1]}")
        pids.append(sim)
        assert alive(sim) and Path(f"/proc/{sim}/cmdline").read_bytes().split(b"\0")[1:3] == [b"-m", b"sitl_stub"]
        os.kill(parent.pid, how)  # SIGTERM: asyncio's default, no cleanup either
        parent.wait(timeout=10)
        assert gone_within(sim, EXIT_WITHIN_S), f"simulator {sim} outlived its parent by {EXIT_WITHIN_S} s"
    parent.stdout.close()
    parent.stderr.close()


def test_a_parent_already_gone_is_noticed_at_once():
    not_the_parent = os.getpid() + 1  # the child's parent is this process
    out = subprocess.run(
        [sys.executable, "-m", "sitl_stub", "--local-port", "0", "--parent-pid", str(not_the_parent)],
        capture_output=True,
        text=True,
        timeout=START_TIMEOUT_S,
    )
    assert out.returncode == 1 and out.stderr == f"sitl-stub: parent process {not_the_parent} is gone\n"
    assert out.stdout == ""
