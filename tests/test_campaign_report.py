"""A campaign's rows, report, --where filter, best flight and progress (offboard.campaign.results, report, where,
best, progress): pure code on hand-made rows."""

from __future__ import annotations

import io
import tomllib
from pathlib import Path

import pytest

from offboard.campaign.best import best_row, controller_block
from offboard.campaign.progress import Progress
from offboard.campaign.report import bin_labels, bin_of, cell_means, percentiles, report_markdown, worst
from offboard.campaign.results import error_row, flight_row, read_csv, read_table, write_tables
from offboard.campaign.spec import parse_campaign
from offboard.campaign.where import WhereError, parse_where
from offboard.plan.load import load_plan
from offboard.plan.toml_loader import parse_toml

CAMPAIGN = parse_campaign(
    """
name = "r"
plans = ["p.toml"]
sample = "random"
count = 6
[axes]
output = ["attitude", "rates"]
wind_speed = { min = 0.0, max = 5.0 }
""",
    "r.toml",
)


def _row(i: int, output: str, wind: float, rms: float | None, cause: str = "") -> dict:
    return {
        "id": f"{i:04d}",
        "plan": "p.toml",
        "output": output,
        "wind_speed": wind,
        "seed": 0,
        "ran": True,
        "completed": not cause,
        "failure_cause": cause,
        "rms_position_error_m": rms,
        "max_position_error_m": None if rms is None else 2 * rms,
    }


ROWS = [
    _row(0, "attitude", 0.5, 0.01),
    _row(1, "rates", 1.5, 0.02),
    _row(2, "attitude", 4.9, 0.30, "failsafe: position (-6.0, 0.1) m is 1.0 m outside"),
    _row(3, "rates", 2.5, 0.04),
    _row(4, "attitude", 3.0, 0.05),
    {**error_row("0005", {"plan": "p.toml", "output": "rates", "wind_speed": 1.0, "seed": 0}, "no heartbeat")},
]


def test_percentiles_interpolate_between_order_statistics():
    p = percentiles([4.0, 1.0, 3.0, 2.0])
    assert p == {"p50": 2.5, "p90": pytest.approx(3.7), "p99": pytest.approx(3.97), "max": 4.0}
    assert percentiles([7.0]) == {"p50": 7.0, "p90": 7.0, "p99": 7.0, "max": 7.0}


def test_the_worst_are_failed_first_then_largest_error_and_never_the_unrun():
    assert [r["id"] for r in worst(ROWS, 3)] == ["0002", "0004", "0003"]
    tie = [_row(1, "a", 0, 0.1), _row(0, "a", 0, 0.1), _row(2, "a", 0, None)]
    assert [r["id"] for r in worst(tie)] == ["0002", "0000", "0001"]


def test_range_axes_are_cut_into_bins_and_listed_axes_keep_their_values():
    wind = CAMPAIGN.axes[1]
    assert bin_labels(wind) == ["0–1", "1–2", "2–3", "3–4", "4–5"]
    assert bin_of(wind, 0.0) == "0–1" and bin_of(wind, 2.5) == "2–3" and bin_of(wind, 5.0) == "4–5"
    assert bin_labels(CAMPAIGN.axes[0]) == ["attitude", "rates"]
    means = cell_means(ROWS, CAMPAIGN.axes[0], wind)  # a row per wind bin, a column per output
    assert means[0] == [0.01, None]  # the rates flight in wind 0-1 did not run
    assert means[1] == [None, 0.02]
    assert means[2] == [None, 0.04]
    assert means[3] == [0.05, None]
    assert means[4] == [0.30, None]


