"""Datasets at a URL: s3://, gs://, https://, file:// or a plain path, read through fsspec.

The manifest is fetched first; every shard a reader asks for is copied into a local cache and its
sha256 checked against the manifest before a single sample of it is handed out. A mismatch is an
:class:`~lcprep.errors.IntegrityError` naming the shard, never a silent read.

Reading a stranger's shards is safe here: file names from a manifest must be single plain path
components (they cannot leave the cache directory), tar members are read into memory and never
extracted, only the member types of the sample contract are accepted (no pickle, no ``.pth``), and
oversized or malformed members are rejected with an error naming shard and member.

S3-compatible stores are configured the usual way (``AWS_ACCESS_KEY_ID``, ``AWS_SECRET_ACCESS_KEY``,
``AWS_ENDPOINT_URL`` for MinIO/Ceph/...), or with ``storage_options`` passed to fsspec.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import shutil
import subprocess
import tarfile
import tempfile
import weakref
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, BinaryIO

from fsspec.core import url_to_fs

from lcprep.errors import FormatError, IntegrityError, LcprepError, MissingInputError

MANIFEST = "manifest.json"
BUILD_JSON = "build.json"
MAX_JSON_BYTES = 64 * 1024 * 1024  # a manifest of a million shards is ~150 MB; ours are far smaller
DEFAULT_MAX_MEMBER_BYTES = 256 * 1024 * 1024
CHUNK = 1 << 20

# Member types of the sample contract (lcprep/sample.py). Anything else is refused unread.
ALLOWED_MEMBERS: frozenset[str] = frozenset(
    {"rgb.jpg", "rgb.png", "rgb.npy", "flow.npy", "flow.png", "cls", "json"}
)
_SAFE_COMPONENT = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,199}$")
_SAFE_KEY = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_-]{0,199}$")
_HEX64 = re.compile(r"^[0-9a-f]{64}$")


class RemoteError(LcprepError):
    """A URL cannot be read or written (not found, refused, no permission)."""


# ----------------------------------------------------------------------------- URLs and files


def is_url(location: str | os.PathLike) -> bool:
    return "://" in str(location) or is_pipe(location)


def is_pipe(location: str | os.PathLike) -> bool:
    """``pipe:CMD``: WebDataset's convention for "the bytes a shell command prints" (the user's own
    command, e.g. ``pipe:curl -sf https://host/ds``; file names appended to it are checked safe)."""
    return str(location).startswith("pipe:")


def join(base: str | os.PathLike, *names: str) -> str:
    """Child of a URL or a path; URLs keep their scheme and always use ``/``."""
    if not is_url(base):
        return str(Path(base, *names))
    return "/".join([str(base).rstrip("/"), *[n.strip("/") for n in names]])


def filesystem(location: str | os.PathLike, storage_options: dict | None = None):
    """(fsspec filesystem, path inside it) for a URL or a local path."""
    try:
        return url_to_fs(str(location), **(storage_options or {}))
    except (ImportError, ValueError) as exc:
        # fsspec raises ImportError for a scheme whose package (s3fs, gcsfs, aiohttp) is missing.
        raise RemoteError(f"{location}: cannot open this kind of location: {exc}") from exc


def is_local_fs(fs) -> bool:
    protocol = fs.protocol if isinstance(fs.protocol, tuple) else (fs.protocol,)
    return "file" in protocol or "local" in protocol


def is_http_fs(fs) -> bool:
    protocol = fs.protocol if isinstance(fs.protocol, tuple) else (fs.protocol,)
    return "http" in protocol or "https" in protocol


def _open_read(fs, path: str) -> BinaryIO:
    # Plain web servers often ignore Range; a streaming file (block_size=0) never needs it.
    kwargs: dict[str, Any] = {"block_size": 0} if is_http_fs(fs) else {}
    return fs.open(path, "rb", **kwargs)


