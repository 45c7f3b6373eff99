"""The packer: unit outputs -> deterministic, atomically written WebDataset shards.

Work units (lcprep.pipeline.units) append encoded samples to a *unit blob* (members back to back) and an
index (key, split, label, member offsets). The packer then lays the samples of one (scale, TTE)
dataset out over shards:

* order: ``sha256(f"{seed}:{key}")`` ascending, per split, so neighbouring windows of one vehicle
  land far apart and the order never depends on how the work was cut into units or workers;
* count: enough shards for the sample and byte caps, and never fewer than ``min_shards`` per split
  when the split has that many samples (one shard per reader for that many readers); samples are
  dealt evenly (shard sizes differ by at most one sample);
* bytes: plain ustar, members of a sample sorted by name, mtime 0, uid/gid 0, no user names, mode
  0444: the same samples give the same bytes;
* atomicity: every file is written to a temp name in the same folder, fsynced (done-markers
  excepted: a resume re-hashes the shard they vouch for) and ``os.replace``d; the folder is
  fsynced once its shards are all in place.

Writes go through :mod:`lcprep.io.store`, to a local folder (its ``atomic_write``) or to an object
store (local temp file, then one upload). The unit blobs themselves are :mod:`lcprep.pipeline.blobs`.
"""

from __future__ import annotations

import hashlib
import json
import math
import tarfile
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, BinaryIO

from lcprep.format.manifest import ShardEntry
from lcprep.format.names import SPLITS, shard_name
from lcprep.io.store import open_store
from lcprep.pipeline.blobs import BlobReader, Entry

TAR_MODE = 0o444


# ------------------------------------------------------------------------------ layout


def order_key(seed: int, key: str) -> str:
    """Sort key of a sample: a seeded hash, so order mixes vehicles but never changes by itself."""
    return hashlib.sha256(f"{int(seed)}:{key}".encode()).hexdigest()


def shard_count(n: int, nbytes: int, max_samples: int, max_bytes: int, min_shards: int) -> int:
    """Shards for one split of ``n`` samples and ``nbytes`` bytes."""
    if n == 0:
        return 0
    k = max(math.ceil(n / max(1, max_samples)), math.ceil(nbytes / max(1, max_bytes)), 1)
    if n >= min_shards:
        k = max(k, min_shards)
    return min(k, n)


@dataclass(frozen=True)
class ShardPlan:
    split: str
    index: int
    entries: tuple[Entry, ...]

    @property
    def file(self) -> str:
        return shard_name(self.split, self.index)


