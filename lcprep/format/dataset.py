"""Datasets at a URL or path: the manifest checked, every shard verified before it is read.

The manifest is fetched first; every shard a reader asks for is copied into a local cache and its
sha256 checked against the manifest before a single sample of it is handed out. A mismatch is an
:class:`~lcprep.errors.IntegrityError` naming the shard, never a silent read. File names from a
manifest must be single plain path components (they cannot leave the cache directory).
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import shutil
import tempfile
import weakref
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from lcprep.errors import FormatError, IntegrityError, MissingInputError
from lcprep.format.tar import DEFAULT_MAX_MEMBER_BYTES, iter_tar_samples
from lcprep.io.urls import (
    MAX_JSON_BYTES,
    fetch,
    file_digest,
    filesystem,
    is_local_fs,
    is_pipe,
    is_url,
    join,
    read_bytes,
)

MANIFEST = "manifest.json"
BUILD_JSON = "build.json"
_SAFE_COMPONENT = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,199}$")
_HEX64 = re.compile(r"^[0-9a-f]{64}$")


def safe_name(name: Any, where: str, what: str = "a plain file name") -> str:
    """A file name from a manifest: one path component, no '..', no separators, no hidden files."""
    if not isinstance(name, str) or not _SAFE_COMPONENT.match(name) or ".." in name:
        raise FormatError(where, None, repr(name), f"{what} (letters, digits, '_', '-', '.', no '/' or '..')")
    return name


def safe_dataset_path(name: Any, where: str) -> str:
    """A dataset folder from build.json, e.g. ``roi-x3/tte-20``: relative, plain components."""
    if not isinstance(name, str) or not name:
        raise FormatError(where, None, repr(name), "a relative dataset folder like 'roi-x3/tte-20'")
    for part in name.split("/"):
        safe_name(part, where, "a relative dataset folder like 'roi-x3/tte-20'")
    return name


def parse_json(data: bytes, where: str) -> Any:
    try:
        return json.loads(data.decode("utf-8"))
    except UnicodeDecodeError as exc:
        raise FormatError(where, None, repr(data[:40]), "UTF-8 JSON") from exc
    except json.JSONDecodeError as exc:
        line = data.decode("utf-8").splitlines()[exc.lineno - 1] if exc.lineno else ""
        raise FormatError(where, exc.lineno, line, f"JSON ({exc.msg})") from exc


def _check_file_entry(entry: Any, where: str, what: str) -> None:
    if not isinstance(entry, dict):
        raise FormatError(where, None, repr(entry)[:80], f"{what}: an object with file, bytes, sha256")
    safe_name(entry.get("file"), where)
    n = entry.get("bytes")
    if not isinstance(n, int) or isinstance(n, bool) or n < 0:
        raise FormatError(where, None, repr(n), f"{what} {entry.get('file')}: bytes as a non-negative integer")
    digest = entry.get("sha256")
    if not isinstance(digest, str) or not _HEX64.match(digest):
        raise FormatError(where, None, repr(digest), f"{what} {entry.get('file')}: sha256 as 64 lower-case hex digits")


def check_manifest(manifest: Any, where: str) -> dict:
    """The checks a reader needs before trusting a manifest's file list (the full schema check is
    ``lcprep verify``'s job): format, and every listed file safe to fetch and verify."""
    if not isinstance(manifest, dict):
        raise FormatError(where, None, repr(manifest)[:80], "a JSON object (an lcprep dataset manifest)")
    if manifest.get("format") != "lcprep-dataset":
        raise FormatError(where, None, repr(manifest.get("format")), "format 'lcprep-dataset'")
    if manifest.get("format_version") != 1:
        raise FormatError(where, None, repr(manifest.get("format_version")), "format_version 1")
    shards = manifest.get("shards")
    if not isinstance(shards, list):
        raise FormatError(where, None, repr(shards)[:80], "a list of shards")
    seen: set[str] = set()
    for entry in shards:
        _check_file_entry(entry, where, "shard")
        if not isinstance(entry.get("split"), str) or not _SAFE_COMPONENT.match(entry["split"]):
            raise FormatError(where, None, repr(entry.get("split")), f"shard {entry['file']}: a split name")
        samples = entry.get("samples")
        if not isinstance(samples, int) or isinstance(samples, bool) or samples < 0:
            raise FormatError(where, None, repr(samples), f"shard {entry['file']}: samples as a non-negative integer")
        if entry["file"] in seen or entry["file"] == MANIFEST:
            raise FormatError(where, None, entry["file"], "each shard listed once")
        seen.add(entry["file"])
    index = manifest.get("samples_index")
    if index is not None:
        # Its name is checked now; its size and digest when the index itself is fetched
        # (listed_files), so a reader that needs only the shards is not held up by it.
        if not isinstance(index, dict):
            raise FormatError(where, None, repr(index)[:80], "samples_index: an object with file, bytes, sha256")
        safe_name(index.get("file"), where)
        if index["file"] in seen or index["file"] == MANIFEST:
            raise FormatError(where, None, index["file"], "a samples index that is not also a shard")
    return manifest


