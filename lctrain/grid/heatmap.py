"""Heatmap PNGs of a grid table: one panel per model and metric, ROI scale across, horizon or TTE down.

matplotlib is optional (the ``train`` extra brings it) and imported inside the function; the
figure is drawn on an Agg canvas without pyplot (no global state), and the PNG carries no
software/date metadata, so the same results give the same bytes.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from lctrain.fit.report import figure_png

from .plan import Cell

PANELS = (("accuracy", "accuracy %"), ("macro_f1", "macro-F1 %"))


def heatmap_png(title: str, cells: Sequence[Cell], results: Sequence, row_name: str,
                row_key: Callable[[Cell], int]) -> bytes:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    models = list(dict.fromkeys(c.model for c in cells))
    rows = sorted({row_key(c) for c in cells})
    rois = sorted({c.roi for c in cells})
    fig = Figure(figsize=(3.2 * len(PANELS) + 0.8, 0.6 + 1.9 * len(models)), dpi=100)
    FigureCanvasAgg(fig)
    axes = fig.subplots(len(models), len(PANELS), squeeze=False)
    for i, model in enumerate(models):
        for j, (key, label) in enumerate(PANELS):
            grid = np.full((len(rows), len(rois)), np.nan)
            for r, rk in enumerate(rows):
                for k, roi in enumerate(rois):
                    vals = [getattr(x, key) for x in results
                            if x.cell.model == model and row_key(x.cell) == rk and x.cell.roi == roi]
                    if vals:
                        grid[r, k] = 100 * sum(vals) / len(vals)
            ax = axes[i][j]
            im = ax.imshow(grid, cmap="viridis", vmin=0, vmax=100, aspect="auto")
            for r in range(len(rows)):
                for k in range(len(rois)):
                    v = grid[r, k]
                    ax.text(k, r, "-" if np.isnan(v) else f"{v:.1f}", ha="center", va="center",
                            color="white" if not np.isnan(v) and v < 60 else "black", fontsize=8)
            ax.set_xticks(range(len(rois)), [f"x{k}" for k in rois])
            ax.set_yticks(range(len(rows)), [str(rk) for rk in rows])
            ax.set_xlabel("ROI scale")
            ax.set_ylabel(row_name)
            ax.set_title(f"{model}: {label}", fontsize=9)
            fig.colorbar(im, ax=ax, fraction=0.046, pad=0.04)
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    return figure_png(fig)
