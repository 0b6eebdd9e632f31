"""``offboard reproduce helix|recovery|flips [--json] [--plot FILE.png] [--rate HZ]``: the papers' numerical
examples in closed loop (offboard.reproduce), printed as a table or JSON, optionally plotted."""

from __future__ import annotations

import argparse
import json
import math
from typing import TYPE_CHECKING

from offboard.cli import UserError
from offboard.log.plot import new_figure
from offboard.reproduce import CASES, Reproduction, simulate

if TYPE_CHECKING:
    from matplotlib.figure import Figure

_TABLE_PERIOD = 0.5  # s between rows of the human table


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "reproduce",
        help="fly the papers' numerical examples (Lee, Leok & McClamroch) in simulation",
        description="Closed-loop simulation of the papers' cases with their vehicle and gains: helix = CDC Case I, "
        "recovery = CDC Case II, flips = arXiv Case III. Thrust may go negative in this model.",
    )
    p.add_argument("case", choices=sorted(CASES), help="which example")
    p.add_argument("--json", action="store_true", help="print the result as one JSON object")
    p.add_argument("--plot", metavar="FILE.png", help="draw errors, Psi, f and M against time (needs matplotlib)")
    p.add_argument(
        "--rate", type=float, default=1000.0, metavar="HZ", help="control and integration rate (default 1000)"
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if not 50.0 <= args.rate <= 100_000.0:
        raise UserError(f"--rate {args.rate:g}: must be between 50 and 100000 Hz")
    figure = None if args.plot is None else new_figure(args.plot, size=(9, 10))
    result = simulate(CASES[args.case], dt=1.0 / args.rate)
    if figure is not None:
        _plot(result, figure, args.plot)
    if args.json:
        print(json.dumps(result.to_json(), allow_nan=False))
    else:
        print(_table(result))
    return 0


def _table(r: Reproduction) -> str:
    t0 = r.t0
    lines = [
        r.title,
        f"t = 0: f = {t0.f:.3f} N, M = ({t0.M[0]:.4f}, {t0.M[1]:.4f}, {t0.M[2]:.4f}) N m, Psi = {t0.Psi:.4f}",
        "",
        f"{'t (s)':>7}  {'mode':<9}  {'|e_x| (m)':>10}  {'Psi':>10}  {'f (N)':>8}",
    ]
    step = max(1, round(_TABLE_PERIOD / (r.samples[1].t - r.samples[0].t)))
    for s in r.samples[::step]:
        ex = "-" if s.ex_norm is None else f"{s.ex_norm:.3e}"
        lines.append(f"{s.t:7.2f}  {s.mode:<9}  {ex:>10}  {s.Psi:10.3e}  {s.f:8.2f}")
    lines.append("")
    if len(r.phases) > 1:
        for p in r.phases:
            end = "-" if p.end.ex_norm is None else f"{p.end.ex_norm:.3e} m"
            lines.append(f"{p.t_start:5.2f}-{p.t_end:5.2f} s  {p.mode:<9}  max Psi {p.max_Psi:.3e}  end |e_x| {end}")
    crossing = "never" if r.psi_below_1_at is None else f"{r.psi_below_1_at:.3f} s"
    lines.append(f"Psi < 1 first at: {crossing}")
    ex = "-" if r.final.ex_norm is None else f"{r.final.ex_norm:.3e} m"
    lines.append(f"final (t = {r.final.t:.2f} s): |e_x| = {ex}, Psi = {r.final.Psi:.3e}")
    return "\n".join(lines)


def _plot(r: Reproduction, figure: Figure, path: str) -> None:
    t = [s.t for s in r.samples]
    errors, psi, thrust, moment = figure.subplots(4, 1, sharex=True)
    floor = 1e-12  # exact zeros (|e_x| as a flip starts, Psi at rest) would fall off the log axes
    for key, label in (
        ("ex_norm", "|e_x| (m)"),
        ("ev_norm", "|e_v| (m/s)"),
        ("eR_norm", "|e_R|"),
        ("eOmega_norm", "|e_Omega| (rad/s)"),
    ):
        values = [math.nan if getattr(s, key) is None else max(getattr(s, key), floor) for s in r.samples]
        errors.semilogy(t, values, label=label)
    errors.legend(loc="upper right", fontsize="small")
    errors.set_title(r.title, fontsize="medium")
    psi.semilogy(t, [max(s.Psi, floor) for s in r.samples])
    psi.axhline(1.0, color="grey", linestyle=":")
    psi.set_ylabel("Psi")
    thrust.plot(t, [s.f for s in r.samples])
    thrust.axhline(0.0, color="grey", linestyle=":")
    thrust.set_ylabel("f (N)")
    for i, name in enumerate(("M1", "M2", "M3")):
        moment.plot(t, [s.M[i] for s in r.samples], label=name)
    moment.legend(loc="upper right", fontsize="small")
    moment.set_ylabel("M (N m)")
    moment.set_xlabel("t (s)")
    for p in r.phases:
        if p.mode == "attitude":
            for ax in (errors, psi, thrust, moment):
                ax.axvspan(p.t_start, p.t_end, color="tab:orange", alpha=0.12)
    try:
        figure.savefig(path)
    except OSError as exc:
        raise UserError(f"--plot {path}: {exc.strerror or exc}") from None
