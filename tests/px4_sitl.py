"""A real PX4 SITL (SIH quadrotor) for the tests: found through ``OFFBOARD_PX4_SITL``, started in a fresh work folder
as a chosen instance, stopped by its PID.

``OFFBOARD_PX4_SITL`` names a runtime: a folder with ``bin/px4`` and ``etc/`` (such as a relocatable SITL with its
``run`` script), or a PX4-Autopilot build tree (``build/px4_sitl_default/bin/px4``), or that build folder itself.
PX4 is started the way its ``run`` script and PX4's ``sitl`` launch do it: ``bin/px4 -d -i N -w WORKDIR etc`` with
SIH's environment. PX4's start-up script calls ``px4-param``, ``px4-commander``... which are symlinks to ``px4``
beside it; a runtime whose aliases lost their symlink nature in a copy (plain files, not executable) cannot run
them, so PX4 is started from a folder of fresh symlinks to the runtime's binary, made in the test's own folder
(nothing of the runtime is copied or changed). The child gets the parent-death signal, so a killed test run leaves
no PX4 behind, and the fixture stops it by PID in any case.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import signal
import socket
import subprocess
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path

ENV_VAR = "OFFBOARD_PX4_SITL"
SKIP_REASON = (
    f"real-PX4 tier: set {ENV_VAR} to a PX4 SITL runtime (a folder with bin/px4 and etc/, e.g. ../shared/px4-sitl, "
    "or a PX4-Autopilot build tree) to run it"
)
SIH_ENV = {
    "PX4_SYS_AUTOSTART": "10040",
    "PX4_SIMULATOR": "sihsim",
    "PX4_SIM_MODEL": "sihsim_quadx",
    "HEADLESS": "1",
}
MAX_INSTANCE = 9  # PX4 gives instances above 10 one shared offboard port (14549)
_PR_SET_PDEATHSIG = 1


class RuntimeNotFound(Exception):
    """``OFFBOARD_PX4_SITL`` names no PX4 runtime; the message says what was looked for."""


@dataclass(frozen=True)
class Runtime:
    binary: Path
    etc: Path


def find_runtime(spec: str) -> Runtime:
    root = Path(spec).expanduser().resolve()
    for base in (root, root / "build" / "px4_sitl_default"):
        binary, etc = base / "bin" / "px4", base / "etc"
        if binary.is_file() and etc.is_dir():
            return Runtime(binary, etc)
    raise RuntimeNotFound(f"{ENV_VAR}={spec}: no bin/px4 and etc/ there nor in build/px4_sitl_default/")


def _ports_free(instance: int) -> bool:
    """PX4's instance binds 14580+N (offboard link) and 18570+N (GCS link) and sends to 14540+N, where the test's
    app will listen: all three must be free."""
    for port in (14580 + instance, 18570 + instance, 14540 + instance):
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            try:
                s.bind(("0.0.0.0", port))
            except OSError:
                return False
    return True


def free_instance() -> int:
    for instance in range(MAX_INSTANCE + 1):
        if _ports_free(instance):
            return instance
    raise RuntimeError("no free PX4 SITL instance: ports 14540-14549 / 14580-14589 / 18570-18579 are all taken")


SOUND_ESTIMATE_PARAMS: dict[str, float] = {
    "EKF2_GPS_CTRL": 5,  # GPS position and velocity, not GPS height (0.49 m of noise on SIH's GPS altitude)
    "EKF2_BARO_NOISE": 0.2,  # SIH's baro has 0.08 m of noise, not the 3.5 m EKF2 assumes: height from the baro
    "EKF2_ACC_NOISE": 1.0,  # SIH's accelerometer noise is 0.5-1.8 m/s² (EKF2 assumes 0.35; 1.0 is its maximum)
    "EKF2_GYR_NOISE": 0.1,  # SIH's gyro noise is 0.02-0.10 rad/s (EKF2 assumes 0.015; 0.1 is its maximum)
    "EKF2_GRAV_NOISE": 0.4,  # tilt alignment in ~11 s instead of 33 s, with no pre-arm drop-outs measured
}
"""EKF2 parameters that make PX4 v1.15 SIH's estimate sound for testing: its simulated sensors are far noisier (or,
for the baro, far quieter) than EKF2's defaults assume. Measured standing still from "ready" (RMS / max vs SIH's
truth): z 0.58 / 0.95 m stock, 0.22 / 0.35 m with these; vy 0.33 -> 0.15 m/s; yaw 13.6° -> 3.4°; pre-arm passes
at 12.8 s of PX4 time instead of 35. docs/px4.md has the table."""


TIER_SPEED = 2.0
"""PX4's lockstep clock in the tier runs at twice real time, which halves the tier's wall time (the survey alone
flies 289 s). The app keeps to the vehicle's clock, so a flight is the same flight; only the link's latency doubles
in vehicle time. Measured: the circle with body-rate output 13.6 / 29.2 cm (RMS / max) at 2x, 10.8 / 20.1 cm at
1x; 4x ended in a tilt failsafe (px4-sitl's README). The stock new-user hover flies at 1x, as a user runs it."""


def _bin_folder(runtime: Runtime, folder: Path, params: Mapping[str, float]) -> Path:
    """``folder/px4`` -> the runtime's binary, every ``px4-*`` alias as a symlink to it, and, with ``params``, a
    ``px4-rc.params`` of ``param set`` lines: PX4's start-up script sources that file from its own bin folder
    (PX4 puts it first in PATH) after the airframe's defaults and before the modules start, so the values hold
    from boot, including those that only a reboot would apply."""
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "px4").symlink_to(runtime.binary)
    for alias in runtime.binary.parent.glob("px4-*"):
        if alias.name == "px4-rc.params" and params:
            continue
        (folder / alias.name).symlink_to("px4" if _is_alias_stub(alias) else alias.resolve())
    if params:
        lines = [f"param set {name} {value:g}" for name, value in params.items()]
        (folder / "px4-rc.params").write_text("\n".join(lines) + "\n")
    return folder / "px4"


