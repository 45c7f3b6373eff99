"""Build wall time against its floor, and against the naive per-window extractor.

floor = time to decode the drive once, sequentially (lcprep.prevention.iter_frames, all frames)
      + unique flow fields of the build x measured time of one Farneback pair at S x S
      (divided by workers; this script runs one worker, OpenCV on one thread throughout).

Both parts of the floor are measured in isolation, outside the build, and every timing is taken
``--runs`` times: the ratio reported is the best build over the best floor (the least disturbed
run of each, as timeit advises; the machine may be shared), with the range of the per-run ratios
beside it. The Farneback time spent *inside* the build (the same calls, timed where they run) is
reported too: it is higher than the isolated figure because the rest of the build's work between
two fields evicts Farneback's data from the caches.

    python benchmarks/bench_build.py [--frames 600] [--overlap 2] [--drives longdrive,synth] [--skip-naive]

Writes the drives into a temp folder (1920x600, 10 fps): ``longdrive`` with benchmarks/longdrive.py
(``overlap`` flat-coloured vehicles on a scrolling texture) and ``synth`` with lcprep.synth (about
8 rendered vehicles in view, near ones large: the ROI sizes of a real drive). On each it times:
1. ``--runs`` times, back to back: the floor's two parts, the default build (--roi x3 --tte 20)
   and the full grid (x1..x4 x TTE 0,10,20), one worker;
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

from lcprep import engine  # noqa: E402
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


def flow_pair_seconds(root: Path, cfg: BuildConfig, pairs: int = 300, passes: int = 3) -> tuple[float, float]:
    """Mean time of one flow field on real S x S grey crops of the drive's longest track (the
    quickest of ``passes`` passes over them: a 0.6 s pass is easily disturbed)."""
    (src,) = load_drives([root], cfg)
    track = max(src.drive.tracks.values(), key=lambda t: (len(t), -t.track_id))
    crops = []
    for f, frame in iter_frames(src.drive, track.first, track.first + min(len(track), pairs + 1)):
        i = int(np.searchsorted(track.frames, f))
        crops.append(cv2.cvtColor(crop(frame, square_roi(track.box[i], 3), cfg.size), cv2.COLOR_BGR2GRAY))
    fn = flow_function(cfg.flow)
    best = (float("inf"), float("inf"))
    for _ in range(passes):
        t = clocks()
        for a, b in zip(crops[:-1], crops[1:], strict=True):
            fn(a, b)
        best = min(best, since(t), key=lambda x: x[1])
    return best[0] / (len(crops) - 1), best[1] / (len(crops) - 1)


class FlowTimer:
    """Wraps lcprep.engine's flow_function so that the build's own Farneback calls are timed."""

    def __init__(self) -> None:
        self.cpu = 0.0

    def __call__(self, cfg):
        fn = flow_function(cfg)

        def timed(a, b):
            t = time.process_time()
            out = fn(a, b)
            self.cpu += time.process_time() - t
            return out

        return timed


def timed_build(root: Path, out: Path, cfg: BuildConfig):
    """((wall, CPU), report, CPU seconds inside the build's Farneback calls)."""
    timer = FlowTimer()
    engine.flow_function = timer
    try:
        t = clocks()
        report = build([root], out, cfg, workers=1)
        took = since(t)
    finally:
        engine.flow_function = flow_function
    shutil.rmtree(out)
    return took, report, timer.cpu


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
              + "; ".join(f"{name}: wall {w:.1f} s CPU {c:.1f} s (Farneback {fc:.1f})"
                          for name, ((w, c), _, fc) in builds.items()), flush=True)
    naive = None
    if kind == "longdrive" and not a.skip_naive:
        t = clocks()
        stats = naive_build([root], work / "naive", CONFIGS["x1..x4 x TTE 0,10,20 (12 datasets)"])
        naive = (since(t), stats)
        print(f"naive grid: wall {naive[0][0]:.1f} s, CPU {naive[0][1]:.1f} s, {stats}", flush=True)
    return {"runs": runs, "naive": naive}


