"""``offboard campaign`` as a user runs it: four short flights (tests/plans/campaign_hop.toml: both outputs, with
and without wind, a link latency and a gain) on two workers, then the same campaign killed mid-way and
resumed on one worker, which must give the same table bit for bit but for the host-clock columns; and two of them as
Ray tasks on a real local Ray head (skipped without Ray)."""

from __future__ import annotations

import os
import select
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from flight_helpers import offboard_command, stop_process

from offboard.campaign.results import is_host_column, read_csv, read_table

pq = pytest.importorskip("pyarrow.parquet")

ROOT = Path(__file__).parent.parent
HOP = ROOT / "tests" / "plans" / "campaign_hop.toml"
CAMPAIGN = f"""
name = "hop"
plans = ["{HOP}"]
seed = 3
[axes]
output = ["attitude", "rates"]
wind_speed = [0.0, 2.0]
latency = [20.0]
k_x = [5.0]
"""
TIMEOUT_S = 120


def _run(*args: str, cwd: Path, env: dict[str, str] | None = None) -> subprocess.CompletedProcess[str]:
    process = subprocess.Popen(
        offboard_command("campaign", *args), cwd=cwd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    try:
        out, err = process.communicate(timeout=TIMEOUT_S)
    finally:
        stop_process(process)
    return subprocess.CompletedProcess(process.args, process.returncode, out, err)


def _descendants(pid: int) -> list[int]:
    """Every process below ``pid`` now, from /proc's parent links."""
    parents: dict[int, int] = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:  # gone meanwhile
            continue
        parents[int(stat.parent.name)] = int(fields[1])
    below, frontier = [], [pid]
    while frontier:
        frontier = [p for p, parent in parents.items() if parent in frontier]
        below += frontier
    return below


def _still_running(pids: list[int], within_s: float) -> list[int]:
    """The processes of ``pids`` that have not exited within ``within_s`` seconds (each waited for on its pidfd,
    which becomes readable when it exits)."""
    deadline = time.monotonic() + within_s
    running = []
    for pid in pids:
        try:
            fd = os.pidfd_open(pid)
        except ProcessLookupError:
            continue
        try:
            ready, _, _ = select.select([fd], [], [], max(0.0, deadline - time.monotonic()))
            if not ready:
                running.append(pid)
        finally:
            os.close(fd)
    return running


def _deterministic(rows: list[dict]) -> list[dict]:
    return [{k: v for k, v in row.items() if not is_host_column(k)} for row in rows]


@pytest.fixture(scope="module")
def folder(tmp_path_factory) -> Iterator[Path]:
    """The campaign file's folder, and its run on two workers in ``parallel/``."""
    root = tmp_path_factory.mktemp("campaign")
    (root / "hop.toml").write_text(CAMPAIGN)
    done = _run("hop.toml", "--out", "parallel", "--workers", "2", cwd=root)
    assert done.returncode == 0, done.stderr
    assert "campaign: 4 flights (4 flown now), 0 failed their plan, 0 could not be run" in done.stdout
    yield root


def test_the_folder_holds_the_tables_the_report_the_plots_and_the_logs(folder):
    out = folder / "parallel"
    rows = read_table(out)
    assert [r["id"] for r in rows] == ["0000", "0001", "0002", "0003"]
    assert [(r["output"], r["wind_speed"], r["latency"], r["k_x"], r["seed"]) for r in rows] == [
        ("attitude", 0.0, 20.0, 5.0, 3),
        ("attitude", 2.0, 20.0, 5.0, 3),
        ("rates", 0.0, 20.0, 5.0, 3),
        ("rates", 2.0, 20.0, 5.0, 3),
    ]
    for r in rows:
        assert r["ran"] and r["completed"] and r["failure_cause"] == "" and r["failsafes"] == ""
        assert 0.0 < r["rms_position_error_m"] <= r["max_position_error_m"]
        assert r["segment.hold.rms_position_error_m"] > 0.0 and r["host.wall_time_s"] > 0.0
        assert r["host.counters.link.datagrams_in"] > 0 and r["counters.telemetry.samples"] > 0
    assert rows[1]["rms_position_error_m"] > rows[0]["rms_position_error_m"]  # the wind pushes
    assert read_csv(out).equals(pq.read_table(out / "results.parquet"))
    report = (out / "report.md").read_text()
    assert "# Campaign hop" in report and "### rms_position_error_m by wind_speed (m/s)" in report
    assert "Failed (not completed, or a failsafe): 0 of 4 (0 %)" in report
    for plot in ("error_cdf.png", "heatmap.png"):
        assert (out / "plots" / plot).read_bytes()[:4] == b"\x89PNG"
        assert f"(plots/{plot})" in report
    assert sorted(p.name for p in (out / "logs").iterdir()) == [f"{r['id']}.mcap" for r in rows]


def test_a_killed_campaign_resumes_to_the_same_table_on_one_worker(folder):
    out = folder / "resumed"
    process = subprocess.Popen(
        offboard_command("campaign", "hop.toml", "--out", "resumed", "--workers", "1"),
        cwd=folder,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        for line in process.stderr:  # plain progress lines: stderr is not a terminal
            if line.startswith("campaign: flight 0000:"):
                break
        below = _descendants(process.pid)  # the worker, its flight's simulator, multiprocessing's resource tracker
        os.kill(process.pid, signal.SIGKILL)
        process.wait(TIMEOUT_S)
    finally:
        stop_process(process)
        process.stdout.close()
        process.stderr.close()
    assert process.returncode == -signal.SIGKILL
    assert len(below) >= 2 and _still_running(below, within_s=10.0) == []
    journaled = (out / "flights.jsonl").read_text().splitlines()
    assert 2 <= len(journaled) <= 4 and not (out / "results.parquet").exists()

    limited = _run("hop.toml", "--out", "resumed", "--workers", "1", "--resume", "--limit", "3", cwd=folder)
    assert limited.returncode == 0, limited.stderr
    parallel = _deterministic(read_table(folder / "parallel"))
    assert _deterministic(read_table(out)) == parallel[:3]

    resumed = _run("hop.toml", "--out", "resumed", "--resume", "--keep-logs", "worst", cwd=folder)
    assert resumed.returncode == 0, resumed.stderr
    assert "campaign: 4 flights (1 flown now)" in resumed.stdout
    rows = read_table(out)
    assert _deterministic(rows) == parallel
    assert [r["host.wall_time_s"] for r in rows] != [r["host.wall_time_s"] for r in read_table(folder / "parallel")]
    assert sorted(p.name for p in (out / "logs").iterdir()) == [f"{r['id']}.mcap" for r in rows]


def test_best_names_the_flight_and_the_controller_block(folder):
    done = _run(
        "best", "parallel", "--by", "rms_position_error_m", "--where", "completed and wind_speed < 1", cwd=folder
    )
    assert done.returncode == 0, done.stderr
    rows = [r for r in read_table(folder / "parallel") if r["wind_speed"] < 1]
    best = min(rows, key=lambda r: r["rms_position_error_m"])
    assert done.stdout.startswith(f"best by rms_position_error_m: flight {best['id']} ")
    assert f"  output = {best['output']!r}" in done.stdout
    block = done.stdout.split("with the gains of flight")[1]
    assert "[controller]" in block and "k_x = 5.0\n" in block and f'output = "{best["output"]}"' in block


def test_a_changed_campaign_is_refused_and_a_used_folder_needs_resume(folder):
    changed = folder / "changed.toml"
    changed.write_text(CAMPAIGN.replace("seed = 3", "seed = 4"))
    (folder / "hop.toml").rename(folder / "hop.orig.toml")
    changed.rename(folder / "hop.toml")
    try:
        refused = _run("hop.toml", "--out", "parallel", "--resume", cwd=folder)
        used = _run("hop.toml", "--out", "parallel", cwd=folder)
    finally:
        (folder / "hop.orig.toml").replace(folder / "hop.toml")
    assert refused.returncode == 2 and refused.stderr.count("\n") == 1
    assert "flights.jsonl: started by" in refused.stderr and "has changed since" in refused.stderr
    assert used.returncode == 2 and "already holds a campaign: give --resume" in used.stderr


# A head on loopback for this test alone: without token authentication (Ray 2.61 asks for a token by default), which
# the driver must then be told too.
RAY_ENV = {"RAY_AUTH_MODE": "disabled"}


@pytest.fixture
def ray_head() -> Iterator[str]:
    """A real local Ray head (``ray start --head --block``, so that stopping that one process by its PID takes the
    head's daemons with it) with the checkout on its workers' path; its address."""
    pytest.importorskip("ray", reason="Ray is not installed (pip install -e '.[ray]')")
    temp = Path(tempfile.mkdtemp(prefix="ray-", dir="/tmp"))  # Ray's socket paths must stay short
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    path = os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")]))
    env = {**os.environ, **RAY_ENV, "PYTHONPATH": path}
    command = [str(Path(sys.executable).with_name("ray")), "start", "--head", "--block", f"--port={port}"]
    command += ["--node-ip-address=127.0.0.1", "--num-cpus=2", "--disable-usage-stats", "--include-dashboard=false"]
    command += [f"--temp-dir={temp}"]
    head = subprocess.Popen(command, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        for line in head.stdout:  # the head is up once it says so; it then blocks until stopped
            if "Ray runtime started" in line:
                break
        else:
            pytest.fail(f"ray start exited with {head.wait()}")
        yield f"127.0.0.1:{port}"
    finally:
        stop_process(head, timeout=30.0)
        head.stdout.close()
        shutil.rmtree(temp, ignore_errors=True)


def test_ray_tasks_give_the_local_runs_rows(folder, ray_head):
    done = _run(
        "hop.toml", "--out", "ray", "--ray", ray_head, "--limit", "2", cwd=folder, env={**os.environ, **RAY_ENV}
    )
    assert done.returncode == 0, done.stderr
    assert "campaign: 2 flights (2 flown now), 0 failed their plan, 0 could not be run" in done.stdout
    assert _deterministic(read_table(folder / "ray")) == _deterministic(read_table(folder / "parallel"))[:2]
    assert sorted(p.name for p in (folder / "ray" / "logs").iterdir()) == ["0000.mcap", "0001.mcap"]
