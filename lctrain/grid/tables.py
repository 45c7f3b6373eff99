"""The grid's outputs: grid.csv, table1.md, table2.md (and heatmap PNGs), from the runs on disk.

Every number comes from a cell's report.json (and its metrics.jsonl for training loss), so a
table is a view of the run folders: the same folders give the same bytes, whichever engine ran
them. Cells are means over seeds, with the sample standard deviation when there are several.
"""

from __future__ import annotations

import csv
import io
import json
import logging
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

from lcprep.io import atomic_write_bytes

from . import paper
from .plan import Cell, GridPlan

_log = logging.getLogger(__name__)

CSV_COLUMNS = ("model", "roi", "tte", "horizon", "seed", "accuracy", "balanced_accuracy", "macro_f1", "epochs", "run")
METRICS = (("accuracy", "Accuracy"), ("macro_f1", "Macro-F1"), ("balanced_accuracy", "Balanced accuracy"))
MODEL_NAMES = {"disjoint": "Disjoint", "multiplier": "ST", "trajectory": "Trajectory (kinematic)",
               "spatial": "Spatial stream", "temporal": "Temporal stream", "framepool": "Frame-pooled CNN (clip)",
               "r2plus1d": "R(2+1)D-18 (clip)", "fused": "Fused (clip + trajectory)"}


@dataclass(frozen=True)
class CellResult:
    cell: Cell
    accuracy: float
    balanced_accuracy: float
    macro_f1: float
    epochs: int  # epochs trained
    best_epoch: int  # the epoch of the checkpoint the report evaluates
    majority: dict  # the report's majority-class baseline
    loss_first: float | None  # training loss of the first and last epoch
    loss_last: float | None
    samples: int


def collect(cells: Sequence[Cell], runs: Path) -> list[CellResult]:
    """Results of the cells whose report.json exists (finished cells), in plan order."""
    out = []
    for c in cells:
        folder = runs / c.run
        rep_path = folder / "report.json"
        if not rep_path.is_file():
            continue
        rep = json.loads(rep_path.read_text())
        m = rep["metrics"]
        losses = []
        hist = folder / "metrics.jsonl"
        if hist.is_file():
            losses = [json.loads(line)["train"]["loss"] for line in hist.read_text().splitlines() if line.strip()]
        out.append(CellResult(
            c, float(m["accuracy"]), float(m["balanced_accuracy"]), float(m["macro_f1"]),
            int(rep["config"]["epochs"]), int(rep["epoch"]), rep["majority_baseline"],
            losses[0] if losses else None, losses[-1] if losses else None, int(m["samples"]),
        ))
    return out


def csv_bytes(results: Sequence[CellResult]) -> bytes:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(CSV_COLUMNS)
    for r in results:
        c = r.cell
        w.writerow([c.model, f"x{c.roi}", c.tte, c.horizon, c.seed, f"{r.accuracy:.6f}", f"{r.balanced_accuracy:.6f}",
                    f"{r.macro_f1:.6f}", r.epochs, c.run])
    return buf.getvalue().encode()


def pct(v: float) -> str:
    return f"{100 * v:.2f}"


def mean_std(values: Sequence[float]) -> tuple[float, float | None]:
    n = len(values)
    mean = sum(values) / n
    if n < 2:
        return mean, None
    return mean, math.sqrt(sum((v - mean) ** 2 for v in values) / (n - 1))


def fmt_cell(values: Sequence[float]) -> str:
    mean, std = mean_std(values)
    return pct(mean) if std is None else f"{pct(mean)} ± {pct(std)}"


def _groups(
    results: Sequence[CellResult], row_key: Callable[[Cell], int]
) -> dict[tuple[str, int, int], list[CellResult]]:
    g: dict[tuple[str, int, int], list[CellResult]] = {}
    for r in results:
        g.setdefault((r.cell.model, row_key(r.cell), r.cell.roi), []).append(r)
    return g