def ratios(run: dict, name: str) -> tuple[float, float]:
    """(wall, CPU) ratio of build ``name`` to the floor, both from one run."""
    (w, c), rep, _ = run["builds"][name]
    return w / (run["dec"][0] + rep.flows * run["pair"][0]), c / (run["dec"][1] + rep.flows * run["pair"][1])


def best(runs: list[dict], name: str) -> dict:
    """Best-of-runs figures of build ``name``: the quickest decode, pair and build of the runs."""
    rep = runs[0]["builds"][name][1]
    dec = min(r["dec"][0] for r in runs), min(r["dec"][1] for r in runs)
    pair = min(r["pair"][0] for r in runs), min(r["pair"][1] for r in runs)
    fw, fc = dec[0] + rep.flows * pair[0], dec[1] + rep.flows * pair[1]
    bw = min(r["builds"][name][0][0] for r in runs)
    quickest = min(runs, key=lambda r: r["builds"][name][0][1])
    (_, bc), _, inside = quickest["builds"][name]
    return {"rep": rep, "floor": (fw, fc), "build": (bw, bc), "ratio": (bw / fw, bc / fc), "inside": inside,
            "dec_cpu": dec[1], "pair_cpu": pair[1]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=600)
    ap.add_argument("--overlap", type=int, default=2, help="vehicles on screen at once (longdrive)")
    ap.add_argument("--drives", default="longdrive,synth", help="comma-separated: longdrive, synth")
    ap.add_argument("--runs", type=int, default=3, help="runs of floor + builds; the best of each is reported")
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
    print(f"Each row: best of {a.runs} runs for the floor's parts and for the build; the range of the "
          "per-run CPU ratios last.")
    print("| drive | build | samples | frames decoded | unique flow fields | floor wall / CPU s | build wall / CPU s | "
          "ratio wall | ratio CPU | per-run CPU ratios | Farneback in the build, CPU s (isolated) |")
    print("|---|---|---:|---:|---:|---:|---:|---:|---:|---|---|")
    for kind, r in results.items():
        for name in CONFIGS:
            b = best(r["runs"], name)
            rep = b["rep"]
            samples = sum(d.manifest["total_samples"] for d in rep.datasets)
            cpu = [ratios(x, name)[1] for x in r["runs"]]
            print(f"| {kind} | {name} | {samples} | {rep.frames_decoded} | {rep.flows} | "
                  f"{b['floor'][0]:.1f} / {b['floor'][1]:.1f} | {b['build'][0]:.1f} / {b['build'][1]:.1f} | "
                  f"{b['ratio'][0]:.2f} | {b['ratio'][1]:.2f} | {min(cpu):.2f}-{max(cpu):.2f} | "
                  f"{b['inside']:.1f} ({rep.flows * b['pair_cpu']:.1f}) |")
    for kind, r in results.items():
        if not r["naive"]:
            continue
        (nw, nc), stats = r["naive"]
        grid = "x1..x4 x TTE 0,10,20 (12 datasets)"
        b = best(r["runs"], grid)
        (gw, gc), grep = b["build"], b["rep"]
        print()
        print(f"| grid (12 datasets), 1 worker, {kind} | wall s | CPU s | seeks | frames decoded | flow fields computed |")
        print("|---|---:|---:|---:|---:|---:|")
        print(f"| naive per-window extractor | {nw:.1f} | {nc:.1f} | {stats['seeks']} | {stats['frames_decoded']} | "
              f"{stats['flows']} |")
        print(f"| lcprep build | {gw:.1f} | {gc:.1f} | {grep.units} | {grep.frames_decoded} | {grep.flows} |")
        print(f"\nlcprep build is {nw / gw:.1f}x faster (wall), {nc / gc:.1f}x (CPU) than the naive extractor")


if __name__ == "__main__":
    main()
