"""The ``offboard`` command: one sub-command per module in this package."""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from offboard.errors import OffboardError

# Each module defines ``register(subparsers)``, which adds its parser and sets ``func(args) -> int``.
COMMANDS: tuple[str, ...] = ("bench", "campaign", "fly", "log", "plan", "replay", "reproduce")


class UserError(OffboardError):
    """Bad input from the user: reported as one line on stderr with exit code 2, never a traceback."""


def build_parser(argv: Sequence[str] | None = None) -> argparse.ArgumentParser:
    """The parser, with every command; given the ``argv`` it will parse, only the command named there (if one is):
    a command's module imports what it runs, so ``offboard plan check`` does not load the flight's code."""
    from offboard import __version__

    parser = argparse.ArgumentParser(prog="offboard", description=__doc__)
    parser.add_argument("--version", action="version", version=f"offboard {__version__}")
    subparsers = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    chosen = next((a for a in argv or () if not a.startswith("-")), None)
    for name in (chosen,) if chosen in COMMANDS else COMMANDS:
        importlib.import_module(f"offboard.cli.{name}").register(subparsers)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    args = build_parser(argv).parse_args(argv)
    try:
        return int(args.func(args))
    except OffboardError as exc:  # every one-line error of every command, caught here once
        print(f"offboard: error: {exc}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        return 130
