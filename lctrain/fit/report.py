"""Reports: report.json, the printed table, a confusion-matrix PNG and a training-curve PNG.

The PNGs are drawn with matplotlib (in the ``[train]`` extra, imported only when drawing); without
it the JSON files are still written and a warning says what is missing.
"""

from __future__ import annotations

import io
import logging
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from lcprep.io import atomic_write_bytes, atomic_write_json

from .config import FitConfig, record
from .metrics import majority_baseline, summarise
from .options import FitOptions

log = logging.getLogger(__name__)

FORMAT = "lctrain-report"


def build_report(cm, classes: Sequence[str], train_counts: Sequence[int], cfg: FitConfig, opts: FitOptions, *,
                 dataset, split: str,
                 checkpoint: str, epoch: int) -> dict:
    cm = np.asarray(cm)
    return {
        "format": FORMAT,
        "format_version": 1,
        "model": cfg.model,
        "dataset": dataset.name,
        "dataset_root": dataset.root,
        "manifest_sha256": dataset.sha256,
        "split": split,
        "checkpoint": os.path.basename(checkpoint),
        "epoch": epoch,
        "classes": list(classes),
        "metrics": summarise(cm, classes),
        "majority_baseline": majority_baseline(train_counts, cm, classes),
        "config": record(cfg, opts),
        "versions": versions(),
        "note": "accuracy alone misleads on this class balance: compare balanced accuracy and macro-F1 "
                "with the majority-class baseline",
    }


def versions() -> dict[str, str]:
    import platform

    import torch

    from lcprep import __version__

    out = {"lctrain": __version__, "torch": torch.__version__, "numpy": np.__version__,
           "opencv": cv2.__version__, "python": platform.python_version()}
    if plots_available():
        import matplotlib

        out["matplotlib"] = matplotlib.__version__
    return out


def write_png(png: bytes, path: str | Path) -> None:
    atomic_write_bytes(path, png)


def write(rep: dict, out: str | Path) -> None:
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    # json's own escapes and NaN, as report.json has always been written (lcprep.io.json_bytes)
    atomic_write_json(out / "report.json", rep, ensure_ascii=True, allow_nan=True)
    if plots_available():
        title = f"{rep['model']} on {rep['dataset']} [{rep['split']}], epoch {rep['epoch']}"
        write_png(confusion_png(np.asarray(rep["metrics"]["confusion_matrix"]), rep["classes"], title,
                                rep.get("majority_baseline")), out / "confusion.png")
    else:
        warn_no_plots()


def warn_no_plots() -> None:
    log.warning("no confusion.png / curves.png: matplotlib is not installed (it comes with the [train] extra)")


def format_table(rep: dict) -> str:
    m, b = rep["metrics"], rep["majority_baseline"]
    lines = [
        f"{rep['model']} on {rep['dataset']} [{rep['split']}], {m['samples']} samples, checkpoint {rep['checkpoint']} "
        f"(epoch {rep['epoch']})",
        f"{'':22}{'model':>10}{'majority (' + b['class'] + ')':>18}",
    ]
    for key, label in (("accuracy", "accuracy"), ("balanced_accuracy", "balanced accuracy"), ("macro_f1", "macro-F1")):
        lines.append(f"{label:22}{m[key] * 100:>9.2f}%{b[key] * 100:>17.2f}%")
    lines.append(f"{'class':10}{'precision':>11}{'recall':>9}{'F1':>8}{'support':>9}")
    for c in rep["classes"]:
        pc = m["per_class"][c]
        lines.append(f"{c:10}{pc['precision'] * 100:>10.1f}%{pc['recall'] * 100:>8.1f}%"
                     f"{pc['f1'] * 100:>7.1f}%{pc['support']:>9}")
    lines.append("confusion (rows true, columns predicted): " + "  ".join(rep["classes"]))
    for c, row in zip(rep["classes"], m["confusion_matrix"], strict=True):
        lines.append(f"  {c:6}" + "".join(f"{v:>7}" for v in row))
    return "\n".join(lines)


# -- pictures (matplotlib, an optional dependency of the [train] extra) ---------------------------

def _figure(width_in: float, height_in: float):
    """A matplotlib Figure on the Agg canvas, without pyplot (no global state, no display)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width_in, height_in), dpi=100, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def figure_png(fig) -> bytes:
    """A matplotlib figure as PNG bytes at 100 dpi: lctrain's one way to make a plot's file (fit's
    curves and confusion matrix, anticipation's curves, the grid's heatmaps). No Software or
    timestamp chunk, so the same data give the same bytes (with the same matplotlib)."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100, metadata={"Software": None})
    return buf.getvalue()


def plots_available() -> bool:
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        return False
    return True


