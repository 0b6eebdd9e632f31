"""``offboard bench [--json FILE] [--quick]``: measure what the controller, the simulator, a flight and the log cost
on this machine, and print them against the project's targets (docs/performance.md).

Exit codes: 0 measured (targets are reported, never enforced); 1 a measurement failed (a flight did not complete);
2 bad input.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from offboard.cli import UserError


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "bench",
        help="measure controller, simulator, flight and log performance on this machine",
        description="Run each benchmark after a warm-up, repeat it, and print the median and best repeat against "
        "the targets: controller and reference steps, stub physics, a lockstep flight of flightplans/helix.toml, "
        "loop latency in real time, the flight recorder's write (per message and per control step) and replay, peak "
        "memory, and RotorPy's figures when it is installed. "
        "The full run takes about two minutes (under three on 2 cores).",
    )
    p.add_argument("--json", metavar="FILE", type=Path, help="also write the figures as JSON")
    p.add_argument("--quick", action="store_true", help="a short run of a few seconds (CI smoke test)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if args.json is not None and not args.json.parent.is_dir():
        raise UserError(f"{args.json}: folder {args.json.parent} does not exist")
    # Imported here, not at the top: every `offboard` command imports this module to build its parser.
    from offboard_bench import FULL, QUICK, BenchError, format_table, run_bench

    try:
        doc = run_bench(QUICK if args.quick else FULL, progress=_progress)
    except BenchError as exc:
        print(f"offboard bench: {exc}", file=sys.stderr)
        return 1
    print(format_table(doc))
    if args.json is not None:
        args.json.write_text(json.dumps(doc, indent=2) + "\n")
    return 0


def _progress(line: str) -> None:
    print(f"offboard bench: {line}", file=sys.stderr, flush=True)


__all__ = ["register", "run"]
