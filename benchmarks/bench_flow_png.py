"""flow.png encoding: libpng's adaptive filters (the first default), OpenCV with a fixed UP filter +
RLE (the second), and lcprep.format.png's per-field blocks (now: each field's rows filtered and deflated
on their own, so a build compresses a field once however many windows share it).

    python benchmarks/bench_flow_png.py DATASET_DIR [DATASET_DIR ...]

DATASET_DIR is one (scale, TTE) folder of a build (``OUT/roi-x3/tte-20``). Every sample's flow
member is decoded back to its uint8 strip and re-encoded with each parameter set (OpenCV on one
thread); reports mean bytes, encode and decode CPU ms per sample, and checks every one decodes
to the same codes. The lcprep.format.png row compresses every block of every strip (no sharing): the
build's saving from sharing shows in benchmarks/bench_build.py, not here.
"""

from __future__ import annotations

import argparse
import platform
import tarfile
import time
from pathlib import Path

import cv2
import numpy as np

from lcprep.format import png


def _opencv(params: list[int]):
    return lambda im: cv2.imencode(".png", im, params)[1].tobytes()


CANDIDATES = {
    "OpenCV level 3, adaptive filters (first)": _opencv([cv2.IMWRITE_PNG_COMPRESSION, 3]),
    "OpenCV level 3, UP filter + RLE (second)": _opencv([
        cv2.IMWRITE_PNG_COMPRESSION, 3,
        cv2.IMWRITE_PNG_FILTER, cv2.IMWRITE_PNG_FILTER_UP,
        cv2.IMWRITE_PNG_STRATEGY, cv2.IMWRITE_PNG_STRATEGY_RLE,
    ]),
    # one block per field: S rows of a (N-1)*S x 2S strip
    "lcprep.format.png, one block per field, RLE (now)": lambda im: png.encode_grey(im, im.shape[1] // 2),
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
        for name, encode in CANDIDATES.items():
            t = time.process_time()
            for _ in range(a.reps):
                bufs = [np.frombuffer(encode(im), np.uint8) for im in imgs]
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
