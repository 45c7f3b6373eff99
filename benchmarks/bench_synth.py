"""Throughput of `lcprep synth`: planning, simulated detection, rendering, encoding, whole drives.

    python benchmarks/bench_synth.py                 # the demo default: 1 record x 2 drives x 400
    python benchmarks/bench_synth.py --frames 1000 --drives 1 --raw
    python benchmarks/bench_synth.py --frames 3000 --stages-only   # how planning scales

Runs on one core (OpenCV threads pinned to 1) and prints a Markdown table for
docs/performance.md. Each stage is timed on its own, then the whole generate() call.
"""

from __future__ import annotations

import argparse
import platform
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from lcprep.synth import SynthConfig, generate
from lcprep.synth.detect import detect
from lcprep.synth.render import Renderer
from lcprep.synth.scenario import plan_drive
from lcprep.synth.writers import VideoSink


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--records", type=int, default=1)
    ap.add_argument("--drives", type=int, default=2)
    ap.add_argument("--frames", type=int, default=400)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--raw", action="store_true")
    ap.add_argument("--stages-only", action="store_true", help="skip the whole generate() run")
    args = ap.parse_args()
    cv2.setNumThreads(1)
    cfg = SynthConfig(frames=args.frames)

    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        t = time.perf_counter()
        scn = plan_drive(args.seed, 1, 1, cfg)
        t_plan = time.perf_counter() - t
        t = time.perf_counter()
        truth = detect(scn)
        t_detect = time.perf_counter() - t
        renderer = Renderer(scn)
        t = time.perf_counter()
        frames = [renderer.frame(i) for i in range(min(args.frames, 100))]
        t_render = (time.perf_counter() - t) / len(frames)
        t = time.perf_counter()
        for i in range(min(args.frames, 30)):
            renderer.views(i)  # the ideal frame and the camera's (distorted) one, for --raw
        t_views = (time.perf_counter() - t) / min(args.frames, 30)
        sink = VideoSink(Path(tmp) / "v.mp4", None, 1920, 600, 10.0)
        t = time.perf_counter()
        for f in frames:
            sink.write(f)
        sink.close()
        t_encode = (time.perf_counter() - t) / len(frames)
        rows.append((f"plan one {args.frames}-frame drive (traffic + lane changes)",
                     f"{t_plan:.2f} s",
                     f"{len(scn.vehicles)} vehicles, {len(truth.events)} events"))
        rows.append(("simulated detections of one drive", f"{t_detect:.2f} s",
                     f"{sum(len(x) for x in truth.tracks.values())} detections"))
        rows.append(("render a 1920x600 frame", f"{t_render * 1e3:.1f} ms",
                     f"{1 / t_render:.0f} frames/s"))
        rows.append(("render ideal + lens frames (--raw or --mp4 distorted)", f"{t_views * 1e3:.1f} ms",
                     f"{1 / t_views:.0f} frames/s"))
        rows.append(("encode a frame (mp4v)", f"{t_encode * 1e3:.1f} ms",
                     f"{1 / t_encode:.0f} frames/s"))
        del frames
        if args.stages_only:
            _print(rows)
            return

        t = time.perf_counter()
        drives = generate(Path(tmp) / "out", records=args.records, drives=args.drives,
                          frames=args.frames, seed=args.seed, raw=args.raw)
        t_all = time.perf_counter() - t
        n = args.records * args.drives * args.frames
        events = sum(len(d.events) for d in drives)
        rows.append((f"generate {args.records}x{args.drives}x{args.frames} frames"
                     + (" + raw" if args.raw else ""), f"{t_all:.1f} s",
                     f"{n / t_all:.0f} frames/s, {events} events"))

    _print(rows)


def _print(rows: list[tuple[str, str, str]]) -> None:
    print(f"machine: {platform.machine()} {platform.processor() or ''}, python "
          f"{platform.python_version()}, numpy {np.__version__}, opencv {cv2.__version__}")
    print("| step | time | rate |")
    print("|---|---|---|")
    for name, value, rate in rows:
        print(f"| {name} | {value} | {rate} |")


if __name__ == "__main__":
    main()
