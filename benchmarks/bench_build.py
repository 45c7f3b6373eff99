"""Build wall time against its floor, and against the naive per-window extractor.

floor = time to decode the drive once, sequentially (lcprep.prevention.iter_frames, all frames)
      + time to compute the build's unique flow fields, alone: the very grey crop pairs the build
        computes (captured once from an untimed build), Farneback on each in a tight loop
      (divided by workers; this script runs one worker, OpenCV on one thread throughout).

Farneback's cost depends a little on the crops (up to 7 % between tracks of one drive), so the
floor times the build's own pairs rather than a sample of them. Both parts of the floor are
measured outside the build, and every timing is taken ``--runs`` times: the ratio reported is
the best build over the best floor (the least disturbed run of each, as timeit advises; the
machine may be shared), with the range of the per-run ratios beside it. The Farneback time spent
*inside* the build (the same calls, timed where they run) is reported beside the floor's.

    python benchmarks/bench_build.py [--frames 600] [--overlap 2] [--drives longdrive,synth] [--only x3|grid]
        [--skip-naive]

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

from lcprep.build import build, load_drives  # noqa: E402
from lcprep.config import BuildConfig  # noqa: E402
from lcprep.pipeline import units  # noqa: E402
from lcprep.pipeline.flow import flow_function  # noqa: E402
from lcprep.prevention import iter_frames  # noqa: E402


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


def unique_pairs(root: Path, cfg: BuildConfig, out: Path) -> list[tuple[np.ndarray, np.ndarray]]:
    """The (prev, next) grey crops of every unique flow field the build computes, in its order:
    captured from one untimed build of the same drive and config."""
    pairs: list[tuple[np.ndarray, np.ndarray]] = []

    def capture(flow_cfg):
        fn = flow_function(flow_cfg)

        def keep(a, b):
            pairs.append((a.copy(), b.copy()))
            return fn(a, b)

        return keep

    units.flow_function = capture
    try:
        build([root], out, cfg, workers=1)
    finally:
        units.flow_function = flow_function
        shutil.rmtree(out, ignore_errors=True)
    return pairs


def fields_seconds(pairs: list[tuple[np.ndarray, np.ndarray]], cfg: BuildConfig) -> tuple[float, float]:
    """Time to compute those flow fields, one after another, nothing else in between."""
    fn = flow_function(cfg.flow)
    t = clocks()
    for a, b in pairs:
        fn(a, b)
    return since(t)


class FlowTimer:
    """Wraps lcprep.pipeline.units' flow_function so that the build's own Farneback calls are timed."""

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
    units.flow_function = timer
    try:
        t = clocks()
        report = build([root], out, cfg, workers=1)
        took = since(t)
    finally:
        units.flow_function = flow_function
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
    pairs = {name: unique_pairs(root, cfg, work / f"{kind}-pairs") for name, cfg in CONFIGS.items() if name in a.builds}
    runs = []
    for i in range(a.runs):
        dec, n = decode_seconds(root, single)
        fields = {name: fields_seconds(p, CONFIGS[name]) for name, p in pairs.items()}
        builds = {name: timed_build(root, work / f"{kind}-{i}-{j}", cfg)
                  for j, (name, cfg) in enumerate(CONFIGS.items()) if name in a.builds}
        runs.append({"dec": dec, "fields": fields, "builds": builds})
        print(f"{kind} run {i}: {n} frames 1920x600; decode wall {dec[0]:.2f} s, CPU {dec[1]:.2f} s; "
              + "; ".join(f"{name}: {len(pairs[name])} fields alone {fields[name][1]:.1f} s CPU, build wall {w:.1f} s "
                          f"CPU {c:.1f} s (Farneback inside {fc:.1f})"
                          for name, ((w, c), _, fc) in builds.items()), flush=True)
    naive = None
    if kind == "longdrive" and not a.skip_naive and "x1..x4 x TTE 0,10,20 (12 datasets)" in a.builds:
        t = clocks()
        stats = naive_build([root], work / "naive", CONFIGS["x1..x4 x TTE 0,10,20 (12 datasets)"])
        naive = (since(t), stats)
        print(f"naive grid: wall {naive[0][0]:.1f} s, CPU {naive[0][1]:.1f} s, {stats}", flush=True)
    return {"runs": runs, "naive": naive}


def ratios(run: dict, name: str) -> tuple[float, float]:
    """(wall, CPU) ratio of build ``name`` to the floor, both from one run."""
    (w, c), _, _ = run["builds"][name]
    fw, fc = run["fields"][name]
    return w / (run["dec"][0] + fw), c / (run["dec"][1] + fc)


def best(runs: list[dict], name: str) -> dict:
    """Best-of-runs figures of build ``name``: the quickest decode, flow fields and build of the runs."""
    rep = runs[0]["builds"][name][1]
    dec = min(r["dec"][0] for r in runs), min(r["dec"][1] for r in runs)
    fields = min(r["fields"][name][0] for r in runs), min(r["fields"][name][1] for r in runs)
    fw, fc = dec[0] + fields[0], dec[1] + fields[1]
    bw = min(r["builds"][name][0][0] for r in runs)
    quickest = min(runs, key=lambda r: r["builds"][name][0][1])
    (_, bc), _, inside = quickest["builds"][name]
    return {"rep": rep, "floor": (fw, fc), "build": (bw, bc), "ratio": (bw / fw, bc / fc), "inside": inside,
            "fields_cpu": fields[1]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=600)
    ap.add_argument("--overlap", type=int, default=2, help="vehicles on screen at once (longdrive)")
    ap.add_argument("--drives", default="longdrive,synth", help="comma-separated: longdrive, synth")
    ap.add_argument("--runs", type=int, default=3, help="runs of floor + builds; the best of each is reported")
    ap.add_argument("--skip-naive", action="store_true")
    ap.add_argument("--only", choices=["x3", "grid"], help="time only this build (default: both)")
    a = ap.parse_args()
    a.builds = [n for n in CONFIGS if a.only is None or n.startswith("x3" if a.only == "x3" else "x1..x4")]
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
          "ratio wall | ratio CPU | per-run CPU ratios | Farneback CPU s: inside the build / alone |")
    print("|---|---|---:|---:|---:|---:|---:|---:|---:|---|---|")
    for kind, r in results.items():
        for name in a.builds:
            b = best(r["runs"], name)
            rep = b["rep"]
            samples = sum(d.manifest.total_samples for d in rep.datasets)
            cpu = [ratios(x, name)[1] for x in r["runs"]]
            print(f"| {kind} | {name} | {samples} | {rep.frames_decoded} | {rep.flows} | "
                  f"{b['floor'][0]:.1f} / {b['floor'][1]:.1f} | {b['build'][0]:.1f} / {b['build'][1]:.1f} | "
                  f"{b['ratio'][0]:.2f} | {b['ratio'][1]:.2f} | {min(cpu):.2f}-{max(cpu):.2f} | "
                  f"{b['inside']:.1f} / {b['fields_cpu']:.1f} |")
    for kind, r in results.items():
        if not r["naive"]:
            continue
        (nw, nc), stats = r["naive"]
        grid = "x1..x4 x TTE 0,10,20 (12 datasets)"
        b = best(r["runs"], grid)
        (gw, gc), grep = b["build"], b["rep"]
        print()
        print(f"| grid (12 datasets), 1 worker, {kind} | wall s | CPU s | seeks | frames decoded | flow "
              "fields computed |")
        print("|---|---:|---:|---:|---:|---:|")
        print(f"| naive per-window extractor | {nw:.1f} | {nc:.1f} | {stats['seeks']} | {stats['frames_decoded']} | "
              f"{stats['flows']} |")
        print(f"| lcprep build | {gw:.1f} | {gc:.1f} | {grep.units} | {grep.frames_decoded} | {grep.flows} |")
        print(f"\nlcprep build is {nw / gw:.1f}x faster (wall), {nc / gc:.1f}x (CPU) than the naive extractor")


if __name__ == "__main__":
    main()
