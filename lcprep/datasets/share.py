"""Copy a built dataset to and from an object store or web server: ``lcprep push`` / ``lcprep pull``.

Only what a manifest vouches for travels: the shards, the samples index, the manifest, and for a
whole build root ``build.json``. Every file is checked against the manifest's size and sha256 on
both ends. Both directions resume: a file already at the destination with the right size and
sha256 is skipped. A destination never looks complete before it is: a stale manifest there is
removed first, and the manifest (then ``build.json``) is written last, once every file it lists
is in place.

Each holds its destination while it writes there (:mod:`lcprep.io.lock`): ``push`` the URL (a
lease object; a lock file for a folder), ``pull`` the local folder. A second push to one URL, a
push to a URL a build writes, a pull into a folder another pull or a build writes, is refused
in one line naming the holder. The lock is checked again before each manifest and build.json is
written, so nothing is published under a lease that was lost meanwhile.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import shutil
import sys
import tempfile
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

from tqdm import tqdm

from lcprep.datasets.check import verify_dataset
from lcprep.errors import ConfigError, IntegrityError, MissingInputError
from lcprep.format.manifest import Manifest
from lcprep.format.names import BUILD_JSON, MANIFEST
from lcprep.format.store import load_manifest, read_build
from lcprep.io.atomic import atomic_path, atomic_write_bytes
from lcprep.io.lock import FolderLock, hold_out
from lcprep.io.store import open_store
from lcprep.io.urls import (
    as_lcprep_error,
    exists,
    fetch,
    file_digest,
    filesystem,
    is_http_fs,
    is_local_fs,
    join,
    read_bytes,
    remote_size,
    url_digest,
)


@dataclass
class TransferReport:
    """What a push or pull did: files copied, files already in place, bytes moved."""

    copied: list[str] = field(default_factory=list)
    skipped: list[str] = field(default_factory=list)
    bytes_copied: int = 0

    def add(self, other: TransferReport) -> None:
        self.copied += other.copied
        self.skipped += other.skipped
        self.bytes_copied += other.bytes_copied


def _bar(total: int, desc: str, progress: bool) -> tqdm:
    return tqdm(total=total, desc=desc, unit="B", unit_scale=True, file=sys.stderr,
                disable=None if progress else True, leave=False)


# ----------------------------------------------------------------------------- writing to a URL


def put_file(local: Path, url: str, storage_options: dict | None = None) -> None:
    """Upload one file so that it appears under its final name only when complete."""
    fs, path = filesystem(url, storage_options)
    try:
        if is_local_fs(fs):
            # Local and mounted destinations: temp name in the same folder, then an atomic rename.
            os.makedirs(os.path.dirname(path), exist_ok=True)
            with atomic_path(path) as tmp:
                shutil.copyfile(local, tmp)
        else:
            # Object stores make an object visible only once its upload completed.
            fs.put_file(str(local), path)
    except Exception as exc:
        raise as_lcprep_error(url, exc) from exc
    size = remote_size(url, storage_options)
    if size != local.stat().st_size:
        raise IntegrityError(f"{url}: {size} bytes after upload, expected {local.stat().st_size}")


def remove(url: str, storage_options: dict | None = None) -> None:
    fs, path = filesystem(url, storage_options)
    try:
        fs.rm(path)
    except FileNotFoundError:
        pass
    except Exception as exc:
        raise as_lcprep_error(url, exc) from exc


def _same_remote(url: str, size: int, sha256: str, storage_options: dict | None) -> bool:
    if remote_size(url, storage_options) != size:
        return False
    return url_digest(url, storage_options) == (size, sha256)


def _retire_stale(url: str, data: bytes, storage_options: dict | None) -> bool:
    """Remove the destination's manifest-like file when it differs from ``data``.

    Returns True when the destination already holds exactly ``data``.
    """
    if remote_size(url, storage_options) is None:
        return False
    if read_bytes(url, storage_options=storage_options) == data:
        return True
    remove(url, storage_options)
    return False


# ----------------------------------------------------------------------------- push


def _verifiable(src: Path, name: str) -> None:
    """Refuse to publish a dataset whose manifest ``lcprep verify`` would reject (schema, totals,
    samples.jsonl, stray files); the shards are hashed against it by the caller."""
    findings, _, _, _ = verify_dataset(str(src), name, shards=False)
    if findings:
        first = findings[0]
        where = f"{src / first.file}" + (f" [{first.key}]" if first.key else "")
        more = f" (and {len(findings) - 1} more; run lcprep verify {src})" if len(findings) > 1 else ""
        raise IntegrityError(f"{where}: {first.message}{more}; lcprep verify would reject it, so it is not pushed")


def _check_pins(src: Path, build: dict) -> None:
    """Each dataset manifest against the size and sha256 build.json pins for it."""
    pins = build.get("manifests")
    if pins is None:
        return  # an older build: nothing pinned
    for name in build["datasets"]:
        from lcprep.format.records import manifest_pin

        pin = pins.get(name) if isinstance(pins, dict) else None
        got = manifest_pin((src / name / MANIFEST).read_bytes())
        if not isinstance(pin, dict) or got != {"bytes": pin.get("bytes"), "sha256": pin.get("sha256")}:
            raise IntegrityError(
                f"{src / name / MANIFEST}: sha256 {got['sha256']} is not the one {src / BUILD_JSON} pins; "
                "the manifest changed after the build, refusing to push"
            )


def _local_dataset(src: Path, name: str = ".") -> Manifest:
    manifest = load_manifest(src)
    for entry in manifest.listed_files():
        path = src / entry.file
        if not path.is_file():
            raise MissingInputError(f"{path}: listed in {src / MANIFEST} but missing")
        size, digest = file_digest(path)
        if (size, digest) != (entry.bytes, entry.sha256):
            raise IntegrityError(
                f"{path}: {size} bytes with sha256 {digest}, the manifest lists {entry.bytes} "
                f"bytes with sha256 {entry.sha256}; refusing to push it"
            )
    _verifiable(src, name)
    return manifest


def _no_check() -> None:
    return None


def push_dataset(src: str | os.PathLike, url: str, storage_options: dict | None = None,
                 progress: bool = True, name: str = ".", before_publish=_no_check) -> TransferReport:
    """Push one dataset folder (``OUT/roi-x3/tte-20``, called ``name`` in its build) to ``url``.
    ``before_publish()`` is called right before the manifest is written (the lock's check)."""
    src = Path(src)
    manifest = _local_dataset(src, name)
    data = manifest.data
    report = TransferReport()
    manifest_url = join(url, MANIFEST)
    # An identical manifest there still has its files checked: a previous push may have been cut.
    already = _retire_stale(manifest_url, data, storage_options)
    entries = manifest.listed_files()
    with _bar(sum(e.bytes for e in entries), manifest.dataset or src.name, progress) as bar:
        for entry in entries:
            target = join(url, entry.file)
            if _same_remote(target, entry.bytes, entry.sha256, storage_options):
                report.skipped.append(target)
            else:
                put_file(src / entry.file, target, storage_options)
                report.copied.append(target)
                report.bytes_copied += entry.bytes
            bar.update(entry.bytes)
    if already:
        report.skipped.append(manifest_url)
    else:
        before_publish()
        put_file(src / MANIFEST, manifest_url, storage_options)
        report.copied.append(manifest_url)
        report.bytes_copied += len(data)
    return report


def push(src: str | os.PathLike, url: str, storage_options: dict | None = None,
         progress: bool = True) -> TransferReport:
    """Push a build root (``OUT`` with build.json) or one dataset folder to ``url``."""
    src = Path(src)
    fs, _ = filesystem(url, storage_options)
    if is_http_fs(fs):
        raise ConfigError(f"{url}: web servers are read-only here; push to s3://, gs://, file:// or a "
                          "path, and serve that")
    if (src / MANIFEST).is_file():
        with _held(url, storage_options, "push") as lock:
            return push_dataset(src, url, storage_options, progress, before_publish=lock.check)
    if not (src / BUILD_JSON).is_file():
        raise MissingInputError(f"{src}: neither a dataset folder ({MANIFEST}) nor a build root ({BUILD_JSON})")
    build, data = read_build(str(src))
    for name in build["datasets"]:
        if not (src / name / MANIFEST).is_file():
            raise MissingInputError(f"{src / name}: no {MANIFEST}; finish the build (or run lcprep "
                                    "merge) before pushing")
        _local_dataset(src / name, name)  # every dataset checked before anything is uploaded
    _check_pins(src, build)
    with _held(url, storage_options, "push") as lock:
        report = TransferReport()
        build_url = join(url, BUILD_JSON)
        already = _retire_stale(build_url, data, storage_options)
        for name in build["datasets"]:
            report.add(push_dataset(src / name, join(url, *name.split("/")), storage_options, progress, name,
                                    before_publish=lock.check))
        if already:
            report.skipped.append(build_url)
        else:
            lock.check()
            put_file(src / BUILD_JSON, build_url, storage_options)
            report.copied.append(build_url)
            report.bytes_copied += len(data)
    return report


@contextlib.contextmanager
def _held(url: str, storage_options: dict | None, command: str):
    """The destination of a push held (lease at a URL, lock file in a folder) for the block."""
    from lcprep.io.store import UrlStore

    store = open_store(url)
    if store.remote and storage_options is not None:
        store = UrlStore(url, storage_options)
    with hold_out(store, command=command) as lock:
        yield lock


# ----------------------------------------------------------------------------- pull


def _retire_stale_local(path: Path, data: bytes) -> bool:
    if not path.is_file():
        return False
    if path.read_bytes() == data:
        return True
    path.unlink()
    return False


def pull_dataset(url: str, dest: str | os.PathLike, storage_options: dict | None = None,
                 progress: bool = True, strict: bool = True, pin: dict | None = None,
                 before_publish=_no_check) -> TransferReport:
    """Pull the dataset folder at ``url`` into the local folder ``dest``.

    ``strict=False`` keeps files that do not match the manifest instead of refusing them (for
    ``lcprep verify``, which reports every difference). ``before_publish()`` is called right
    before the manifest is written.
    """
    dest = Path(dest)
    manifest = load_manifest(url, storage_options)
    data = manifest.data
    if pin is not None and strict:
        from lcprep.format.records import manifest_pin

        got = manifest_pin(data)
        if got != {"bytes": pin.get("bytes"), "sha256": pin.get("sha256")}:
            raise IntegrityError(
                f"{join(url, MANIFEST)}: sha256 {got['sha256']} is not the one the build root's {BUILD_JSON} pins "
                f"({pin.get('sha256')}); the manifest changed after the build, refusing to pull it"
            )
    report = TransferReport()
    already = _retire_stale_local(dest / MANIFEST, data)
    entries = manifest.listed_files()
    with _bar(sum(e.bytes for e in entries), manifest.dataset or dest.name, progress) as bar:
        for entry in entries:
            target = dest / entry.file
            source = join(url, entry.file)
            if target.is_file() and file_digest(target) == (entry.bytes, entry.sha256):
                report.skipped.append(str(target))
                bar.update(entry.bytes)
                continue
            fetch(source, target, sha256=entry.sha256, size=entry.bytes,
                  storage_options=storage_options, progress=bar, check=strict)
            report.copied.append(str(target))
            report.bytes_copied += entry.bytes
    if already:
        report.skipped.append(str(dest / MANIFEST))
    else:
        before_publish()
        atomic_write_bytes(dest / MANIFEST, data, durable=False)
        report.copied.append(str(dest / MANIFEST))
        report.bytes_copied += len(data)
    return report


def pull(url: str, dest: str | os.PathLike, storage_options: dict | None = None,
         progress: bool = True, strict: bool = True) -> TransferReport:
    """Pull a dataset folder or a whole build root from ``url`` into ``dest`` (held meanwhile:
    a second pull or a build writing there is refused)."""
    dest = Path(dest)
    lock = FolderLock(dest, command="pull")
    lock.acquire()
    try:
        return _pull(url, dest, storage_options, progress, strict, lock)
    finally:
        lock.release()


def _pull(url: str, dest: Path, storage_options: dict | None, progress: bool, strict: bool,
          lock: FolderLock) -> TransferReport:
    if exists(join(url, MANIFEST), storage_options):
        return pull_dataset(url, dest, storage_options, progress, strict, before_publish=lock.check)
    if not exists(join(url, BUILD_JSON), storage_options):
        raise MissingInputError(f"{url}: no {MANIFEST} (a dataset) or {BUILD_JSON} (a build root) there")
    build, data = read_build(url, storage_options)
    report = TransferReport()
    already = _retire_stale_local(dest / BUILD_JSON, data)
    pins = build.get("manifests") if isinstance(build.get("manifests"), dict) else {}
    for name in build["datasets"]:
        pin = pins.get(name) if isinstance(pins.get(name), dict) else None
        report.add(pull_dataset(join(url, *name.split("/")), dest / name, storage_options, progress, strict, pin,
                                before_publish=lock.check))
    if already:
        report.skipped.append(str(dest / BUILD_JSON))
    else:
        lock.check()
        atomic_write_bytes(dest / BUILD_JSON, data, durable=False)
        report.copied.append(str(dest / BUILD_JSON))
        report.bytes_copied += len(data)
    return report


# ----------------------------------------------------------------------------- local copies


@contextlib.contextmanager
def local_copy(url: str, cache: str | os.PathLike | None = None, storage_options: dict | None = None,
               progress: bool = False) -> Iterator[Path]:
    """A local folder holding what the dataset or build root at ``url`` lists, for a checker.

    Files are fetched whatever their checksum (the checker reports mismatches); files in the copy
    that the manifests do not list are removed, so they cannot be blamed on ``url``. With ``cache``
    the copy is kept under ``cache/<hash of url>`` and refreshed incrementally; without it, it lives
    in a temporary folder for the duration of the ``with`` block.
    """
    tmp = None
    if cache is None:
        tmp = tempfile.mkdtemp(prefix="lcprep-copy-")
        dest = Path(tmp)
    else:
        dest = Path(cache) / hashlib.sha256(str(url).rstrip("/").encode()).hexdigest()[:16]
    try:
        pull(url, dest, storage_options, progress=progress, strict=False)
        _prune(dest)
        yield dest
    finally:
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)


