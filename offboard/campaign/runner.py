"""A campaign from its file to its folder: check everything it names before anything flies, fly what the journal
does not hold yet, keep the logs asked for, and rebuild the tables, the plots and the report from the journal.

The folder: ``flights.jsonl`` (the journal), ``results.parquet``, ``results.csv``, ``report.md``, ``plots/`` and
``logs/`` (the flights' MCAP logs, ``ID.mcap``).
"""

from __future__ import annotations

import os
import time
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from offboard.campaign.apply import plan_for
from offboard.campaign.journal import Journal, JournalError, fingerprint
from offboard.campaign.plots import write_plots
from offboard.campaign.progress import Progress
from offboard.campaign.report import report_markdown, worst
from offboard.campaign.results import require, write_tables
from offboard.campaign.spec import Campaign, CampaignError, FlightSpec, expand, parse_campaign
from offboard.campaign.worker import FlightTask
from offboard.plan.feasibility import check_plan
from offboard.plan.load import load_plan

KeepLogs = Literal["worst", "all", "none"]
LOGS = "logs"


@dataclass(frozen=True, slots=True)
class RunOptions:
    """``out`` None: ``campaigns/NAME-TIME``."""

    out: Path | None = None
    workers: int = 1
    ray: str | None = None
    limit: int | None = None
    resume: bool = False
    keep_logs: KeepLogs = "worst"


@dataclass(frozen=True, slots=True)
class Loaded:
    """A campaign checked against the files it names: its plans' and vehicle's absolute paths and the
    fingerprint of all of them."""

    campaign: Campaign
    plans: Mapping[str, Path]
    vehicle: Path | None
    fingerprint: str


@dataclass(frozen=True, slots=True)
class Outcome:
    folder: Path
    rows: list[dict[str, Any]]
    planned: int
    ran_now: int

    @property
    def not_run(self) -> int:
        return sum(not r["ran"] for r in self.rows)


def load(path: Path) -> Loaded:
    """Read and check a campaign file and every file it names (CampaignError, PlanError: exit 2)."""
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise CampaignError(f"{path}: cannot read: {getattr(exc, 'strerror', None) or exc}") from None
    campaign = parse_campaign(text, str(path))
    plans = {p: (path.parent / p).resolve() for p in campaign.plans}
    outputs = next((a.values for a in campaign.axes if a.name == "output"), (None,))
    for written, plan_path in plans.items():
        if not plan_path.is_file():
            raise CampaignError(f"{path}: plans: {written!r}: no such file ({plan_path})")
        plan = load_plan(plan_path)
        for output in outputs:
            check = check_plan(plan_for(plan, {} if output is None else {"output": output}))
            if not check.ok:
                raise CampaignError(f"{plan_path}: refused before flight: {check.violations[0]}")
    vehicle = None
    if campaign.vehicle is not None:
        from sitl_stub.vehicle import VehicleFileError, load_vehicle

        vehicle = (path.parent / campaign.vehicle).resolve()
        try:
            load_vehicle(vehicle)
        except VehicleFileError as exc:
            raise CampaignError(f"{path}: vehicle: {exc}") from None
    files = [path, *plans.values(), *([vehicle] if vehicle else [])]
    return Loaded(campaign, plans, vehicle, fingerprint(files))


