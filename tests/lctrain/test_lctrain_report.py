"""The run's pictures: curves.png (loss, accuracy, macro-F1 per epoch) and confusion.png, drawn
with matplotlib, same history -> same bytes; TensorBoard scalars from a metrics.jsonl record."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from lctrain.fit import report, tblog

pytestmark = pytest.mark.torch


def _history(n: int, val: bool = True) -> list[dict]:
    out = []
    for e in range(1, n + 1):
        rec = {"epoch": e, "lr": 0.01,
               "train": {"loss": 1.0 / e, "accuracy": 0.5 + 0.04 * e, "balanced_accuracy": 0.4,
                         "macro_f1": 0.3 + 0.05 * e}}
        rec["val"] = ({"loss": 1.2 / e, "accuracy": 0.5, "balanced_accuracy": 0.45, "macro_f1": 0.2 + 0.1 * (e % 3),
                       "samples": 10} if val else None)
        out.append(rec)
    return out


def _image(png: bytes) -> np.ndarray:
    img = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR)
    assert img is not None
    return img


def test_curves_are_three_panels_and_reproducible():
    png = report.curves_png(_history(5))
    assert png == report.curves_png(_history(5))  # no timestamp or software chunk in the PNG
    assert b"tEXt" not in png and b"tIME" not in png
    img = _image(png)
    assert img.shape[1] > 2 * img.shape[0]  # three panels side by side
    # Colour of the val series (matplotlib's tab:orange) is drawn: validation curves are there.
    orange = np.all(np.abs(img.astype(int) - (14, 127, 255)) < 40, axis=2)
    assert orange.sum() > 100
    without_val = _image(report.curves_png(_history(3, val=False)))
    assert np.all(np.abs(without_val.astype(int) - (14, 127, 255)) < 40, axis=2).sum() < orange.sum() / 4
    assert report.curves_png(_history(1))  # one epoch still draws


def test_confusion_png_marks_counts_and_differs_by_matrix():
    cm = np.array([[8, 1, 1], [0, 3, 1], [1, 0, 4]])
    a = report.confusion_png(cm, ["NLC", "LLC", "RLC"], "x")
    assert a == report.confusion_png(cm, ["NLC", "LLC", "RLC"], "x")
    assert a != report.confusion_png(cm.T, ["NLC", "LLC", "RLC"], "x")
    img = _image(a)
    assert img.shape[0] > 200 and img.shape[1] > 200


def test_tensorboard_scalars_of_a_record():
    rec = _history(2)[1]
    s = tblog.scalars(rec)
    assert s["loss/train"] == 0.5 and s["loss/val"] == 0.6 and s["macro_f1/val"] == rec["val"]["macro_f1"]
    assert s["lr"] == 0.01 and "samples/val" not in s
    assert not any(k.endswith("/val") for k in tblog.scalars(_history(1, val=False)[0]))
