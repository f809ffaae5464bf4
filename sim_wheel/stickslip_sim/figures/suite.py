"""The suite report's heat map: per held-out scenario and wheel, the reductions of slip and
contact work by traction control against the tuned PID (medians over seeds)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from stickslip_sim.figures.stairs import _plt, _save

__all__ = ["plot_suite_heatmap"]


def plot_suite_heatmap(rep: dict[str, Any], out: str | Path) -> None:
    """Two panels (slip, contact work): rows the scenarios, columns w1, w2, w3 and the total;
    colour the reduction [%] on a diverging scale (blue: traction control less); grey where
    the two did not both reach the top on a seed, labelled with the top counts."""
    plt = _plt()
    rows = rep["per_scenario"]
    cols = ("w1", "w2", "w3", "total")
    fig, axes = plt.subplots(1, 2, figsize=(11, 0.42 * len(rows) + 2.0), sharey=True)
    try:
        for ax, (key, what) in zip(axes, (("slip_distance", "slip"),
                                          ("contact_work", "contact work")), strict=True):
            grid = np.full((len(rows), len(cols)), np.nan)
            for i, r in enumerate(rows):
                vals = [r["wheels_reduction_pct"][w][key] for w in ("1", "2", "3")]
                vals.append(r["slip_reduction_pct" if key == "slip_distance"
                              else "work_reduction_pct"])
                for j, v in enumerate(vals):
                    if v is not None and r["both_top_seeds"]:
                        grid[i, j] = v
            lim = 100.0
            im = ax.imshow(np.clip(grid, -lim, lim), cmap="RdBu", vmin=-lim, vmax=lim,
                           aspect="auto")
            ax.set_facecolor("0.8")
            for i, r in enumerate(rows):
                t_top = round(r["traction"]["top_fraction"] * len(r["traction"]["outcomes"]))
                for j in range(len(cols)):
                    v = grid[i, j]
                    s = f"{v:+.0f}%" if np.isfinite(v) else f"{r['baseline_top_seeds']}/{t_top}"
                    ax.text(j, i, s, ha="center", va="center", fontsize=7,
                            color="white" if np.isfinite(v) and abs(v) > 60 else "black")
            ax.set_xticks(range(len(cols)), cols)
            ax.set_title(f"{what}: reduction by traction control [%]")
            fig.colorbar(im, ax=ax, shrink=0.6)
        axes[0].set_yticks(range(len(rows)),
                           [r["name"] + (" *" if r["won_both"] else "") for r in rows])
        fig.suptitle(f"{rep.get('suite', 'suite')}: medians over seeds (* won both; grey: "
                     "PID / traction seeds at the top)", fontsize=9)
        fig.tight_layout()
        _save(fig, out)
    finally:
        plt.close(fig)
