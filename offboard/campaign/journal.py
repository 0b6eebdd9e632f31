"""The journal of a campaign's finished flights, ``flights.jsonl`` in its folder: what ``--resume`` keeps and
what the tables and the report are rebuilt from.

The first line names the campaign and the fingerprint of its files (the campaign file, its plans and its
vehicle); every other line is one finished flight's row, written whole, flushed and fsynced before the next, so a
campaign killed at any moment leaves at most one torn last line, which is dropped on reading.
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from offboard.errors import OffboardError

JOURNAL = "flights.jsonl"


class JournalError(OffboardError):
    """A journal that does not belong to this campaign, or cannot be written (exit 2)."""


def fingerprint(files: Iterable[Path]) -> str:
    """The SHA-256 of the files' contents, in order: what makes two runs the same campaign."""
    digest = hashlib.sha256()
    for path in files:
        data = path.read_bytes()
        digest.update(f"{len(data)}\n".encode())
        digest.update(data)
    return digest.hexdigest()


class Journal:
    """The journal of the campaign in ``folder``; ``open`` appends, ``rows`` reads."""

    def __init__(self, folder: Path) -> None:
        self.path = folder / JOURNAL
        self._file: Any = None

    def exists(self) -> bool:
        return self.path.exists()

    def header(self) -> dict[str, Any]:
        """The first line (the campaign's source and fingerprint)."""
        with self.path.open(encoding="utf-8") as f:
            line = f.readline()
        try:
            header = json.loads(line)
        except json.JSONDecodeError:
            header = None
        if not isinstance(header, dict) or "fingerprint" not in header:
            raise JournalError(f"{self.path}: not a campaign journal (its first line has no fingerprint)")
        return header

    def check(self, campaign_fingerprint: str) -> None:
        """Refuse to resume a journal that another campaign (or an edited one) started."""
        header = self.header()
        if header["fingerprint"] != campaign_fingerprint:
            raise JournalError(
                f"{self.path}: started by {header.get('campaign', 'another campaign')} as it was then; the campaign "
                "or a file it names has changed since: use a new --out folder"
            )

    def start(self, header: dict[str, Any]) -> None:
        """A new journal with ``header`` as its first line."""
        self._file = self.path.open("w", encoding="utf-8")
        self._write(header)

    def reopen(self) -> None:
        """Append to the journal; a torn last line (a kill mid-write) is cut off first."""
        data = self.path.read_bytes()
        end = data.rfind(b"\n") + 1
        self._file = self.path.open("r+", encoding="utf-8")
        self._file.truncate(end)
        self._file.seek(end)

    def append(self, row: dict[str, Any]) -> None:
        self._write(row)

    def close(self) -> None:
        if self._file is not None:
            self._file.close()
            self._file = None

    def rows(self) -> dict[str, dict[str, Any]]:
        """The finished flights by id (a flight journaled twice, as after a resume that re-ran it: the last)."""
        rows: dict[str, dict[str, Any]] = {}
        with self.path.open(encoding="utf-8") as f:
            next(f, None)
            for line in f:
                if not line.endswith("\n"):
                    break  # torn by a kill mid-write
                row = json.loads(line)
                rows[row["id"]] = row
        return rows

    def _write(self, record: dict[str, Any]) -> None:
        self._file.write(json.dumps(record, allow_nan=True) + "\n")
        self._file.flush()
        os.fsync(self._file.fileno())


__all__ = ["JOURNAL", "Journal", "JournalError", "fingerprint"]
