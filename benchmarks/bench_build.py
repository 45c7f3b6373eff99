"""Build wall time against its floor, and against the naive per-window extractor.

floor = time to decode the drive once, sequentially (lcprep.prevention.iter_frames, all frames)
      + unique flow fields of the build x measured time of one Farneback pair at S x S
      (divided by workers; this script runs one worker, OpenCV on one thread throughout).

    python benchmarks/bench_build.py [--frames 600] [--overlap 2] [--drives longdrive,synth] [--skip-naive]

Writes the drives into a temp folder (1920x600, 10 fps): ``longdrive`` with benchmarks/longdrive.py
(``overlap`` flat-coloured vehicles on a scrolling texture) and ``synth`` with lcprep.synth (about
8 rendered vehicles in view, near ones large: the ROI sizes of a real drive). On each it times:
1. the default build (--roi x3 --tte 20) and the full grid (x1..x4 x TTE 0,10,20), one worker,
   each ``--runs`` times (the lowest wall and CPU time kept, as for the floor's two parts);
2. the naive extractor (benchmarks/naive_extractor.py) on the full grid (longdrive only).
One-time imports the first build would pay (fsspec, webdataset) are done before any timing.
"""

from __future__ import annotations

import argparse
import platform
import shutil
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


def flow_pair_seconds(root: Path, cfg: BuildConfig, pairs: int = 300) -> tuple[float, float]:
    """Mean time of one flow field on real S x S grey crops of the drive's longest track."""
    (src,) = load_drives([root], cfg)
    track = max(src.drive.tracks.values(), key=lambda t: (len(t), -t.track_id))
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


def timed_build(root: Path, out: Path, cfg: BuildConfig, runs: int):
    """(wall, CPU) of the build, the lowest of ``runs`` fresh builds (as for the floor's parts)."""
    times = []
    for i in range(runs):
        t = clocks()
        report = build([root], out / f"run{i}", cfg, workers=1)
        times.append(since(t))
        shutil.rmtree(out / f"run{i}")
    return (min(w for w, _ in times), min(c for _, c in times)), report


def best(a: tuple[float, float], b: tuple[float, float]) -> tuple[float, float]:
    return min(a[0], b[0]), min(a[1], b[1])


def write_drive(kind: str, where: Path, frames: int, overlap: int) -> Path:
    """The root folder (holding RECORD1/) of a fresh benchmark drive."""
    if kind == "longdrive":
        return write_long_drive(where, frames, track_frames=150, overlap=overlap).parents[1]
    if kind == "synth":
        from lcprep.synth import generate

        generate(where, records=1, drives=1, frames=frames, seed=0)
        return where
    raise SystemExit(f"--drives: expected longdrive or synth, got {kind!r}")


def warm_up() -> None:
    # The manifest reader imports fsspec (and the packer webdataset) on first use: a one-time
    # cost of the process, not of a drive, that would otherwise land on the first timed build.
    import fsspec  # noqa: F401
    import webdataset  # noqa: F401


def bench_drive(kind: str, work: Path, a: argparse.Namespace) -> dict:
    single = BuildConfig(scales=(3,), ttes=(20,))
    grid = BuildConfig(scales=(1, 2, 3, 4), ttes=(0, 10, 20))
    root = write_drive(kind, work / kind, a.frames, a.overlap)
    dec, n = decode_seconds(root, single)
    pair = flow_pair_seconds(root, single)
    builds = {}
    for name, cfg in (("x3, TTE 20", single), ("x1..x4 x TTE 0,10,20 (12 datasets)", grid)):
        builds[name] = timed_build(root, work / f"{kind}-{name.split()[0].replace(',', '')}", cfg, a.runs)
        print(f"{kind} build {name}: wall {builds[name][0][0]:.1f} s, CPU {builds[name][0][1]:.1f} s", flush=True)
    # Floor parts measured again after the builds; the lower of the two is kept (shared machine).
    dec = best(dec, decode_seconds(root, single)[0])
    pair = best(pair, flow_pair_seconds(root, single))
    print(f"{kind}: {n} frames 1920x600; decode wall {dec[0]:.2f} s ({n / dec[0]:.0f} fps), CPU {dec[1]:.2f} s; "
          f"Farneback {1000 * pair[0]:.2f} ms/pair wall, {1000 * pair[1]:.2f} ms CPU at 112x112", flush=True)
    naive = None
    if kind == "longdrive" and not a.skip_naive:
        t = clocks()
        stats = naive_build([root], work / "naive", grid)
        naive = (since(t), stats)
        print(f"naive grid: wall {naive[0][0]:.1f} s, CPU {naive[0][1]:.1f} s, {stats}", flush=True)
    return {"dec": dec, "pair": pair, "builds": builds, "naive": naive}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=600)
    ap.add_argument("--overlap", type=int, default=2, help="vehicles on screen at once (longdrive)")
    ap.add_argument("--drives", default="longdrive,synth", help="comma-separated: longdrive, synth")
    ap.add_argument("--runs", type=int, default=2, help="builds timed per config; the lowest is kept")
    ap.add_argument("--skip-naive", action="store_true")
    a = ap.parse_args()
    cv2.setNumThreads(1)
    warm_up()
    results = {}
    with tempfile.TemporaryDirectory() as tmp:
        for kind in a.drives.split(","):
            results[kind] = bench_drive(kind.strip(), Path(tmp), a)
    print()
    print(f"Machine: {platform.machine()}, Python {platform.python_version()}, OpenCV {cv2.__version__}, "
          "1 worker, OpenCV 1 thread")
    print("| drive | build | samples | frames decoded | unique flow fields | floor wall / CPU s | build wall / CPU s | "
          "ratio wall | ratio CPU |")
    print("|---|---|---:|---:|---:|---:|---:|---:|---:|")
    for kind, r in results.items():
        dec, pair = r["dec"], r["pair"]
        for name, ((w, c), rep) in r["builds"].items():
            fw, fc = dec[0] + rep.flows * pair[0], dec[1] + rep.flows * pair[1]
            samples = sum(d.manifest["total_samples"] for d in rep.datasets)
            print(f"| {kind} | {name} | {samples} | {rep.frames_decoded} | {rep.flows} | {fw:.1f} / {fc:.1f} | "
                  f"{w:.1f} / {c:.1f} | {w / fw:.2f} | {c / fc:.2f} |")
    for kind, r in results.items():
        if not r["naive"]:
            continue
        (nw, nc), stats = r["naive"]
        (gw, gc), grep = r["builds"]["x1..x4 x TTE 0,10,20 (12 datasets)"]
        print()
        print(f"| grid (12 datasets), 1 worker, {kind} | wall s | CPU s | seeks | frames decoded | flow fields computed |")
        print("|---|---:|---:|---:|---:|---:|")
        print(f"| naive per-window extractor | {nw:.1f} | {nc:.1f} | {stats['seeks']} | {stats['frames_decoded']} | "
              f"{stats['flows']} |")
        print(f"| lcprep build | {gw:.1f} | {gc:.1f} | {grep.units} | {grep.frames_decoded} | {grep.flows} |")
        print(f"\nlcprep build is {nw / gw:.1f}x faster (wall), {nc / gc:.1f}x (CPU) than the naive extractor")


if __name__ == "__main__":
    main()
