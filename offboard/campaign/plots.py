"""The report's plots (matplotlib, Agg: no display needed): the error's CDF and a heat map of the mean error over
two axes. Written to ``plots/`` in the campaign folder; the file names are returned for the report."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from offboard.campaign.report import ERROR, bin_labels, cell_means
from offboard.campaign.spec import Campaign

CDF = "error_cdf.png"
HEATMAP = "heatmap.png"


def write_plots(campaign: Campaign, rows: Sequence[Mapping[str, Any]], folder: Path) -> list[str]:
    """The plots for ``rows`` in ``folder`` (created); their paths relative to its parent, for the report."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    folder.mkdir(parents=True, exist_ok=True)
    written = []
    ran = [r for r in rows if r.get("ran") and r.get(ERROR) is not None]
    fig, ax = plt.subplots(figsize=(6, 4), layout="constrained")
    by_output = sorted({r["output"] for r in ran}) if any("output" in r for r in ran) else [None]
    for output in by_output:
        values = sorted(r[ERROR] for r in ran if output is None or r["output"] == output)
        if values:
            ax.step(values, [(i + 1) / len(values) for i in range(len(values))], where="post", label=output or "all")
    ax.set_xlabel(f"{ERROR} (m)")
    ax.set_ylabel("fraction of flights")
    ax.set_title(f"{campaign.name}: error CDF ({len(ran)} flights)")
    ax.grid(True, alpha=0.3)
    ax.legend()
    fig.savefig(folder / CDF, dpi=100)
    plt.close(fig)
    written.append(f"{folder.name}/{CDF}")
    if campaign.heatmap is not None:
        axes = {a.name: a for a in campaign.axes}
        x, y = axes[campaign.heatmap[0]], axes[campaign.heatmap[1]]
        means = cell_means(rows, x, y)
        grid = [[float("nan") if v is None else v for v in row] for row in means]
        fig, ax = plt.subplots(figsize=(7, 5), layout="constrained")
        image = ax.imshow(grid, origin="lower", aspect="auto", cmap="viridis")
        ax.set_xticks(range(len(bin_labels(x))), bin_labels(x), rotation=30)
        ax.set_yticks(range(len(bin_labels(y))), bin_labels(y))
        ax.set_xlabel(x.name)
        ax.set_ylabel(y.name)
        for i, row in enumerate(means):
            for j, v in enumerate(row):
                if v is not None:
                    ax.text(j, i, f"{v:.3g}", ha="center", va="center", color="w", fontsize=8)
        fig.colorbar(image, label=f"mean {ERROR} (m)")
        ax.set_title(f"{campaign.name}: mean {ERROR} per cell")
        fig.savefig(folder / HEATMAP, dpi=100)
        plt.close(fig)
        written.append(f"{folder.name}/{HEATMAP}")
    return written


__all__ = ["write_plots"]
