"""Reading a dataset's manifest.json: the shard list, per-split counts and the manifest hash.

The manifest is the only lcprep output lctrain reads besides the shards themselves. A dataset is a
folder or any URL prefix WebDataset can open (``http://``, ``pipe:``, ``gs://`` ...): shard URLs
are ``ROOT/<file>`` for each shard the manifest lists.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from typing import Any

from lcprep.errors import MissingInputError
from lcprep.format import MAX_JSON_BYTES, Manifest, parse_manifest, read_bytes

_REQUIRED = ("format", "format_version", "dataset", "horizon", "size", "classes", "splits", "shards")


@dataclass(frozen=True)
class ShardInfo:
    """A shard of lcprep's manifest (its ``ShardEntry``) and where lctrain reads it."""

    file: str
    split: str
    samples: int
    url: str
    sha256: str = ""  # the manifest's digest of the shard (keys the decoded cache)


@dataclass(frozen=True)
class DatasetInfo:
    """A dataset as lctrain reads it: lcprep's typed ``Manifest`` and where each of its shards is read.

    Its fields are the manifest's (``name``, ``horizon``, ``size``, ``classes``, ...); ``sha256`` is
    the hash of the manifest bytes, ``doc`` the parsed manifest itself: checkpoints record it so
    that `lctrain predict` makes its inputs exactly as this dataset was made (ROI scale, size,
    flow, codecs), without the dataset at hand.
    """

    root: str
    manifest: Manifest = field(repr=False)
    shards: tuple[ShardInfo, ...]

    @property
    def name(self) -> str:
        return self.manifest.dataset

    @property
    def horizon(self) -> int:
        return self.manifest.horizon

    @property
    def size(self) -> int:
        return self.manifest.size

    @property
    def tte(self) -> int:
        return self.manifest.tte

    @property
    def roi_scale(self) -> int:
        return self.manifest.roi_scale

    @property
    def classes(self) -> tuple[str, ...]:
        return self.manifest.classes

    @property
    def class_counts(self) -> dict[str, dict[str, int]]:
        """split -> class name -> count."""
        return {split: dict(entry.classes) for split, entry in self.manifest.split_entries.items()}

    @property
    def flow_bound(self) -> float:
        return self.manifest.flow_bound

    @property
    def sha256(self) -> str:
        return self.manifest.sha256

    @property
    def doc(self) -> dict[str, Any]:
        return self.manifest.raw

    def split_shards(self, split: str) -> list[ShardInfo]:
        return [s for s in self.shards if s.split == split]

    def split_samples(self, split: str) -> int:
        return sum(s.samples for s in self.split_shards(split))

    def has_split(self, split: str) -> bool:
        return self.split_samples(split) > 0

    def counts(self, split: str) -> list[int]:
        by_name = self.class_counts.get(split, {})
        return [int(by_name.get(c, 0)) for c in self.classes]


def _join(root: str, name: str) -> str:
    if "://" in root or root.startswith("pipe:"):
        return root.rstrip("/") + "/" + name
    return os.path.join(root, name)


def _read(url: str) -> bytes:
    if "://" not in url and not url.startswith("pipe:") and not os.path.exists(url):
        raise MissingInputError(f"{url}: no such file (a dataset folder holds manifest.json)")
    return read_bytes(url, MAX_JSON_BYTES)  # lcprep's bounded read: a hostile manifest cannot fill memory


_OPEN: list = []  # remote datasets in use: their temporary caches live as long as the process


def load_verified(root: str | os.PathLike, cache: str | os.PathLike | None = None) -> DatasetInfo:
    """Like :func:`load_manifest`, for a folder or an ``s3://``, ``https://``, ... URL, with every
    shard checked against the manifest's size and sha256 before training reads it.

    Remote shards are fetched into ``cache`` (a temporary folder when None) by lcprep.format.dataset; a
    mismatch is an IntegrityError naming the shard. The shard URLs of the result are the verified
    local files; ``root`` stays what the user gave.
    """
    from dataclasses import replace

    from lcprep.format import is_url, open_dataset

    root = str(root)
    if root.endswith("manifest.json"):
        root = root[: -len("manifest.json")].rstrip("/") or "."
    if not is_url(root):
        load_manifest(root)  # a local folder: the same errors as before for what is not a dataset
    ds = open_dataset(root, cache=cache)
    _OPEN.append(ds)
    folder = ds.materialise(shards_only=True)
    return replace(load_manifest(folder), root=root)


def load_manifest(root: str | os.PathLike) -> DatasetInfo:
    """Parse ROOT/manifest.json strictly; errors name the file, line, text and what was expected."""
    root = str(root)
    if root.endswith("manifest.json"):
        root = root[: -len("manifest.json")].rstrip("/") or "."
    url = _join(root, "manifest.json")
    blob = _read(url)
    # Every field is used below (sizes decide what is allocated, names what is opened): the
    # whole manifest follows its schema first (schema=True), or this is one line naming the first violation.
    parsed = parse_manifest(blob, url, require=_REQUIRED, schema=True)  # lcprep's one manifest parser
    shards = [ShardInfo(s.file, s.split, s.samples, _join(root, s.file), s.sha256) for s in parsed.shards]
    return DatasetInfo(root, parsed, tuple(shards))
