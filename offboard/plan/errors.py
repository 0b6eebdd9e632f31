"""The one exception of the plan package: a bad plan, described in one line that names the file."""

from __future__ import annotations

from offboard.errors import OffboardError


class PlanError(OffboardError, ValueError):
    """A plan that cannot be loaded or flown. ``str(exc)`` is one line, ``"FILE: where: what is wrong"``, ready to
    show to the user (the CLI prints it and exits with code 2)."""


__all__ = ["PlanError"]