def listed_files(manifest: dict, where: str = MANIFEST) -> list[dict]:
    """Every file a manifest vouches for (shards, then the samples index), as {file, bytes, sha256}."""
    files = [{"file": s["file"], "bytes": s["bytes"], "sha256": s["sha256"]} for s in manifest["shards"]]
    index = manifest.get("samples_index")
    if index is not None:
        _check_file_entry(index, where, "samples_index")
        files.append({"file": index["file"], "bytes": index["bytes"], "sha256": index["sha256"]})
    return files


def read_manifest(url: str, storage_options: dict | None = None) -> tuple[dict, bytes]:
    """(checked manifest, its exact bytes) of the dataset at ``url`` (a dataset folder)."""
    where = join(url, MANIFEST)
    data = read_bytes(where, MAX_JSON_BYTES, storage_options)
    return check_manifest(parse_json(data, where), where), data


def read_build(url: str, storage_options: dict | None = None) -> tuple[dict, bytes]:
    """(build.json, its exact bytes) of the build root at ``url``; dataset folders checked safe."""
    where = join(url, BUILD_JSON)
    data = read_bytes(where, MAX_JSON_BYTES, storage_options)
    build = parse_json(data, where)
    if not isinstance(build, dict) or build.get("format") != "lcprep-build":
        raise FormatError(where, None, repr(build)[:80] if not isinstance(build, dict) else repr(build.get("format")), "format 'lcprep-build'")
    datasets = build.get("datasets")
    if not isinstance(datasets, list):
        raise FormatError(where, None, repr(datasets)[:80], "a list of dataset folders")
    for name in datasets:
        safe_dataset_path(name, where)
    return build, data


@dataclass(frozen=True)
class ShardRef:
    file: str
    split: str
    samples: int
    bytes: int
    sha256: str


