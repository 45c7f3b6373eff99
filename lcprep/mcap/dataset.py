"""Find a built dataset, pick samples from it, and read them raw from their shards.

Selection works from ``samples.jsonl`` (every planned window, sorted by key, with its shard), so a
few keys cost reading only their shards, never a scan of the dataset. Decoding is left to
``lcprep.format.sample.decode_sample``, the only function that knows the member encoding.
"""

from __future__ import annotations

import json
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from lcprep.errors import ConfigError, FormatError, IntegrityError, MissingInputError
from lcprep.format.manifest import Manifest
from lcprep.format.names import BUILD_JSON, MANIFEST, SAMPLES_INDEX, SHARD_RE
from lcprep.format.store import find_datasets, load_manifest, read_samples_index
from lcprep.format.tar import iter_tar_samples, member_cap
from lcprep.io.urls import file_digest
from lcprep.prevention.model import CLASS_NAMES


@dataclass(frozen=True)
class Dataset:
    root: Path  # the dataset folder (holds manifest.json)
    manifest: Manifest

    @property
    def name(self) -> str:
        return self.manifest.dataset or self.root.name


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
        return Dataset(p, load_manifest(p, schema=True))
    done = [n for n in names if (p / n / MANIFEST).is_file()]
    if len(done) == 1:
        return Dataset(p / done[0], load_manifest(p / done[0], schema=True))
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


def shard_path(ds: Dataset, shard: str) -> Path:
    """The local file of a shard that samples.jsonl names, only if the manifest lists it and the
    file inside the dataset folder has the size and sha256 the manifest records: samples.jsonl
    is as untrusted as the shards, so a name in it ("/etc/passwd", "../x.tar") is never opened."""
    listed = {sh.file: sh for sh in ds.manifest.shards}
    entry = listed.get(shard)
    if entry is None or SHARD_RE.match(str(shard)) is None:
        raise IntegrityError(f"{ds.root / SAMPLES_INDEX}: names shard {str(shard)[:80]!r}, which the manifest "
                             "does not list; not opened")
    path = ds.root / shard
    if not path.is_file():
        raise MissingInputError(f"{path}: shard listed in samples.jsonl is missing")
    if path.resolve().parent != ds.root.resolve():
        raise IntegrityError(f"{path}: resolves outside the dataset folder (a link?); not opened")
    size, digest = file_digest(path)
    if size != entry.bytes or digest != entry.sha256:
        raise IntegrityError(f"{path}: size or sha256 differs from the manifest's; not read (run lcprep verify)")
    return path


def iter_raw(ds: Dataset, entries: Sequence[Entry]) -> Iterator[tuple[Entry, dict[str, Any]]]:
    """(entry, raw sample: ``__key__``, ``__url__`` + member type -> bytes), shard by shard.

    Shards come in the order their first entry appears, samples of a shard in entry order; each
    shard is checked against the manifest (:func:`shard_path`) and then read once, front to back,
    by the safe tar reader (no links, no sparse or oversize members), so memory holds one shard's
    wanted samples at most.
    """
    by_shard: dict[str, list[Entry]] = {}
    for e in entries:
        by_shard.setdefault(e.shard, []).append(e)
    cap = member_cap(ds.manifest.horizon, ds.manifest.size)
    for shard, group in by_shard.items():
        path = shard_path(ds, shard)
        wanted = {e.key for e in group}
        found: dict[str, dict[str, Any]] = {}
        for raw in iter_tar_samples(path, max_member_bytes=cap, name=str(path)):
            if raw["__key__"] in wanted:
                found[raw["__key__"]] = raw
        for e in group:
            if e.key not in found:
                raise MissingInputError(f"{path}: sample {e.key} listed in samples.jsonl is not in the shard")
            yield e, found.pop(e.key)


def decode_entry(ds: Dataset, raw: dict[str, Any]):
    """``decode_sample`` with the manifest's frame count and size (headers checked before decoding)."""
    from lcprep.format.sample import decode_sample

    return decode_sample(raw, size=ds.manifest.size, n_frames=ds.manifest.horizon)
