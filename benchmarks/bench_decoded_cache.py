"""lctrain samples/s per core from the decoded cache against from the shards, and the cache's size.

Writes a synthetic dataset in the lcprep format (tests/support/lctrain_fixtures.py: 40 stored frames of
112x112, rgb.jpg filmstrip + flow.png, like a default build) unless --dataset is given, then, in
one process with one torch thread (samples/s per core), times one epoch of the training split
through lctrain's ShardStream + ModelInputs (horizon 20, L = 10, T = 5, training augmentation on)
for each model:

  shards   every sample decoded from its tar (lcprep.format.sample), as without --decoded-cache
  cache    the same stream from a filled --decoded-cache (memory-mapped, page cache warm)

and, as the floor of both, every sample's whole window as uint8 arrays without any transform
(decode_coded from the tar, or a copy out of the cache), plus the one-off cost of filling the
cache, with its bytes per sample. "from cache without the digest check" is the cached epoch with the
cache's per-frame digest check (xxh3) switched off (run alternately with the checked one); its last
column is the check's share of the checked epoch's CPU time. The transform alone (ModelInputs on samples
already in memory, with their per-sample RNG), is the ceiling of the cached stream: what is left
once decoding is gone. Both streams give the same tensors (tests/lctrain/test_lctrain_cache.py); the
batches are not collated, so the figures are the loader's own work per core. Pin it to one core
(taskset) for per-core figures on a machine with other work:

    taskset -c 0 .venv/bin/python benchmarks/bench_decoded_cache.py --samples 96 --shards 4 --repeat 3
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "support"))

import cv2  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402

from lctrain.data.decoded_cache import FOLDER, DecodedCache  # noqa: E402
from lctrain.data.manifest import load_manifest  # noqa: E402
from lctrain.data.stream import ShardStream  # noqa: E402
from lctrain.data.transforms import InputSpec, ModelInputs  # noqa: E402


def epoch(info, model: str, horizon: int, cache: str | None, check: bool = True) -> int:
    """One epoch; ``check=False``: the cache's digest check of the frames and fields read switched off
    (what the cache cost before the check, for the check's share of the loader's time)."""
    import lctrain.data.decoded_cache as dc

    saved = dc.CachedShard._check
    if not check:
        dc.CachedShard._check = lambda *a: None
    try:
        st = ShardStream(info, "train", ModelInputs(InputSpec(model, horizon=horizon, augment=True)), seed=0,
                         decoded_cache=cache)
        return sum(1 for _ in st)
    finally:
        dc.CachedShard._check = saved


def decode_only(info, cache: str | None) -> int:
    """Every sample's whole window as arrays: decoded from the tars, or copied out of the cache."""
    from lcprep.format.sample import decode_coded
    from lcprep.format.tar import safe_tarfile_to_samples

    n = 0
    for s in info.split_shards("train"):
        if cache is None:
            for raw in safe_tarfile_to_samples([{"url": s.url}]):
                decode_coded(raw)
                n += 1
        else:
            entry = DecodedCache(cache).open(s, size=info.size, n_frames=info.horizon)
            for i in range(len(entry)):
                c = entry.sample(i)
                np.array(c.rgb), np.array(c.flow_codes)
                n += 1
    return n


def transform_only(info, model: str, horizon: int, cache: str) -> tuple[int, float]:
    """Seconds for ModelInputs alone over every sample of the split, held in memory beforehand."""
    from lctrain.data.stream import sample_rng

    samples = []
    for s in info.split_shards("train"):
        entry = DecodedCache(cache).open(s, size=info.size, n_frames=info.horizon)
        for i in range(len(entry)):
            c = entry.sample(i)
            samples.append(type(c)(c.key, np.array(c.rgb), np.array(c.flow_codes), c.flow_bound, c.label, c.meta))
    tf = ModelInputs(InputSpec(model, horizon=horizon, augment=True))
    t = CLOCK()
    for c in samples:
        tf(c, sample_rng(0, 0, c.key))
    return len(samples), CLOCK() - t


CLOCK = time.process_time  # --clock cpu (default): this process's CPU seconds, i.e. per core


