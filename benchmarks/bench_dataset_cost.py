"""The paper's 12-dataset grid (x1..x4 x TTE 0/10/20) on the whole PREVENTION dataset, from measured costs.

    python benchmarks/bench_dataset_cost.py [--frames 300] [--seed 0] [--real-frames 232000]
                                            [--ray-startup-s 4.2] [--ray-unit-s 0.0]

One synthetic raw drive (``lcprep synth --raw``, default traffic) is measured stage by stage, in
this process, OpenCV on one thread, CPU seconds (``time.process_time``):

- ``decode``: a raw frame read and debayered (``iter_frames``), and an mp4 frame (web layout);
- ``undistort``: the lens correction of the frame's ROI parts for the whole grid (all four scales;
  ``region_undistorter``, as the build does it);
- ``crops``: one ROI cut and resized to 112 px plus its grey copy (``lcprep.pipeline.roi.crop``);
- ``flow``: one Farneback field between two consecutive 112 px grey crops (every 3rd frame's pairs);
- ``encode + write``: the rest of a real grid build of the same drive (``lcprep build --roi
  x1,x2,x3,x4 --tte 0,10,20 --undistort on``, one worker, in a child process): its CPU minus the
  stages above times the build's own counts (frames decoded, crops, flow fields), per sample.

Extrapolated to ``--real-frames`` (docs/prevention-format.md: 11 drives, at least 232,000 frames at
10 Hz, about 6.4 h) for the per-frame stages (every frame decoded and corrected: an upper bound, a
build decodes only the frames its windows need) and to ``--real-samples`` for the per-sample ones
(docs/performance.md, decoded cache: ~3,890 windows per dataset from the real label counts, NLC
3110 / LLC 342 / RLC 438, x 12 datasets), with the synthetic build's crops and fields per sample
(synthetic drives change lanes far more often than real traffic, so their samples per frame
are ~10x the real ones and per-frame counts would overstate the crops and flow). 16 cores: the build's units (2,000
frames each: 116+ units for the dataset) run one per core. Ray on 4 x 16 cores: the same work
over 64 cores plus Ray's start-up and per-unit overhead as ``benchmarks/bench_distributed.py``
measured them (``--ray-startup-s``, ``--ray-unit-s``). Bytes: the build's shards per sample; the
decoded cache: every sample's uint8 window (N x S x S x 3 + (N-1) x S x S x 2 bytes).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT)]

GRID = dict(scales=(1, 2, 3, 4), ttes=(0, 10, 20))
CHILD = r"""
import json, sys, time
import cv2
cv2.setNumThreads(1)
from lcprep.build import build
from lcprep.config import BuildConfig
t = time.process_time()
r = build([sys.argv[1]], sys.argv[2], BuildConfig(scales=(1, 2, 3, 4), ttes=(0, 10, 20), undistort="on"),
          workers=1, progress=False)