class _PipeReader:
    """Read the standard output of a ``pipe:`` command; a failed command is an error on close."""

    def __init__(self, url: str):
        self.url = url
        self.proc = subprocess.Popen(url[len("pipe:"):], shell=True, stdout=subprocess.PIPE)

    def read(self, n: int = -1) -> bytes:
        return self.proc.stdout.read(n)

    def close(self, failed: bool = False) -> None:
        if self.proc.poll() is None and not failed:
            self.proc.stdout.read(1 << 20)  # tar padding a reader left; lets the command finish
        self.proc.stdout.close()
        if failed and self.proc.poll() is None:
            self.proc.kill()
        rc = self.proc.wait()
        if rc != 0 and not failed:
            raise RemoteError(f"{self.url}: the command exited with status {rc}")

    def __enter__(self) -> _PipeReader:
        return self

    def __exit__(self, exc_type, *exc) -> None:
        self.close(failed=exc_type is not None)


def open_url(url: str, storage_options: dict | None = None) -> BinaryIO:
    """A binary stream of the object at ``url`` (fsspec URL, local path or ``pipe:`` command)."""
    if is_pipe(url):
        return _PipeReader(str(url))  # type: ignore[return-value]
    fs, path = filesystem(url, storage_options)
    return _open_read(fs, path)


def as_lcprep_error(url: str, exc: Exception) -> LcprepError:
    if isinstance(exc, LcprepError):
        return exc
    if isinstance(exc, FileNotFoundError):
        return MissingInputError(f"{url}: not found")
    if isinstance(exc, PermissionError):
        return RemoteError(f"{url}: permission denied ({exc})")
    return RemoteError(f"{url}: {type(exc).__name__}: {exc}")


def exists(url: str, storage_options: dict | None = None) -> bool:
    fs, path = filesystem(url, storage_options)
    try:
        if not is_local_fs(fs):
            fs.invalidate_cache(path)
        return bool(fs.exists(path))
    except FileNotFoundError:
        return False
    except Exception as exc:  # network errors of any client library
        raise as_lcprep_error(url, exc) from exc


def remote_size(url: str, storage_options: dict | None = None) -> int | None:
    """Size in bytes of the object at ``url``, or None when it does not exist."""
    fs, path = filesystem(url, storage_options)
    try:
        if not is_local_fs(fs):
            fs.invalidate_cache(path)
        info = fs.info(path)
    except FileNotFoundError:
        return None
    except Exception as exc:
        raise as_lcprep_error(url, exc) from exc
    size = info.get("size")
    return None if size is None else int(size)


def read_bytes(url: str, max_bytes: int = MAX_JSON_BYTES, storage_options: dict | None = None) -> bytes:
    """The whole object at ``url``; more than ``max_bytes`` is an error, not a memory blow-up."""
    try:
        with open_url(url, storage_options) as f:
            data = f.read(max_bytes + 1)
    except Exception as exc:
        raise as_lcprep_error(url, exc) from exc
    if len(data) > max_bytes:
        raise IntegrityError(f"{url}: larger than the {max_bytes} bytes allowed for this file")
    return data


def file_digest(path: str | os.PathLike) -> tuple[int, str]:
    """(size, sha256 hex) of a local file."""
    h = hashlib.sha256()
    size = 0
    with open(path, "rb") as f:
        while chunk := f.read(CHUNK):
            h.update(chunk)
            size += len(chunk)
    return size, h.hexdigest()


def url_digest(url: str, storage_options: dict | None = None) -> tuple[int, str]:
    """(size, sha256 hex) of the object at ``url``, streamed."""
    h = hashlib.sha256()
    size = 0
    try:
        with open_url(url, storage_options) as f:
            while chunk := f.read(CHUNK):
                h.update(chunk)
                size += len(chunk)
    except Exception as exc:
        raise as_lcprep_error(url, exc) from exc
    return size, h.hexdigest()


