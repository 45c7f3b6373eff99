"""flow.png encoding: libpng's adaptive filters (the old default) against the fixed UP filter + RLE.

    python benchmarks/bench_flow_png.py DATASET_DIR [DATASET_DIR ...]

DATASET_DIR is one (scale, TTE) folder of a build (``OUT/roi-x3/tte-20``). Every sample's flow
member is decoded back to its uint8 strip and re-encoded with each parameter set (OpenCV on one
thread); reports mean bytes, encode and decode CPU ms per sample, and checks every one decodes
to the same codes.
"""

from __future__ import annotations

import argparse
import platform
import tarfile
import time
from pathlib import Path

import cv2
import numpy as np

CANDIDATES = {
    "level 3, adaptive filters (before)": [cv2.IMWRITE_PNG_COMPRESSION, 3],
    "level 3, UP filter + RLE (now)": [
        cv2.IMWRITE_PNG_COMPRESSION, 3,
        cv2.IMWRITE_PNG_FILTER, cv2.IMWRITE_PNG_FILTER_UP,
        cv2.IMWRITE_PNG_STRATEGY, cv2.IMWRITE_PNG_STRATEGY_RLE,
    ],
    "level 1, UP filter + RLE": [
        cv2.IMWRITE_PNG_COMPRESSION, 1,
        cv2.IMWRITE_PNG_FILTER, cv2.IMWRITE_PNG_FILTER_UP,
        cv2.IMWRITE_PNG_STRATEGY, cv2.IMWRITE_PNG_STRATEGY_RLE,
    ],
}  # fmt: skip


def strips(dataset: Path) -> list[np.ndarray]:
    out = []
    for tar in sorted(dataset.glob("*.tar")):
        with tarfile.open(tar) as tf:
            for m in tf.getmembers():
                if m.name.endswith(".flow.png"):
                    data = tf.extractfile(m).read()
                    out.append(cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("datasets", type=Path, nargs="+")
    ap.add_argument("--reps", type=int, default=3)
    a = ap.parse_args()
    cv2.setNumThreads(1)
    print(f"Machine: {platform.machine()}, Python {platform.python_version()}, OpenCV {cv2.__version__}, 1 thread")
    print("| dataset | samples | encoder | bytes per sample | encode CPU ms | decode CPU ms |")
    print("|---|---:|---|---:|---:|---:|")
    for ds in a.datasets:
        imgs = strips(ds)
        if not imgs:
            raise SystemExit(f"{ds}: no *.flow.png members in its shards")
        for name, params in CANDIDATES.items():
            t = time.process_time()
            for _ in range(a.reps):
                bufs = [cv2.imencode(".png", im, params)[1] for im in imgs]
            ms = 1000 * (time.process_time() - t) / (a.reps * len(imgs))
            t = time.process_time()
            for _ in range(a.reps):
                back = [cv2.imdecode(b, cv2.IMREAD_UNCHANGED) for b in bufs]
            dec = 1000 * (time.process_time() - t) / (a.reps * len(imgs))
            assert all(np.array_equal(x, im) for x, im in zip(back, imgs, strict=True))
            size = sum(len(b) for b in bufs) / len(bufs)
            print(f"| {ds} | {len(imgs)} | {name} | {size:,.0f} | {ms:.2f} | {dec:.2f} |", flush=True)


if __name__ == "__main__":
    main()