def test_the_report_has_percentiles_per_axis_failures_and_the_worst_flights():
    text = report_markdown(CAMPAIGN, ROWS, 6, ["plots/error_cdf.png"])
    assert "6 in the table: 5 ran, 1 could not be run" in text
    assert "Failed (not completed, or a failsafe): 1 of 5 (20 %)" in text
    assert "| rms_position_error_m | 5 | 0.04 | 0.2 | 0.29 | 0.3 |" in text
    assert "| attitude | 3 | 1 | 0.05 | 0.25 | 0.295 | 0.3 |" in text
    assert "| 4–5 | 1 | 1 | 0.3 | 0.3 | 0.3 | 0.3 |" in text
    assert "| failsafe: position (#, #) m is # m outside | 1 | 17 % |" in text
    assert "| not run: no heartbeat | 1 | 17 % |" in text
    worst_part = text.split("## The 5 worst flights")[1]
    assert worst_part.index("| 0002 |") < worst_part.index("| 0004 |")
    assert "![plots/error_cdf.png](plots/error_cdf.png)" in text


def test_a_seed_drawn_from_a_range_is_no_axis_to_read():
    lossy = parse_campaign(
        'plans = ["p.toml"]\nsample = "random"\ncount = 2\n[axes]\nloss = [0.0, 0.1]\njitter = [0.0]\n'
        "seed = { min = 0, max = 9 }\n",
        "l.toml",
    )
    text = report_markdown(lossy, [], 0)
    assert "by loss" in text and "by seed" not in text


SUMMARY = {
    "completed": False,
    "plan": "circle",
    "vehicle_time_s": 30.0,
    "wall_time_s": 5.5,
    "rms_position_error_m": 0.1,
    "max_position_error_m": 0.3,
    "rms_position_error_truth_m": 0.2,
    "segments": [
        {"name": "hover", "mode": "position", "duration_s": 3.0, "rms_position_error_m": 0.05},
        {"name": "hover", "mode": "position", "duration_s": 4.0, "rms_position_error_m": 0.06},
        {"name": "circle", "mode": "position", "duration_s": 13.8, "rms_position_error_m": 0.12},
    ],
    "setpoints_sent": 100,
    "loop_latency_ms": {"p50": 0.3, "p99": 0.6, "max": 2.0},
    "failsafes": [{"vehicle_time_s": 12.0, "reason": "tilt", "text": "tilt 50°"}, {"reason": "geofence"}],
    "counters": {"link": {"datagrams_in": 7}, "telemetry": {"samples": 5}},
    "log": "/somewhere/0001.mcap",
}


def test_a_flight_row_is_flat_and_names_the_host_clock_columns():
    row = flight_row("0001", {"plan": "p.toml", "seed": 3}, SUMMARY, False, "a failsafe fired")
    assert row["id"] == "0001" and row["plan"] == "p.toml" and row["plan_name"] == "circle"
    assert row["failsafes"] == "tilt; geofence" and row["failure_cause"] == "failsafe: tilt"
    assert row["segment.hover.duration_s"] == 3.0 and row["segment.hover#2.duration_s"] == 4.0
    assert row["segment.circle.rms_position_error_m"] == 0.12
    assert row["host.wall_time_s"] == 5.5 and row["host.loop_latency_ms.p99"] == 0.6
    assert row["rms_position_error_truth_m"] == 0.2  # timed by the vehicle's ticks: the same on any machine
    assert row["host.counters.link.datagrams_in"] == 7 and row["counters.telemetry.samples"] == 5
    assert "log" not in row and "wall_time_s" not in row and "segments" not in row
    assert all(not isinstance(v, dict | list) for v in row.values())
    ok = flight_row("0002", {}, {**SUMMARY, "completed": True, "failsafes": []}, True, "landed")
    assert ok["failure_cause"] == "" and ok["failsafes"] == ""
    aborted = flight_row("0003", {}, {**SUMMARY, "failsafes": []}, False, "plan aborted: timeout")
    assert aborted["failure_cause"] == "plan aborted: timeout"


