"""Lens undistortion: decode + undistort against decode alone, per frame, and the auto scores.

Writes one synthetic drive with the raw video (the camera's distorted image) and an undistorted
mp4, and a second drive of the same scene whose mp4 is distorted. Then, for raw and mp4, it times
decoding a run of frames sequentially (``lcprep.prevention.iter_frames``) with and without
``undistort=True`` (the toolkit's ``initUndistortRectifyMap(K, d, I, K)`` + cubic ``remap``, maps
built once per drive and cached), best of --repeat runs, and prints ms per frame. Last, it prints
the ``--undistort auto`` decision with both scores for the three videos.

    python benchmarks/bench_undistort.py [--frames 120] [--repeat 3]
"""

from __future__ import annotations

import argparse
import os
import platform
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import cv2

from lcprep.prevention import decide_undistort, iter_frames, open_drive
from lcprep.prevention.undistort import format_decision
from lcprep.synth import SynthConfig, generate


def per_frame(drive, undistort: bool, repeat: int) -> float:
    best = float("inf")
    for _ in range(repeat):
        t = time.perf_counter()
        n = sum(1 for _, f in iter_frames(drive, undistort=undistort) if f is not None)
        best = min(best, (time.perf_counter() - t) / n)
    return best * 1e3


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=120)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        (d,) = generate(root / "a", drives=1, frames=args.frames, seed=args.seed, raw=True)
        (dd,) = generate(root / "b", drives=1, frames=args.frames, seed=args.seed,
                         config=replace(SynthConfig(), mp4_distorted=True))
        raw = open_drive(d.path, video=d.path / "video_camera1.raw")
        mp4 = open_drive(d.path)
        mp4d = open_drive(dd.path)
        print(f"machine: {platform.machine()} {os.cpu_count()} cpus, python {platform.python_version()}, "
              f"opencv {cv2.__version__} ({cv2.getNumThreads()} threads)")
        print(f"{args.frames} frames of 1920x600, best of {args.repeat}")
        print("| video | decode ms/frame | decode + undistort ms/frame | undistort alone |")
        print("|---|---:|---:|---:|")
        for name, drive in (("raw (BayerBG)", raw), ("mp4 (mp4v)", mp4)):
            iter_frames(drive, 0, 1, undistort=True).__next__()  # build the maps once (cached)
            a = per_frame(drive, False, args.repeat)
            b = per_frame(drive, True, args.repeat)
            print(f"| {name} | {a:.2f} | {b:.2f} | {b - a:.2f} |")
        print()
        print("| video | auto decision |")
        print("|---|---|")
        for name, drive in (("mp4 written undistorted", mp4), ("mp4 written distorted", mp4d),
                            ("raw", raw)):
            print(f"| {name} | {format_decision(decide_undistort(drive, 'auto').to_dict())} |")


if __name__ == "__main__":
    main()
