"""lctrain loader throughput against raw tar reading (samples/s, and per worker).

Writes a synthetic dataset in the lcprep format (tests/support/lctrain_fixtures.py) unless --dataset is
given, then times, over one epoch of the training split:

  raw tar      tarfile iteration reading every member's bytes (the floor of any reader)
  wds samples  webdataset tarfile_samples grouping (no decoding)
  decode       + lcprep.format.sample.decode_sample (the one decoder)
  loader       lctrain ShardStream + ModelInputs + DataLoader, per model and worker count

    .venv/bin/python benchmarks/bench_loader.py --samples 256 --shards 8 --workers 0,1,2
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import tarfile
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "support"))

import torch  # noqa: E402
from webdataset.tariterators import tarfile_samples  # noqa: E402

from lcprep.format.sample import decode_sample  # noqa: E402
from lctrain.data.manifest import load_manifest  # noqa: E402
from lctrain.data.stream import ShardStream, make_loader  # noqa: E402
from lctrain.data.transforms import InputSpec, ModelInputs  # noqa: E402

REPEAT = 2


def timed(fn) -> tuple[int, float]:
    """Best of REPEAT runs: on a shared machine the fastest run is the least disturbed one."""
    best = None
    for _ in range(REPEAT):
        t = time.perf_counter()
        n = fn()
        dt = time.perf_counter() - t
        best = dt if best is None else min(best, dt)
    return n, best


def raw_tar(urls) -> int:
    n = 0
    for u in urls:
        with tarfile.open(u) as tf:
            for m in tf:
                if m.isreg():
                    tf.extractfile(m).read()
                    n += m.name.endswith(".cls")
    return n


def wds_samples(urls, decode=False) -> int:
    n = 0
    for raw in tarfile_samples({"url": u} for u in urls):
        if decode:
            decode_sample(raw)
        n += 1
    return n


def loader(info, model, workers, horizon, batch) -> int:
    st = ShardStream(info, "train", ModelInputs(InputSpec(model, horizon=horizon, augment=True)), seed=0)
    n = 0
    for b in make_loader(st, batch, workers):
        n += len(b["label"])
    return n


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--dataset", help="an existing dataset folder (default: write a synthetic one)")
    ap.add_argument("--samples", type=int, default=256)
    ap.add_argument("--shards", type=int, default=8)
    ap.add_argument("--horizon", type=int, default=40, help="stored window length of the synthetic data")
    ap.add_argument("--use-horizon", type=int, default=20, help="--horizon given to the loader")
    ap.add_argument("--flow-codec", default="png", choices=["png", "npy"])
    ap.add_argument("--workers", default="0,1,2")
    ap.add_argument("--models", default="disjoint,multiplier")
    ap.add_argument("--batch", type=int, default=16)
    ap.add_argument("--repeat", type=int, default=2, help="report the best of this many runs")
    a = ap.parse_args()
    global REPEAT
    REPEAT = a.repeat
    torch.set_num_threads(1)
    with tempfile.TemporaryDirectory() as tmp:
        if a.dataset:
            root = Path(a.dataset)
        else:
            from lctrain_fixtures import write_dataset

            root = write_dataset(Path(tmp) / "ds", n_train=a.samples, n_val=0, train_shards=a.shards, val_shards=0,
                                 horizon=a.horizon, flow_codec=a.flow_codec)
        info = load_manifest(root)
        urls = [s.url for s in info.split_shards("train")]
        mb = sum(os.path.getsize(u) for u in urls) / 1e6
        print(f"# {platform.machine()} {os.cpu_count()} cores, torch {torch.__version__}; {len(urls)} shards, "
              f"{info.split_samples('train')} samples, {mb:.1f} MB, stored horizon {info.horizon}, flow "
              f"{a.flow_codec}, "
          f"best of {a.repeat}, load average {os.getloadavg()[0]:.1f}")
        print("| stage | workers | samples/s | samples/s per worker |")
        print("|---|---|---|---|")
        wds_samples(urls)  # warm the page cache
        for name, fn in (("raw tar read", lambda: raw_tar(urls)), ("wds grouping", lambda: wds_samples(urls)),
                         ("+ decode_sample", lambda: wds_samples(urls, decode=True))):
            n, dt = timed(fn)
            print(f"| {name} | 1 (main) | {n / dt:.0f} | {n / dt:.0f} |")
        for model in a.models.split(","):
            for w in (int(x) for x in a.workers.split(",")):
                n, dt = timed(lambda model=model, w=w: loader(info, model, w, a.use_horizon, a.batch))
                per = n / dt / max(1, w)
                print(f"| loader {model} (h{a.use_horizon}, augment) | {w} | {n / dt:.0f} | {per:.0f} |")


if __name__ == "__main__":
    main()