def _prune(root: Path) -> None:
    folders = [root] if (root / MANIFEST).is_file() else [
        root / name for name in read_build(str(root))[0]["datasets"]
    ]
    for folder in folders:
        keep = {e.file for e in load_manifest(folder).listed_files()} | {MANIFEST}
        for p in folder.iterdir():
            if p.is_file() and p.name not in keep:
                p.unlink()


# ----------------------------------------------------------------------------- builds to a URL


def staging_for(url: str, staging: str | os.PathLike | None = None) -> tuple[Path, bool]:
    """(local folder a build for ``url`` is made in, whether it is a default one to remove after).

    The default is the same folder for the same URL (under the system temp folder), so that
    ``--resume`` after an interruption finds the units already done.
    """
    if staging is not None:
        return Path(staging), False
    tag = hashlib.sha256(str(url).rstrip("/").encode()).hexdigest()[:16]
    return Path(tempfile.gettempdir()) / f"lcprep-staging-{tag}", True


def publish(staging: Path, url: str, remove_after: bool, progress: bool = True) -> TransferReport:
    """Push a finished build from its staging folder to ``url`` (resumable, manifests last)."""
    report = push(staging, url, progress=progress)
    if remove_after:
        shutil.rmtree(staging, ignore_errors=True)
    return report
