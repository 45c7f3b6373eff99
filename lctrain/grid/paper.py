"""The paper's own accuracies (%), to print beside a grid's cells; never computed by lctrain.

Source: D. Fernández-Llorca, M. Biparva, R. Izquierdo-Gonzalo, J. K. Tsotsos, "Two-Stream
Networks for Lane-Change Prediction of Surrounding Vehicles" (paper text in
../shared/paper/000_d34a7c0b21fbd6a8.txt), Table I
(classification accuracy, TTE 0, validation set) and Table II (prediction accuracy, observation
horizon 20), PREVENTION dataset. "Disjoint" is lctrain's ``disjoint``, "ST" its ``multiplier``.
Only accuracy is published; there are no per-seed figures.
"""

from __future__ import annotations

CITATION = ("Fernández-Llorca, Biparva, Izquierdo-Gonzalo, Tsotsos, \"Two-Stream Networks for Lane-Change "
            "Prediction of Surrounding Vehicles\"")

ROIS = (1, 2, 3, 4)

# (model, observation horizon) -> accuracy % at ROI x1..x4, TTE 0
TABLE1: dict[tuple[str, int], tuple[float, ...]] = {
    ("disjoint", 20): (83.22, 86.18, 86.26, 87.43),
    ("disjoint", 30): (83.55, 86.69, 86.84, 86.68),
    ("disjoint", 40): (84.97, 87.69, 89.46, 88.79),
    ("multiplier", 20): (83.39, 85.03, 86.51, 86.16),
    ("multiplier", 30): (84.38, 84.70, 85.36, 84.73),
    ("multiplier", 40): (86.02, 87.83, 90.30, 89.64),
}

# (model, TTE) -> accuracy % at ROI x1..x4, observation horizon 20
TABLE2: dict[tuple[str, int], tuple[float, ...]] = {
    ("disjoint", 10): (84.05, 84.54, 85.20, 85.36),
    ("disjoint", 20): (85.20, 88.82, 91.02, 90.92),
    ("multiplier", 10): (84.70, 85.69, 85.20, 86.51),
    ("multiplier", 20): (86.84, 90.30, 91.45, 91.94),
}
TABLE2_HORIZON = 20


def table1(model: str, horizon: int, roi: int) -> float | None:
    row = TABLE1.get((model, horizon))
    return row[ROIS.index(roi)] if row and roi in ROIS else None


def table2(model: str, tte: int, horizon: int, roi: int) -> float | None:
    row = TABLE2.get((model, tte)) if horizon == TABLE2_HORIZON else None
    return row[ROIS.index(roi)] if row and roi in ROIS else None
