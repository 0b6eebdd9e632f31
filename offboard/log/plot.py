"""A flight log as a picture: position against its reference per axis, position error, attitude error Psi, thrust
and body rates against vehicle time, with the segment switches marked.

matplotlib is imported here only (the ``plot`` extra), through ``matplotlib.figure.Figure``, which renders with Agg
and needs no display.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from offboard.control.setpoint import RateSetpoint
from offboard.errors import OffboardError
from offboard.log.reader import FlightLog
from offboard.log.schema import (
    CONTROL,
    EVENTS,
    REFERENCE_TRAJECTORY,
    SETPOINT,
    STATE,
    ControlRecord,
    EventKind,
    EventRecord,
    ReferenceRecord,
    SetpointRecord,
    StateRecord,
)
from offboard.reference import TrajectoryPoint

if TYPE_CHECKING:
    from matplotlib.figure import Figure

_AXES = ("north", "east", "down")
_RATES = ("roll", "pitch", "yaw")


class PlotError(OffboardError):
    """The plot cannot be drawn or written; the message is one line for the user."""


def new_figure(path: str | Path, size: tuple[float, float] = (11, 16)) -> Figure:
    """A blank figure for ``path``, after checking that matplotlib is installed, the folder exists and the file
    extension names a format matplotlib writes; :class:`PlotError` otherwise. Call it before the work that feeds
    the plot, so that a typo fails at once."""
    try:
        from matplotlib.figure import Figure
    except ImportError:
        raise PlotError("--plot needs matplotlib: pip install 'offboard[plot]'") from None
    path = Path(path)
    if not path.parent.is_dir():
        raise PlotError(f"--plot {path}: folder {path.parent} does not exist")
    figure = Figure(figsize=size, layout="constrained")
    ext = path.suffix.lstrip(".").lower()
    if ext not in figure.canvas.get_supported_filetypes():
        raise PlotError(f"--plot {path}: unsupported image format {ext or '(no extension)'!r}; use .png")
    return figure


class _Series:
    """The log's flight data as numpy arrays (one pass over the file)."""

    def __init__(self, log: FlightLog) -> None:
        state_t, x, omega = [], [], []
        ref_t, ref_x, err = [], [], []
        ctrl_t, psi, force, omega_c = [], [], [], []
        sp_t, thrust, rates = [], [], []
        self.segments: list[tuple[float, str]] = []
        last_x = None
        for record in log.records(STATE, REFERENCE_TRAJECTORY, CONTROL, SETPOINT, EVENTS):
            match record:
                case StateRecord(state=s):
                    state_t.append(s.t)
                    x.append(s.x)
                    omega.append(s.Omega)
                    last_x = s.x
                case ReferenceRecord(t=t, point=TrajectoryPoint(x=xd)):
                    ref_t.append(t)
                    ref_x.append(xd)
                    err.append(math.nan if last_x is None else math.dist(last_x, xd))
                case ControlRecord(t=t, control=c):
                    ctrl_t.append(t)
                    psi.append(c.Psi)
                    force.append(c.f)
                    omega_c.append(c.Omega_c)
                case SetpointRecord(t=t, type_mask=mask):
                    sp_t.append(t)
                    thrust.append(record.thrust)
                    # An attitude setpoint's body_rates are zeros the autopilot ignores: not worth a line.
                    rates.append(record.body_rates if mask == RateSetpoint.TYPE_MASK else (np.nan,) * 3)
                case EventRecord(t=t, kind=EventKind.SEGMENT_START, fields=fields):
                    self.segments.append((t, str(fields.get("name", ""))))
        self.state_t, self.x, self.omega = np.asarray(state_t), _rows(x), _rows(omega)
        self.ref_t, self.ref_x, self.error = np.asarray(ref_t), _rows(ref_x), np.asarray(err)
        self.ctrl_t, self.psi, self.force, self.omega_c = (np.asarray(ctrl_t), np.asarray(psi), np.asarray(force),
                                                           _rows(omega_c))  # fmt: skip
        self.sp_t, self.thrust, self.rates = np.asarray(sp_t), np.asarray(thrust), _rows(rates)


def _rows(values: list) -> np.ndarray:
    return np.asarray(values, dtype=float).reshape(-1, 3)


def plot_flight(log: FlightLog, figure: Figure, path: str | Path) -> None:
    """Draw ``log`` on ``figure`` (from :func:`new_figure`) and write it to ``path``."""
    data = _Series(log)
    axes = figure.subplots(9, 1, sharex=True)
    position, (error, psi, thrust), body_rates = axes[:3], axes[3:6], axes[6:]
    for i, (ax, name) in enumerate(zip(position, _AXES, strict=True)):
        ax.plot(data.state_t, data.x[:, i], label="vehicle", linewidth=1.0)
        ax.plot(data.ref_t, data.ref_x[:, i], label="reference", linestyle="--", linewidth=1.0)
        ax.set_ylabel(f"{name} (m)")
    position[0].legend(loc="upper right", fontsize="small")
    error.plot(data.ref_t, data.error * 100.0, linewidth=1.0)
    error.set_ylabel("|x - x_d| (cm)")
    psi.semilogy(data.ctrl_t, np.maximum(data.psi, 1e-12), linewidth=1.0)  # exact zeros fall off a log axis
    psi.set_ylabel("Psi(R, R_c)")
    thrust.plot(data.sp_t, data.thrust, label="setpoint (normalised)", linewidth=1.0)
    thrust.set_ylabel("thrust (0..1)")
    newtons = thrust.twinx()
    newtons.plot(data.ctrl_t, data.force, color="tab:red", label="f (N)", linewidth=0.8, alpha=0.6)
    newtons.set_ylabel("f (N)")
    thrust.legend(loc="upper left", fontsize="small")
    newtons.legend(loc="upper right", fontsize="small")
    for i, (ax, name) in enumerate(zip(body_rates, _RATES, strict=True)):
        _rates(ax, data, i, name)
    axes[-1].set_xlabel("vehicle time (s)")
    for ax in axes:
        ax.grid(True, linewidth=0.4)
        for t, _name in data.segments:
            ax.axvline(t, color="0.6", linewidth=0.8, linestyle=":", zorder=0)
    for t, name in data.segments:
        position[0].annotate(name, (t, 1.0), xycoords=("data", "axes fraction"), xytext=(2, -10),
                             textcoords="offset points", fontsize="small", color="0.3")  # fmt: skip
    figure.suptitle(f"{log.plan or log.path.name}: {log.path.name}" + ("" if log.complete else " (recovered)"))
    try:
        figure.savefig(path, dpi=100)
    except OSError as exc:
        raise PlotError(f"--plot {path}: {exc.strerror or exc}") from None


def _rates(ax, data: _Series, i: int, name: str) -> None:
    ax.plot(data.state_t, data.omega[:, i], label="Omega (vehicle)", linewidth=1.0)
    ax.plot(data.ctrl_t, data.omega_c[:, i], label="Omega_c", linestyle="--", linewidth=1.0)
    if np.isfinite(data.rates[:, i]).any():
        ax.plot(data.sp_t, data.rates[:, i], label="rate setpoint", linewidth=0.8, alpha=0.7)
    ax.set_ylabel(f"{name} rate (rad/s)")
    if i == 0:
        ax.legend(loc="upper right", fontsize="small")


__all__ = ["PlotError", "new_figure", "plot_flight"]
