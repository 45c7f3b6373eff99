"""Streaming shards into batches: seeded shard + sample shuffling, split by rank and by worker.

Every reader (one DataLoader worker of one rank) gets a disjoint slice of the epoch's shard
permutation, so across all processes each sample is read exactly once per epoch. The permutation
depends on (seed, epoch) only, so all ranks agree on it without talking. Samples are shuffled in a
bounded buffer of raw (still encoded) samples before decoding, which keeps memory per worker at
``shuffle_buffer`` encoded samples.
"""

from __future__ import annotations

import logging
import random
import zlib
from collections.abc import Callable, Iterable, Iterator
from typing import Any

import numpy as np
import torch
from torch.utils.data import DataLoader, IterableDataset, get_worker_info

from lcprep.errors import ConfigError, IntegrityError, LcprepError
from lcprep.format import CodedSample, Sample, SampleError, decode_coded
from lcprep.format import member_cap as _member_cap
from lcprep.format import safe_tarfile_to_samples as tarfile_samples  # no pickle, bounded members

from .manifest import DatasetInfo, ShardInfo

log = logging.getLogger(__name__)

Transform = Callable[[Sample | CodedSample, np.random.Generator], dict[str, Any]]

# The shuffle buffer holds encoded samples; besides its sample count it is bounded by their bytes,
# so that a shard of huge (valid-looking) members cannot hold GBs per worker.
SHUFFLE_BUFFER_BYTES = 64 * 1024 * 1024


def member_cap(info: DatasetInfo) -> int:
    """The largest member a sample of this dataset can need; the reader refuses bigger ones
    before reading them."""
    return _member_cap(info.horizon, info.size)


def _raw_bytes(raw: Any) -> int:
    """Bytes an item of the shuffle buffer holds: an encoded sample's members (a decoded-cache
    reference holds none: its arrays are memory-mapped)."""
    if not isinstance(raw, dict):
        return 0
    return sum(len(v) for v in raw.values() if isinstance(v, bytes | bytearray))


def bounded_shuffle(
    stream: Iterable[dict[str, Any]], rng: random.Random, max_items: int, max_bytes: int,
    size_of: Callable[[dict[str, Any]], int] = _raw_bytes,
) -> Iterator[dict[str, Any]]:
    """Buffer-shuffle ``stream`` holding at most ``max_items`` samples and, beyond one sample,
    at most ``max_bytes`` of them. With small samples (every real dataset) it draws exactly what
    the count-only buffer drew, so orders are unchanged."""
    buf: list[dict[str, Any]] = []
    held = 0
    for raw in stream:
        size = size_of(raw)
        if len(buf) < max_items and (not buf or held + size <= max_bytes):
            buf.append(raw)
            held += size
            continue
        i = rng.randrange(len(buf))
        held += size - size_of(buf[i])
        buf[i], raw = raw, buf[i]
        yield raw
        while len(buf) > 1 and held > max_bytes:  # a big sample came in: shrink to fit
            out = buf.pop(rng.randrange(len(buf)))
            held -= size_of(out)
            yield out
    rng.shuffle(buf)
    yield from buf


def epoch_shards(shards: list[ShardInfo], seed: int, epoch: int, shuffle: bool) -> list[ShardInfo]:
    """The epoch's shard order; identical on every rank and worker."""
    order = sorted(shards, key=lambda s: s.file)
    if shuffle:
        random.Random(f"shards/{seed}/{epoch}").shuffle(order)
    return order


def reader_shards(
    shards: list[ShardInfo], reader: int, readers: int, seed: int, epoch: int, shuffle: bool
) -> list[ShardInfo]:
    check_readers(len(shards), readers)
    return epoch_shards(shards, seed, epoch, shuffle)[reader::readers]


def check_readers(n_shards: int, readers: int, what: str = "split") -> None:
    if n_shards < readers:
        raise ConfigError(
            f"the {what} has {n_shards} shard(s) but {readers} readers (ranks x workers) would read it: "
            f"every reader needs at least one shard; lower --workers or the number of processes, "
            f"or rebuild the dataset with more shards"
        )


def sample_rng(seed: int, epoch: int, key: str) -> np.random.Generator:
    """Per-sample augmentation RNG: depends on the sample, not on which worker reads it."""
    return np.random.default_rng([seed, epoch, zlib.crc32(key.encode())])


