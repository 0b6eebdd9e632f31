"""No orphans from ``offboard fly``: its built-in simulator exits within a second of the app's death, ``kill -9``
included (no handler, no finaliser of the app runs).

tests/test_stub_orphans.py kills a small parent that starts :class:`offboard.builtin_sim.BuiltinSimulator`; here the
parent is the real ``offboard fly`` in the middle of a real-time flight. The simulator is found as the app's child
in /proc, and every process is stopped by its PID in a finaliser.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest
from flight_helpers import PLANS, offboard_command, wait_for_line
from test_stub_orphans import EXIT_WITHIN_S, gone_within, killed_at_exit

from offboard.builtin_sim import BuiltinSimulator
from sitl_stub import cli

pytestmark = [
    pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc"),
    pytest.mark.timeout(60),
]


def children(pid: int) -> list[int]:
    """The PIDs whose parent is ``pid``, from each process's /proc stat (/proc/PID/task/*/children needs a kernel
    built with CONFIG_PROC_CHILDREN, which this machine's is not)."""
    found = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except (FileNotFoundError, ProcessLookupError, IndexError):  # gone meanwhile
            continue
        if int(fields[1]) == pid:
            found.append(int(stat.parent.name))
    return found


def is_simulator(pid: int) -> bool:
    return Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")[1:3] == [b"-m", b"sitl_stub"]


def test_the_builtin_simulator_dies_with_a_killed_offboard_fly(tmp_path):
    app = subprocess.Popen(
        offboard_command("fly", str(PLANS / "hover.toml"), "--speed", "1", "--log", str(tmp_path / "flight.mcap")),
        stdin=subprocess.DEVNULL,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        cwd=tmp_path,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )
    try:
        with killed_at_exit([]) as sims:
            # Printed once the simulator is up and its heartbeat has come: the app is flying it.
            wait_for_line(app.stderr, "waiting for the vehicle to be healthy and armable")
            sims += [pid for pid in children(app.pid) if is_simulator(pid)]
            assert len(sims) == 1, children(app.pid)
            os.kill(app.pid, signal.SIGKILL)
            app.wait(timeout=10)
            assert gone_within(sims[0], EXIT_WITHIN_S), f"simulator {sims[0]} outlived the app by {EXIT_WITHIN_S} s"
    finally:
        if app.poll() is None:  # the app is killed through Popen, which knows whether its PID is still its own
            app.kill()
            app.wait()
        app.stderr.close()


def test_the_app_at_max_speed_runs_the_builtin_simulator_in_strict_lockstep():
    def speed(args: list[str]) -> str:
        return args[args.index("--speed") + 1]

    assert speed(BuiltinSimulator(14540, speed="max").args) == "lockstep"
    assert speed(BuiltinSimulator(14540, speed="1").args) == "1"
    assert cli.build_parser().parse_args(["--speed", "lockstep"]).speed == "lockstep"
    assert cli.build_parser().parse_args(["--speed", "max", "--idle-speed", "5"]).idle_speed == 5.0
