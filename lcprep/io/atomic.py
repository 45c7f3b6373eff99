"""The one way lcprep and lctrain write a file: under a temp name beside it, then renamed, so a
reader (or a resumed build) never sees half a file. Also the folder fsync of commit points and the
clean-up of temp files a crash left."""

from __future__ import annotations

import contextlib
import errno
import os
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import BinaryIO

from lcprep.errors import OutputError


def temp_path(path: str | Path) -> Path:
    """The temp name beside ``path`` that a write goes through. It carries the pid, so a worker
    left running by a killed build and the build that resumes it never write through the same
    temp file; it ends in ``.tmp``, so :func:`remove_temp_files` finds what a crash left."""
    path = Path(path)
    return path.with_name(f".{path.name}.{os.getpid()}.tmp")


@contextlib.contextmanager
def atomic_path(path: str | Path, durable: bool = False) -> Iterator[Path]:
    """A temp path beside ``path`` for writers that need a file name (a streaming writer, a copy);
    when the block ends cleanly the file is renamed to ``path`` (fsynced first if ``durable``),
    when it raises the temp file is removed. Nothing appears under ``path`` before it is whole."""
    path = Path(path)
    tmp = temp_path(path)
    try:
        yield tmp
        if durable:
            fd = os.open(tmp, os.O_RDONLY)
            try:
                os.fsync(fd)
            finally:
                os.close(fd)
        os.replace(tmp, path)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        if exc.errno in _FULL:
            # A write() that fails for lack of space names no file: say which one, and how full.
            raise OutputError(f"{path}: cannot write it: {os.strerror(exc.errno)} ({_free(path.parent)})") from exc
        raise
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


_FULL = {errno.ENOSPC, errno.EDQUOT, errno.EFBIG, errno.EROFS}


def _free(folder: Path) -> str:
    try:
        st = os.statvfs(folder)
    except OSError:
        return "free space unknown"
    return f"{st.f_bavail * st.f_frsize} bytes free on its file system"


def atomic_write(path: str | Path, write: Callable[[BinaryIO], None], durable: bool = True) -> Path:
    """Call ``write(f)`` on a temp file beside ``path``, then rename it into place.

    The rename makes the file appear whole or not at all to any reader, and to a build killed at any
    point. ``durable`` adds an fsync of the data before the rename, so that after a power loss the
    name holds the whole file or nothing; files a resume re-verifies anyway (shard done-markers)
    skip it. The rename itself reaches the disk at the next :func:`sync_dir` of the folder, which
    the build calls at its commit points (before a manifest, after it), not after every file.
    """
    path = Path(path)
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        write(f)
        if durable:
            f.flush()
            os.fsync(f.fileno())
    return path


def atomic_write_bytes(path: str | Path, data: bytes, durable: bool = True) -> Path:
    """:func:`atomic_write` of ``data``, creating the folder if needed."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    return atomic_write(path, lambda f: f.write(data), durable)


def sync_dir(folder: str | Path) -> None:
    """fsync a folder: the renames and removals done in it so far survive a power loss."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass  # some filesystems cannot fsync a directory; the renames are still atomic
    finally:
        os.close(fd)


def remove_temp_files(folder: str | Path) -> int:
    """Delete temp files left by an interrupted build under ``folder``; returns how many."""
    n = 0
    for p in Path(folder).rglob(".*.tmp"):
        p.unlink(missing_ok=True)
        n += 1
    return n
