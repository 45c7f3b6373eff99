"""Safe reading of a dataset's shards: tar members into memory, never extracted.

Reading a stranger's shards is safe here: tar members are read into memory and never extracted,
only the member types of the sample contract are accepted (no pickle, no ``.pth``), and oversized
or malformed members are rejected with an error naming shard and member.
"""

from __future__ import annotations

import os
import re
import tarfile
from collections.abc import Iterable, Iterator
from typing import BinaryIO

from lcprep.errors import IntegrityError, MissingInputError
from lcprep.io.urls import as_lcprep_error, is_url, open_url

DEFAULT_MAX_MEMBER_BYTES = 256 * 1024 * 1024


def member_cap(horizon: object, size: object) -> int:
    """The largest member a sample of a dataset with this horizon and frame size can need: its
    frames stored raw (npy, the largest codec) plus headers. Readers that know the manifest refuse
    bigger members before reading them; never above DEFAULT_MAX_MEMBER_BYTES."""
    if not isinstance(horizon, int) or not isinstance(size, int) or horizon < 1 or size < 1:
        return DEFAULT_MAX_MEMBER_BYTES
    return min(DEFAULT_MAX_MEMBER_BYTES, horizon * size * size * 3 + (1 << 16))

# Member types of the sample contract (lcprep/format/sample.py). Anything else is refused unread.
ALLOWED_MEMBERS: frozenset[str] = frozenset(
    {"rgb.jpg", "rgb.png", "rgb.npy", "flow.npy", "flow.png", "cls", "json"}
)
_SAFE_KEY = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_-]{0,199}$")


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
                raise IntegrityError(f"{shard}: member {member.name!r} is not a regular file (links, folders and "
                                     "devices are refused)")
            if member.issparse():
                # A GNU sparse member stores a map of holes: a few KB in the tar read back as
                # hundreds of MB of zeros. lcprep never writes one; refused before it is read.
                raise IntegrityError(f"{shard}: member {member.name!r} is a sparse file "
                                     "(refused: it expands when read)")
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
