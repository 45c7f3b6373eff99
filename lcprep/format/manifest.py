"""A dataset's manifest.json as a type: :class:`Manifest`, parsed once by :func:`parse_manifest`
(the one parser) and checked safe to act on, with the :class:`ShardEntry` and :class:`FileEntry`
it lists. :mod:`lcprep.format.records` builds the dict that is written;
:mod:`lcprep.format.store` reads and writes the file.
"""

from __future__ import annotations

import hashlib
import re
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from lcprep.errors import FormatError
from lcprep.format.names import DATASET_FORMAT, FORMAT_VERSION, MANIFEST, SAFE_COMPONENT, safe_name
from lcprep.format.records import file_fingerprint
from lcprep.io.jsonio import parse_json

_HEX64 = re.compile(r"^[0-9a-f]{64}$")


@dataclass(frozen=True)
class ShardEntry:
    """One finished shard as the manifest lists it."""

    file: str  # e.g. "train-000003.tar", relative to the dataset folder
    split: str  # "train" or "val"
    samples: int
    bytes: int
    sha256: str

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> ShardEntry:
        return cls(
            file=str(d["file"]),
            split=str(d["split"]),
            samples=int(d["samples"]),
            bytes=int(d["bytes"]),
            sha256=str(d["sha256"]),
        )

    @classmethod
    def of_file(cls, path: str | Path, split: str, samples: int) -> ShardEntry:
        """Fingerprint a finished shard on disk."""
        fp = file_fingerprint(path)
        return cls(Path(path).name, split, int(samples), fp["bytes"], fp["sha256"])


