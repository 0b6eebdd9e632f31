"""Progress of a campaign on stderr: on a terminal one bar rewritten in place with the ETA, otherwise (a log
file, CI) one plain line per finished flight."""

from __future__ import annotations

import sys
import time
from collections.abc import Mapping
from typing import Any, TextIO

_BAR = 30


class Progress:
    """``done(row)`` after each flight; ``close()`` at the end. The ETA is this run's mean time per flight times
    what is left (the flights already in the journal of a resumed run are not counted as this run's)."""

    def __init__(self, total: int, already: int = 0, stream: TextIO | None = None) -> None:
        self.stream = stream or sys.stderr
        self.live = self.stream.isatty()
        self.total, self.already, self.count, self.failed = total, already, 0, 0
        self.started = time.monotonic()

    def done(self, row: Mapping[str, Any]) -> None:
        self.count += 1
        self.failed += bool(row.get("failure_cause"))
        finished = self.already + self.count
        elapsed = time.monotonic() - self.started
        eta = _duration(elapsed / self.count * (self.total - finished))
        counts = f"{finished}/{self.total} flights, {self.failed} failed, {_duration(elapsed)} elapsed, ETA {eta}"
        if self.live:
            filled = _BAR * finished // max(self.total, 1)
            print(f"\r\033[K[{'#' * filled}{'.' * (_BAR - filled)}] {counts}", end="", file=self.stream, flush=True)
        else:
            outcome = row.get("failure_cause") or f"rms {_metres(row.get('rms_position_error_m'))}"
            print(f"campaign: flight {row['id']}: {outcome}; {counts}", file=self.stream, flush=True)

    def close(self) -> None:
        if self.live and self.count:
            print(file=self.stream, flush=True)


def _duration(seconds: float) -> str:
    seconds = round(seconds)
    return f"{seconds // 60}m{seconds % 60:02d}s" if seconds >= 60 else f"{seconds}s"


def _metres(value: Any) -> str:
    return "–" if value is None else f"{value:.4f} m"


__all__ = ["Progress"]
