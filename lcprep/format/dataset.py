"""Datasets at a URL or path: the manifest checked, every shard verified before it is read.

The manifest is fetched first; every shard a reader asks for is copied into a local cache and its
sha256 checked against the manifest before a single sample of it is handed out. A mismatch is an
:class:`~lcprep.errors.IntegrityError` naming the shard, never a silent read. File names from a
manifest must be single plain path components (they cannot leave the cache directory).
"""

from __future__ import annotations

import hashlib
import os
import shutil
import tempfile
import weakref
from collections.abc import Iterator
from pathlib import Path

from lcprep.errors import IntegrityError, MissingInputError
from lcprep.format.manifest import FileEntry, Manifest, ShardEntry
from lcprep.format.names import MANIFEST, safe_name
from lcprep.format.store import load_manifest
from lcprep.format.tar import DEFAULT_MAX_MEMBER_BYTES, iter_tar_samples
from lcprep.io.atomic import atomic_write
from lcprep.io.urls import fetch, file_digest, filesystem, is_local_fs, is_pipe, is_url, join


class RemoteDataset:
    """A dataset at a URL or path; shards are fetched on demand and verified before use.

    ``cache`` is a folder kept between runs (files already there are re-hashed, not re-fetched);
    without it a private temporary folder is used and removed by :meth:`close`. A local dataset is
    verified in place and never copied.
    """

    def __init__(
        self,
        url: str,
        manifest: Manifest,
        cache: str | os.PathLike | None = None,
        storage_options: dict | None = None,
    ):
        self.url = str(url).rstrip("/") if is_url(url) else str(url)
        self.manifest = manifest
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
        return self.manifest.dataset or self.url

    @property
    def splits(self) -> list[str]:
        return self.manifest.splits

    def shards(self, split: str | None = None) -> list[ShardEntry]:
        return self.manifest.shards_of(split)

    def num_samples(self, split: str | None = None) -> int:
        return sum(s.samples for s in self.shards(split))

    # -- verified local copies

    def local_path(self, file: str, progress=None) -> Path:
        """Verified local path of a file the manifest lists (a shard or the samples index)."""
        if file in self._verified:
            return self._verified[file]
        entry: FileEntry | ShardEntry | None = next((e for e in self.manifest.shards if e.file == file), None)
        if entry is None:
            entry = next((e for e in self.manifest.listed_files() if e.file == file), None)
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
            fetch(where, dest, sha256=entry.sha256, size=entry.bytes,
                  storage_options=self.storage_options, progress=progress)
        self._verified[file] = dest
        return dest

    def _check_local(self, path: Path, entry: FileEntry | ShardEntry, where: str, missing_is_error: bool) -> bool:
        if not path.is_file():
            if missing_is_error:
                raise MissingInputError(f"{where}: listed in the manifest but missing")
            return False
        size, digest = file_digest(path)
        if size == entry.bytes and digest == entry.sha256:
            return True
        if not self.local:
            return False  # a stale or damaged cache entry: fetch it again
        raise IntegrityError(
            f"{where}: {size} bytes with sha256 {digest}, the manifest lists {entry.bytes} bytes "
            f"with sha256 {entry.sha256}; refusing to use it"
        )

    def shard_paths(self, split: str | None = None, progress=None) -> list[Path]:
        """Verified local paths of every shard of ``split`` (all splits when None)."""
        return [self.local_path(s.file, progress) for s in self.shards(split)]

    def materialise(self, progress=None, shards_only: bool = False) -> Path:
        """A local dataset folder for readers that take a path: every listed file (or only the
        shards) fetched and verified, then (for a remote dataset) the manifest's exact bytes
        written beside them, last.
        """
        entries = self.manifest.shards if shards_only else self.manifest.listed_files()
        for entry in entries:
            self.local_path(entry.file, progress)
        if not self.local:
            self.cache_dir.mkdir(parents=True, exist_ok=True)
            target = self.cache_dir / MANIFEST
            if not (target.is_file() and target.read_bytes() == self.manifest.data):
                atomic_write(target, lambda f: f.write(self.manifest.data), durable=False)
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
    manifest = load_manifest(str(url), storage_options)
    return RemoteDataset(str(url), manifest, cache=cache, storage_options=storage_options)