def table_md(title: str, intro: str, cells: Sequence[Cell], results: Sequence[CellResult], row_name: str,
             row_key: Callable[[Cell], int], paper_value: Callable[[str, int, int], float | None]) -> str:
    """One table per metric: rows model x row_key (horizon or TTE), columns ROI scales; the
    majority baseline per row_key; the paper's accuracy beside each accuracy cell; then the
    training loss (first -> last epoch) of each cell."""
    models = list(dict.fromkeys(c.model for c in cells))
    rows = sorted({row_key(c) for c in cells})
    rois = sorted({c.roi for c in cells})
    groups = _groups(results, row_key)
    seeds = sorted({c.seed for c in cells})
    lines = [f"# {title}", "", intro, "",
             f"Cells: mean over {len(seeds)} seed(s) ({', '.join(map(str, seeds))})"
             + (", ± the sample standard deviation" if len(seeds) > 1 else "")
             + f"; {len(results)} of {len(cells)} run(s) finished (a missing one shows as -).",
             "**[paper: X]** is the accuracy published in the paper for that cell (" + paper.CITATION
             + "), printed for comparison only: it was not computed here, on this data.", ""]
    header = f"| Method | {row_name} | " + " | ".join(f"x{k}" for k in rois) + " |"
    sep = "|---|---|" + "---|" * len(rois)
    for key, label in METRICS:
        lines += [f"## {label} (%)", "", header, sep]
        for model in models:
            for rk in rows:
                vals = []
                for roi in rois:
                    got = groups.get((model, rk, roi))
                    text = fmt_cell([getattr(r, key) for r in got]) if got else "-"
                    p = paper_value(model, rk, roi) if key == "accuracy" else None
                    vals.append(text + (f" **[paper: {p:.2f}]**" if p is not None else ""))
                lines.append(f"| {MODEL_NAMES.get(model, model)} | {rk} | " + " | ".join(vals) + " |")
        for rk in rows:
            vals, cls = [], set()
            for roi in rois:
                got = next((r for r in results if row_key(r.cell) == rk and r.cell.roi == roi), None)
                vals.append(pct(got.majority[key]) if got else "-")
                if got:
                    cls.add(got.majority["class"])
            lines.append(f"| majority ({'/'.join(sorted(cls)) or '-'}) | {rk} | " + " | ".join(vals) + " |")
        lines.append("")
    lines += ["## Training loss (first → last epoch)", "", header, sep]
    for model in models:
        for rk in rows:
            vals = []
            for roi in rois:
                got = groups.get((model, rk, roi))
                if not got or any(r.loss_first is None for r in got):
                    vals.append("-")
                    continue
                first = sum(r.loss_first for r in got) / len(got)
                last = sum(r.loss_last for r in got) / len(got)
                vals.append(f"{first:.3f} → {last:.3f} ({got[0].epochs} ep.)")
            lines.append(f"| {MODEL_NAMES.get(model, model)} | {rk} | " + " | ".join(vals) + " |")
    lines.append("")
    return "\n".join(lines)


def write_all(plan_: GridPlan, runs: Path, log: Callable[[str], None] = _log.info) -> list[Path]:
    """grid.csv, table1.md, table2.md and (with matplotlib) table1.png, table2.png under runs."""
    res1 = collect(plan_.table1, runs)
    res2 = collect(plan_.table2, runs)
    written = [atomic_write_bytes(runs / "grid.csv", csv_bytes(res1 + res2))]
    specs = [
        ("table1", plan_.table1, res1, "Table I: lane-change classification (TTE 0), validation split",
         "Obs. horizon", lambda c: c.horizon, paper.table1),
        ("table2", plan_.table2, res2,
         f"Table II: lane-change prediction (observation horizon {plan_.table2_horizon}), validation split",
         "TTE", lambda c: c.tte, lambda m, t, roi: paper.table2(m, t, plan_.table2_horizon, roi)),
    ]
    for stem, cells, res, title, row_name, row_key, paper_value in specs:
        if not cells:
            continue
        intro = ("Built by `lctrain grid` from the run folders beside this file; every number is its run's "
                 "report.json (best checkpoint on the validation split).")
        md = table_md(title, intro, cells, res, row_name, row_key, paper_value)
        written.append(atomic_write_bytes(runs / f"{stem}.md", md.encode()))
        from .heatmap import heatmap_png

        try:
            png = heatmap_png(title, cells, res, row_name, row_key,
                              "frames" if stem == "table1" else "frames before fe")
        except ImportError:
            log("grid: heatmaps skipped (matplotlib is not installed; it comes with the [train] extra)")
            continue
        written.append(atomic_write_bytes(runs / f"{stem}.png", png))
    return written
