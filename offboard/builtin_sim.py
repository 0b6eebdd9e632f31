"""The built-in simulator, used when no autopilot URL is given: ``sitl_stub`` on loopback UDP, in a child process
(:class:`BuiltinSimulator`) or in the app's own event loop (:class:`InProcessSimulator`).

Either way the app talks to it exactly as it talks to PX4 (UDP, MAVLink, its own clock). In real time a child
process runs the simulator on the machine's other core, like PX4 SITL, so the app's work never delays a tick. In
strict lockstep (``offboard fly --speed max``, a campaign's flights) the two take turns anyway, and in one process
the same flight, record for record, costs about a third less CPU: no second interpreter to start, no hand-over
between processes (docs/performance.md). The app listens first (``udpin://127.0.0.1:PORT`` on a free port) and the
simulator is started with ``--port PORT``, so it sends its first heartbeat to the app as PX4's offboard link sends
to 14540.

With a signing key the simulator signs as the app does. The key goes to it in a file only the user can read
(``--signing-key-file``), deleted once the simulator is up, because any user of the machine can read a command line.

The simulator is started with ``--parent-pid`` of this process, so it exits within a second of the app's death
however the app dies (``kill -9`` included): no simulator outlives the app that started it. It always binds free
ports (tests run beside a real PX4 on PX4's fixed ones); ``instance`` N gives it PX4 SITL instance N's system id
(N + 1), and ``gcs_port`` adds PX4's ground-station link, sending to that port from a free one (``gcs_local_port``),
where a test can play the ground station (e.g. command Hold mid-flight). ``faults`` are ``sitl-stub``'s link-fault
options without the dashes (``{"loss": "0.1", "latency": "20"}``).
"""

from __future__ import annotations

import asyncio
import collections
import contextlib
import os
import re
import sys
import tempfile
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

from offboard.errors import OffboardError

_READY = re.compile(rb"^sitl-stub: udp (\S+):(\d+) -> \S+ gcs (?:\S+:(\d+) -> \S+|off) sysid (\d+)")
START_TIMEOUT_S = 20.0


class SimulatorError(OffboardError):
    """The built-in simulator would not start; the message is one line."""

    exit_code = 1


class BuiltinSimulator:
    """``async with BuiltinSimulator(port, speed="max") as sim: ...`` runs ``python -m sitl_stub`` until exit."""

    def __init__(
        self,
        port: int,
        *,
        speed: str = "1",
        seed: int = 0,
        vehicle: Path | None = None,
        signing_key: bytes | None = None,
        instance: int | None = None,
        gcs_port: int | None = None,
        perfect_state: bool = False,
        faults: Mapping[str, str] | None = None,
    ) -> None:
        self.args = simulator_args(port, speed, seed, vehicle, instance, gcs_port, perfect_state, faults)
        self.args += ["--parent-pid", str(os.getpid())]
        self._signing_key = signing_key
        self.process: asyncio.subprocess.Process | None = None
        self.local_port: int | None = None
        """The simulator's onboard (offboard API) link port, once started."""
        self.gcs_local_port: int | None = None
        """Its ground-station link's port, once started with a ``gcs_port``."""
        self.sysid: int | None = None
        """Its MAV_SYS_ID, once started."""
        self.stderr_tail: collections.deque[str] = collections.deque(maxlen=20)
        self._drain: asyncio.Future[None] | None = None

    async def start(self) -> BuiltinSimulator:
        with _key_file(self._signing_key) as key_args:
            self.process = await asyncio.create_subprocess_exec(
                sys.executable,
                "-m",
                "sitl_stub",
                *self.args,
                *key_args,
                stdin=asyncio.subprocess.DEVNULL,
                stdout=asyncio.subprocess.PIPE,
                stderr=asyncio.subprocess.PIPE,
            )
            assert self.process.stdout is not None
            try:
                line = await asyncio.wait_for(self.process.stdout.readline(), START_TIMEOUT_S)
            except TimeoutError:
                await self.stop()
                raise SimulatorError(f"the built-in simulator did not start within {START_TIMEOUT_S:g} s") from None
        match = _READY.match(line)
        if match is None:
            err = b""
            if self.process.stderr is not None:
                with contextlib.suppress(TimeoutError):
                    err = await asyncio.wait_for(self.process.stderr.read(), 5.0)
            await self.stop()
            detail = (err or line).decode(errors="replace").strip().splitlines()
            raise SimulatorError(f"the built-in simulator failed: {detail[-1] if detail else 'no output'}")
        self.local_port = int(match.group(2))
        self.gcs_local_port = None if match.group(3) is None else int(match.group(3))
        self.sysid = int(match.group(4))
        self._drain = asyncio.ensure_future(self._keep_stderr())
        return self

    async def _keep_stderr(self) -> None:
        # Read the child's stderr so it can never block on a full pipe; its last lines explain a crash.
        assert self.process is not None and self.process.stderr is not None
        async for line in self.process.stderr:
            self.stderr_tail.append(line.decode(errors="replace").rstrip())

    async def stop(self) -> None:
        process, self.process = self.process, None
        if process is None or process.returncode is not None:
            return
        with contextlib.suppress(ProcessLookupError):
            process.terminate()
        try:
            await asyncio.wait_for(process.wait(), 5.0)
        except TimeoutError:
            with contextlib.suppress(ProcessLookupError):
                process.kill()
            await process.wait()
        if self._drain is not None:
            await asyncio.gather(self._drain, return_exceptions=True)

    async def __aenter__(self) -> BuiltinSimulator:
        return await self.start()

    async def __aexit__(self, *exc: object) -> None:
        await self.stop()


