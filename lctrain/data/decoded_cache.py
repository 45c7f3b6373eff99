"""``--decoded-cache DIR``: every shard's decoded uint8 frames and flow codes, memory-mapped.

Decoding (JPEG/PNG filmstrips) is the loader's whole cost, and a grid decodes the same few
datasets again for every cell, seed and epoch. The cache decodes each shard once and keeps

    DIR/lctrain-decoded-v1/<shard sha256>/rgb.u8      (n, N, S, S, 3) uint8, C order
                                          flow.u8     (n, N-1, S, S, 2) uint8 flow codes
                                          index.json  keys, labels, flow bounds, sample json, shapes

- **Never stale**: an entry is named by the manifest's sha256 of its shard, which fit and eval
  check against the file before anything reads it; a rebuilt shard has another digest and so
  another entry. Entries are shared by every dataset, cell, epoch and reader that uses the shard.
- **Written once, atomically**: the first reader of a shard takes an exclusive lock
  (``<sha256>.lock``), writes the entry into a temporary folder and renames it into place, so
  an entry appears whole or not at all; concurrent readers and ranks wait on the lock and then
  map the finished files read-only. A killed writer leaves only a temporary folder, removed by
  the next writer.
- **Checked when opened**: the index's format, digest and sample count must match the manifest,
  its shapes must be the manifest's horizon and size, and each file's size must equal its
  declared shape before it is mapped.
- **Checked as read**: the index holds a 64-bit xxh3 digest of every stored frame and flow
  field, and a reader checks those of the frames and fields its model reads, each time it reads
  them (a disjoint net reads 1 frame and L fields of the window). A flipped or zeroed byte in
  ``rgb.u8``/``flow.u8`` is one line naming the entry, the sample and the frame, never served;
  deleting the entry makes the next reader rebuild it from the shard. Per frame rather than per
  entry because a digest of the whole entry on first open is a pass over every byte per
  process, and DataLoader workers are new processes every epoch; xxh3 rather than CRC-32
  because it is ~4x faster (CRC-32 of the frames read cost 8-10 % of the cached loader's time,
  xxh3 a few %; docs/performance.md).
- **Hostile samples refused before decoding**: the writer decodes each member with the manifest's
  size and horizon (as the streaming reader does), so a sample whose json and image headers agree
  on a size the manifest does not vouch for is refused from its headers and never allocated or
  written. Such a sample keeps its place in the entry as a zero row with its one-line error, and
  a reader meets it where the stream would have: it stops on it, or with ``--skip-bad-samples``
  skips it and counts it, exactly as without the cache.

Only the stored bytes are cached: horizon slicing, stream selection and augmentation still run
per sample, per epoch, so a run gives the same results with and without the cache.
"""

from __future__ import annotations

import fcntl
import json
import os
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import xxhash

from lcprep.errors import IntegrityError
from lcprep.format import (
    CodedSample,
    SampleError,
    decode_coded,
    member_cap,
    safe_tarfile_to_samples,
)

from .manifest import ShardInfo

FORMAT = "lctrain-decoded-cache"
VERSION = 2  # v2: an xxh3 digest per frame and flow field (v1 entries, without them, are not read)
FOLDER = f"lctrain-decoded-v{VERSION}"
_digest = xxhash.xxh3_64_intdigest  # of one frame or field (C-contiguous uint8)
MAX_SIDE = 4096  # sanity bound on a stored frame side / window length read from an index


@dataclass(frozen=True)
class CachedShard:
    """One shard's samples, frames and flow codes mapped read-only from the cache."""

    sha256: str
    keys: list[str]
    labels: list[int]
    bounds: list[float]
    metas: list[dict[str, Any]]
    rgb: np.ndarray  # (n, N, S, S, 3) uint8, mapped read-only
    flow: np.ndarray  # (n, N-1, S, S, 2) uint8, mapped read-only
    url: str = ""  # the shard as this reader names it (in errors)
    errors: tuple[str | None, ...] = ()  # per sample: why it was refused when written, or None
    rgb_digest: list[list[int]] | None = None  # (n, N) xxh3-64 of each stored frame
    flow_digest: list[list[int]] | None = None  # (n, N-1) xxh3-64 of each stored flow field
    folder: Path | None = None

    def __len__(self) -> int:
        return len(self.keys)

    def sample(self, i: int, frames=None, fields=None) -> CodedSample:
        """Sample i, with the digests of its frames ``frames`` and flow fields ``fields`` (indices
        into the stored window; None: all) checked; a damaged one is an IntegrityError naming the
        entry. A sample refused when the entry was written raises its SampleError here."""
        if self.errors and self.errors[i] is not None:
            raise SampleError(self.url, self.keys[i], self.errors[i])
        if self.rgb_digest is not None and self.flow_digest is not None:
            self._check(i, "rgb.u8", "frame", self.rgb[i], self.rgb_digest[i], frames)
            self._check(i, "flow.u8", "flow field", self.flow[i], self.flow_digest[i], fields)
        return CodedSample(key=self.keys[i], rgb=self.rgb[i], flow_codes=self.flow[i], flow_bound=self.bounds[i],
                           label=self.labels[i], meta=self.metas[i])

    def _check(self, i: int, name: str, what: str, window: np.ndarray, digests: list[int], which) -> None:
        for j in range(len(window)) if which is None else which:
            if _digest(window[j]) != digests[j]:
                raise IntegrityError(
                    f"{self.folder / name if self.folder else name}: sample {self.keys[i]} {what} {int(j)} does not "
                    f"match its digest: the decoded-cache entry is damaged; delete {self.folder} and it is rebuilt "
                    f"from the shard"
                )


