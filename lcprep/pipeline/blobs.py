"""Unit blobs: the encoded samples of one work unit, back to back in one file, and their index.

A unit (lcprep.pipeline.units) appends samples with :class:`BlobWriter`; its commit marker lists
the :class:`Entry` of each; the packer (lcprep.pipeline.pack) reads them back with
:class:`BlobReader`, locally or with ranged reads at a URL.
"""

from __future__ import annotations

import hashlib
from collections import OrderedDict
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, BinaryIO

from lcprep.io.store import open_store


@dataclass(frozen=True)
class Entry:
    """One encoded sample inside a unit blob."""

    dataset: str  # "roi-x3/tte-20"
    key: str
    split: str
    label: int
    blob: str  # blob file name, relative to the units folder
    members: tuple[tuple[str, int, int], ...]  # (member name, offset, length), sorted by name

    @property
    def nbytes(self) -> int:
        return sum(n for _, _, n in self.members)

    def to_dict(self) -> dict[str, Any]:
        return {
            "dataset": self.dataset,
            "key": self.key,
            "split": self.split,
            "label": self.label,
            "blob": self.blob,
            "members": [list(m) for m in self.members],
        }

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> Entry:
        return cls(
            str(d["dataset"]),
            str(d["key"]),
            str(d["split"]),
            int(d["label"]),
            str(d["blob"]),
            tuple((str(m[0]), int(m[1]), int(m[2])) for m in d["members"]),
        )


class BlobWriter:
    """Appends samples (member dicts from ``lcprep.format.sample.encode_sample``) to an open binary file."""

    def __init__(self, f: BinaryIO, blob: str):
        self.f = f
        self.blob = blob
        self.offset = 0
        # Hashed as written: the unit's commit marker records it, and a resume keeps the blob only
        # if it still hashes to it (so the blob itself need not be fsynced).
        self.sha256 = hashlib.sha256()

    def add(self, dataset: str, split: str, label: int, sample: Mapping[str, Any]) -> Entry:
        key = str(sample["__key__"])
        members = []
        for name in sorted(n for n in sample if n != "__key__"):
            data = sample[name]
            data = data.encode() if isinstance(data, str) else bytes(data)
            self.f.write(data)
            self.sha256.update(data)
            members.append((name, self.offset, len(data)))
            self.offset += len(data)
        return Entry(dataset, key, split, int(label), self.blob, tuple(members))


class BlobReader:
    """Reads samples back from the blobs of a units folder, keeping up to ``max_open`` files open
    (samples are read in shuffled order, from every unit; a build may have thousands of units).

    A units folder at a URL (``s3://.../.work/units``) is read with one ranged request per sample:
    a sample's members lie back to back in its blob."""

    def __init__(self, folder: str | Path, max_open: int = 128):
        store = open_store(folder)
        self.store = store if store.remote else None
        self.folder = Path(folder) if self.store is None else folder
        self.max_open = max(1, max_open)
        self._open: OrderedDict[str, BinaryIO] = OrderedDict()

    def members(self, entry: Entry) -> list[tuple[str, bytes]]:
        if self.store is not None:
            return self._remote_members(entry)
        f = self._open.get(entry.blob)
        if f is None:
            if len(self._open) >= self.max_open:
                self._open.popitem(last=False)[1].close()
            f = self._open[entry.blob] = open(self.folder / entry.blob, "rb")  # noqa: SIM115 (closed in close())
        else:
            self._open.move_to_end(entry.blob)
        out = []
        for name, offset, length in entry.members:
            f.seek(offset)
            data = f.read(length)
            if len(data) != length:
                raise OSError(f"{self.folder / entry.blob}: truncated at sample {entry.key}")
            out.append((name, data))
        return out

    def _remote_members(self, entry: Entry) -> list[tuple[str, bytes]]:
        if not entry.members:
            return []
        start = min(o for _, o, _ in entry.members)
        end = max(o + n for _, o, n in entry.members)
        data = self.store.read_range(entry.blob, start, end)
        if len(data) != end - start:
            raise OSError(f"{self.store.location}/{entry.blob}: truncated at sample {entry.key}")
        return [(name, data[o - start : o - start + n]) for name, o, n in entry.members]

    def close(self) -> None:
        for f in self._open.values():
            f.close()
        self._open.clear()
