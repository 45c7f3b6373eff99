"""Vehicle-frames per second of `lctrain predict` against the extractor alone (docs/performance.md).

    python benchmarks/bench_predict.py [--frames 60] [--models disjoint,multiplier] [--width 1.0]
                                       [--device cpu] [--batch-size 16] [--threads 0] [--repeat 1]
                                       [--skip-extractor] [--json FILE]

One synthetic drive (``lcprep synth``, seed 0) is swept at stride 1 with the default build recipe
(ROI x3, 112 px, Farneback, JPEG 90 round trip) and the default fit config (horizon 20; the
multiplier's 5 anchor frames of 10 fields). Measured, each on the whole sweep, best of ``--repeat``:

- ``extractor``: reader + planner sweep + one-pass extractor (decode, crops, flow), no model;
- ``inputs``: the same plus predict's input making (JPEG round trip, dequantise, eval transform);
- ``predict <model>``: the whole of ``predict_drive`` (random weights: throughput does not depend
  on them), for each model at ``--width`` (1.0 = the paper's CNN-M-2048 / ResNet-50).

A vehicle-frame is one (track, frame) row of the predictions table. Every track's first
horizon - 1 frames are cut and flowed but give no row, so short drives understate the rate.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT)]


def setup(frames: int, tmp: Path):
    from lcprep.cli import main as lcprep
    from lcprep.prevention import find_drives, open_drive

    try:
        lcprep(["synth", str(tmp / "drives"), "--records", "1", "--drives", "1", "--frames", str(frames), "--seed", "0"])
    except SystemExit as exc:
        if exc.code:
            raise
    return open_drive(find_drives(tmp / "drives")[0])


def recipe():
    from lcprep.config import BuildConfig
    from lctrain.predict.recipe import Recipe

    b = BuildConfig(scales=(3,))
    return Recipe(b, 3, b.horizon, "roi-x3/tte-20", "")


def best(fn, repeat: int) -> tuple[float, float, int]:
    """(wall s, CPU s of this process, rows) of the quickest run. CPU time is the steadier figure
    on a shared machine: wall time adds the wait for a free core."""
    runs, rows = [], 0
    for _ in range(repeat):
        t, c = time.perf_counter(), time.process_time()
        rows = fn()
        runs.append((time.perf_counter() - t, time.process_time() - c))
    wall, cpu = min(runs)
    return wall, cpu, rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=60)
    ap.add_argument("--models", default="disjoint,multiplier")
    ap.add_argument("--width", type=float, default=1.0)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--batch-size", type=int, default=16)
    ap.add_argument("--threads", type=int, default=0, help="torch threads (0: torch's default)")
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--skip-extractor", action="store_true", help="time the models only")
    ap.add_argument("--json", default=None)
    a = ap.parse_args()
    import cv2
    import torch

    from lctrain.fit.config import FitConfig
    from lctrain.models.bundle import build_parts
    from lctrain.predict.sweep import Model, predict_drive, sweep_inputs

    if a.threads > 0:
        torch.set_num_threads(a.threads)
    dev = torch.device(a.device)
    rec = recipe()
    out = {"machine": f"{platform.machine()}, {os.cpu_count()} CPUs, torch {torch.__version__} "
                      f"({torch.get_num_threads()} threads), OpenCV {cv2.__version__}",
           "device": torch.cuda.get_device_name(0) if dev.type == "cuda" else "cpu",
           "frames": a.frames, "width": a.width, "batch_size": a.batch_size}
    with tempfile.TemporaryDirectory() as tmp:
        drive = setup(a.frames, Path(tmp))
        spec = FitConfig("-", "-", model="disjoint").input_spec(train=False)

        def extractor() -> int:
            sw, _ = sweep_inputs(rec, spec, drive)
            from lcprep.pipeline.extract import Failed, extract, max_roi_side
            from lcprep.pipeline.flow import flow_function
            from lcprep.prevention import iter_frames

            b = rec.build
            start, stop = min(w.first for w in sw.windows), max(w.last for w in sw.windows) + 1
            return sum(not isinstance(x, Failed) for x in extract(
                iter_frames(drive, start, stop), sw.windows, (3,), b.size, flow_function(b.flow), b.flow.bound,
                max_side=max_roi_side(drive.width, drive.height)))

        def inputs() -> int:
            _, items = sweep_inputs(rec, spec, drive)
            return sum(1 for _ in items)

        results = {}
        sw, _ = sweep_inputs(rec, spec, drive)
        out["tracks"] = len({w.track_id for w in sw.windows})
        names = [] if a.skip_extractor else [("extractor", extractor), ("inputs", inputs)]
        for name, fn in names:
            s, c, rows = best(fn, a.repeat)
            results[name] = {"seconds": s, "cpu_seconds": c, "rows": rows, "vehicle_frames_per_s": rows / s,
                             "vehicle_frames_per_cpu_s": rows / c}
            print(f"{name}: {rows} vehicle-frames in {s:.2f} s ({c:.2f} CPU s) = {rows / s:.1f}/s", flush=True)
        for model in a.models.split(","):
            cfg = FitConfig("-", "-", model=model, width=a.width, batch_size=a.batch_size)
            parts = build_parts(cfg.model_config(3, rec.build.size))
            for m in parts.values():
                m.to(dev).eval()
            mdl = Model(cfg, parts, rec, dev, "", 0)
            stats = {}

            def run(mdl=mdl, stats=stats) -> int:
                r = predict_drive(mdl, drive, 1, a.batch_size)
                stats.update(r.stats)
                return r.rows

            s, c, rows = best(run, a.repeat)
            results[f"predict {model}"] = {"seconds": s, "cpu_seconds": c, "rows": rows,
                                           "vehicle_frames_per_s": rows / s, "vehicle_frames_per_cpu_s": rows / c,
                                           "crops": stats.get("crops"), "flows": stats.get("flows")}
            print(f"predict {model} (width {a.width:g}): {rows} vehicle-frames in {s:.2f} s ({c:.2f} CPU s) "
                  f"= {rows / s:.1f}/s; {stats.get('crops')} crops, {stats.get('flows')} flow fields", flush=True)
        out["results"] = results
    print(json.dumps(out, indent=1))
    if a.json:
        Path(a.json).write_text(json.dumps(out, indent=1) + "\n")


if __name__ == "__main__":
    main()