class RemoteDataset:
    """A dataset at a URL or path; shards are fetched on demand and verified before use.

    ``cache`` is a folder kept between runs (files already there are re-hashed, not re-fetched);
    without it a private temporary folder is used and removed by :meth:`close`. A local dataset is
    verified in place and never copied.
    """

    def __init__(
        self,
        url: str,
        manifest: dict,
        manifest_bytes: bytes,
        cache: str | os.PathLike | None = None,
        storage_options: dict | None = None,
    ):
        self.url = str(url).rstrip("/") if is_url(url) else str(url)
        self.manifest = manifest
        self.manifest_bytes = manifest_bytes
        self.storage_options = storage_options
        self.local = not is_url(url) or (not is_pipe(url) and is_local_fs(filesystem(url, storage_options)[0]))
        self._verified: dict[str, Path] = {}
        self._tmp: str | None = None
        if self.local:
            fs, root = filesystem(url, storage_options)
            self.cache_dir = Path(root)
        elif cache is not None:
            # One folder per dataset URL, so two datasets with equal shard names never collide.
            tag = hashlib.sha256(self.url.encode()).hexdigest()[:16]
            self.cache_dir = Path(cache) / tag
        else:
            self._tmp = tempfile.mkdtemp(prefix="lcprep-cache-")
            self.cache_dir = Path(self._tmp)
            self._finalizer = weakref.finalize(self, shutil.rmtree, self._tmp, True)

    # -- what the manifest says

    @property
    def name(self) -> str:
        return str(self.manifest.get("dataset", self.url))

    @property
    def splits(self) -> list[str]:
        return sorted({s["split"] for s in self.manifest["shards"]})

    def shards(self, split: str | None = None) -> list[ShardRef]:
        return [
            ShardRef(s["file"], s["split"], s["samples"], s["bytes"], s["sha256"])
            for s in self.manifest["shards"]
            if split is None or s["split"] == split
        ]

    def num_samples(self, split: str | None = None) -> int:
        return sum(s.samples for s in self.shards(split))

    # -- verified local copies

    def local_path(self, file: str, progress=None) -> Path:
        """Verified local path of a file the manifest lists (a shard or the samples index)."""
        if file in self._verified:
            return self._verified[file]
        entry = next((e for e in self.manifest["shards"] if e["file"] == file), None)
        if entry is None:
            entry = next((e for e in listed_files(self.manifest, join(self.url, MANIFEST)) if e["file"] == file), None)
        if entry is None:
            raise MissingInputError(f"{join(self.url, MANIFEST)}: lists no file {file!r}")
        name = safe_name(file, join(self.url, MANIFEST))
        dest = self.cache_dir / name
        # Defence in depth: whatever the name check missed must still land inside the cache.
        if Path(os.path.abspath(dest)).parent != Path(os.path.abspath(self.cache_dir)):
            raise IntegrityError(f"{join(self.url, MANIFEST)}: file {file!r} would leave the cache folder")
        where = join(self.url, name)
        if self.local:
            self._check_local(dest, entry, where, missing_is_error=True)
        elif not (dest.is_file() and self._check_local(dest, entry, where, missing_is_error=False)):
            fetch(where, dest, sha256=entry["sha256"], size=entry["bytes"],
                  storage_options=self.storage_options, progress=progress)
        self._verified[file] = dest
        return dest

    def _check_local(self, path: Path, entry: dict, where: str, missing_is_error: bool) -> bool:
        if not path.is_file():
            if missing_is_error:
                raise MissingInputError(f"{where}: listed in the manifest but missing")
            return False
        size, digest = file_digest(path)
        if size == entry["bytes"] and digest == entry["sha256"]:
            return True
        if not self.local:
            return False  # a stale or damaged cache entry: fetch it again
        raise IntegrityError(
            f"{where}: {size} bytes with sha256 {digest}, the manifest lists {entry['bytes']} bytes "
            f"with sha256 {entry['sha256']}; refusing to use it"
        )

    def shard_paths(self, split: str | None = None, progress=None) -> list[Path]:
        """Verified local paths of every shard of ``split`` (all splits when None)."""
        return [self.local_path(s.file, progress) for s in self.shards(split)]

    def materialise(self, progress=None, shards_only: bool = False) -> Path:
        """A local dataset folder for readers that take a path: every listed file (or only the
        shards) fetched and verified, then (for a remote dataset) the manifest's exact bytes
        written beside them, last.
        """
        entries = self.manifest["shards"] if shards_only else listed_files(self.manifest, join(self.url, MANIFEST))
        for entry in entries:
            self.local_path(entry["file"], progress)
        if not self.local:
            self.cache_dir.mkdir(parents=True, exist_ok=True)
            target = self.cache_dir / MANIFEST
            if not (target.is_file() and target.read_bytes() == self.manifest_bytes):
                fd, tmp = tempfile.mkstemp(prefix=f".{MANIFEST}.", suffix=".part", dir=self.cache_dir)
                with os.fdopen(fd, "wb") as f:
                    f.write(self.manifest_bytes)
                os.replace(tmp, target)
        return self.cache_dir

    def samples(self, split: str | None = None, max_member_bytes: int = DEFAULT_MAX_MEMBER_BYTES) -> Iterator[dict]:
        """Raw samples of ``split`` in manifest order, each shard verified before it is opened."""
        for s in self.shards(split):
            yield from iter_tar_samples(self.local_path(s.file), max_member_bytes=max_member_bytes, name=s.file)

    def close(self) -> None:
        if self._tmp is not None:
            self._finalizer()
            self._verified.clear()

    def __enter__(self) -> RemoteDataset:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def open_dataset(
    url: str | os.PathLike,
    cache: str | os.PathLike | None = None,
    storage_options: dict | None = None,
) -> RemoteDataset:
    """Open the dataset folder at ``url`` (``s3://b/roi-x3/tte-20``, ``https://...``, a path).

    The manifest is read and checked now; shards are fetched and verified lazily.
    """
    manifest, data = read_manifest(str(url), storage_options)
    return RemoteDataset(str(url), manifest, data, cache=cache, storage_options=storage_options)
