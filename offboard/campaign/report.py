"""The campaign report (``report.md``), from the rows alone. Pure.

Errors are summarised as percentiles p50/p90/p99/max (linear interpolation) over the flights that ran and have
the value, overall and per value of each axis; an axis drawn at random from a range is cut into
:data:`RANGE_BINS` equal bins. A flight *failed* when it did not complete its plan or a failsafe fired (its
``failure_cause`` is set); a flight that could not be run at all is counted apart. Causes are counted by kind:
their numbers (a position, a time) are replaced by ``#``.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping, Sequence
from typing import Any

from offboard.campaign.results import columns
from offboard.campaign.spec import AXES, Axis, Campaign

Row = Mapping[str, Any]
ERROR = "rms_position_error_m"
"""The error the report, the heat map and the worst flights rank by."""
RANGE_BINS = 5
_NUMBER = re.compile(r"[-+]?\d+(?:\.\d+)?")
"""Axes whose flights differ a little from run to run (measured: docs/campaigns.md)."""
WORST = 5
PERCENTILES = (50, 90, 99)


def percentiles(values: Sequence[float]) -> dict[str, float]:
    """p50, p90, p99 (linear interpolation between order statistics) and max of ``values`` (not empty)."""
    ordered = sorted(values)
    out = {f"p{p}": _quantile(ordered, p / 100.0) for p in PERCENTILES}
    out["max"] = ordered[-1]
    return out


def failed(row: Row) -> bool:
    """The flight ran and did not complete its plan, or a failsafe fired."""
    return bool(row.get("ran")) and bool(row.get("failure_cause"))


def worst(rows: Sequence[Row], n: int = WORST) -> list[Row]:
    """The ``n`` worst flights that ran: failed ones first, then by ``rms_position_error_m``, largest first (no
    value counts as the largest), ties by id."""
    ran = [r for r in rows if r.get("ran")]
    return sorted(ran, key=lambda r: (not failed(r), -_value_or_inf(r.get(ERROR)), r["id"]))[:n]


def bin_labels(axis: Axis) -> list[str]:
    """The cells of ``axis`` in order: its values, or :data:`RANGE_BINS` bins of a range drawn at random."""
    if axis.values or axis.steps is not None:
        return [_show(v) for v in axis.points()]
    return [_bin_text(axis, i) for i in range(RANGE_BINS)]


def bin_of(axis: Axis, value: Any) -> str:
    """The cell of ``value`` on ``axis`` (one of :func:`bin_labels`)."""
    if axis.values or axis.steps is not None:
        return _show(value)
    i = int((float(value) - axis.low) / (axis.high - axis.low) * RANGE_BINS)
    return _bin_text(axis, min(max(i, 0), RANGE_BINS - 1))


def cell_means(rows: Sequence[Row], x: Axis, y: Axis, column: str = ERROR) -> list[list[float | None]]:
    """The mean of ``column`` per cell of two axes (rows: ``y``'s cells, columns: ``x``'s; None: no value)."""
    xs, ys = bin_labels(x), bin_labels(y)
    sums = [[0.0] * len(xs) for _ in ys]
    counts = [[0] * len(xs) for _ in ys]
    for row in rows:
        value = row.get(column)
        if value is None or not row.get("ran"):
            continue
        i, j = ys.index(bin_of(y, row[y.name])), xs.index(bin_of(x, row[x.name]))
        sums[i][j] += value
        counts[i][j] += 1
    return [
        [s / c if c else None for s, c in zip(srow, crow, strict=True)] for srow, crow in zip(sums, counts, strict=True)
    ]


def report_markdown(campaign: Campaign, rows: Sequence[Row], planned: int, plots: Sequence[str] = ()) -> str:
    """``report.md``: the campaign, the error percentiles overall and per axis, failures and causes, the worst
    flights. ``planned``: how many flights the run was asked for (all, or ``--limit``)."""
    ran = [r for r in rows if r.get("ran")]
    not_run = [r for r in rows if not r.get("ran")]
    bad = [r for r in ran if failed(r)]
    out = [f"# Campaign {campaign.name}", ""]
    if campaign.description:
        out += [campaign.description, ""]
    sample = f"a random sample of {campaign.count} (seed {campaign.seed})" if campaign.sample == "random" else "a grid"
    out += [
        f"`{campaign.source}`: {campaign.size} flights as {sample}; {planned} asked for, {len(rows)} in the table: "
        f"{len(ran)} ran, {len(not_run)} could not be run. "
        f"Failed (not completed, or a failsafe): {len(bad)} of {len(ran)} ({_share(len(bad), len(ran))}).",
        "",
        "## Errors",
        "",
        "Over every flight that ran (m):",
        "",
        *_percentile_table([c for c in columns(rows) if _is_error_column(c)], ran),
    ]
    axes = [Axis("plan", values=campaign.plans), *campaign.axes] if len(campaign.plans) > 1 else list(campaign.axes)
    # Seeds drawn from a range say nothing in bins: each is its own noise.
    for axis in (a for a in axes if not (a.name == "seed" and not a.values)):
        unit = AXES[axis.name].unit if axis.name in AXES else ""
        out += ["", f"### {ERROR} by {axis.name}" + (f" ({unit})" if unit else ""), ""]
        out += _axis_table(axis, ran)
    out += ["", "## Failures", ""]
    out += _failure_table(bad + not_run, len(rows))
    out += ["", f"## The {min(WORST, len(ran))} worst flights", ""]
    out += _worst_table(campaign, worst(rows))
    if plots:
        out += ["", "## Plots", ""] + [f"![{p}]({p})" for p in plots]
    return "\n".join(out) + "\n"


def _extent(axis: Axis) -> tuple[Any, ...]:
    return axis.values or (axis.low, axis.high)


def _percentile_table(names: Sequence[str], rows: Sequence[Row]) -> list[str]:
    lines = ["| column | flights | p50 | p90 | p99 | max |", "|---|---:|---:|---:|---:|---:|"]
    for name in names:
        values = [r[name] for r in rows if r.get(name) is not None]
        if values:
            p = percentiles(values)
            lines.append(f"| {name} | {len(values)} | " + " | ".join(_num(p[k]) for k in p) + " |")
    return lines


def _axis_table(axis: Axis, rows: Sequence[Row]) -> list[str]:
    lines = [f"| {axis.name} | flights | failed | p50 | p90 | p99 | max |", "|---|---:|---:|---:|---:|---:|---:|"]
    for label in bin_labels(axis):
        cell = [r for r in rows if bin_of(axis, r[axis.name]) == label]
        values = [r[ERROR] for r in cell if r.get(ERROR) is not None]
        p = percentiles(values) if values else {}
        stats = " | ".join(_num(p[k]) if p else "–" for k in ("p50", "p90", "p99", "max"))
        lines.append(f"| {label} | {len(cell)} | {sum(map(failed, cell))} | {stats} |")
    return lines


def _failure_table(rows: Sequence[Row], total: int) -> list[str]:
    if not rows:
        return ["None: every flight completed its plan without a failsafe."]
    causes: dict[str, int] = {}
    for row in rows:
        cause = _NUMBER.sub("#", row["failure_cause"])  # one line per kind, not per position or time
        causes[cause] = causes.get(cause, 0) + 1
    lines = ["| cause | flights | share |", "|---|---:|---:|"]
    for cause, n in sorted(causes.items(), key=lambda kv: (-kv[1], kv[0])):
        lines.append(f"| {_cell(cause)} | {n} | {_share(n, total)} |")
    return lines


def _worst_table(campaign: Campaign, rows: Sequence[Row]) -> list[str]:
    params = list(campaign.parameters)
    head = ["id", *params, ERROR, "max_position_error_m", "failure_cause"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for row in rows:
        cells = [row["id"], *(_show(row.get(p)) for p in params)]
        cells += [_num(row.get(ERROR)), _num(row.get("max_position_error_m")), _cell(row.get("failure_cause") or "")]
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def _is_error_column(name: str) -> bool:
    return name.endswith("position_error_m") and not name.startswith("host.")


def _quantile(ordered: Sequence[float], q: float) -> float:
    position = q * (len(ordered) - 1)
    lo = math.floor(position)
    hi = min(lo + 1, len(ordered) - 1)
    return ordered[lo] + (ordered[hi] - ordered[lo]) * (position - lo)


def _value_or_inf(value: Any) -> float:
    return math.inf if value is None or (isinstance(value, float) and math.isnan(value)) else float(value)


def _bin_text(axis: Axis, i: int) -> str:
    width = (axis.high - axis.low) / RANGE_BINS
    return f"{_show(axis.low + i * width)}–{_show(axis.low + (i + 1) * width)}"


def _show(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:.6g}"
    return "" if value is None else str(value)


def _num(value: Any) -> str:
    return "–" if value is None else f"{value:.4g}"


def _share(n: int, total: int) -> str:
    return f"{100.0 * n / total:.0f} %" if total else "–"


def _cell(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")


__all__ = [
    "ERROR",
    "RANGE_BINS",
    "bin_labels",
    "bin_of",
    "cell_means",
    "failed",
    "percentiles",
    "report_markdown",
    "worst",
]