def fetch(
    url: str,
    dest: str | os.PathLike,
    *,
    sha256: str,
    size: int,
    storage_options: dict | None = None,
    progress=None,
    check: bool = True,
) -> Path:
    """Copy ``url`` to ``dest`` and check it is exactly ``size`` bytes with digest ``sha256``.

    The copy goes to a temporary name beside ``dest`` and is renamed only once verified, so a
    half-fetched or tampered file never appears under the final name. ``progress`` (a tqdm bar or
    anything with ``update(n)``) is advanced by the bytes read. ``check=False`` keeps a file that
    does not match (at most ``size + 1`` bytes of it) for a checker that reports the difference.
    """
    dest = Path(dest)
    dest.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{dest.name}.", suffix=".part", dir=dest.parent)
    h = hashlib.sha256()
    got = 0
    try:
        with os.fdopen(fd, "wb") as out:
            try:
                with open_url(url, storage_options) as f:
                    while chunk := f.read(CHUNK):
                        got += len(chunk)
                        if got > size and not check:
                            chunk = chunk[: len(chunk) - (got - size - 1)]
                            got = size + 1
                            h.update(chunk)
                            out.write(chunk)
                            break
                        if got > size:
                            raise IntegrityError(
                                f"{url}: longer than the {size} bytes the manifest lists; refusing to use it"
                            )
                        h.update(chunk)
                        out.write(chunk)
                        if progress is not None:
                            progress.update(len(chunk))
            except LcprepError:
                raise
            except Exception as exc:
                raise as_lcprep_error(url, exc) from exc
        if got != size and check:
            raise IntegrityError(f"{url}: {got} bytes, the manifest lists {size}; refusing to use it")
        digest = h.hexdigest()
        if digest != sha256 and check:
            raise IntegrityError(
                f"{url}: sha256 {digest} does not match the manifest's {sha256}; refusing to use it"
            )
        os.replace(tmp, dest)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return dest


# ----------------------------------------------------------------------------- manifests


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


# ----------------------------------------------------------------------------- safe tar reading


def _safe_member_name(name: str, shard: str) -> tuple[str, str]:
    """(key, member type) of a tar member name; anything that could leave a folder is refused."""
    if (
        not name
        or name.startswith(("/", "\\"))
        or "\\" in name
        or "\x00" in name
        or ".." in name.split("/")
        or re.match(r"^[A-Za-z]:", name)
    ):
        raise IntegrityError(f"{shard}: member name {name!r} escapes the dataset folder; refusing to read the shard")
    if "/" in name:
        raise IntegrityError(f"{shard}: member name {name!r} has a folder; lcprep sample keys have none")
    key, dot, ext = name.partition(".")
    if not dot or not _SAFE_KEY.match(key):
        raise IntegrityError(f"{shard}: member name {name!r} is not KEY.TYPE with a plain key")
    if ext not in ALLOWED_MEMBERS:
        raise IntegrityError(
            f"{shard}: member {name!r} has type {ext!r}, which lcprep never decodes "
            f"(accepted: {', '.join(sorted(ALLOWED_MEMBERS))}); refusing to read the shard"
        )
    return key, ext


def _complete(sample: dict, shard: str) -> dict:
    kinds = {k.split(".", 1)[0] for k in sample if not k.startswith("__")}
    missing = {"rgb", "flow", "cls", "json"} - kinds
    if missing:
        raise IntegrityError(f"{shard}: sample {sample['__key__']!r} lacks member(s) {', '.join(sorted(missing))}")
    return sample


