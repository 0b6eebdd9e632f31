"""The campaign's journal (offboard.campaign.journal) and the logs it keeps (offboard.campaign.runner.LogKeeper):
files in a temporary folder, no flights."""

from __future__ import annotations

import json

import pytest

from offboard.campaign.journal import Journal, JournalError, fingerprint
from offboard.campaign.runner import LogKeeper


def test_a_torn_last_line_is_dropped_and_cut_off_on_reopening(tmp_path):
    journal = Journal(tmp_path)
    journal.start({"campaign": "c.toml", "fingerprint": "abc"})
    journal.append({"id": "0000", "ran": True, "x": 0.1})
    journal.append({"id": "0001", "ran": False, "x": None})
    journal.close()
    with journal.path.open("a") as f:
        f.write('{"id": "0002", "ran": tr')  # a kill in the middle of a write
    assert list(journal.rows()) == ["0000", "0001"]
    journal.reopen()
    journal.append({"id": "0001", "ran": True, "x": 0.2})  # a flight run again on resuming replaces the first try
    journal.close()
    lines = journal.path.read_text().splitlines()
    assert len(lines) == 4 and all(json.loads(line) for line in lines)
    assert journal.rows()["0001"] == {"id": "0001", "ran": True, "x": 0.2}
    journal.check("abc")
    with pytest.raises(JournalError, match=r"started by c\.toml as it was then; the campaign or a file it names"):
        journal.check("abd")


def test_a_file_without_a_header_is_not_a_journal(tmp_path):
    (tmp_path / "flights.jsonl").write_text("hello\n")
    with pytest.raises(JournalError, match="not a campaign journal"):
        Journal(tmp_path).header()


def test_the_fingerprint_changes_with_any_file(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    a.write_text("x = 1\n")
    b.write_text("y = 2\n")
    first = fingerprint([a, b])
    assert fingerprint([a, b]) == first
    b.write_text("y = 3\n")
    assert fingerprint([a, b]) != first


def _rows(errors: list[float | None]) -> list[dict]:
    return [
        {
            "id": f"{i:04d}",
            "ran": True,
            "failure_cause": "" if e is not None else "failsafe: tilt",
            "rms_position_error_m": e,
        }
        for i, e in enumerate(errors)
    ]


def test_the_worst_five_logs_are_kept_as_flights_finish_and_partial_ones_go_at_the_end(tmp_path):
    keeper = LogKeeper(tmp_path, "worst", [])
    partial = tmp_path / ".0007.mcap.123.part"
    partial.write_text("being written")
    for row in _rows([0.5, 0.1, None, 0.3, 0.2, 0.05, 0.4]):
        (tmp_path / f"{row['id']}.mcap").write_text("log")
        keeper.add(row)
        assert len([p for p in tmp_path.iterdir() if not p.name.startswith(".")]) <= 5
    assert partial.exists()
    keeper.prune()
    assert sorted(p.name for p in tmp_path.iterdir()) == [f"{i}.mcap" for i in ("0000", "0002", "0003", "0004", "0006")]


@pytest.mark.parametrize(("keep", "left"), [("all", 3), ("none", 0)])
def test_all_or_no_logs(tmp_path, keep, left):
    keeper = LogKeeper(tmp_path, keep, [])
    for row in _rows([0.1, 0.2, 0.3]):
        (tmp_path / f"{row['id']}.mcap").write_text("log")
        keeper.add(row)
    keeper.prune()
    assert len(list(tmp_path.iterdir())) == left