def _is_alias_stub(path: Path) -> bool:
    """An alias that runs ``px4``: a symlink to it, or one flattened into a file holding the word "px4"."""
    if path.is_symlink():
        return path.resolve().name == "px4"
    try:
        return path.stat().st_size < 16 and path.read_text().strip() == "px4"
    except (OSError, UnicodeDecodeError):
        return False


def _die_with_parent() -> None:
    libc = ctypes.CDLL(None, use_errno=True)
    libc.prctl(_PR_SET_PDEATHSIG, signal.SIGTERM)


@dataclass
class Px4:
    """A running PX4 SITL: its process, instance, work folder and console file."""

    process: subprocess.Popen[bytes]
    instance: int
    workdir: Path
    console: Path

    @property
    def url(self) -> str:
        """The app's URL for this instance's offboard link (PX4 sends from 14580+N to 14540+N)."""
        return f"udpin://0.0.0.0:{14540 + self.instance}"

    @property
    def gcs_port(self) -> int:
        """PX4's ground-station link port: a ground station that sends here first is answered here."""
        return 18570 + self.instance

    @property
    def system_id(self) -> int:
        return self.instance + 1

    def console_text(self) -> str:
        return self.console.read_text(errors="replace")

    def ulogs(self) -> list[Path]:
        return sorted(self.workdir.glob("log/**/*.ulg"))

    def stop(self, timeout: float = 10.0) -> None:
        """SIGTERM to PX4's PID (it closes its ULog and exits within about a second), SIGKILL if it does not."""
        p = self.process
        if p.poll() is not None:
            return
        p.send_signal(signal.SIGTERM)
        try:
            p.wait(timeout)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()


@contextlib.contextmanager
def running_px4(
    runtime: Runtime,
    folder: Path,
    instance: int | None = None,
    params: Mapping[str, float] | None = None,
    speed: float = 1.0,
) -> Iterator[Px4]:
    """PX4 started in ``folder/work`` (fresh) as ``instance`` (default: the first free one) with ``params`` set
    before its modules start (default: PX4's own), its lockstep clock at ``speed`` times real time; stopped on
    exit."""
    instance = free_instance() if instance is None else instance
    binary = _bin_folder(runtime, folder / "bin", params or {})
    workdir = folder / "work"
    workdir.mkdir(parents=True)
    console = folder / "console.txt"
    with console.open("wb") as out:
        process = subprocess.Popen(
            [str(binary), "-d", "-i", str(instance), "-w", str(workdir), str(runtime.etc)],
            stdin=subprocess.DEVNULL,
            stdout=out,
            stderr=subprocess.STDOUT,
            env={**os.environ, **SIH_ENV, "PX4_SIM_SPEED_FACTOR": f"{speed:g}"},
            preexec_fn=_die_with_parent,  # a killed test run must not leave PX4 running
        )
    px4 = Px4(process, instance, workdir, console)
    try:
        yield px4
    finally:
        px4.stop()
