"""``offboard campaign CAMPAIGN.toml``: fly every flight a campaign names against the built-in simulator, in
parallel, into one folder of results; ``offboard campaign best DIR``: the best flight of a finished campaign.

Exit codes: 0 every flight ran (a flight that fails its plan is a result); 1 some could not be run; 2 bad input.
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from offboard.cli import UserError

if TYPE_CHECKING:
    from offboard.plan.model import ControllerSettings

# A lockstep flight is the app and its simulator handing each tick to the other: two processes, one of them
# running at a time. On 2 CPUs two flights at once took 9.8 s against 4.1 s for one (docs/campaigns.md).
DEFAULT_WORKERS = os.cpu_count() or 1

_USAGE = """offboard campaign CAMPAIGN.toml [--out DIR] [--workers N] [--ray ADDRESS|auto] [--limit N] [--resume]
                         [--keep-logs worst|all|none]
       offboard campaign best DIR --by COLUMN [--where EXPR]"""


def register(subparsers: argparse._SubParsersAction) -> None:
    # Two forms under one name (a campaign file, or "best DIR"): the arguments are parsed by run() itself.
    p = subparsers.add_parser(
        "campaign",
        help="fly a campaign of flights (a grid or a random sample over vehicle, wind, link and gains) and report",
        add_help=False,
        prefix_chars="\0",
    )
    p.add_argument("argv", nargs=argparse.REMAINDER)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    argv: Sequence[str] = args.argv
    if argv[:1] == ["best"]:
        return _best(_best_parser().parse_args(argv[1:]))
    return _run(_run_parser().parse_args(argv))


def _run_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="offboard campaign",
        usage=_USAGE,
        description="Fly every flight CAMPAIGN.toml names (docs/campaigns.md) against the built-in simulator in "
        "lockstep, several at a time, and write DIR: results.parquet, results.csv, report.md, plots/, logs/. "
        "'offboard campaign best DIR --by COLUMN' then picks the best flight.",
    )
    p.add_argument("campaign", metavar="CAMPAIGN.toml", type=Path)
    p.add_argument("--out", metavar="DIR", type=Path, help="the campaign's folder (default campaigns/NAME-TIME)")
    p.add_argument(
        "--workers",
        metavar="N",
        type=int,
        default=DEFAULT_WORKERS,
        help=f"flights at a time (default {DEFAULT_WORKERS}: the CPUs; docs/campaigns.md measures it)",
    )
    p.add_argument(
        "--ray", metavar="ADDRESS", help="run each flight as a task on this Ray cluster ('auto': the local one)"
    )
    p.add_argument("--limit", metavar="N", type=int, help="fly only the first N flights of the campaign")
    p.add_argument("--resume", action="store_true", help="continue the campaign in --out DIR: keep finished flights")
    p.add_argument(
        "--keep-logs",
        choices=("worst", "all", "none"),
        default="worst",
        help="flight logs kept in DIR/logs: the 5 worst (default; failed flights first), all or none",
    )
    return p


def _best_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="offboard campaign best",
        description="Print the flight of a finished campaign with the lowest COLUMN, its parameters and results, "
        "and for a gain sweep the [controller] block to paste into the plan.",
    )
    p.add_argument("folder", metavar="DIR", type=Path)
    p.add_argument(
        "--by",
        metavar="COLUMN",
        default="rms_position_error_m",
        help="the column to minimise (default rms_position_error_m)",
    )
    p.add_argument(
        "--where",
        metavar="EXPR",
        help="only flights where EXPR holds: a column (completed), not X, and COLUMN OP VALUE (OP one of < <= > "
        ">= == !=, VALUE a number or a quoted string), joined with 'and'",
    )
    return p


def _run(args: argparse.Namespace) -> int:
    from offboard.campaign.runner import RunOptions, run

    if args.workers < 1:
        raise UserError(f"--workers {args.workers}: expected at least 1")
    if args.limit is not None and args.limit < 1:
        raise UserError(f"--limit {args.limit}: expected at least 1")
    if args.resume and args.out is None:
        raise UserError("--resume continues a campaign's folder: give it with --out DIR")
    options = RunOptions(
        out=args.out,
        workers=args.workers,
        ray=args.ray,
        limit=args.limit,
        resume=args.resume,
        keep_logs=args.keep_logs,
    )
    previous = signal.signal(signal.SIGTERM, _interrupt)  # a kill stops as cleanly as Ctrl-C
    try:
        outcome = run(args.campaign, options)
    except KeyboardInterrupt:
        where = f" --out {args.out}" if args.out else ""
        print(
            f"offboard: campaign interrupted; the finished flights are kept: --resume{where} runs the rest",
            file=sys.stderr,
        )
        raise
    finally:
        signal.signal(signal.SIGTERM, previous)
    failed = sum(bool(r["failure_cause"]) and r["ran"] for r in outcome.rows)
    print(
        f"campaign: {len(outcome.rows)} flights ({outcome.ran_now} flown now), {failed} failed their plan, "
        f"{outcome.not_run} could not be run"
    )
    print(f"report: {outcome.folder / 'report.md'}")
    return 1 if outcome.not_run else 0


def _interrupt(signum: int, frame: object) -> None:
    raise KeyboardInterrupt


def _best(args: argparse.Namespace) -> int:
    from offboard.campaign.best import KEY_RESULTS, best_row, controller_block
    from offboard.campaign.results import columns, read_table, require
    from offboard.campaign.runner import journal_header
    from offboard.campaign.spec import GAIN_AXES
    from offboard.campaign.where import parse_where

    header = journal_header(args.folder)
    require("pyarrow")
    if not (args.folder / "results.parquet").is_file():
        raise UserError(f"{args.folder}: no results.parquet (the campaign has not finished: --resume it)")
    rows = read_table(args.folder)
    names = columns(rows)
    if args.by not in names:
        raise UserError(f"--by {args.by!r}: no such column in {args.folder}/results.parquet")
    keep = parse_where(args.where, names) if args.where is not None else None
    row = best_row(rows, args.by, keep)
    if row is None:
        print(
            f"offboard: no flight{' where ' + args.where if args.where else ''} has a value of {args.by}",
            file=sys.stderr,
        )
        return 1
    params = [p for p in header.get("parameters", []) if p in row]
    print(f"best by {args.by}: flight {row['id']} ({args.by} = {row[args.by]!r})")
    print("parameters:")
    for name in params:
        print(f"  {name} = {row[name]!r}")
    print("results:")
    for name in dict.fromkeys((args.by, *KEY_RESULTS)):
        if name in row:
            print(f"  {name} = {row[name]!r}")
    swept = {p: row[p] for p in params if p in GAIN_AXES or p == "output"}
    if set(swept) & set(GAIN_AXES):
        print(f"\n# {row['plan']} with the gains of flight {row['id']}:")
        print(controller_block(_controller(header, row["plan"], swept)), end="")
    return 0


def _controller(header: Mapping[str, Any], plan: str, swept: Mapping[str, Any]) -> ControllerSettings:
    """The controller settings of ``plan`` (as the campaign wrote it) with the swept gains and output."""
    from offboard.campaign.apply import plan_for
    from offboard.plan.load import load_plan

    path = header.get("plans", {}).get(plan)
    if path is None:
        raise UserError(f"the campaign's journal does not name the plan {plan!r}")
    return plan_for(load_plan(path), swept).controller


__all__ = ["register", "run"]
