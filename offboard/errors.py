"""The one base of every error the user is told about in one line: ``offboard.cli.main`` catches it once, prints
``offboard: error: <message>`` and exits with its ``exit_code``.

Each module raises its own kind (``PlanError``, ``LogError``, ``LinkError``...), so code that calls the library can
tell them apart; the command line needs only this base. A message names the file, field, option or cause; it is
never a traceback.
"""

from __future__ import annotations


class OffboardError(Exception):
    """A one-line error for the user; ``exit_code`` 2 is bad input (a file, an option, a URL), 1 a flight, link or
    simulator that failed."""

    exit_code = 2


__all__ = ["OffboardError"]