def _count(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and value >= 0


def _file_entry(entry: Any, where: str, what: str) -> FileEntry:
    if not isinstance(entry, dict):
        raise FormatError(where, None, repr(entry)[:80], f"{what}: an object with file, bytes, sha256")
    safe_name(entry.get("file"), where)
    n = entry.get("bytes")
    if not _count(n):
        raise FormatError(where, None, repr(n), f"{what} {entry.get('file')}: bytes as a non-negative integer")
    digest = entry.get("sha256")
    if not isinstance(digest, str) or not _HEX64.match(digest):
        raise FormatError(where, None, repr(digest), f"{what} {entry.get('file')}: sha256 as 64 lower-case hex digits")
    return FileEntry(entry["file"], n, digest)


@dataclass(frozen=True)
class FileEntry:
    """A file a manifest vouches for: name in the dataset folder, size and sha256."""

    file: str
    bytes: int
    sha256: str


@dataclass(frozen=True)
class SplitEntry:
    """One split as the manifest's ``splits`` block counts it."""

    samples: int
    shards: int
    classes: dict[str, int]  # class name -> written samples
    pattern: str | None = None  # train-{000000..000007}.tar; absent for a split without shards


@dataclass(frozen=True)
class Manifest:
    """A dataset's manifest.json, parsed once (:func:`parse_manifest`) and checked safe to act on:
    every file it lists is a plain name in the dataset folder with a size and a sha256.

    Its fields are read through typed properties (``horizon``, ``size``, ``split_entries``, ...);
    one that is missing or of another type is a FormatError naming the manifest, so a reader
    needs no schema check to get a clear line (readers that use every field parse with
    ``schema=True``). ``raw`` is the whole JSON object (verify checks it against the schema,
    lctrain's checkpoints record it); ``data`` its exact bytes (lctrain records their sha256).
    """

    raw: dict[str, Any]
    data: bytes
    where: str
    shards: tuple[ShardEntry, ...]

    @property
    def sha256(self) -> str:
        return hashlib.sha256(self.data).hexdigest()

    def _field(self, key: str, kind: type | tuple[type, ...], what: str, block: Mapping[str, Any] | None = None) -> Any:
        """``key`` of the manifest (or of one of its blocks), of type ``kind`` (never a bool)."""
        value = (self.raw if block is None else block).get(key)
        if isinstance(value, bool) or not isinstance(value, kind):
            raise FormatError(self.where, None, repr(value)[:80], f'"{key}" as {what}')
        return value

    def _count_of(self, key: str, block: Mapping[str, Any] | None = None) -> int:
        value = self._field(key, int, "a non-negative integer", block)
        if value < 0:
            raise FormatError(self.where, None, repr(value), f'"{key}" as a non-negative integer')
        return value

    @property
    def dataset(self) -> str:
        return str(self.raw.get("dataset", ""))

    @property
    def roi_scale(self) -> int:
        return self._count_of("roi_scale")

    @property
    def tte(self) -> int:
        return self._count_of("tte")

    @property
    def horizon(self) -> int:
        """Frames per stored window."""
        return self._count_of("horizon")

    @property
    def size(self) -> int:
        """Side of the square crops, in pixels."""
        return self._count_of("size")

    @property
    def classes(self) -> tuple[str, ...]:
        names = self._field("classes", list, "a list of class names")
        if not all(isinstance(c, str) for c in names):
            raise FormatError(self.where, None, repr(names)[:80], '"classes" as a list of names')
        return tuple(names)

    @property
    def total_samples(self) -> int:
        return self._count_of("total_samples")

    @property
    def skipped(self) -> dict[str, int]:
        """Skip reason -> planned windows skipped for it."""
        block = self._field("skipped", dict, "an object of counts")
        return {str(reason): self._count_of(reason, block) for reason in block}

    @property
    def split_entries(self) -> dict[str, SplitEntry]:
        """The ``splits`` block: split name -> its counts, in the manifest's order."""
        splits = self._field("splits", dict, "an object per split")
        out = {}
        for name in splits:
            entry = self._field(name, dict, "an object with samples, shards and classes", splits)
            classes = self._field("classes", dict, "an object of counts", entry)
            pattern = entry.get("pattern")
            out[str(name)] = SplitEntry(
                self._count_of("samples", entry),
                self._count_of("shards", entry),
                {str(c): self._count_of(c, classes) for c in classes},
                pattern if isinstance(pattern, str) else None,
            )
        return out

    @property
    def flow_bound(self) -> float:
        """The flow quantisation bound, in pixels."""
        flow = self._field("flow", dict, "an object")
        return float(self._field("bound", (int, float), "a number", flow))

    @property
    def config_fingerprint(self) -> str:
        return self._field("config_fingerprint", str, "a string")

    @property
    def versions(self) -> dict[str, Any]:
        """Versions that shaped the bytes (lcprep, numpy, opencv, ...)."""
        return self._field("versions", dict, "an object")

    @property
    def inputs(self) -> list[Any]:
        """The input drives' records (files by size and sha256)."""
        return self._field("inputs", list, "a list")

    def shards_of(self, split: str | None = None) -> list[ShardEntry]:
        return [s for s in self.shards if split is None or s.split == split]

    @property
    def splits(self) -> list[str]:
        return sorted({s.split for s in self.shards})

    def samples_index(self) -> FileEntry | None:
        """The samples.jsonl entry, its size and digest checked now (the name was checked at parse)."""
        index = self.raw.get("samples_index")
        return None if index is None else _file_entry(index, self.where, "samples_index")

    def listed_files(self) -> list[FileEntry]:
        """Every file the manifest vouches for: shards, then the samples index."""
        files = [FileEntry(s.file, s.bytes, s.sha256) for s in self.shards]
        index = self.samples_index()
        return files + ([index] if index is not None else [])


def parse_manifest(
    data: bytes, where: str = MANIFEST, require: Sequence[str] = (), *, schema: bool = False
) -> Manifest:
    """The one manifest parser: JSON, the keys a reader ``require``s, format and version, and every
    listed file safe to fetch and verify. ``schema=True`` (readers that use every field: sizes
    decide what is allocated, names what is opened) also checks the whole manifest against
    schemas/manifest.schema.json, one line naming the first violation; ``lcprep verify`` reports
    every violation as a finding instead."""
    manifest = parse_json(data, where)
    if not isinstance(manifest, dict):
        raise FormatError(where, None, repr(manifest)[:80], "a JSON object (an lcprep dataset manifest)")
    missing = [k for k in require if k not in manifest]
    if missing:
        raise FormatError(where, None, ", ".join(sorted(manifest)), f"an lcprep manifest with keys {missing}")
    if manifest.get("format") != DATASET_FORMAT:
        raise FormatError(where, None, repr(manifest.get("format")), f"format '{DATASET_FORMAT}'")
    if manifest.get("format_version") != FORMAT_VERSION:
        raise FormatError(where, None, repr(manifest.get("format_version")), f"format_version {FORMAT_VERSION}")
    if schema:
        from lcprep.format.schemas_io import MANIFEST_SCHEMA, require_valid

        require_valid(manifest, MANIFEST_SCHEMA, where, "a dataset manifest")
    # Absent: a manifest that lists no shards (the MCAP export reads a dataset by its samples.jsonl);
    # readers that need the list say so with ``require``.
    listed = manifest.get("shards", [])
    if not isinstance(listed, list):
        raise FormatError(where, None, repr(listed)[:80], "a list of shards")
    seen: set[str] = set()
    shards = []
    for entry in listed:
        f = _file_entry(entry, where, "shard")
        if not isinstance(entry.get("split"), str) or not SAFE_COMPONENT.match(entry["split"]):
            raise FormatError(where, None, repr(entry.get("split")), f"shard {f.file}: a split name")
        samples = entry.get("samples")
        if not _count(samples):
            raise FormatError(where, None, repr(samples), f"shard {f.file}: samples as a non-negative integer")
        if f.file in seen or f.file == MANIFEST:
            raise FormatError(where, None, f.file, "each shard listed once")
        seen.add(f.file)
        shards.append(ShardEntry(f.file, entry["split"], samples, f.bytes, f.sha256))
    index = manifest.get("samples_index")
    if index is not None:
        # Its name is checked now; its size and digest when the index itself is used
        # (Manifest.listed_files), so a reader that needs only the shards is not held up by it.
        if not isinstance(index, dict):
            raise FormatError(where, None, repr(index)[:80], "samples_index: an object with file, bytes, sha256")
        safe_name(index.get("file"), where)
        if index["file"] in seen or index["file"] == MANIFEST:
            raise FormatError(where, None, index["file"], "a samples index that is not also a shard")
    return Manifest(manifest, bytes(data), where, tuple(shards))
