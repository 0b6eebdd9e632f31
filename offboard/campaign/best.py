"""``offboard campaign best``: the flight with the lowest value of a column among those a filter keeps, and the
``[controller]`` block that reproduces its gains in a plan. Pure."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

from offboard.campaign.apply import toml_value
from offboard.campaign.where import Predicate
from offboard.plan.model import ControllerSettings

Row = Mapping[str, Any]
KEY_RESULTS = (
    "completed",
    "failure_cause",
    "rms_position_error_m",
    "max_position_error_m",
    "vehicle_time_s",
)


def best_row(rows: Sequence[Row], by: str, keep: Predicate | None = None) -> Row | None:
    """The row with the lowest ``by`` (ties: the lowest id) among the rows ``keep`` keeps that have a value;
    None when there is none."""
    candidates = [r for r in rows if (keep is None or keep(r)) and r.get(by) is not None and not _is_nan(r.get(by))]
    return min(candidates, key=lambda r: (r[by], r["id"]), default=None)


def controller_block(controller: ControllerSettings) -> str:
    """``controller`` as the ``[controller]`` table of a plan file (docs/plans.md): every gain per axis, the
    output, and the integral action (``k_i = 0`` when it is off)."""
    g = controller.gains
    lines = [
        "[controller]",
        f"output = {toml_value(controller.output)}",
        f"k_x = {_vec(g.k_x)}",
        f"k_v = {_vec(g.k_v)}",
        f"k_R = {_vec(g.k_R)}",
        f"k_Omega = {_vec(g.k_Omega)}",
    ]
    integral = controller.integral
    if integral is None:
        lines.append("k_i = 0.0")
    else:
        lines += [f"k_i = {_vec(integral.k_i)}", f"c_i = {integral.c1!r}", f"i_max = {_vec(integral.max_force)}"]
    return "\n".join(lines) + "\n"


def _vec(v: Sequence[float]) -> str:
    """One number when the three axes agree (as a plan may write it), else the array."""
    return repr(float(v[0])) if len(set(v)) == 1 else toml_value([float(x) for x in v])


def _is_nan(value: Any) -> bool:
    return isinstance(value, float) and math.isnan(value)


__all__ = ["KEY_RESULTS", "best_row", "controller_block"]