def test_the_tables_read_back_as_written(tmp_path):
    pytest.importorskip("pyarrow")
    import pyarrow.parquet as pq

    rows = [flight_row("0000", {"plan": "p.toml", "seed": 1}, SUMMARY, False, "x"), ROWS[-1]]
    write_tables(rows, tmp_path)
    back = read_table(tmp_path)
    assert back[0]["segment.hover#2.duration_s"] == 4.0 and back[1]["error"] == "no heartbeat"
    assert back[1]["rms_position_error_m"] is None and back[0]["rms_position_error_m"] == 0.1
    assert read_csv(tmp_path).equals(pq.read_table(tmp_path / "results.parquet"))


@pytest.mark.parametrize(
    ("expr", "ids"),
    [
        ("completed", ["0000", "0001", "0003", "0004"]),
        ("not completed", ["0002", "0005"]),
        ("rms_position_error_m < 0.03", ["0000", "0001"]),
        ("completed and wind_speed >= 2.5", ["0003", "0004"]),
        ("output == 'rates' and ran", ["0001", "0003"]),
        ('failure_cause != ""', ["0002", "0005"]),
        ('rms_position_error_m<=0.02 and not output=="rates"', ["0000"]),
        ("wind_speed > 1e9", []),
    ],
)
def test_where_keeps_the_rows_it_names(expr, ids):
    keep = parse_where(expr, ROWS[0].keys() | ROWS[-1].keys())
    assert [r["id"] for r in ROWS if keep(r)] == ids


@pytest.mark.parametrize(
    ("expr", "message"),
    [
        ("speed < 3", "no column 'speed'"),
        ("completed or ran", "expected 'and' before 'or'"),
        ("rms_position_error_m <", "needs a number or a string after it"),
        ("rms_position_error_m < wind_speed", "expected a number or a quoted string"),
        ("__import__('os')", "cannot read"),
        ("", "empty expression"),
        ("completed and", "ends where a column was expected"),
    ],
)
def test_a_bad_where_is_one_line(expr, message):
    with pytest.raises(WhereError, match="^--where.*" + message.replace("(", r"\(").replace(")", r"\)")):
        parse_where(expr, ROWS[0].keys())


def test_best_is_the_lowest_value_among_the_kept_ties_by_id():
    assert best_row(ROWS, "rms_position_error_m")["id"] == "0000"
    assert best_row(ROWS, "rms_position_error_m", parse_where("output == 'rates'", ROWS[0].keys()))["id"] == "0001"
    assert best_row(ROWS, "rms_position_error_m", lambda r: False) is None
    assert best_row([_row(3, "a", 0, 0.1), _row(2, "a", 0, 0.1)], "rms_position_error_m")["id"] == "0002"


def test_the_controller_block_reads_back_as_the_same_settings():
    plan = load_plan(Path(__file__).parent.parent / "flightplans" / "circle.toml")
    block = controller_block(plan.controller)
    assert block.startswith('[controller]\noutput = "attitude"\n')
    tomllib.loads(block)
    again = parse_toml('name = "b"\n' + block + '[[segment]]\nmode = "takeoff"\naltitude = 1.0\n', "block")
    assert again.controller == plan.controller


class _Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_progress_is_a_bar_with_an_eta_on_a_terminal_and_a_line_per_flight_otherwise():
    terminal = _Terminal()
    progress = Progress(4, already=1, stream=terminal)
    progress.done({"id": "0001", "failure_cause": "", "rms_position_error_m": 0.1})
    progress.close()
    text = terminal.getvalue()
    assert text.startswith("\r\033[K[" + "#" * 15 + "." * 15 + "] 2/4 flights, 0 failed, ")
    assert " ETA " in text and text.endswith("\n")
    plain = io.StringIO()
    progress = Progress(2, stream=plain)
    progress.done({"id": "0000", "failure_cause": "failsafe: tilt"})
    progress.done({"id": "0001", "failure_cause": "", "rms_position_error_m": 0.01234})
    lines = plain.getvalue().splitlines()
    assert lines[0].startswith("campaign: flight 0000: failsafe: tilt; 1/2 flights, 1 failed, ")
    assert lines[1].startswith("campaign: flight 0001: rms 0.0123 m; 2/2 flights, 1 failed, ")
    assert lines[1].endswith("ETA 0s")