def layout(
    entries: Iterable[Entry], seed: int, max_samples: int, max_bytes: int, min_shards: int
) -> list[ShardPlan]:
    """Assign samples of one dataset to shards: seeded order, even deal, caps respected."""
    by_split: dict[str, list[Entry]] = {s: [] for s in SPLITS}
    seen: set[str] = set()
    for e in entries:
        if e.key in seen:
            raise ValueError(f"sample key {e.key} appears twice in dataset {e.dataset}")
        seen.add(e.key)
        by_split[e.split].append(e)
    plans: list[ShardPlan] = []
    for split in SPLITS:
        items = sorted(by_split[split], key=lambda e: order_key(seed, e.key))
        n = len(items)
        k = shard_count(n, sum(e.nbytes for e in items), max_samples, max_bytes, min_shards)
        while True:
            parts = [items[i * n // k : (i + 1) * n // k] for i in range(k)] if k else []
            too_big = any(sum(e.nbytes for e in p) > max_bytes and len(p) > 1 for p in parts)
            if not too_big or k >= n:
                break
            k += 1  # uneven sample sizes: one more shard until every shard fits the byte cap
        plans.extend(ShardPlan(split, i, tuple(p)) for i, p in enumerate(parts))
    return plans


# ------------------------------------------------------------------------------ tar


def _tarinfo(name: str, size: int) -> tarfile.TarInfo:
    info = tarfile.TarInfo(name)
    info.size = size
    info.mtime = 0
    info.mode = TAR_MODE
    info.uid = info.gid = 0
    info.uname = info.gname = ""
    info.type = tarfile.REGTYPE
    return info


def write_tar(f: BinaryIO, samples: Iterable[tuple[str, Sequence[tuple[str, bytes]]]]) -> int:
    """Write ``(key, [(member, bytes), ...])`` samples as a deterministic ustar; returns the count.

    The bytes are those ``tarfile`` writes for the same members (tested): its own ustar headers,
    data padded to 512-byte blocks, two zero blocks and zeros up to a 10240-byte record at the
    end. Members are written straight to ``f`` instead of through ``TarFile.addfile``, which
    copies every member through a file object (a fifth of the packing time).
    """
    n = offset = 0
    for key, members in samples:
        for member, data in sorted(members):
            header = _tarinfo(f"{key}.{member}", len(data)).tobuf(tarfile.USTAR_FORMAT, "utf-8", "surrogateescape")
            pad = -len(data) % tarfile.BLOCKSIZE
            f.write(header)
            f.write(data)
            if pad:
                f.write(tarfile.NUL * pad)
            offset += len(header) + len(data) + pad
        n += 1
    end = 2 * tarfile.BLOCKSIZE
    end += -(offset + end) % tarfile.RECORDSIZE
    f.write(tarfile.NUL * end)
    return n


class HashingWriter:
    """Passes writes on to ``f``, counting and hashing them: a shard's size and sha256 without
    reading it back."""

    def __init__(self, f: BinaryIO):
        self.f = f
        self.bytes = 0
        self.sha256 = hashlib.sha256()

    def write(self, data: bytes) -> int:
        self.f.write(data)
        self.sha256.update(data)
        self.bytes += len(data)
        return len(data)


class _ShardWrite:
    """Writes one planned shard and describes it from what was written (no second read)."""

    def __init__(self, plan: ShardPlan, reader: BlobReader):
        self.plan = plan
        self.reader = reader
        self.out: HashingWriter | None = None

    def write(self, f: BinaryIO) -> None:
        self.out = HashingWriter(f)
        write_tar(self.out, ((e.key, self.reader.members(e)) for e in self.plan.entries))

    def inspect(self, _path: Path) -> ShardEntry:
        assert self.out is not None, "inspect before write"
        p = self.plan
        return ShardEntry(p.file, p.split, len(p.entries), self.out.bytes, self.out.sha256.hexdigest())


def _marker(file: str) -> str:
    return f".{file}.done.json"


def pack(
    dataset_dir: str | Path | Any,
    plans: Sequence[ShardPlan],
    reader: BlobReader,
    resume: bool = False,
    progress: Callable[[int], None] | None = None,
) -> tuple[list[ShardEntry], int]:
    """Write the planned shards of one dataset; returns (shard infos, shards kept from a previous run).

    ``dataset_dir`` is a folder, a URL or a :mod:`lcprep.io.store` store. Each shard is committed
    (written atomically, or uploaded whole) before its done-marker. With ``resume`` a shard whose
    done-marker matches its plan and whose bytes still match the recorded size and sha256 is kept.
    """
    store = open_store(dataset_dir)
    store.makedirs()
    infos: list[ShardEntry] = []
    kept = 0
    for plan in plans:
        marker = _marker(plan.file)
        keys = [e.key for e in plan.entries]
        done_bytes = store.read_bytes(marker) if resume else None
        if done_bytes is not None:
            done = json.loads(done_bytes)
            info = ShardEntry.from_dict(done["shard"])
            if (
                done.get("keys") == keys
                and (info.file, info.split, info.samples) == (plan.file, plan.split, len(keys))
                and store.matches(plan.file, info.bytes, info.sha256)
            ):
                infos.append(info)
                kept += 1
                if progress:
                    progress(len(keys))
                continue

        job = _ShardWrite(plan, reader)
        info = store.write(plan.file, job.write, job.inspect)
        blob = json.dumps({"shard": info.to_dict(), "keys": keys}, sort_keys=True).encode()
        store.write_bytes(marker, blob, durable=False)
        infos.append(info)
        if progress:
            progress(len(keys))
    store.sync()
    return infos, kept


def remove_markers(dataset_dir: str | Path | Any) -> None:
    store = open_store(dataset_dir)
    for name in store.names():
        if name.startswith(".") and name.endswith(".done.json"):
            store.remove(name)


def iter_tar(path: str | Path) -> Iterator[tuple[str, bytes]]:
    """(member name, bytes) of a tar, in order: for tests and benchmarks."""
    with tarfile.open(path, "r") as tar:
        for m in tar:
            f = tar.extractfile(m)
            yield m.name, f.read() if f else b""
