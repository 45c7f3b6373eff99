"""The class / split / scale / TTE table of built datasets (and of a plan, for ``--dry-run``)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from lcprep.errors import MissingInputError
from lcprep.format.manifest import Manifest
from lcprep.format.names import SPLITS
from lcprep.format.store import find_datasets, load_manifest
from lcprep.io.urls import join
from lcprep.prevention.model import CLASS_NAMES


def dataset_record(manifest: Manifest) -> dict[str, Any]:
    """The part of a manifest the table shows: counts per split and class, skips per reason."""
    return {
        "dataset": manifest.dataset,
        "roi_scale": manifest.roi_scale,
        "tte": manifest.tte,
        "splits": {
            s: {"samples": e.samples, "shards": e.shards, "classes": dict(e.classes)}
            | ({"pattern": e.pattern} if e.pattern else {})
            for s, e in manifest.split_entries.items()
        },
        "skipped": manifest.skipped,
        "total_samples": manifest.total_samples,
    }


def collect(root: str | Path) -> list[dict[str, Any]]:
    """Records of every dataset under a build root (or of one dataset folder), sorted by scale, TTE."""
    names = find_datasets(root)
    if not names:
        raise MissingInputError(f"{root}: no dataset found (no manifest.json, no build.json)")
    records = [dataset_record(load_manifest(join(root, n) if n != "." else root, schema=True)) for n in names]
    return sorted(records, key=lambda r: (r["roi_scale"], r["tte"], r["dataset"]))


def table(records: Sequence[Mapping[str, Any]]) -> tuple[list[str], list[list[str]]]:
    """(header, rows): one row per dataset, a column per split x class, one per skip reason."""
    reasons = sorted({r for rec in records for r in rec["skipped"]})
    header = ["dataset"]
    header += [f"{s} {c}" for s in SPLITS for c in CLASS_NAMES]
    header += ["total"] + [f"skip {r}" for r in reasons]
    rows = []
    for rec in records:
        row = [str(rec["dataset"])]
        for s in SPLITS:
            classes = rec["splits"].get(s, {}).get("classes", {})
            row += [str(classes.get(c, 0)) for c in CLASS_NAMES]
        row.append(str(rec["total_samples"]))
        row += [str(rec["skipped"].get(r, 0)) for r in reasons]
        rows.append(row)
    return header, rows


def render(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    """Plain aligned text: first column left-aligned, numbers right-aligned."""
    widths = [max(len(x) for x in col) for col in zip(header, *rows, strict=True)]

    def line(cells: Sequence[str]) -> str:
        parts = [cells[0].ljust(widths[0])] + [c.rjust(w) for c, w in zip(cells[1:], widths[1:], strict=True)]
        return "  ".join(parts).rstrip()

    return "\n".join([line(header), *(line(r) for r in rows)])


def format_table(records: Sequence[Mapping[str, Any]]) -> str:
    return render(*table(records)) + patterns_text(records)


def patterns_text(records: Sequence[Mapping[str, Any]]) -> str:
    """The shards of each split as the brace pattern WebDataset users paste, one line per dataset."""
    lines = []
    for rec in records:
        parts = [f"{s}: {rec['splits'][s]['pattern']}" for s in SPLITS if rec["splits"].get(s, {}).get("pattern")]
        if parts:
            lines.append(f"  {rec['dataset']}/  " + "  ".join(parts))
    return ("\nshards (brace patterns, relative to each dataset folder):\n" + "\n".join(lines)) if lines else ""