def best_of(repeat: int, fn) -> tuple[int, float]:
    best, n = None, 0
    for _ in range(repeat):
        t = CLOCK()
        n = fn()
        dt = CLOCK() - t
        best = dt if best is None else min(best, dt)
    return n, best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--dataset", help="an existing dataset folder (default: write a synthetic one)")
    ap.add_argument("--samples", type=int, default=128)
    ap.add_argument("--shards", type=int, default=4)
    ap.add_argument("--horizon", type=int, default=20, help="--horizon given to the loader")
    ap.add_argument("--models", default="disjoint,multiplier")
    ap.add_argument("--repeat", type=int, default=2, help="report the best of this many epochs")
    ap.add_argument("--cache-dir", help="where to put the cache (default: a temp folder; use local disk)")
    ap.add_argument("--clock", choices=["cpu", "wall"], default="cpu",
                    help="cpu: samples per CPU second of this process (per core, robust to other jobs on a shared "
                         "machine); wall: per elapsed second (an idle machine, pinned to one core)")
    a = ap.parse_args()
    global CLOCK
    CLOCK = time.process_time if a.clock == "cpu" else time.perf_counter
    torch.set_num_threads(1)
    cv2.setNumThreads(1)  # one core: OpenCV's own threads would count CPU time on a second one
    with tempfile.TemporaryDirectory() as tmp:
        if a.dataset:
            root = Path(a.dataset)
        else:
            from lctrain_fixtures import write_dataset

            root = write_dataset(Path(tmp) / "ds", n_train=a.samples, n_val=0, train_shards=a.shards, val_shards=0,
                                 horizon=40, flow_codec="png")
        info = load_manifest(root)
        cache = a.cache_dir or str(Path(tmp) / "cache")
        shards = info.split_shards("train")
        n = info.split_samples("train")
        mb = sum(os.path.getsize(s.url) for s in shards) / 1e6
        t = CLOCK()
        for s in shards:
            DecodedCache(cache).open(s, size=info.size, n_frames=info.horizon)
        fill = CLOCK() - t
        size = sum(p.stat().st_size for p in (Path(cache) / FOLDER).rglob("*") if p.is_file())
        print(f"# {platform.machine()} {os.cpu_count()} cores, torch {torch.__version__}, 1 thread; {len(shards)} "
              f"shards, {n} samples, {mb:.1f} MB of shards, stored horizon {info.horizon}, size {info.size}; best of "
              f"{a.repeat}; {a.clock} clock; load average {os.getloadavg()[0]:.1f}")
        print(f"# cache fill: {fill:.1f} s ({n / fill:.0f} samples/s), {size / 1e6:.1f} MB = "
              f"{size / n / 1e6:.2f} MB per sample ({size / (mb * 1e6):.1f}x the shards)")
        print(f"| model (h{a.horizon}, augment) | from shards, samples/s | from cache, samples/s | ratio | "
              f"transform alone, samples/s | from cache without the digest check | the check's share |")
        print("|---|---|---|---|---|---|---|")
        ns, ts = best_of(a.repeat, lambda: decode_only(info, None))
        nc, tc = best_of(a.repeat, lambda: decode_only(info, cache))
        print(f"| whole window as uint8 arrays, no transform | {ns / ts:.0f} | {nc / tc:.0f} | "
              f"{ts / tc:.1f}x | - | - | - |")
        for model in a.models.split(","):
            ns, ts = best_of(a.repeat, lambda model=model: epoch(info, model, a.horizon, None))
            # with and without the check alternately, so that both see the same load
            checked, without = [], []
            for _ in range(a.repeat):
                checked.append(best_of(1, lambda model=model: epoch(info, model, a.horizon, cache)))
                without.append(best_of(1, lambda model=model: epoch(info, model, a.horizon, cache, check=False)))
            nc, tc = min(checked, key=lambda x: x[1])
            no, to = min(without, key=lambda x: x[1])
            nt, tt = min((transform_only(info, model, a.horizon, cache) for _ in range(a.repeat)), key=lambda x: x[1])
            assert ns == nc == no == nt == n
            print(f"| {model} | {ns / ts:.0f} | {nc / tc:.0f} | {ts / tc:.1f}x | {nt / tt:.0f} | {no / to:.0f} | "
                  f"{(tc - to) / tc * 100:+.1f} % |")
        print(f"# load average at the end {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