def run(path: Path, options: RunOptions) -> Outcome:
    """Fly the campaign in ``path`` as ``options`` say and write its folder (``options.out``)."""
    loaded = load(path)
    require("pyarrow", "matplotlib")
    out = options.out or Path("campaigns") / f"{loaded.campaign.name}-{time.strftime('%Y%m%d-%H%M%S')}"
    flights = expand(loaded.campaign)[: options.limit]
    journal = _open_journal(path, loaded, out, options.resume)
    done = {i: r for i, r in journal.rows().items() if r["ran"]} if options.resume else {}
    todo = [f for f in flights if f.id not in done]
    logs = out / LOGS
    logs.mkdir(exist_ok=True)
    tasks = [_task(loaded, f, logs) for f in todo]
    keeper = LogKeeper(logs, options.keep_logs, list(done.values()))
    progress = Progress(len(flights), len(flights) - len(todo))
    if options.resume:
        journal.reopen()
    try:
        for row in _rows(tasks, options):
            journal.append(row)
            keeper.add(row)
            progress.done(row)
    finally:
        progress.close()
        journal.close()
        keeper.prune()
    ids = {f.id for f in flights}
    rows = sorted((r for i, r in journal.rows().items() if i in ids), key=lambda r: r["id"])
    write_tables(rows, out)
    plots = write_plots(loaded.campaign, rows, out / "plots")
    (out / "report.md").write_text(report_markdown(loaded.campaign, rows, len(flights), plots), "utf-8")
    return Outcome(out, rows, len(flights), len(todo))


def journal_header(folder: Path) -> dict[str, Any]:
    """What the journal in ``folder`` says about its campaign (for ``offboard campaign best``)."""
    journal = Journal(folder)
    if not journal.exists():
        raise JournalError(f"{folder}: no campaign here (no {journal.path.name})")
    return journal.header()


def _open_journal(path: Path, loaded: Loaded, out: Path, resume: bool) -> Journal:
    journal = Journal(out)
    if resume:
        if not journal.exists():
            raise JournalError(f"--resume: {journal.path} does not exist: nothing to resume")
        journal.check(loaded.fingerprint)
        return journal
    if journal.exists():
        raise JournalError(f"{out} already holds a campaign: give --resume to continue it, or a new --out")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise JournalError(f"--out {out}: cannot create it: {exc.strerror or exc}") from None
    journal.start(
        {
            "campaign": str(path.resolve()),
            "name": loaded.campaign.name,
            "fingerprint": loaded.fingerprint,
            "plans": {k: str(v) for k, v in loaded.plans.items()},
            "parameters": list(loaded.campaign.parameters),
        }
    )
    return journal


def _task(loaded: Loaded, flight: FlightSpec, logs: Path) -> FlightTask:
    return FlightTask(
        id=flight.id,
        params=dict(flight.params),
        plan_path=str(loaded.plans[str(flight.params["plan"])]),
        vehicle_path=str(loaded.vehicle) if loaded.vehicle else None,
        log_path=str((logs / f"{flight.id}.mcap").resolve()),
    )


def _rows(tasks: Sequence[FlightTask], options: RunOptions) -> Iterator[dict[str, Any]]:
    from offboard.campaign.pool import run_local, run_ray

    if not tasks:
        return iter(())
    if options.ray is not None:
        return run_ray(tasks, options.ray)
    return run_local(tasks, min(options.workers, len(tasks)))


class LogKeeper:
    """Keeps the logs ``--keep-logs`` asks for as the flights finish: all, none, or the worst few so far (so the
    folder never holds more than those and the ones being written)."""

    def __init__(self, folder: Path, keep: KeepLogs, rows: list[dict[str, Any]]) -> None:
        self.folder, self.keep, self.rows = folder, keep, rows

    def add(self, row: dict[str, Any]) -> None:
        self.rows.append(row)
        self._prune(partials=False)  # the logs still being written are the other flights'

    def prune(self) -> None:
        """Remove every log not kept, the partial ones of interrupted flights too."""
        self._prune(partials=True)

    def _prune(self, partials: bool) -> None:
        kept = worst(self.rows) if self.keep == "worst" else self.rows if self.keep == "all" else []
        names = {f"{r['id']}.mcap" for r in kept}
        for entry in os.scandir(self.folder):
            if entry.name not in names and (partials or not entry.name.startswith(".")):
                os.unlink(entry.path)


__all__ = ["LOGS", "KeepLogs", "Loaded", "LogKeeper", "Outcome", "RunOptions", "journal_header", "load", "run"]