class ShardStream(IterableDataset):
    """One split of a dataset as an iterable of transformed samples for this rank's readers."""

    def __init__(
        self,
        info: DatasetInfo,
        split: str,
        transform: Transform,
        *,
        seed: int = 0,
        shuffle: bool = True,
        shuffle_buffer: int = 64,
        rank: int = 0,
        world_size: int = 1,
        decoded_cache: str | None = None,
        skip_bad: bool = False,
        shuffle_buffer_bytes: int = SHUFFLE_BUFFER_BYTES,
    ):
        self.info = info
        self.split = split
        self.shards = info.split_shards(split)
        self.transform = transform
        self.seed = seed
        self.shuffle = shuffle
        self.shuffle_buffer = shuffle_buffer
        self.rank = rank
        self.world_size = world_size
        self.skip_bad = skip_bad
        self.shuffle_buffer_bytes = shuffle_buffer_bytes
        self.epoch = 0
        self.decoded_cache = decoded_cache  # a folder: read decoded shards from lctrain.data.decoded_cache

    def set_epoch(self, epoch: int) -> None:
        self.epoch = epoch

    def rank_samples(self, num_workers: int) -> int:
        """How many samples this rank reads this epoch (for progress bars and step counts)."""
        n = max(1, num_workers)
        readers = self.world_size * n
        return sum(
            s.samples
            for w in range(n)
            for s in reader_shards(self.shards, self.rank * n + w, readers, self.seed, self.epoch, self.shuffle)
        )

    def _reader(self) -> tuple[int, list[ShardInfo]]:
        wi = get_worker_info()
        worker, workers = (wi.id, wi.num_workers) if wi is not None else (0, 1)
        readers = self.world_size * workers
        reader = self.rank * workers + worker
        return reader, reader_shards(self.shards, reader, readers, self.seed, self.epoch, self.shuffle)

    def _items(self, mine: list[ShardInfo]) -> Iterator[Any]:
        """This reader's samples in shard order: raw (encoded) samples, or (cached shard, index)."""
        if self.decoded_cache is None:
            yield from tarfile_samples(({"url": s.url} for s in mine), max_member_bytes=member_cap(self.info))
            return
        from .decoded_cache import DecodedCache

        cache = DecodedCache(self.decoded_cache)
        for s in mine:
            entry = cache.open(s, size=self.info.size, n_frames=self.info.horizon)
            for i in range(len(entry)):
                yield entry, i

    def raw_samples(self) -> Iterator[Any]:
        """This reader's samples (still encoded, or cache references) in buffer-shuffled order.

        The buffer holds what ``_items`` yields and draws from the same RNG either way, so the
        decoded cache changes where a sample comes from, never the order.
        """
        reader, mine = self._reader()
        stream = self._items(mine)
        if not self.shuffle or self.shuffle_buffer <= 1:
            yield from stream
            return
        rng = random.Random(f"samples/{self.seed}/{self.epoch}/{reader}")
        yield from bounded_shuffle(stream, rng, self.shuffle_buffer, self.shuffle_buffer_bytes)

    def __iter__(self) -> Iterator[dict[str, Any]]:
        pixels = getattr(self.transform, "needs_pixels", True)
        reads = getattr(self.transform, "reads", None)  # the cached frames and fields to check
        checked = reads(self.info.horizon) if reads is not None else (None, None)
        for item in self.raw_samples():
            try:
                if isinstance(item, tuple):
                    sample = item[0].sample(item[1], *checked)
                else:
                    sample = decode_coded(item, pixels=pixels, size=self.info.size, n_frames=self.info.horizon)
            except SampleError as exc:
                if not self.skip_bad:
                    raise
                # One line per bad sample; the epoch's record counts them (expected - seen).
                log.info("lctrain: skipping bad sample: %s", exc)
                continue
            out = self.transform(sample, sample_rng(self.seed, self.epoch, sample.key))
            out["key"] = sample.key
            yield out


def _one_line(exc: Exception) -> IntegrityError:
    """A DataLoader worker's error comes back as ``type(msg)`` where msg holds the worker's whole
    traceback; the CLI prints one line: the original message, the traceback's last line."""
    text = str(exc)
    if text.startswith("Caught ") and "DataLoader worker" in text.splitlines()[0]:
        last = [ln for ln in text.splitlines() if ln.strip()][-1]
        text = last.split(": ", 1)[1] if ": " in last and last.split(": ", 1)[0].endswith("Error") else last
    return IntegrityError(text)


class _Loader(DataLoader):
    """A DataLoader whose errors stay one line whether a worker or the main process raised them."""

    def __iter__(self):
        it = super().__iter__()
        try:
            yield from self._batches(it)
        finally:
            # An error leaves the iterator (and its worker processes) referenced by the
            # traceback; shut the workers down now rather than when it is collected.
            shutdown = getattr(it, "_shutdown_workers", None)
            if shutdown is not None:
                shutdown()

    @staticmethod
    def _batches(it):
        while True:
            try:
                batch = next(it)
            except StopIteration:
                return
            except LcprepError as exc:
                if str(exc).startswith("Caught "):
                    raise _one_line(exc) from None
                raise
            except RuntimeError as exc:  # an error class DataLoader could not rebuild from msg
                lines = [ln for ln in str(exc).splitlines() if ln.strip()]
                if lines and "DataLoader worker" in lines[0] and lines[-1].startswith("lcprep."):
                    raise _one_line(exc) from None  # type: ignore[arg-type]
                raise
            yield batch


def make_loader(stream: ShardStream, batch_size: int, workers: int) -> DataLoader:
    """A DataLoader over the stream; checks up front that every reader gets a shard."""
    check_readers(len(stream.shards), stream.world_size * max(1, workers), f"{stream.split} split")
    return _Loader(
        stream,
        batch_size=batch_size,
        num_workers=workers,
        persistent_workers=False,  # workers are re-created per epoch so they see set_epoch()
        pin_memory=torch.cuda.is_available(),
    )


def batches_per_epoch(stream: ShardStream, batch_size: int, workers: int) -> int:
    """Each worker batches its own samples, so the last batch of every worker may be short."""
    n = max(1, workers)
    readers = stream.world_size * n
    total = 0
    for w in range(n):
        shards = reader_shards(stream.shards, stream.rank * n + w, readers, stream.seed, stream.epoch, stream.shuffle)
        total += -(-sum(s.samples for s in shards) // batch_size)
    return total
