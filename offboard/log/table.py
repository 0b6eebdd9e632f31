"""The summary JSON as the table ``fly`` and ``replay`` print at the end of a flight."""

from __future__ import annotations

from typing import Any


def _m(value: float | None) -> str:
    return "-" if value is None else f"{value * 100:.1f} cm"


def _truth_line(summary: dict[str, Any]) -> str:
    """The position errors against ground truth, beside the table's errors against the estimate."""

    def cm(value: float | None) -> str:
        return "-" if value is None else f"{value * 100:.1f}"

    rms, peak = summary["rms_position_error_truth_m"], summary["max_position_error_truth_m"]
    segments = ", ".join(
        f"{s['name']} {cm(s['rms_position_error_truth_m'])}/{cm(s['max_position_error_truth_m'])}"
        for s in summary["segments"]
        if s["rms_position_error_truth_m"] is not None
    )
    line = f"against the simulator's ground truth: all position segments rms {cm(rms)} cm, max {cm(peak)} cm"
    line += f"; rms/max cm: {segments}" if segments else ""
    start = summary.get("estimate_error_vs_truth_at_start_m")
    if start is not None:
        line += "; the estimate at the start was off by " + "/".join(cm(v) for v in start) + " cm (N/E/D)"
    return line


def summary_table(summary: dict[str, Any]) -> str:
    """Segments with duration and position errors, the errors against ground truth when the summary has them,
    then the totals: setpoints, rate, latency, failsafes."""
    rows = [("segment", "mode", "duration", "rms error", "max error")]
    for s in summary["segments"]:
        errors = _m(s["rms_position_error_m"]), _m(s["max_position_error_m"])
        rows.append((s["name"], s["mode"], f"{s['duration_s']:.2f} s", *errors))
    rows.append(("all position segments", "", f"{summary['vehicle_time_s'] or 0:.2f} s",
                 _m(summary["rms_position_error_m"]), _m(summary["max_position_error_m"])))  # fmt: skip
    widths = [max(len(r[i]) for r in rows) for i in range(5)]
    lines = ["  ".join(cell.ljust(w) for cell, w in zip(r, widths, strict=True)).rstrip() for r in rows]
    lines.insert(1, "  ".join("-" * w for w in widths))
    if "rms_position_error_truth_m" in summary:
        lines.append(_truth_line(summary))
    lat = summary["loop_latency_ms"]
    rate = summary["setpoint_rate_hz"]
    lines.append(f"setpoints: {summary['setpoints_sent']} at {rate:.0f} Hz" if rate is not None else "setpoints: none")
    if lat and lat.get("p50") is not None:
        lines.append(f"loop latency: p50 {lat['p50']:.2f} ms, p99 {lat['p99']:.2f} ms, max {lat['max']:.2f} ms")
    for f in summary["failsafes"]:
        lines.append(f"failsafe at {f['vehicle_time_s']:.2f} s: {f['reason']}")
    return "\n".join(lines)


__all__ = ["summary_table"]
