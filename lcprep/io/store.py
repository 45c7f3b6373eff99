"""Where a build's outputs go: a local folder, or a folder at an fsspec URL (s3://, gs://, ...).

The build, the units and the packer write through a store, so that each worker writes its unit
blobs and the driver its shards to the destination *directly*. Both stores give the same
guarantee: an object appears under its final name only when complete.

* :class:`LocalStore`: temp file beside the target, fsync, ``os.replace`` (:func:`atomic_write`);
  ``sync`` fsyncs the folder at the build's commit points.
* :class:`UrlStore`: the object is written to a local temp file first, then uploaded under its
  final key. An object store makes an upload visible only once it completed, so a reader (or a
  resumed build) never sees half an object; commit markers are uploaded after what they vouch for.

``file://`` URLs open a :class:`LocalStore` (a rename is atomic there, an fsspec put is not).
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import shutil
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any, BinaryIO, TypeVar

from lcprep.errors import IntegrityError
from lcprep.io.atomic import atomic_write, sync_dir, temp_path
from lcprep.io.urls import (
    MAX_JSON_BYTES,
    as_lcprep_error,
    file_digest,
    filesystem,
    is_url,
    join,
    read_capped,
)

T = TypeVar("T")


def _no_inspect(_path: Path) -> None:
    return None


class LocalStore:
    """A local folder; every write is ``atomic_write`` (tmp + fsync + rename)."""

    remote = False

    def __init__(self, root: str | os.PathLike):
        self.root = Path(root)

    @property
    def location(self) -> str:
        return str(self.root)

    def child(self, *names: str) -> LocalStore:
        return LocalStore(self.root.joinpath(*names))

    def path(self, name: str) -> Path:
        return self.root / name

    def makedirs(self, name: str = "") -> None:
        (self.root / name).mkdir(parents=True, exist_ok=True)

    def write(
        self,
        name: str,
        write: Callable[[BinaryIO], None],
        inspect: Callable[[Path], T] = _no_inspect,
        durable: bool = True,
    ) -> T:
        """``write(f)`` into ``name`` atomically; returns ``inspect(path of the finished file)``.
        ``durable``: fsync the data before the rename (:func:`atomic_write`)."""
        path = atomic_write(self.root / name, write, durable)
        return inspect(path)

    def write_bytes(self, name: str, data: bytes, durable: bool = True) -> None:
        self.write(name, lambda f: f.write(data), durable=durable)

    def create(self, name: str, data: bytes) -> bool:
        """Write ``data`` as ``name`` only if nothing is there: True if created, False if a file
        was already there. Exclusive: the complete temp file is hard-linked to the name (``link``
        fails when the name exists), so the name never shows a partial file either."""
        path = self.root / name
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = temp_path(path)
        try:
            tmp.write_bytes(data)
            os.link(tmp, path)
        except FileExistsError:
            return False
        finally:
            tmp.unlink(missing_ok=True)
        return True

    def sync(self, name: str = "") -> None:
        """Make the renames done in folder ``name`` so far survive a power loss."""
        sync_dir(self.root / name)

    def read_bytes(self, name: str, max_bytes: int = MAX_JSON_BYTES) -> bytes | None:
        try:
            with open(self.root / name, "rb") as f:
                data = read_capped(f, max_bytes)
        except FileNotFoundError:
            return None
        if len(data) > max_bytes:
            raise IntegrityError(f"{self.root / name}: larger than the {max_bytes} bytes allowed for this file")
        return data

    def size(self, name: str) -> int | None:
        try:
            return (self.root / name).stat().st_size
        except FileNotFoundError:
            return None

    def exists(self, name: str) -> bool:
        return (self.root / name).exists()

    def matches(self, name: str, size: int, sha256: str) -> bool:
        """Whether ``name`` holds exactly these bytes (hashed again: a local file can be edited)."""
        path = self.root / name
        return path.is_file() and file_digest(path) == (size, sha256)

    def names(self, name: str = "") -> list[str]:
        """Entries (files and folders) directly under ``name``; none when it does not exist."""
        try:
            return sorted(os.listdir(self.root / name))
        except (FileNotFoundError, NotADirectoryError):
            return []

    def remove(self, name: str) -> None:
        (self.root / name).unlink(missing_ok=True)

    def remove_tree(self, name: str = "", prune_parent: bool = False) -> None:
        path = self.root / name
        if path.is_dir():
            shutil.rmtree(path, ignore_errors=True)
        else:
            path.unlink(missing_ok=True)
        parent = path.parent
        # An emptied dataset group (roi-x3/) goes too, as a fresh build would not have it.
        if prune_parent and parent.is_dir() and not any(parent.iterdir()):
            parent.rmdir()

    def read_range(self, name: str, start: int, end: int) -> bytes:
        with open(self.root / name, "rb") as f:
            f.seek(start)
            return f.read(end - start)


class UrlStore:
    """A folder at an fsspec URL: local temp file, then one upload per object (atomic on S3/GCS)."""

    remote = True

    def __init__(self, url: str, storage_options: dict | None = None):
        self.url = url.rstrip("/")
        self.storage_options = storage_options
        self.fs, self._root = filesystem(self.url, storage_options)
        self._root = self._root.rstrip("/")

    @property
    def location(self) -> str:
        return self.url

    def child(self, *names: str) -> UrlStore:
        return UrlStore(join(self.url, *names), self.storage_options)

    def _key(self, name: str) -> str:
        return f"{self._root}/{name.strip('/')}" if name else self._root

    def _call(self, name: str, fn: Callable[[], T]) -> T:
        try:
            return fn()
        except Exception as exc:  # network and permission errors of any client library
            raise as_lcprep_error(join(self.url, name), exc) from exc

    def makedirs(self, name: str = "") -> None:
        pass  # object stores have no folders: a key's prefix exists once an object is under it

    def write(
        self,
        name: str,
        write: Callable[[BinaryIO], None],
        inspect: Callable[[Path], T] = _no_inspect,
        durable: bool = True,
    ) -> T:
        """``write(f)`` into a local temp file, ``inspect`` it, upload it as ``name``; returns what
        ``inspect`` returned. The temp file carries the pid (several workers share a temp dir).
        ``durable`` changes nothing here: a completed upload is the object store's to keep."""
        fd, tmp = tempfile.mkstemp(prefix=f".lcprep-{os.getpid()}-", suffix=".part")
        try:
            with os.fdopen(fd, "wb") as f:
                write(f)
            result = inspect(Path(tmp))
            size = os.path.getsize(tmp)
            key = self._key(name)
            self._call(name, lambda: self.fs.put_file(tmp, key))
        finally:
            Path(tmp).unlink(missing_ok=True)
        got = self.size(name)
        if got != size:
            raise IntegrityError(f"{join(self.url, name)}: {got} bytes after upload, expected {size}")
        return result

    def write_bytes(self, name: str, data: bytes, durable: bool = True) -> None:
        self.write(name, lambda f: f.write(data))

    def create(self, name: str, data: bytes) -> bool | None:
        """Write the small object ``data`` as ``name`` only if no object is there, where the store
        can make that condition (S3's ``If-None-Match: *``, fsspec's ``mode="create"``; the
        memory filesystem): True if created, False if an object was there. None: this filesystem
        has no conditional write, and the object was written unconditionally. An S3-compatible
        server may also ignore the condition and answer True: callers read back (lcprep.io.lock).
        """
        key = self._key(name)

        def put() -> bool | None:
            self.fs.invalidate_cache(key)
            try:
                self.fs.pipe_file(key, data, mode="create")
                return True
            except FileExistsError:
                return False
            except (TypeError, NotImplementedError, ValueError):
                self.fs.pipe_file(key, data)
                return None

        return self._call(name, put)

    def sync(self, name: str = "") -> None:
        """Nothing to do: an object is durable once its upload completed."""

    def _info(self, name: str) -> dict[str, Any] | None:
        key = self._key(name)

        def info() -> dict[str, Any] | None:
            # Listings are cached by fsspec clients; other processes write here, so ask afresh.
            self.fs.invalidate_cache(key)
            try:
                return self.fs.info(key)
            except FileNotFoundError:
                return None

        return self._call(name, info)

    def read_bytes(self, name: str) -> bytes | None:
        key = self._key(name)

        def cat() -> bytes | None:
            try:
                return self.fs.cat_file(key)
            except FileNotFoundError:
                return None

        return self._call(name, cat)

    def size(self, name: str) -> int | None:
        info = self._info(name)
        if info is None or info.get("type") == "directory" or info.get("size") is None:
            return None
        return int(info["size"])

    def exists(self, name: str) -> bool:
        return self._info(name) is not None

    def matches(self, name: str, size: int, sha256: str) -> bool:
        """Size only: objects appear complete or not at all, and a commit marker listing the sha256
        is uploaded only after its object; hashing it again would download every shard."""
        return self.size(name) == size

    def names(self, name: str = "") -> list[str]:
        key = self._key(name)

        def ls() -> list[str]:
            self.fs.invalidate_cache(key)
            try:
                found = self.fs.ls(key, detail=False)
            except FileNotFoundError:
                return []
            return sorted({p.rstrip("/").rsplit("/", 1)[-1] for p in found if p.rstrip("/") != key})

        return self._call(name, ls)

    def remove(self, name: str) -> None:
        key = self._key(name)
        with contextlib.suppress(FileNotFoundError):
            self._call(name, lambda: self.fs.rm_file(key))

    def remove_tree(self, name: str = "", prune_parent: bool = False) -> None:
        key = self._key(name)  # no folders to prune on an object store

        def rm() -> None:
            self.fs.invalidate_cache(key)
            if self.fs.exists(key):
                self.fs.rm(key, recursive=True)

        with contextlib.suppress(FileNotFoundError):
            self._call(name, rm)

    def read_range(self, name: str, start: int, end: int) -> bytes:
        # One ranged GET per sample: the packer reads samples in shuffled order, so block caches
        # of a file object would fetch far more than they use.
        key = self._key(name)
        return self._call(name, lambda: self.fs.cat_file(key, start=start, end=end))


Store = LocalStore | UrlStore


def open_store(location: str | os.PathLike | Store) -> Store:
    """The store of a local folder, a ``file://`` URL or any other fsspec URL."""
    if isinstance(location, LocalStore | UrlStore):
        return location
    text = str(location)
    if text.startswith("file://"):
        return LocalStore(text[len("file://"):])
    if is_url(text):
        return UrlStore(text)
    return LocalStore(Path(location))


def is_remote_out(location: str | os.PathLike) -> bool:
    """Whether ``--out`` names an object store (not a folder on this machine)."""
    return open_store(location).remote


def local_cache_for(url: str) -> Path:
    """A local folder for what a build to ``url`` keeps on this machine (the input cache of a
    remote SRC): the same folder for the same URL, so ``--resume`` finds it again."""
    tag = hashlib.sha256(str(url).rstrip("/").encode()).hexdigest()[:16]
    return Path(tempfile.gettempdir()) / f"lcprep-out-{tag}"