class DecodedCache:
    def __init__(self, root: str | os.PathLike):
        self.root = Path(root) / FOLDER

    def entry_dir(self, shard: ShardInfo) -> Path:
        return self.root / shard.sha256

    def open(self, shard: ShardInfo, *, size: int, n_frames: int) -> CachedShard:
        """The shard's entry, decoding the shard into the cache first if no reader has yet.

        ``size`` and ``n_frames`` are the manifest's (its size and horizon): every sample is
        checked against them before it is decoded, as the streaming reader checks it."""
        if len(shard.sha256) != 64 or not all(c in "0123456789abcdef" for c in shard.sha256):
            raise IntegrityError(f"{shard.file}: the manifest gives no sha256 for it, so it cannot be cached")
        if not (1 <= size <= MAX_SIDE and 2 <= n_frames <= MAX_SIDE):
            raise IntegrityError(f"{shard.file}: the manifest's size {size} / horizon {n_frames} are out of range "
                                 f"(1..{MAX_SIDE} / 2..{MAX_SIDE})")
        final = self.entry_dir(shard)
        if not (final / "index.json").is_file():
            self.root.mkdir(parents=True, exist_ok=True)
            with open(self.root / f"{shard.sha256}.lock", "a+b") as lock:
                fcntl.flock(lock, fcntl.LOCK_EX)
                if not (final / "index.json").is_file():
                    self._write(shard, final, size, n_frames)
        return _load(final, shard, size, n_frames)

    def _write(self, shard: ShardInfo, final: Path, size: int, n_frames: int) -> None:
        for stale in self.root.glob(f".{shard.sha256}.*.tmp"):  # left by a killed writer (we hold the lock)
            shutil.rmtree(stale, ignore_errors=True)
        tmp = self.root / f".{shard.sha256}.{os.getpid()}.tmp"
        tmp.mkdir()
        rgb_shape, flow_shape = [n_frames, size, size, 3], [n_frames - 1, size, size, 2]
        try:
            index: dict[str, Any] = {"format": FORMAT, "format_version": VERSION, "shard": shard.file,
                                     "shard_sha256": shard.sha256, "samples": [], "rgb_shape": rgb_shape,
                                     "flow_shape": flow_shape}
            with open(tmp / "rgb.u8", "wb") as frgb, open(tmp / "flow.u8", "wb") as fflow:
                # The streaming reader's member cap: an oversize member is refused unread.
                for raw in safe_tarfile_to_samples([{"url": shard.url}], max_member_bytes=member_cap(n_frames, size)):
                    try:
                        # The manifest's size and horizon: a bomb is refused from its headers.
                        c = decode_coded(raw, size=size, n_frames=n_frames)
                    except SampleError as exc:
                        # Kept in place (zero row + its error) so that readers meet it where the
                        # stream would have and stop or skip exactly as without the cache.
                        frgb.write(bytes(int(np.prod(rgb_shape))))
                        fflow.write(bytes(int(np.prod(flow_shape))))
                        index["samples"].append({"key": exc.key, "error": exc.why, "rgb_xxh3": [], "flow_xxh3": []})
                        continue
                    shapes = [list(c.rgb.shape), list(c.flow_codes.shape)]
                    if shapes != [rgb_shape, flow_shape]:  # decode_coded checked them: a guard, not a path
                        raise IntegrityError(f"{shard.file}: sample {c.key} has frames {shapes[0]} / flow {shapes[1]}, "
                                             f"the manifest's size and horizon give {rgb_shape} / {flow_shape}")
                    rgb = np.ascontiguousarray(c.rgb, dtype=np.uint8)
                    flow = np.ascontiguousarray(c.flow_codes, dtype=np.uint8)
                    frgb.write(rgb.tobytes())
                    fflow.write(flow.tobytes())
                    index["samples"].append({"key": c.key, "label": c.label, "bound": c.flow_bound, "meta": c.meta,
                                             "rgb_xxh3": [_digest(f) for f in rgb],
                                             "flow_xxh3": [_digest(f) for f in flow]})
                for f in (frgb, fflow):
                    f.flush()
                    os.fsync(f.fileno())
            (tmp / "index.json").write_text(json.dumps(index, sort_keys=True, separators=(",", ":")))
            os.replace(tmp, final)  # the entry appears whole or not at all
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise


