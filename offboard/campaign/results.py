"""One flight's row (its parameters and its flight summary, flattened), and the campaign's tables.

A row is flat: scalar summary keys as they are; per-segment keys as ``segment.NAME.KEY`` (a name used twice gets
``#2``, ``#3``...); the link's and telemetry's counters as ``host.counters.link.KEY`` and ``counters.telemetry.KEY``;
``failsafes`` joined into one string; ``failure_cause`` empty for a flight that completed without a failsafe.
Whatever depends on the host's clock is named ``host.*``: the wall time, the loop latency and the link's counters
(they include the ticks the app still answers after the flight, until it closes the link). Every other column is
the same, bit for bit, whenever the same campaign is flown, the errors against ground truth included.
:func:`flight_row` and :func:`error_row` are pure; :func:`write_tables` writes ``results.parquet`` and
``results.csv``.
"""

from __future__ import annotations

import importlib.util
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from offboard.campaign.spec import CampaignError

if TYPE_CHECKING:
    import pyarrow

HOST_PREFIX = "host."
_HOST_KEYS = ("wall_time_s",)
_SKIPPED = ("log", "forwarded")  # where this machine put the log; what a relay counted (never in a campaign)


def flight_row(
    flight_id: str, params: Mapping[str, Any], summary: Mapping[str, Any], completed: bool, reason: str
) -> dict[str, Any]:
    """The row of a flight that ran: ``completed`` and ``reason`` as the flight ended (FlightResult)."""
    row: dict[str, Any] = {"id": flight_id, **params, "ran": True, "error": ""}
    failsafes = [str(f.get("reason") or f.get("text") or "") for f in summary.get("failsafes", [])]
    ok = completed and not failsafes
    row.update(completed=completed, reason=reason, failsafes="; ".join(failsafes))
    row["failure_cause"] = "" if ok else (f"failsafe: {failsafes[0]}" if failsafes else reason)
    for key, value in summary.items():
        if key in _SKIPPED or key in ("completed", "failsafes"):
            continue
        if key == "plan":
            row["plan_name"] = value
        elif key == "segments":
            row.update(_segments(value))
        elif key == "loop_latency_ms":
            row.update(_flat(f"{HOST_PREFIX}{key}", value))
        elif key == "counters":
            counters = value or {}
            # The link's counts run on to the link's close, after the flight: how far depends on the host.
            row.update(_flat(f"{HOST_PREFIX}{key}.link", counters.get("link", {})))
            row.update(_flat(f"{key}.telemetry", counters.get("telemetry", {})))
        elif key in _HOST_KEYS:
            row[HOST_PREFIX + key] = value
        elif not isinstance(value, dict | list):
            row[key] = value
    return row


def error_row(flight_id: str, params: Mapping[str, Any], error: str) -> dict[str, Any]:
    """The row of a flight that could not be run (the simulator did not start...): ``ran`` false."""
    return {
        "id": flight_id,
        **params,
        "ran": False,
        "error": error,
        "completed": False,
        "reason": "",
        "failsafes": "",
        "failure_cause": f"not run: {error}",
    }


def require(*modules: str) -> None:
    """Refuse in one line, before anything flies, when a module of the campaign extra is missing."""
    missing = [m for m in modules if importlib.util.find_spec(m) is None]
    if missing:
        raise CampaignError(f"offboard campaign needs {' and '.join(missing)}: pip install 'offboard[campaign]'")


def columns(rows: Sequence[Mapping[str, Any]]) -> list[str]:
    """Every column of ``rows``, in order of first appearance (rows sorted by id, so always the same order)."""
    seen: dict[str, None] = {}
    for row in rows:
        seen.update(dict.fromkeys(row))
    return list(seen)


def is_host_column(name: str) -> bool:
    """A column whose values come from the host's clock, so differ between runs."""
    return name.startswith(HOST_PREFIX)


def write_tables(rows: Sequence[Mapping[str, Any]], folder: Path) -> None:
    """``results.parquet`` and ``results.csv`` in ``folder``, one row per flight (missing keys null)."""
    import pyarrow as pa
    import pyarrow.csv as pa_csv
    import pyarrow.parquet as pq

    names = columns(rows)
    table = pa.table({name: pa.array([row.get(name) for row in rows]) for name in names})
    pq.write_table(table, folder / "results.parquet")
    pa_csv.write_csv(table, folder / "results.csv")


def read_table(folder: Path) -> list[dict[str, Any]]:
    """The rows of ``folder``'s results.parquet."""
    import pyarrow.parquet as pq

    return pq.read_table(folder / "results.parquet").to_pylist()


def read_csv(folder: Path) -> pyarrow.Table:
    """``folder``'s results.csv with results.parquet's column types (an id stays a string): an empty field is
    null, a quoted empty one the empty string, as they were written."""
    import pyarrow.csv as pa_csv
    import pyarrow.parquet as pq

    schema = pq.read_schema(folder / "results.parquet")
    options = pa_csv.ConvertOptions(column_types=schema, strings_can_be_null=True, quoted_strings_can_be_null=False)
    return pa_csv.read_csv(folder / "results.csv", convert_options=options)


def _segments(segments: Iterable[Mapping[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    used: dict[str, int] = {}
    for segment in segments:
        name = str(segment.get("name") or segment.get("mode"))
        used[name] = used.get(name, 0) + 1
        label = name if used[name] == 1 else f"{name}#{used[name]}"
        for key, value in segment.items():
            if key == "name" or isinstance(value, dict | list):
                continue
            host = HOST_PREFIX if key in _HOST_KEYS else ""
            out[f"{host}segment.{label}.{key}"] = value
    return out


def _flat(prefix: str, table: Mapping[str, Any]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in table.items():
        if isinstance(value, dict):
            out.update(_flat(f"{prefix}.{key}", value))
        elif not isinstance(value, list):
            out[f"{prefix}.{key}"] = value
    return out


__all__ = [
    "HOST_PREFIX",
    "columns",
    "error_row",
    "flight_row",
    "is_host_column",
    "read_csv",
    "read_table",
    "require",
    "write_tables",
]
