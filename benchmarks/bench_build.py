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


def clocks() -> tuple[float, float]:
    """(wall, CPU of this process incl. decoder threads): CPU time is what contention on a shared
    machine distorts least."""
    return time.perf_counter(), time.process_time()


def since(t: tuple[float, float]) -> tuple[float, float]:
    w, c = clocks()
    return w - t[0], c - t[1]


def decode_seconds(root: Path, cfg: BuildConfig) -> tuple[tuple[float, float], int]:
    (src,) = load_drives([root], cfg)
    t = clocks()
    n = sum(1 for _ in iter_frames(src.drive, 0, None))
    return since(t), n


def flow_pair_seconds(root: Path, cfg: BuildConfig, pairs: int = 300) -> float:
    """Mean time of one flow field on real S x S grey crops of the drive's first track."""
    (src,) = load_drives([root], cfg)
    track = src.drive.tracks[min(src.drive.tracks)]
    crops = []
    for f, frame in iter_frames(src.drive, track.first, track.first + min(len(track), pairs + 1)):
        i = int(np.searchsorted(track.frames, f))
        crops.append(cv2.cvtColor(crop(frame, square_roi(track.box[i], 3), cfg.size), cv2.COLOR_BGR2GRAY))
    fn = flow_function(cfg.flow)
    t = clocks()
    for a, b in zip(crops[:-1], crops[1:], strict=True):
        fn(a, b)
    w, c = since(t)
    return w / (len(crops) - 1), c / (len(crops) - 1)


def timed_build(root: Path, out: Path, cfg: BuildConfig):
    t = clocks()
    report = build([root], out, cfg, workers=1)
    return since(t), report


def best(a: tuple[float, float], b: tuple[float, float]) -> tuple[float, float]:
    return min(a[0], b[0]), min(a[1], b[1])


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
        builds = {}
        for name, cfg in (("x3, TTE 20", single), ("x1..x4 x TTE 0,10,20 (12 datasets)", grid)):
            builds[name] = timed_build(root, work / name.split()[0].replace(",", ""), cfg)
            print(f"build {name}: wall {builds[name][0][0]:.1f} s, CPU {builds[name][0][1]:.1f} s", flush=True)
        # Floor parts measured again after the builds; the lower of the two is kept (shared machine).
        dec = best(dec, decode_seconds(root, single)[0])
        pair = best(pair, flow_pair_seconds(root, single))
        print(f"drive: {n} frames 1920x600; decode wall {dec[0]:.2f} s ({n / dec[0]:.0f} fps), CPU {dec[1]:.2f} s; "
              f"Farneback {1000 * pair[0]:.2f} ms/pair wall, {1000 * pair[1]:.2f} ms CPU at 112x112", flush=True)
        naive = None
        if not a.skip_naive:
            t = clocks()
            stats = naive_build([root], work / "naive", grid)
            naive = (since(t), stats)
            print(f"naive grid: wall {naive[0][0]:.1f} s, CPU {naive[0][1]:.1f} s, {stats}", flush=True)
    print()
    print(f"Machine: {platform.machine()}, Python {platform.python_version()}, OpenCV {cv2.__version__}, "
          "1 worker, OpenCV 1 thread")
    print("| build | samples | frames decoded | unique flow fields | floor wall / CPU s | build wall / CPU s | "
          "ratio wall | ratio CPU |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|")
    for name, ((w, c), rep) in builds.items():
        fw, fc = dec[0] + rep.flows * pair[0], dec[1] + rep.flows * pair[1]
        samples = sum(d.manifest["total_samples"] for d in rep.datasets)
        print(f"| {name} | {samples} | {rep.frames_decoded} | {rep.flows} | {fw:.1f} / {fc:.1f} | {w:.1f} / {c:.1f} | "
              f"{w / fw:.2f} | {c / fc:.2f} |")
    if naive:
        (nw, nc), stats = naive
        (gw, gc), grep = builds["x1..x4 x TTE 0,10,20 (12 datasets)"]
        print()
        print("| grid (12 datasets), 1 worker | wall s | CPU s | seeks | frames decoded | flow fields computed |")
        print("|---|---:|---:|---:|---:|---:|")
        print(f"| naive per-window extractor | {nw:.1f} | {nc:.1f} | {stats['seeks']} | {stats['frames_decoded']} | "
              f"{stats['flows']} |")
        print(f"| lcprep build | {gw:.1f} | {gc:.1f} | {grep.units} | {grep.frames_decoded} | {grep.flows} |")
        print(f"\nlcprep build is {nw / gw:.1f}x faster (wall), {nc / gc:.1f}x (CPU) than the naive extractor")


if __name__ == "__main__":
    main()