def _shape(value: Any, rank: int, where: Path) -> tuple[int, ...]:
    if (not isinstance(value, list) or len(value) != rank
            or not all(isinstance(v, int) and 0 <= v <= MAX_SIDE for v in value[1:]) or not isinstance(value[0], int)):
        raise IntegrityError(f"{where}: shape {value!r} is not {rank} non-negative integers; delete the entry")
    return tuple(value)


def _load(folder: Path, shard: ShardInfo, size: int, n_frames: int) -> CachedShard:
    where = folder / "index.json"
    try:
        index = json.loads(where.read_text())
    except (OSError, ValueError) as exc:
        raise IntegrityError(f"{where}: unreadable decoded-cache index ({exc}); delete {folder}") from None
    if not isinstance(index, dict) or index.get("format") != FORMAT or index.get("format_version") != VERSION:
        raise IntegrityError(f"{where}: not a {FORMAT} v{VERSION} index; delete {folder}")
    samples = index.get("samples")
    if index.get("shard_sha256") != shard.sha256 or not isinstance(samples, list) or len(samples) != shard.samples:
        raise IntegrityError(f"{where}: holds {len(samples) if isinstance(samples, list) else '?'} samples of shard "
                             f"{str(index.get('shard_sha256'))[:12]}..., the manifest has {shard.samples} in "
                             f"{shard.sha256[:12]}...; delete {folder}")
    n = len(samples)
    if n == 0:
        empty = np.zeros((0, 1, 1, 1, 1), dtype=np.uint8)
        return CachedShard(shard.sha256, [], [], [], [], empty, empty, shard.url)
    rgb_shape = _shape(index.get("rgb_shape"), 4, where)
    flow_shape = _shape(index.get("flow_shape"), 4, where)
    want_shapes = ((n_frames, size, size, 3), (n_frames - 1, size, size, 2))
    if (rgb_shape, flow_shape) != want_shapes:
        raise IntegrityError(f"{where}: holds frames {list(rgb_shape)} / flow {list(flow_shape)}, the manifest's "
                             f"size {size} and horizon {n_frames} give {list(want_shapes[0])} / "
                             f"{list(want_shapes[1])}; delete {folder}")
    arrays = []
    for name, shape in (("rgb.u8", rgb_shape), ("flow.u8", flow_shape)):
        path = folder / name
        want = n * int(np.prod(shape))
        if not path.is_file() or path.stat().st_size != want:
            raise IntegrityError(f"{path}: expected {want} bytes for {n} x {list(shape)} uint8; delete {folder}")
        # A plain ndarray view of the mapping (it keeps the map open): np.memmap's own indexing
        # and view bookkeeping cost more per sample than the bytes a sample reads.
        arrays.append(np.asarray(np.memmap(path, dtype=np.uint8, mode="r", shape=(n, *shape))))
    try:
        keys = [str(s["key"]) for s in samples]
        errors = tuple(None if "error" not in s else str(s["error"]) for s in samples)
        labels = [int(s["label"]) if e is None else -1 for s, e in zip(samples, errors, strict=True)]
        bounds = [float(s["bound"]) if e is None else 0.0 for s, e in zip(samples, errors, strict=True)]
        metas = [s["meta"] if e is None else {} for s, e in zip(samples, errors, strict=True)]
        # A refused sample's zero row is never served: its digests are never looked at.
        rgb_digest = np.array([s["rgb_xxh3"] if e is None else [0] * rgb_shape[0]
                               for s, e in zip(samples, errors, strict=True)], dtype=np.uint64)
        flow_digest = np.array([s["flow_xxh3"] if e is None else [0] * flow_shape[0]
                                for s, e in zip(samples, errors, strict=True)], dtype=np.uint64)
    except (KeyError, TypeError, ValueError, OverflowError):
        raise IntegrityError(f"{where}: a sample entry lacks key, label, bound, meta or digests; "
                             f"delete {folder}") from None
    if rgb_digest.shape != (n, rgb_shape[0]) or flow_digest.shape != (n, flow_shape[0]):
        raise IntegrityError(f"{where}: digest lists do not match the shapes; delete {folder}")
    return CachedShard(shard.sha256, keys, labels, bounds, metas, arrays[0], arrays[1], shard.url,
                       errors if any(e is not None for e in errors) else (), rgb_digest.tolist(), flow_digest.tolist(),
                       folder)
