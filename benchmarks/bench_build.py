"""Build wall time against its floor, and against the naive per-window extractor.

floor = time to decode the drive once, sequentially (lcprep.prevention.iter_frames, all frames)
      + unique flow fields of the build x measured time of one Farneback pair at S x S
      (divided by workers; this script runs one worker, OpenCV on one thread throughout).

    python benchmarks/bench_build.py [--frames 600] [--overlap 2] [--drives longdrive,synth] [--skip-naive]

Writes the drives into a temp folder (1920x600, 10 fps): ``longdrive`` with benchmarks/longdrive.py
(``overlap`` flat-coloured vehicles on a scrolling texture) and ``synth`` with lcprep.synth (about
8 rendered vehicles in view, near ones large: the ROI sizes of a real drive). On each it times:
1. ``--runs`` times, back to back: the floor's two parts, the default build (--roi x3 --tte 20)
   and the full grid (x1..x4 x TTE 0,10,20), one worker; each run gives a ratio under the load
   of its moment (the machine may be shared), the median run is reported with the range;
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


def timed_build(root: Path, out: Path, cfg: BuildConfig):
    t = clocks()
    report = build([root], out, cfg, workers=1)
    took = since(t)
    shutil.rmtree(out)
    return took, report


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


CONFIGS = {
    "x3, TTE 20": BuildConfig(scales=(3,), ttes=(20,)),
    "x1..x4 x TTE 0,10,20 (12 datasets)": BuildConfig(scales=(1, 2, 3, 4), ttes=(0, 10, 20)),
}


def bench_drive(kind: str, work: Path, a: argparse.Namespace) -> dict:
    """Per run: the floor's two parts, then each build, back to back, so that every run's ratio
    compares times taken under the same load (the machine is shared)."""
    single = CONFIGS["x3, TTE 20"]
    root = write_drive(kind, work / kind, a.frames, a.overlap)
    runs = []
    for i in range(a.runs):
        dec, n = decode_seconds(root, single)
        pair = flow_pair_seconds(root, single)
        builds = {name: timed_build(root, work / f"{kind}-{i}-{j}", cfg) for j, (name, cfg) in enumerate(CONFIGS.items())}
        runs.append({"dec": dec, "pair": pair, "builds": builds})
        print(f"{kind} run {i}: {n} frames 1920x600; decode wall {dec[0]:.2f} s, CPU {dec[1]:.2f} s; "
              f"Farneback {1000 * pair[0]:.2f} ms/pair wall, {1000 * pair[1]:.2f} ms CPU at 112x112; "
              + "; ".join(f"{name}: wall {w:.1f} s CPU {c:.1f} s" for name, ((w, c), _) in builds.items()), flush=True)
    naive = None
    if kind == "longdrive" and not a.skip_naive:
        t = clocks()
        stats = naive_build([root], work / "naive", CONFIGS["x1..x4 x TTE 0,10,20 (12 datasets)"])
        naive = (since(t), stats)
        print(f"naive grid: wall {naive[0][0]:.1f} s, CPU {naive[0][1]:.1f} s, {stats}", flush=True)
    return {"runs": runs, "naive": naive}


def median_run(runs: list[dict], name: str) -> dict:
    """The run whose CPU ratio for build ``name`` is the median (the upper one of an even count)."""
    return sorted(runs, key=lambda run: ratios(run, name)[5])[len(runs) // 2]


def ratios(run: dict, name: str) -> tuple[float, float, float, float, float, float]:
    """(floor wall, floor CPU, build wall, build CPU, ratio wall, ratio CPU) of one run."""
    (w, c), rep = run["builds"][name]
    fw = run["dec"][0] + rep.flows * run["pair"][0]
    fc = run["dec"][1] + rep.flows * run["pair"][1]
    return fw, fc, w, c, w / fw, c / fc


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=600)
    ap.add_argument("--overlap", type=int, default=2, help="vehicles on screen at once (longdrive)")
    ap.add_argument("--drives", default="longdrive,synth", help="comma-separated: longdrive, synth")
    ap.add_argument("--runs", type=int, default=3, help="runs of floor + builds; the median ratio is reported")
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
    print(f"Each row: the run with the median CPU ratio of {a.runs}; the range of CPU ratios over the runs last.")
    print("| drive | build | samples | frames decoded | unique flow fields | floor wall / CPU s | build wall / CPU s | "
          "ratio wall | ratio CPU | CPU ratio range |")
    print("|---|---|---:|---:|---:|---:|---:|---:|---:|---|")
    for kind, r in results.items():
        for name in CONFIGS:
            run = median_run(r["runs"], name)
            fw, fc, w, c, rw, rc = ratios(run, name)
            rep = run["builds"][name][1]
            samples = sum(d.manifest["total_samples"] for d in rep.datasets)
            cpu = [ratios(x, name)[5] for x in r["runs"]]
            lo, hi = min(cpu), max(cpu)
            print(f"| {kind} | {name} | {samples} | {rep.frames_decoded} | {rep.flows} | {fw:.1f} / {fc:.1f} | "
                  f"{w:.1f} / {c:.1f} | {rw:.2f} | {rc:.2f} | {lo:.2f}-{hi:.2f} |")
    for kind, r in results.items():
        if not r["naive"]:
            continue
        (nw, nc), stats = r["naive"]
        grid = "x1..x4 x TTE 0,10,20 (12 datasets)"
        (gw, gc), grep = median_run(r["runs"], grid)["builds"][grid]
        print()
        print(f"| grid (12 datasets), 1 worker, {kind} | wall s | CPU s | seeks | frames decoded | flow fields computed |")
        print("|---|---:|---:|---:|---:|---:|")
        print(f"| naive per-window extractor | {nw:.1f} | {nc:.1f} | {stats['seeks']} | {stats['frames_decoded']} | "
              f"{stats['flows']} |")
        print(f"| lcprep build | {gw:.1f} | {gc:.1f} | {grep.units} | {grep.frames_decoded} | {grep.flows} |")
        print(f"\nlcprep build is {nw / gw:.1f}x faster (wall), {nc / gc:.1f}x (CPU) than the naive extractor")


if __name__ == "__main__":
    main()
