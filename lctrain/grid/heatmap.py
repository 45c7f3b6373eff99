"""Heatmap PNGs of a grid table: one panel per model and metric, ROI scale across, horizon or TTE down.

Each cell shows the model's figure and, under it, the majority-class baseline of the same dataset
(always answering the training split's most frequent class); the colour is the difference, in
percentage points, so a model that only matches the baseline (84 % accuracy on a set that is 84 %
NLC) is white, not a bright "result".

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


SPAN = 40.0  # percentage points from the baseline at the ends of the colour scale (fixed: same bytes)


def heatmap_png(title: str, cells: Sequence[Cell], results: Sequence, row_name: str,
                row_key: Callable[[Cell], int], row_unit: str = "") -> bytes:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    models = list(dict.fromkeys(c.model for c in cells))
    rows = sorted({row_key(c) for c in cells})
    rois = sorted({c.roi for c in cells})
    fig = Figure(figsize=(3.8 * len(PANELS) + 0.8, 1.0 + 2.2 * len(models)), dpi=100, layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(len(models), len(PANELS), squeeze=False)
    for i, model in enumerate(models):
        for j, (key, label) in enumerate(PANELS):
            grid = np.full((len(rows), len(rois)), np.nan)
            base = np.full((len(rows), len(rois)), np.nan)
            for r, rk in enumerate(rows):
                for k, roi in enumerate(rois):
                    got = [x for x in results if x.cell.model == model and row_key(x.cell) == rk and x.cell.roi == roi]
                    if got:
                        grid[r, k] = 100 * sum(getattr(x, key) for x in got) / len(got)
                        base[r, k] = 100 * sum(float(x.majority[key]) for x in got) / len(got)
            ax = axes[i][j]
            im = ax.imshow(grid - base, cmap="RdBu", vmin=-SPAN, vmax=SPAN, aspect="auto")
            for r in range(len(rows)):
                for k in range(len(rois)):
                    v, b = grid[r, k], base[r, k]
                    text = "-" if np.isnan(v) else f"{v:.1f}\n(maj. {b:.1f})"
                    strong = not np.isnan(v) and abs(v - b) > 0.6 * SPAN
                    ax.text(k, r, text, ha="center", va="center", color="white" if strong else "black", fontsize=8)
            ax.set_xticks(range(len(rois)), [f"x{k}" for k in rois])
            ax.set_yticks(range(len(rows)), [str(rk) for rk in rows])
            ax.set_xlabel("ROI scale (x vehicle box)", fontsize=9)
            ax.set_ylabel(f"{row_name} ({row_unit})" if row_unit else row_name, fontsize=9)
            ax.set_title(f"{model}: {label}", fontsize=9)
            bar = fig.colorbar(im, ax=ax, fraction=0.046, pad=0.04)
            bar.set_label("points above the majority baseline", fontsize=7)
            bar.ax.tick_params(labelsize=7)
    fig.suptitle(title + "\neach cell: the model's %, under it the majority-class baseline's; frames at 10 Hz",
                 fontsize=9)
    return figure_png(fig)
