"""Find a built dataset, pick samples from it, and read them raw from their shards.

Selection works from ``samples.jsonl`` (every planned window, sorted by key, with its shard), so a
few keys cost reading only their shards, never a scan of the dataset. Decoding is left to
``lcprep.format.sample.decode_sample``, the only function that knows the member encoding.
"""

from __future__ import annotations

import json
import tarfile
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from lcprep.errors import ConfigError, FormatError, MissingInputError
from lcprep.format.manifest import (
    BUILD_JSON,
    MANIFEST,
    SAMPLES_INDEX,
    find_datasets,
    read_manifest,
    read_samples_index,
)
from lcprep.prevention.model import CLASS_NAMES


@dataclass(frozen=True)
class Dataset:
    root: Path  # the dataset folder (holds manifest.json)
    manifest: dict[str, Any]

    @property
    def name(self) -> str:
        return str(self.manifest.get("dataset", self.root.name))


@dataclass(frozen=True)
class Entry:
    """One written sample as samples.jsonl lists it."""

    key: str
    shard: str
    label: int
    split: str


def is_dataset_path(path: str | Path) -> bool:
    p = Path(path)
    return (p / MANIFEST).is_file() or (p / BUILD_JSON).is_file()


def open_dataset(path: str | Path) -> Dataset:
    """A dataset folder, or a build root that holds exactly one finished dataset."""
    p = Path(path)
    if not p.exists():
        raise MissingInputError(f"{p}: no such dataset folder")
    if not is_dataset_path(p):
        raise MissingInputError(f"{p}: not a dataset (no {MANIFEST}) and not a build (no {BUILD_JSON})")
    names = find_datasets(p)
    if names == ["."]:
        return Dataset(p, read_manifest(p))
    done = [n for n in names if (p / n / MANIFEST).is_file()]
    if len(done) == 1:
        return Dataset(p / done[0], read_manifest(p / done[0]))
    if not done:
        raise MissingInputError(f"{p}: build has no finished dataset (no */*/{MANIFEST})")
    raise ConfigError(f"{p} holds {len(done)} datasets; name one: " + ", ".join(str(p / n) for n in done))


def read_index(ds: Dataset) -> tuple[list[Entry], dict[str, dict[str, Any]]]:
    """(written entries sorted by key, skipped key -> its row)."""
    where = ds.root / SAMPLES_INDEX
    written: list[Entry] = []
    skipped: dict[str, dict[str, Any]] = {}
    for n, row in enumerate(read_samples_index(ds.root), 1):
        if row["status"] == "skipped":
            skipped[row["key"]] = row
            continue
        try:
            if row["status"] != "written":
                raise ValueError(row["status"])
            written.append(Entry(row["key"], row["shard"], int(row["label"]), row.get("split", "")))
        except (ValueError, KeyError, TypeError):
            raise FormatError(where, n, json.dumps(row), '"status": "written" with "shard" and '
                              '"label", or "status": "skipped"') from None
    written.sort(key=lambda e: e.key)
    return written, skipped


def class_index(name: str) -> int:
    up = name.strip().upper()
    if up in CLASS_NAMES:
        return CLASS_NAMES.index(up)
    if up.isdigit() and int(up) < len(CLASS_NAMES):
        return int(up)
    raise ConfigError(f"unknown class {name!r}; choose from {', '.join(CLASS_NAMES)}")


def select(
    ds: Dataset,
    keys: Sequence[str] = (),
    limit: int | None = None,
    class_name: str | None = None,
) -> list[Entry]:
    """Entries in key order: the given keys, or the first ``limit`` (of one class if asked)."""
    written, skipped = read_index(ds)
    if keys:
        if limit is not None or class_name is not None:
            raise ConfigError("--keys cannot be combined with --limit or --class")
        by_key = {e.key: e for e in written}
        chosen = []
        for key in dict.fromkeys(keys):
            if key in by_key:
                chosen.append(by_key[key])
            elif key in skipped:
                rec = skipped[key]
                raise ConfigError(f"sample {key} was planned but skipped ({rec.get('reason')}: "
                                  f"{rec.get('detail', '')}) in {ds.root}")
            else:
                near = [e.key for e in written if e.key.split("-")[:2] == key.split("-")[:2]][:3]
                hint = f"; same vehicle: {', '.join(near)}" if near else ""
                raise ConfigError(f"unknown sample key {key!r} in {ds.root} "
                                  f"({len(written)} samples written){hint}")
        return sorted(chosen, key=lambda e: e.key)
    chosen = written
    if class_name is not None:
        want = class_index(class_name)
        chosen = [e for e in chosen if e.label == want]
    if limit is not None:
        if limit < 1:
            raise ConfigError(f"--limit must be >= 1, got {limit}")
        chosen = chosen[:limit]
    if not chosen:
        what = f"of class {class_name.upper()} " if class_name else ""
        raise ConfigError(f"no samples {what}in {ds.root}")
    return chosen


def iter_raw(ds: Dataset, entries: Sequence[Entry]) -> Iterator[tuple[Entry, dict[str, Any]]]:
    """(entry, raw sample: ``__key__`` + member name -> bytes), shard by shard.

    Shards come in the order their first entry appears, samples of a shard in entry order; each
    shard is read once, front to back, so memory holds one shard's wanted samples at most.
    """
    by_shard: dict[str, list[Entry]] = {}
    for e in entries:
        by_shard.setdefault(e.shard, []).append(e)
    for shard, group in by_shard.items():
        path = ds.root / shard
        if not path.is_file():
            raise MissingInputError(f"{path}: shard listed in samples.jsonl is missing")
        wanted = {e.key for e in group}
        found: dict[str, dict[str, Any]] = {}
        try:
            with tarfile.open(path, "r:*") as tar:
                for member in tar:
                    if not member.isfile():
                        continue
                    key, _, ext = member.name.rsplit("/", 1)[-1].partition(".")
                    if key in wanted and ext:
                        fh = tar.extractfile(member)
                        assert fh is not None
                        found.setdefault(key, {"__key__": key})[ext] = fh.read()
        except tarfile.TarError as exc:
            raise FormatError(path, None, str(exc), "a readable tar shard") from exc
        for e in group:
            if e.key not in found:
                raise MissingInputError(f"{path}: sample {e.key} listed in samples.jsonl is not in the shard")
            yield e, found.pop(e.key)
