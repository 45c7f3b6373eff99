"""Classification metrics from a confusion matrix (rows: true class, columns: predicted).

Accuracy alone misleads on PREVENTION's class balance (always answering NLC scores about 80 %),
so every report carries balanced accuracy, macro-F1, per-class precision/recall and the
majority-class baseline beside the model.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np


def confusion_matrix(y_true: Sequence[int], y_pred: Sequence[int], n_classes: int) -> np.ndarray:
    cm = np.zeros((n_classes, n_classes), dtype=np.int64)
    np.add.at(cm, (np.asarray(y_true, dtype=np.int64), np.asarray(y_pred, dtype=np.int64)), 1)
    return cm


def _div(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    # 0/0 counts as 0 (sklearn's zero_division=0), so an absent class never yields NaN.
    return np.divide(a, b, out=np.zeros_like(a, dtype=np.float64), where=b > 0)


def summarise(cm: np.ndarray, classes: Sequence[str]) -> dict:
    """accuracy, balanced accuracy (mean recall over classes present), macro-F1, per-class figures."""
    cm = np.asarray(cm, dtype=np.int64)
    tp = np.diag(cm).astype(np.float64)
    support = cm.sum(axis=1).astype(np.float64)
    predicted = cm.sum(axis=0).astype(np.float64)
    precision = _div(tp, predicted)
    recall = _div(tp, support)
    f1 = _div(2 * precision * recall, precision + recall)
    present = support > 0
    total = int(cm.sum())
    return {
        "samples": total,
        "accuracy": float(tp.sum() / total) if total else 0.0,
        "balanced_accuracy": float(recall[present].mean()) if present.any() else 0.0,
        "macro_f1": float(f1[present].mean()) if present.any() else 0.0,
        "per_class": {
            c: {"precision": float(precision[i]), "recall": float(recall[i]), "f1": float(f1[i]),
                "support": int(support[i])}
            for i, c in enumerate(classes)
        },
        "confusion_matrix": cm.tolist(),
    }


def majority_baseline(train_counts: Sequence[int], eval_cm: np.ndarray, classes: Sequence[str]) -> dict:
    """What always answering the training set's most frequent class scores on the evaluated set."""
    cls = int(np.argmax(train_counts))
    support = np.asarray(eval_cm).sum(axis=1)
    cm = np.zeros_like(np.asarray(eval_cm))
    cm[:, cls] = support
    out = summarise(cm, classes)
    out["class"] = classes[cls]
    return out