cpu = time.process_time() - t
print(json.dumps({"cpu": cpu, "frames": r.frames_decoded, "crops": r.crops, "flows": r.flows, "units": r.units}))
"""


def load() -> str:
    return " ".join(f"{v:.1f}" for v in os.getloadavg())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--real-frames", type=int, default=232_000)
    ap.add_argument("--real-samples", type=int, default=12 * 3890,
                    help="samples of the grid on the real labels (12 datasets x ~3,890 windows)")
    ap.add_argument("--ray-startup-s", type=float, default=4.2)
    ap.add_argument("--ray-unit-s", type=float, default=0.0)
    a = ap.parse_args()
    import cv2

    from lcprep.config import BuildConfig
    from lcprep.pipeline.flow import flow_function
    from lcprep.pipeline.plan import plan_drive
    from lcprep.pipeline.roi import crop, square_rois
    from lcprep.prevention import iter_frames, open_drive
    from lcprep.prevention.undistort import region_undistorter
    from lcprep.synth import generate

    cv2.setNumThreads(1)
    cfg = BuildConfig(**GRID, undistort="on")
    print(f"# {platform.machine()} {os.cpu_count()} cpus, python {platform.python_version()}, OpenCV "
          f"{cv2.__version__}, 1 thread; {a.frames}-frame synthetic raw drive, seed {a.seed}; load average "
          f"at start {load()}", flush=True)
    with tempfile.TemporaryDirectory() as tmp:
        (d,) = generate(Path(tmp) / "src", drives=1, frames=a.frames, seed=a.seed, raw=True)
        web = open_drive(d.path)  # the mp4 (web layout), for comparison
        t = time.process_time()
        n_mp4 = sum(1 for _ in iter_frames(web))
        mp4_ms = (time.process_time() - t) / n_mp4 * 1e3
        (d.path / "video_camera1.mp4").unlink()  # the build reads the raw video (toolkit layout)
        drive = open_drive(d.path)
        assert drive.files.video_kind == "raw"
        need: dict[int, set] = {}
        for tp in plan_drive(drive, cfg).values():
            for w in tp.windows:
                for s in cfg.scales:
                    for f, r in zip(w.frames, square_rois(w.boxes, s), strict=True):
                        need.setdefault(f, set()).add((w.track_id, s, r))
        fix = region_undistorter(drive.intrinsics, drive.width, drive.height)
        flow_fn = flow_function(cfg.flow)
        spent = dict(decode=0.0, undistort=0.0, crops=0.0, flow=0.0)
        count = dict(decode=0, undistort=0, crops=0, flow=0)
        prev: dict = {}
        it = iter_frames(drive)
        while True:
            t = time.process_time()
            got = next(it, None)
            spent["decode"] += time.process_time() - t
            if got is None:
                break
            f, frame = got
            count["decode"] += 1
            rois = sorted(need.get(f, ()), key=lambda k: (k[0], k[1], k[2].x, k[2].y, k[2].side))
            if not rois:
                prev = {}
                continue
            parts = sorted({(max(r.x, 0), max(r.y, 0), min(r.x + r.side, drive.width), min(r.y + r.side, drive.height))
                            for _, _, r in rois if r.x + r.side > 0 and r.y + r.side > 0
                            and r.x < drive.width and r.y < drive.height})
            t = time.process_time()
            frame = fix(frame, parts)
            spent["undistort"] += time.process_time() - t
            count["undistort"] += 1
            cur = {}
            t = time.process_time()
            for track, s, r in rois:
                cur[(track, s)] = cv2.cvtColor(crop(frame, r, cfg.size), cv2.COLOR_BGR2GRAY)
            spent["crops"] += time.process_time() - t
            count["crops"] += len(rois)
            if f % 3 == 0:
                pairs = [(prev[k], g) for k, g in cur.items() if k in prev]
                t = time.process_time()
                for p, g in pairs:
                    flow_fn(p, g)
                spent["flow"] += time.process_time() - t
                count["flow"] += len(pairs)
            prev = cur
        per = {k: spent[k] / max(count[k], 1) for k in spent}  # CPU s per unit of each stage
        out = Path(tmp) / "out"
        r = subprocess.run([sys.executable, "-c", CHILD, str(d.path), str(out)], check=True, capture_output=True,
                           text=True, cwd=ROOT)
        b = json.loads(r.stdout.strip().splitlines()[-1])
        samples, shard_bytes, cache_bytes = 0, 0, 0
        for mf in sorted(out.rglob("manifest.json")):
            m = json.loads(mf.read_text())
            n = sum(int(s["samples"]) for s in m["shards"])
            samples += n
            shard_bytes += sum(int(s["bytes"]) for s in m["shards"])
            hz, size = int(m["config"]["horizon"]), int(m["config"]["size"])
            cache_bytes += n * (hz * size * size * 3 + (hz - 1) * size * size * 2)
        stages_cpu = (b["frames"] * (per["decode"] + per["undistort"]) + b["crops"] * per["crops"]
                      + b["flows"] * per["flow"])
        rest = max(b["cpu"] - stages_cpu, 0.0)
        per_sample_rest = rest / max(samples, 1)
    fs = a.real_frames / b["frames"]  # per-frame stages: every frame decoded and corrected (an upper bound)
    ss = a.real_samples / max(samples, 1)  # per-sample stages: the synthetic drive's crops and fields per sample
    rows = [
        ("decode (raw frame, debayer)", "frame", per["decode"], b["frames"], fs),
        ("undistort (the grid's ROI parts)", "frame", per["undistort"], b["frames"], fs),
        ("crops (cut + resize to 112 + grey)", "crop", per["crops"], b["crops"], ss),
        ("flow (Farneback, 112 px)", "field", per["flow"], b["flows"], ss),
        ("encode + write + the rest", "sample", per_sample_rest, samples, ss),
    ]
    print(f"grid build of the synthetic drive: {b['cpu']:.1f} CPU s, {b['frames']} frames decoded, {b['crops']} crops, "
          f"{b['flows']} flow fields, {samples} samples, {shard_bytes / 1e6:.1f} MB of shards; "
          f"mp4 decode {mp4_ms:.2f} ms/frame (web layout, for comparison)")
    print()
    print(f"| stage | per | CPU ms each | in the synthetic build | for {a.real_frames:,} frames / {a.real_samples:,} "
          "samples | CPU h (1 core) |")
    print("|---|---|---:|---:|---:|---:|")
    total = 0.0
    for name, unit, sec, n, k in rows:
        real = sec * n * k
        total += real
        print(f"| {name} | {unit} | {sec * 1e3:.2f} | {n:,} | {n * k:,.0f} | {real / 3600:.2f} |")
    units = -(-a.real_frames // 2000)
    ray = total / 64 + a.ray_startup_s + a.ray_unit_s * units
    print(f"| **grid build** | | | | | **{total / 3600:.2f}** |")
    print()
    print(f"| machine | wall hours (CPU bound, {units}+ units of 2,000 frames) |")
    print("|---|---:|")
    print(f"| 1 core | {total / 3600:.2f} |")
    print(f"| 16 cores (local engine, one unit per core) | {total / 16 / 3600:.2f} |")
    print(f"| Ray, 4 x 16 cores (+ {a.ray_startup_s:g} s start-up, {a.ray_unit_s:g} s per unit) | {ray / 3600:.2f} |")
    print()
    print(f"| output for {a.real_frames:,} frames | GB |")
    print("|---|---:|")
    print(f"| shards (12 datasets, {a.real_samples:,} samples) | {shard_bytes * ss / 1e9:.1f} |")
    print(f"| decoded cache for the grid (uint8 windows, every sample) | {cache_bytes * ss / 1e9:.1f} |")
    print(f"# load average at end {load()}")


if __name__ == "__main__":
    main()
