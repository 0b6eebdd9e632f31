"""The status line: a live view of the flying plan, at most a few times a second of vehicle time."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

from offboard.geometry import norm
from offboard.pipeline import Step

STATUS_PERIOD_S = 0.2  # vehicle seconds between live status updates


@dataclass(frozen=True, slots=True)
class Status:
    """A live view of the flight for a progress line: segment, times (s), position error (m), thrust (0..1)."""

    segment: str
    t: float
    segment_time: float
    position_error: float
    thrust: float

    def line(self) -> str:
        """The one-line text: the position error in cm, or a dash when the segment does not track a position."""
        error = f"{self.position_error * 100:6.1f} cm" if self.position_error == self.position_error else "      - "
        return (
            f"  {self.segment:<16} t {self.t:7.2f} s  seg {self.segment_time:6.2f} s  |e_x| {error}  "
            f"thrust {self.thrust:.3f}"
        )


class StatusLine:
    """Hands ``show`` the :class:`Status` of a control step, at most once per ``period_s`` of vehicle time."""

    def __init__(self, show: Callable[[Status], None], period_s: float = STATUS_PERIOD_S) -> None:
        self._show = show
        self._period_s = period_s
        self._last_t = -math.inf

    def update(self, step: Step, t: float, thrust: float) -> None:
        """The control step ``step`` at vehicle time ``t`` sent ``thrust``: show it unless one was shown lately."""
        if t - self._last_t < self._period_s:
            return
        self._last_t = t
        seq = step.sequence
        error = norm(step.control.e_x) if seq.mode == "position" else math.nan
        self._show(Status(seq.name, t, seq.segment_time, error, thrust))


__all__ = ["STATUS_PERIOD_S", "Status", "StatusLine"]