def iter_tar_samples(
    path: str | os.PathLike, *, max_member_bytes: int = DEFAULT_MAX_MEMBER_BYTES, name: str | None = None,
    storage_options: dict | None = None,
) -> Iterator[dict]:
    """Samples (``{"__key__", "__url__", member type: bytes}``) of one shard, read as a stream.

    ``path`` is a local file (verified by :class:`RemoteDataset`) or a URL read as it comes.
    Nothing is extracted to disk. Only regular-file members with contract types are read; links,
    folders, devices, escaping names, oversize members, repeated members and samples split across
    the tar are errors naming the shard and the member.
    """
    shard = name or str(path)
    if is_url(path):
        try:
            raw = open_url(str(path), storage_options)
        except Exception as exc:
            raise as_lcprep_error(str(path), exc) from exc
    else:
        try:
            raw = open(path, "rb")  # noqa: SIM115 - closed below, with the tar
        except FileNotFoundError:
            raise MissingInputError(f"{shard}: not found") from None
    with raw:
        yield from _tar_stream_samples(raw, shard, max_member_bytes)


def _tar_stream_samples(raw: BinaryIO, shard: str, max_member_bytes: int) -> Iterator[dict]:
    try:
        tf = tarfile.open(fileobj=raw, mode="r|")  # noqa: SIM115 - closed below; plain tar only, no decompressor
    except (tarfile.TarError, OSError) as exc:
        raise IntegrityError(f"{shard}: not a readable tar ({exc})") from exc
    done: set[str] = set()
    current: dict | None = None
    with tf:
        while True:
            try:
                member = tf.next()
            except (tarfile.TarError, EOFError, OSError) as exc:
                raise IntegrityError(f"{shard}: malformed tar after {len(done)} samples ({exc})") from exc
            if member is None:
                break
            key, ext = _safe_member_name(member.name, shard)
            if not member.isreg():
                raise IntegrityError(f"{shard}: member {member.name!r} is not a regular file (links, folders and devices are refused)")
            if member.size > max_member_bytes:
                raise IntegrityError(
                    f"{shard}: member {member.name!r} is {member.size} bytes, over the limit of {max_member_bytes}"
                )
            if current is not None and key != current["__key__"]:
                done.add(current["__key__"])
                yield _complete(current, shard)
                current = None
            if current is None:
                if key in done:
                    raise IntegrityError(f"{shard}: members of sample {key!r} are not stored together")
                current = {"__key__": key, "__url__": shard}
            if ext in current:
                raise IntegrityError(f"{shard}: sample {key!r} has member {ext!r} twice")
            try:
                f = tf.extractfile(member)
                data = f.read() if f is not None else b""
            except (tarfile.TarError, EOFError, OSError) as exc:
                raise IntegrityError(f"{shard}: member {member.name!r} cannot be read ({exc})") from exc
            if len(data) != member.size:
                raise IntegrityError(f"{shard}: member {member.name!r} is truncated")
            current[ext] = data
    if current is not None:
        yield _complete(current, shard)


def safe_tarfile_to_samples(src: Iterable[dict], max_member_bytes: int = DEFAULT_MAX_MEMBER_BYTES) -> Iterator[dict]:
    """WebDataset pipeline stage: ``{"url": local verified path}`` dicts in, raw samples out.

    A drop-in for ``webdataset.tarfile_to_samples()`` with the checks of :func:`iter_tar_samples`.
    """
    for item in src:
        url = item["url"]
        yield from iter_tar_samples(url, max_member_bytes=max_member_bytes, name=str(url))


# ----------------------------------------------------------------------------- datasets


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

    def iter_shard_paths(self, split: str | None = None, progress=None) -> Iterator[Path]:
        """Like :meth:`shard_paths`, but each shard is fetched only when the consumer reaches it."""
        for s in self.shards(split):
            yield self.local_path(s.file, progress)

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


__all__ = [
    "ALLOWED_MEMBERS",
    "RemoteDataset",
    "RemoteError",
    "ShardRef",
    "check_manifest",
    "exists",
    "fetch",
    "file_digest",
    "filesystem",
    "is_url",
    "iter_tar_samples",
    "join",
    "listed_files",
    "open_dataset",
    "read_build",
    "read_manifest",
    "safe_tarfile_to_samples",
    "url_digest",
]
