"""ROI resizing: lcprep.pipeline.roi.resize_square against plain cv2.INTER_AREA, time and quality.

    python benchmarks/bench_resize.py [--frames 300] [--every 5]

Writes the two benchmark drives of bench_build.py (longdrive and a lcprep.synth drive, 1920x600),
decodes every ``every``-th frame and cuts each tracked vehicle's ROI at scales x1..x4 (zero padding
included), then resizes every square to 112 px both ways. Reports, per band of ROI side L, the
mean time of each (OpenCV on one thread, CPU time) and the PSNR of resize_square's output against
INTER_AREA's (colour, uint8), and plain INTER_LINEAR to 112 px for comparison. Squares with L <= 112
are the same code in both (copy / bilinear enlargement) and are left out.
"""

from __future__ import annotations

import argparse
import math
import platform
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_build import write_drive  # noqa: E402

from lcprep.build import load_drives  # noqa: E402
from lcprep.config import BuildConfig  # noqa: E402
from lcprep.pipeline.roi import Roi, cut, resize_square, square_roi  # noqa: E402
from lcprep.prevention import iter_frames  # noqa: E402

S = 112
BANDS = [(113, 223), (224, 224), (225, 447), (448, 895), (896, 10**6)]


def drive_rois(root: Path, frames: int, every: int) -> list[tuple[np.ndarray, Roi]]:
    """(frame, ROI) of every vehicle at scales x1..x4 on every ``every``-th of the first frames."""
    (src,) = load_drives([root], BuildConfig(scales=(3,), ttes=(20,)))
    out = []
    for f, frame in iter_frames(src.drive, 0, frames):
        if frame is None or f % every:
            continue
        for t in src.drive.tracks.values():
            i = int(np.searchsorted(t.frames, f))
            if i < len(t.frames) and t.frames[i] == f:
                out.extend((frame, square_roi(t.box[i], k)) for k in (1, 2, 3, 4))
    return out


def squares(root: Path, frames: int, every: int) -> list[np.ndarray]:
    """The padded squares of those ROIs that a shrink resizes (side > S)."""
    cuts = (cut(frame, roi) for frame, roi in drive_rois(root, frames, every))
    return [np.ascontiguousarray(sq) for sq in cuts if sq.shape[0] > S]


def cpu_ms(fn, img: np.ndarray, reps: int) -> float:
    t = time.process_time()
    for _ in range(reps):
        fn(img)
    return 1000 * (time.process_time() - t) / reps


def area(img: np.ndarray) -> np.ndarray:
    return cv2.resize(img, (S, S), interpolation=cv2.INTER_AREA)


def fast(img: np.ndarray) -> np.ndarray:
    return resize_square(img, S)


def linear(img: np.ndarray) -> np.ndarray:
    return cv2.resize(img, (S, S), interpolation=cv2.INTER_LINEAR)


def psnr(a: np.ndarray, b: np.ndarray) -> float:
    mse = float(np.mean((a.astype(np.float64) - b.astype(np.float64)) ** 2))
    return math.inf if mse == 0 else 10 * math.log10(255.0**2 / mse)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--every", type=int, default=5)
    ap.add_argument("--reps", type=int, default=3)
    a = ap.parse_args()
    cv2.setNumThreads(1)
    print(f"Machine: {platform.machine()}, Python {platform.python_version()}, OpenCV {cv2.__version__}, 1 thread")
    print("| drive | ROI side L | squares | INTER_AREA ms | resize_square ms | speed-up | PSNR dB min / p5 / median "
          "| plain INTER_LINEAR: ms, median PSNR dB |")
    print("|---|---|---:|---:|---:|---:|---|---|")
    with tempfile.TemporaryDirectory() as tmp:
        for kind in ("longdrive", "synth"):
            root = write_drive(kind, Path(tmp) / kind, a.frames, 2)
            sqs = squares(root, a.frames, a.every)
            for lo, hi in BANDS:
                band = [q for q in sqs if lo <= q.shape[0] <= hi]
                if not band:
                    continue
                ta = sum(cpu_ms(area, q, a.reps) for q in band) / len(band)
                tf = sum(cpu_ms(fast, q, a.reps) for q in band) / len(band)
                p = np.array([psnr(fast(q), area(q)) for q in band])
                finite = p[np.isfinite(p)]
                stat = (
                    "exact (identical)"
                    if not len(finite)
                    else f"{p.min():.1f} / {np.percentile(p, 5):.1f} / {np.median(p):.1f}"
                )
                tl = sum(cpu_ms(linear, q, a.reps) for q in band) / len(band)
                lin = float(np.median([psnr(linear(q), area(q)) for q in band]))
                label = f"{lo}" if lo == hi else f"{lo}-{hi}" if hi < 10**6 else f">= {lo}"
                print(f"| {kind} | {label} | {len(band)} | {ta:.3f} | {tf:.3f} | {ta / tf:.1f}x | {stat} | "
                      f"{tl:.3f}, {lin:.1f} |", flush=True)


if __name__ == "__main__":
    main()
