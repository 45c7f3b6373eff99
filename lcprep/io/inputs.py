"""Drives at a URL (``s3://fleet/prevention``, ``gs://...``, ``file://...``): a local input cache.

The reader (:mod:`lcprep.prevention`) works on local files. A build from a URL mirrors the remote
tree into a cache folder (``OUT/.work/inputs`` by default) under the same relative paths, so the
very same layout rules and parsers apply and the build's bytes cannot depend on where the drives
were read from:

- the driver lists SRC once (names, sizes, ETags) and copies the small files the reader needs
  (labels, detections, calibration, camera log; :data:`SMALL_FILES`);
- each video is fetched by a worker (a task of the build's engine, :func:`fetch_video`), into a
  temporary name that is renamed only once its size matches the listing. The ETag (or size, where
  the store gives none) is kept beside it, so a resumed build never fetches a cached video twice,
  and a video that changed remotely is fetched again.

Only files whose names the reader knows are copied; other data next to the drives (other cameras,
lidar) is never read.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from lcprep.errors import IntegrityError, MissingInputError
from lcprep.io.atomic import atomic_path, atomic_write_bytes
from lcprep.io.urls import CHUNK, as_lcprep_error, filesystem, is_local_fs, is_url, open_url

VIDEO_FILES = frozenset({"video_camera1.mp4", "video_camera1.raw"})
SMALL_FILES = frozenset(
    {
        "detections_tracked.txt",
        "lane_changes.txt",
        "labels.txt",
        "camera1_intrinsic_calibration.dat",
        "camera1_extrinsic_calibration.dat",
        "log_camera1.txt",
    }
)
SIDECAR = ".lcprep-fetch.json"  # beside a cached file: what was fetched (url, bytes, etag)


@dataclass(frozen=True)
class RemoteFile:
    """One object of a remote SRC, and where its copy lives in the cache."""

    url: str
    local: str  # path in the cache
    size: int
    etag: str  # the store's ETag, "" where it gives none (size alone then tells a change)

    @property
    def sidecar(self) -> Path:
        p = Path(self.local)
        return p.with_name(p.name + SIDECAR)


@dataclass(frozen=True)
class RemoteSource:
    """A SRC URL, its mirror folder in the cache, and the files the reader will need."""

    url: str
    root: str  # local mirror of the URL (find_drives runs on it)
    small: tuple[RemoteFile, ...]
    videos: tuple[RemoteFile, ...]


def is_remote(src: str | os.PathLike) -> bool:
    """A SRC read through fsspec rather than the local reader (any URL; file:// included)."""
    return is_url(src)


def mirror_root(cache: str | Path, url: str) -> Path:
    """Where ``url`` is mirrored: ``cache/<protocol>/<bucket>/<path>``. The last two components stay
    the remote ones (RECORDr/DRIVEd), which the layout rules read the drive numbers from."""
    fs, path = filesystem(url)
    protocol = fs.protocol[0] if isinstance(fs.protocol, tuple) else fs.protocol
    parts = [p for p in path.strip("/").split("/") if p not in ("", ".", "..")]
    return Path(cache, protocol, *parts)


def _etag(info: dict[str, Any]) -> str:
    for key in ("ETag", "etag", "md5Hash", "md5_hash"):
        if info.get(key):
            return str(info[key]).strip('"')
    return ""


def discover(url: str, cache: str | Path) -> RemoteSource:
    """List ``url`` (a drive, record or root folder) and map the reader's files into the cache."""
    fs, base = filesystem(url)
    try:
        if not is_local_fs(fs):
            fs.invalidate_cache()
        if not fs.isdir(base):
            raise MissingInputError(f"drive, record or root folder not found: {url}")
        listing = fs.find(base, detail=True)
    except MissingInputError:
        raise
    except Exception as exc:  # any client library's network error
        raise as_lcprep_error(url, exc) from exc
    root = mirror_root(cache, url)
    base = base.rstrip("/")
    small, videos = [], []
    for path in sorted(listing):
        info = listing[path]
        name = path.rsplit("/", 1)[-1]
        if info.get("type", "file") != "file" or name not in SMALL_FILES | VIDEO_FILES:
            continue
        rel = path[len(base):].strip("/")
        if any(p in ("", ".", "..") for p in rel.split("/")):
            continue  # a name that would leave the mirror folder is never copied
        item = RemoteFile(
            url=url.rstrip("/") + "/" + rel,
            local=str(root.joinpath(*rel.split("/"))),
            size=int(info.get("size") or 0),
            etag=_etag(info),
        )
        (videos if name in VIDEO_FILES else small).append(item)
    if not videos and not small:
        raise MissingInputError(
            f"no PREVENTION drive under {url} (looked for DRIVE<d>/ folders holding detection_camera1/ "
            "or processed_data/detection_camera1/ and video_camera1.mp4 or .raw)"
        )
    return RemoteSource(url, str(root), tuple(small), tuple(videos))


def is_cached(item: RemoteFile) -> bool:
    """The cached copy is complete (its size is the listing's) and of the same remote object."""
    local = Path(item.local)
    if not local.is_file() or local.stat().st_size != item.size:
        return False
    try:
        seen = json.loads(item.sidecar.read_text())
    except (OSError, ValueError):
        return False
    return seen == {"url": item.url, "bytes": item.size, "etag": item.etag}


def fetch_file(item: RemoteFile) -> bool:
    """Copy ``item`` into the cache unless it is cached already; True when it was fetched.

    The copy appears under its final name only once it has exactly the listed size; then the
    sidecar records what was fetched (a crash between the two costs one refetch, never a wrong file).
    """
    if is_cached(item):
        return False
    local = Path(item.local)
    local.parent.mkdir(parents=True, exist_ok=True)
    got = 0
    with atomic_path(local) as tmp, open(tmp, "wb") as out:
        try:
            with open_url(item.url) as f:
                while chunk := f.read(CHUNK):
                    got += len(chunk)
                    out.write(chunk)
        except Exception as exc:
            raise as_lcprep_error(item.url, exc) from exc
        if got != item.size:  # raised inside: the temp file goes, nothing is renamed
            raise IntegrityError(f"{item.url}: read {got} bytes, the listing says {item.size}; not using it")
    side = json.dumps({"url": item.url, "bytes": item.size, "etag": item.etag}, sort_keys=True)
    atomic_write_bytes(item.sidecar, side.encode(), durable=False)
    return True


def fetch_video(item: RemoteFile) -> tuple[str, bool]:
    """The engine task of one video: (url, whether it had to be fetched). Top level: picklable."""
    return item.url, fetch_file(item)


def fetch_small(sources: list[RemoteSource]) -> int:
    """The driver's part: copy every small file (labels, calibration); returns how many moved."""
    return sum(fetch_file(f) for s in sources for f in s.small)
