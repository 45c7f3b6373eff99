"""Build wall time against its floor, and against the naive per-window extractor.

floor = time to decode the drive once, sequentially (lcprep.prevention.iter_frames, all frames)
      + unique flow fields of the build x measured time of one Farneback pair at S x S
      (divided by workers; this script runs one worker, OpenCV on one thread throughout).

    python benchmarks/bench_build.py [--frames 600] [--overlap 2] [--skip-naive]

Writes a drive with benchmarks/longdrive.py (1920x600, 10 fps) into a temp folder, then times:
1. the default build (--roi x3 --tte 20) and the full grid (x1..x4 x TTE 0,10,20), one worker;
2. the naive extractor (benchmarks/naive_extractor.py) on the full grid.
"""

from __future__ import annotations

import argparse
import platform
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from longdrive import write_long_drive  # noqa: E402
from naive_extractor import naive_build  # noqa: E402

from lcprep.build import build, load_drives  # noqa: E402
from lcprep.config import BuildConfig  # noqa: E402
from lcprep.flow import flow_function  # noqa: E402
from lcprep.prevention import iter_frames  # noqa: E402
from lcprep.roi import crop, square_roi  # noqa: E402


def decode_seconds(root: Path, cfg: BuildConfig) -> tuple[float, int]:
    (src,) = load_drives([root], cfg)
    t = time.perf_counter()
    n = sum(1 for _ in iter_frames(src.drive, 0, None))
    return time.perf_counter() - t, n


def flow_pair_seconds(root: Path, cfg: BuildConfig, pairs: int = 300) -> float:
    """Mean time of one flow field on real S x S grey crops of the drive's first track."""
    (src,) = load_drives([root], cfg)
    track = src.drive.tracks[min(src.drive.tracks)]
    crops = []
    for f, frame in iter_frames(src.drive, track.first, track.first + min(len(track), pairs + 1)):
        i = int(np.searchsorted(track.frames, f))
        crops.append(cv2.cvtColor(crop(frame, square_roi(track.box[i], 3), cfg.size), cv2.COLOR_BGR2GRAY))
    fn = flow_function(cfg.flow)
    t = time.perf_counter()
    for a, b in zip(crops[:-1], crops[1:], strict=True):
        fn(a, b)
    return (time.perf_counter() - t) / (len(crops) - 1)


def timed_build(root: Path, out: Path, cfg: BuildConfig):
    t = time.perf_counter()
    report = build([root], out, cfg, workers=1)
    return time.perf_counter() - t, report


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=600)
    ap.add_argument("--overlap", type=int, default=2, help="vehicles on screen at once")
    ap.add_argument("--skip-naive", action="store_true")
    a = ap.parse_args()
    cv2.setNumThreads(1)
    single = BuildConfig(scales=(3,), ttes=(20,))
    grid = BuildConfig(scales=(1, 2, 3, 4), ttes=(0, 10, 20))
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        root = write_long_drive(work / "drive", a.frames, track_frames=150, overlap=a.overlap).parents[1]
        dec, n = decode_seconds(root, single)
        pair = flow_pair_seconds(root, single)
        print(f"drive: {n} frames 1920x600; decode {dec:.2f} s ({n / dec:.0f} fps); "
              f"Farneback {1000 * pair:.2f} ms/pair at 112x112", flush=True)
        rows = []
        for name, cfg in (("x3, TTE 20", single), ("x1..x4 x TTE 0,10,20 (12 datasets)", grid)):
            sec, rep = timed_build(root, work / name.split()[0].replace(",", ""), cfg)
            floor = dec + rep.flows * pair
            samples = sum(d.manifest["total_samples"] for d in rep.datasets)
            rows.append((name, samples, rep.flows, floor, sec, rep.frames_decoded))
            print(f"build {name}: {sec:.1f} s, {samples} samples, {rep.flows} unique flow fields, "
                  f"floor {floor:.1f} s, ratio {sec / floor:.2f}", flush=True)
        naive = None
        if not a.skip_naive:
            t = time.perf_counter()
            stats = naive_build([root], work / "naive", grid)
            naive = (time.perf_counter() - t, stats)
            print(f"naive grid: {naive[0]:.1f} s, {stats}", flush=True)
    print()
    print(f"Machine: {platform.machine()}, Python {platform.python_version()}, OpenCV {cv2.__version__}, 1 worker, "
          "OpenCV 1 thread")
    print("| build | samples | unique flow fields | floor s | build s | build / floor |")
    print("|---|---:|---:|---:|---:|---:|")
    for name, samples, flows, floor, sec, _ in rows:
        print(f"| {name} | {samples} | {flows} | {floor:.1f} | {sec:.1f} | {sec / floor:.2f} |")
    if naive:
        sec, stats = naive
        print()
        print("| grid (12 datasets) | seconds | frames decoded | flow fields computed |")
        print("|---|---:|---:|---:|")
        print(f"| naive per-window extractor | {sec:.1f} | {stats['frames_decoded']} | {stats['flows']} |")
        print(f"| lcprep build | {rows[1][4]:.1f} | {rows[1][5]} | {rows[1][2]} |")
        print(f"\nbuild is {sec / rows[1][4]:.1f}x faster than the naive extractor on the grid")


if __name__ == "__main__":
    main()