def simulator_args(
    port: int,
    speed: str = "1",
    seed: int = 0,
    vehicle: Path | None = None,
    instance: int | None = None,
    gcs_port: int | None = None,
    perfect_state: bool = False,
    faults: Mapping[str, str] | None = None,
) -> list[str]:
    """``sitl-stub``'s arguments for a built-in simulator sending to ``port`` from a free one."""
    # "max" is strict lockstep: the app steps every tick from the first (offboard.link.lockstep), so the whole
    # flight, waits and AUTO.LAND included, runs as fast as the two can take turns, the same at any load.
    args = ["--port", str(port), "--local-port", "0", "--speed", "lockstep" if speed == "max" else speed]
    args += ["--seed", str(seed)]
    if vehicle is not None:
        args += ["--vehicle", str(vehicle)]
    if instance is not None:
        args += ["--instance", str(instance)]
    if gcs_port is not None:
        args += ["--gcs-port", str(gcs_port)]
    if perfect_state:
        args.append("--perfect-state")
    for name, value in (faults or {}).items():
        args += [f"--{name}", str(value)]
    return args


class InProcessSimulator:
    """The built-in simulator in the app's own process and event loop, on loopback UDP as the child process is:
    ``sitl-stub`` built from the same arguments (:func:`simulator_args`; no signing), the same flight, record for
    record. Lockstep flights use it (``offboard fly --speed max`` unsigned, a campaign's flights)."""

    def __init__(self, port: int, *, signing_key: bytes | None = None, **options: Any) -> None:
        if signing_key is not None:
            raise SimulatorError("the in-process simulator does not sign: fly a signed link with the child process")
        self.args = simulator_args(port, **options)
        self.local_port: int | None = None
        self.gcs_local_port: int | None = None
        self.sysid: int | None = None
        self._sim: Any = None

    async def start(self) -> InProcessSimulator:
        from sitl_stub.cli import simulator_from_argv  # the simulator is loaded only when one is flown in-process

        try:
            sim = simulator_from_argv(self.args)
            await sim.start()
        except (ValueError, OSError) as exc:
            raise SimulatorError(f"the built-in simulator failed: {exc}") from None
        self._sim = sim
        self.local_port, self.sysid = sim.local_port, sim.sysid
        self.gcs_local_port = sim.gcs_local_port
        return self

    async def stop(self) -> None:
        sim, self._sim = self._sim, None
        if sim is not None:
            await sim.stop()

    async def __aenter__(self) -> InProcessSimulator:
        return await self.start()

    async def __aexit__(self, *exc: object) -> None:
        await self.stop()


@contextlib.contextmanager
def _key_file(key: bytes | None) -> Iterator[list[str]]:
    """The simulator's arguments for ``key``: a private file holding its hex digits, removed on exit."""
    if key is None:
        yield []
        return
    fd, path = tempfile.mkstemp(prefix="offboard-key-", suffix=".hex")  # mode 0600
    try:
        with os.fdopen(fd, "w") as f:
            f.write(key.hex())
        yield ["--signing-key-file", path]
    finally:
        os.unlink(path)


__all__ = ["BuiltinSimulator", "SimulatorError"]