def confusion_png(cm: np.ndarray, classes: Sequence[str], title: str | None = None,
                  baseline: dict | None = None) -> bytes:
    """PNG of the row-normalised confusion matrix: colour = share of the true class, each cell
    labelled with its count and row percentage, true classes down, predicted across. With
    ``baseline`` (metrics.majority_baseline), a line under the matrix sets the model's accuracy
    and balanced accuracy beside the majority-class baseline's."""
    cm = np.asarray(cm)
    k = len(classes)
    rows = cm.sum(axis=1, keepdims=True)
    frac = np.divide(cm, rows, out=np.zeros(cm.shape, float), where=rows > 0)
    side = 1.5 + 0.9 * k
    fig = _figure(side + 1.6, side)
    ax = fig.add_subplot()
    im = ax.imshow(frac, cmap="Blues", vmin=0.0, vmax=1.0)
    for i in range(k):
        for j in range(k):
            ink = "white" if frac[i, j] > 0.55 else "black"
            ax.text(j, i, f"{int(cm[i, j])}\n{frac[i, j] * 100:.0f}%", ha="center", va="center", color=ink, fontsize=10)
    ax.set_xticks(range(k), labels=list(classes))
    ax.set_yticks(range(k), labels=[f"{c} ({int(n)})" for c, n in zip(classes, rows[:, 0], strict=True)])
    ax.set_xlabel("predicted class")
    ax.set_ylabel("true class (samples)")
    ax.set_title(title or "confusion matrix (rows sum to 100 %)", fontsize=10)
    fig.colorbar(im, ax=ax, shrink=0.8, label="share of the true class")
    if baseline is not None:
        m = summarise(cm, classes)
        fig.supxlabel(f"accuracy {m['accuracy']:.0%}, balanced {m['balanced_accuracy']:.0%}; always "
                      f"{baseline.get('class', 'majority')}: {baseline['accuracy']:.0%}, balanced "
                      f"{baseline['balanced_accuracy']:.0%}", fontsize=9)
    return figure_png(fig)


def _series(history: Sequence[dict], part: str, key: str) -> list[float | None]:
    return [(h.get(part) or {}).get(key) for h in history]


def curves_png(history: Sequence[dict], baseline: dict | None = None) -> bytes:
    """PNG of the training curves per epoch, one panel each for loss (train, val), accuracy
    (train, val, val balanced accuracy) and macro-F1 (train, val); the best epoch (highest val
    macro-F1, as best.pt) is marked, and ``baseline`` (metrics.majority_baseline of the
    validation split) is drawn on the score panels: what always answering the majority class
    scores. Train scores come from the training pass (augmented, with dropout), val scores from
    the evaluation of the fused prediction. One legend for all panels, under them."""
    from matplotlib.ticker import MaxNLocator

    epochs = [int(h["epoch"]) for h in history]
    fig = _figure(12.0, 4.0)
    axes = fig.subplots(1, 3)
    panels = (
        ("loss", "cross-entropy per sample (nats)", [("train", "loss", "train"), ("val", "loss", "val")], None),
        ("accuracy", "accuracy (fraction of samples)", [("train", "accuracy", "train"), ("val", "accuracy", "val"),
                                                        ("val", "balanced_accuracy", "val balanced")], (0.0, 1.02)),
        ("macro-F1", "macro-F1 (0 to 1)", [("train", "macro_f1", "train"), ("val", "macro_f1", "val")], (0.0, 1.02)),
    )
    styles = {"train": ("tab:blue", "-", "o"), "val": ("tab:orange", "-", "s"),
              "val balanced": ("tab:green", "--", "^")}
    f1 = _series(history, "val", "macro_f1")
    best = epochs[max((i for i, v in enumerate(f1) if v is not None), key=lambda i: f1[i])] if any(
        v is not None for v in f1) else None
    for ax, (title, ylabel, lines, ylim) in zip(axes, panels, strict=True):
        for part, key, label in lines:
            pts = [(e, v) for e, v in zip(epochs, _series(history, part, key), strict=True) if v is not None]
            if pts:
                color, ls, marker = styles[label]
                ax.plot([e for e, _ in pts], [v for _, v in pts], color=color, linestyle=ls, marker=marker,
                        markersize=4, label=label)
        if best is not None:
            ax.axvline(best, color="grey", linestyle=":", linewidth=1, label=f"best (epoch {best})")
        if baseline is not None and title != "loss":
            for key, colour, what in (("accuracy", "tab:orange", "val"),
                                      ("balanced_accuracy", "tab:green", "val balanced"),
                                      ("macro_f1", "tab:orange", "val")):
                if (key == "macro_f1") == (title == "macro-F1") and key in baseline:
                    ax.axhline(float(baseline[key]), color=colour,
                               linestyle=(0, (1, 3)) if what == "val" else (0, (4, 4)),
                               linewidth=1.2, alpha=0.8, label=f"majority baseline ({what})")
        ax.set_title(title)
        ax.set_xlabel("epoch")
        ax.set_ylabel(ylabel)
        if ylim:
            ax.set_ylim(*ylim)
        else:
            ax.set_ylim(bottom=0)
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.grid(True, alpha=0.3)
    handles: dict[str, Any] = {}
    for ax in axes:
        for h, label in zip(*ax.get_legend_handles_labels(), strict=True):
            handles.setdefault(label, h)
    if handles:  # under the panels: it covers no curve and no title
        fig.legend(list(handles.values()), list(handles), loc="outside lower center", ncol=min(len(handles), 6),
                   fontsize=8, frameon=False)
    return figure_png(fig)
