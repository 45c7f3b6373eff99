"""Reports: report.json, the printed table, a confusion-matrix PNG and a training-curve PNG.

PNGs are drawn with OpenCV (already a dependency) so no plotting library is needed.
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np

from .metrics import majority_baseline, summarise

FORMAT = "lctrain-report"


def build_report(cm, classes: Sequence[str], train_counts: Sequence[int], cfg, *, dataset, split: str,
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
        "config": cfg.to_dict(),
        "versions": versions(),
        "note": "accuracy alone misleads on this class balance: compare balanced accuracy and macro-F1 "
                "with the majority-class baseline",
    }


def versions() -> dict[str, str]:
    import platform

    import torch

    from lcprep._version import __version__

    return {"lctrain": __version__, "torch": torch.__version__, "numpy": np.__version__,
            "opencv": cv2.__version__, "python": platform.python_version()}


def write_json(obj, path: str | Path) -> None:
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(obj, indent=2, sort_keys=True) + "\n")
    os.replace(tmp, path)


def write_png(img: np.ndarray, path: str | Path) -> None:
    ok, buf = cv2.imencode(".png", img)
    if not ok:
        raise OSError(f"cannot encode {path}")
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_bytes(buf.tobytes())
    os.replace(tmp, path)


def write(rep: dict, out: str | Path) -> None:
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    write_json(rep, out / "report.json")
    write_png(confusion_png(np.asarray(rep["metrics"]["confusion_matrix"]), rep["classes"]), out / "confusion.png")


def format_table(rep: dict) -> str:
    m, b = rep["metrics"], rep["majority_baseline"]
    lines = [
        f"{rep['model']} on {rep['dataset']} [{rep['split']}], {m['samples']} samples, checkpoint {rep['checkpoint']} (epoch {rep['epoch']})",
        f"{'':22}{'model':>10}{'majority (' + b['class'] + ')':>18}",
    ]
    for key, label in (("accuracy", "accuracy"), ("balanced_accuracy", "balanced accuracy"), ("macro_f1", "macro-F1")):
        lines.append(f"{label:22}{m[key] * 100:>9.2f}%{b[key] * 100:>17.2f}%")
    lines.append(f"{'class':10}{'precision':>11}{'recall':>9}{'F1':>8}{'support':>9}")
    for c in rep["classes"]:
        pc = m["per_class"][c]
        lines.append(f"{c:10}{pc['precision'] * 100:>10.1f}%{pc['recall'] * 100:>8.1f}%{pc['f1'] * 100:>7.1f}%{pc['support']:>9}")
    lines.append("confusion (rows true, columns predicted): " + "  ".join(rep["classes"]))
    for c, row in zip(rep["classes"], m["confusion_matrix"], strict=True):
        lines.append(f"  {c:6}" + "".join(f"{v:>7}" for v in row))
    return "\n".join(lines)


def _text(img, s, org, scale=0.5, color=(0, 0, 0), thick=1):
    cv2.putText(img, s, org, cv2.FONT_HERSHEY_SIMPLEX, scale, color, thick, cv2.LINE_AA)


def confusion_png(cm: np.ndarray, classes: Sequence[str], cell: int = 90) -> np.ndarray:
    """Row-normalised heat map (white -> blue) with counts and row percentages in each cell."""
    k = len(classes)
    margin = 80
    img = np.full((margin + k * cell + 30, margin + k * cell + 20, 3), 255, np.uint8)
    rows = cm.sum(axis=1, keepdims=True)
    frac = np.divide(cm, rows, out=np.zeros(cm.shape, float), where=rows > 0)
    for i in range(k):
        for j in range(k):
            v = frac[i, j]
            color = (255, int(255 - 180 * v), int(255 - 220 * v))  # BGR
            x0, y0 = margin + j * cell, margin + i * cell
            cv2.rectangle(img, (x0, y0), (x0 + cell, y0 + cell), color, -1)
            cv2.rectangle(img, (x0, y0), (x0 + cell, y0 + cell), (120, 120, 120), 1)
            ink = (255, 255, 255) if v > 0.55 else (0, 0, 0)
            _text(img, str(int(cm[i, j])), (x0 + 10, y0 + cell // 2 - 4), 0.6, ink, 2)
            _text(img, f"{v * 100:.0f}%", (x0 + 10, y0 + cell // 2 + 22), 0.5, ink)
        _text(img, classes[i], (10, margin + i * cell + cell // 2 + 5), 0.55)
        _text(img, classes[i], (margin + i * cell + 20, margin - 12), 0.55)
    _text(img, "true \\ predicted", (8, 22), 0.5)
    _text(img, "rows: true class", (margin, margin + k * cell + 20), 0.45, (90, 90, 90))
    return img


def curves_png(history: Sequence[dict], width: int = 640, height: int = 360) -> np.ndarray:
    """Training loss (left axis scale) and validation macro-F1 / balanced accuracy (0..1) per epoch."""
    img = np.full((height, width, 3), 255, np.uint8)
    left, r, t, b = 60, 20, 30, 50
    cv2.rectangle(img, (left, t), (width - r, height - b), (0, 0, 0), 1)
    epochs = [h["epoch"] for h in history]
    if not epochs:
        return img
    e0, e1 = min(epochs), max(max(epochs), min(epochs) + 1)

    def px(e, v, vmax):
        x = left + (e - e0) / (e1 - e0) * (width - left - r)
        y = height - b - (v / vmax if vmax > 0 else 0) * (height - t - b)
        return int(round(x)), int(round(y))

    losses = [h["train"]["loss"] for h in history]
    lmax = max(losses) * 1.1 if losses and max(losses) > 0 else 1.0
    series = [("train loss", losses, lmax, (200, 60, 0))]
    for key, name, color in (("macro_f1", "val macro-F1", (0, 140, 0)), ("balanced_accuracy", "val bal. acc.", (0, 0, 200))):
        vals = [h["val"][key] if h.get("val") else None for h in history]
        if any(v is not None for v in vals):
            series.append((name, vals, 1.0, color))
    for i, (name, vals, vmax, color) in enumerate(series):
        pts = [px(e, v, vmax) for e, v in zip(epochs, vals, strict=True) if v is not None]
        for p, q in zip(pts, pts[1:], strict=False):
            cv2.line(img, p, q, color, 2, cv2.LINE_AA)
        for p in pts:
            cv2.circle(img, p, 3, color, -1)
        _text(img, name, (left + 10 + 170 * i, 20), 0.45, color)
    _text(img, f"epoch {e0}..{max(epochs)}", (left, height - 18), 0.45)
    _text(img, f"loss max {lmax:.3g}; scores 0..1", (width // 2, height - 18), 0.45, (90, 90, 90))
    return img
