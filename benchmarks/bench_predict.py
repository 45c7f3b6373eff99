"""`lctrain predict`: CPU vehicle-frames/s per core of each stage, and the end-to-end rate with --workers N.

    python benchmarks/bench_predict.py [--frames 800] [--model disjoint] [--width 0.25] [--workers 1,2]
                                       [--batch-size 16] [--repeat 1] [--json FILE]

One synthetic drive (``lcprep synth``, seed 0, default traffic) is swept at stride 1 with the default
build recipe (ROI x3, 112 px, Farneback, JPEG 90 round trip, 4:4:4) and the default fit config
(horizon 20). A vehicle-frame is one (track, frame) row of the predictions table.

Per stage, from one in-process run of ``predict_drive`` (``--workers 1``, OpenCV and torch on one
thread), CPU seconds of this process (``time.process_time``), each stage timed where it runs:

- ``decode``: the drive's frames read alone (``iter_frames``), as a reference;
- ``extractor``: decode, crops and flow fields of every unit (the run's CPU minus the two below);
- ``inputs``: input making (``InputMaker``: JPEG round trip of the frames read, the eval transform
  of the stored codes);
- ``model``: the forward passes (random weights at ``--width``: throughput does not depend on them).

End to end: wall seconds of ``predict_drive(..., workers=N)`` for each N of ``--workers`` (the units
of ``lctrain.predict.sweep.CHUNK_FRAMES`` frames in N DataLoader worker processes, the model in
this one), with the CPU of this process and of its workers; the load average is printed beside it,
since wall time on a shared machine includes the wait for a core.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT)]


def setup(frames: int, tmp: Path):
    from lcprep.prevention import find_drives, open_drive
    from lcprep.synth import generate

    generate(tmp / "drives", records=1, drives=1, frames=frames, seed=0)
    return open_drive(find_drives(tmp / "drives")[0])


def recipe():
    from lcprep.config import BuildConfig
    from lctrain.data import Recipe

    b = BuildConfig(scales=(3,))
    return Recipe(b, 3, b.horizon, "roi-x3/tte-20", "")


def children_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def load() -> str:
    return " ".join(f"{v:.1f}" for v in os.getloadavg())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=800)
    ap.add_argument("--model", default="disjoint")
    ap.add_argument("--width", type=float, default=0.25)
    ap.add_argument("--workers", default="1,2")
    ap.add_argument("--batch-size", type=int, default=16)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--json", default=None)
    a = ap.parse_args()
    import cv2
    import torch

    import lctrain.predict.inputs as inputs_mod
    import lctrain.predict.sweep as sweep
    from lcprep.prevention import iter_frames
    from lctrain.fit.config import FitConfig
    from lctrain.models.bundle import build_parts
    from lctrain.predict import Model, predict_drive

    cv2.setNumThreads(1)
    torch.set_num_threads(1)
    dev = torch.device(a.device)
    rec = recipe()
    out: dict = {"machine": f"{platform.machine()}, {os.cpu_count()} CPUs, torch {torch.__version__}, "
                            f"OpenCV {cv2.__version__}", "frames": a.frames, "model": a.model, "width": a.width,
                 "batch_size": a.batch_size, "chunk_frames": sweep.CHUNK_FRAMES}
    with tempfile.TemporaryDirectory() as tmp:
        drive = setup(a.frames, Path(tmp))
        cfg = FitConfig(model=a.model, width=a.width, batch_size=a.batch_size)
        parts = build_parts(cfg.model_config(3, rec.build.size))
        for m in parts.values():
            m.to(dev).eval()
        mdl = Model(cfg, parts, rec, dev, "", 0)
        print(f"# {out['machine']}; {a.frames}-frame synthetic drive; {a.model} at width {a.width:g}, batch "
              f"{a.batch_size}; load average at start {load()}", flush=True)

        # Stages, in process: wrap the two timed calls where predict makes them.
        spent = {"inputs": 0.0, "model": 0.0}
        real_call, real_forward = inputs_mod.InputMaker.__call__, sweep.forward

        def timed_call(self, ex):
            t = time.process_time()
            r = real_call(self, ex)
            spent["inputs"] += time.process_time() - t
            return r

        def timed_forward(model, batch):
            t = time.process_time()
            r = real_forward(model, batch)
            spent["model"] += time.process_time() - t
            return r

        best = None
        for _ in range(a.repeat):
            spent.update(inputs=0.0, model=0.0)
            inputs_mod.InputMaker.__call__, sweep.forward = timed_call, timed_forward
            try:
                t = time.process_time()
                res = predict_drive(mdl, drive, 1, a.batch_size)
                total = time.process_time() - t
            finally:
                inputs_mod.InputMaker.__call__, sweep.forward = real_call, real_forward
            run = (total, dict(spent), res)
            best = run if best is None or total < best[0] else best
        total, spent_best, res = best
        rows = res.rows
        t = time.process_time()
        n_frames = sum(1 for _, f in iter_frames(drive) if f is not None)
        decode = time.process_time() - t
        stages = {"decode (reference)": decode * res.stats["frames"] / max(n_frames, 1),
                  "extractor": total - spent_best["inputs"] - spent_best["model"],
                  "inputs": spent_best["inputs"], "model": spent_best["model"]}
        out["rows"], out["tracks"], out["units"] = rows, len(set(res.track_id.tolist())), None
        out["stats"] = res.stats
        print(f"{rows} vehicle-frames of {out['tracks']} tracks; {res.stats['frames']} frames decoded, "
              f"{res.stats['crops']} crops, {res.stats['flows']} flow fields (units of {sweep.CHUNK_FRAMES} frames)")
        print("| stage | CPU s | CPU ms per vehicle-frame | vehicle-frames per CPU s (one core) | x extractor |")
        print("|---|---:|---:|---:|---:|")
        for name, sec in stages.items():
            print(f"| {name} | {sec:.2f} | {sec / rows * 1e3:.2f} | {rows / sec:.1f} | "
                  f"{sec / stages['extractor']:.2f} |")
        feed = stages["extractor"] + stages["inputs"]
        print(f"| extractor + inputs (what a worker does) | {feed:.2f} | {feed / rows * 1e3:.2f} | "
              f"{rows / feed:.1f} | |")
        out["stages_cpu_s"] = stages
        results = {}
        for n in (int(v) for v in a.workers.split(",")):
            runs = []
            for _ in range(a.repeat):
                c0, k0, w0 = time.process_time(), children_cpu(), time.perf_counter()
                r = predict_drive(mdl, drive, 1, a.batch_size, workers=n)
                runs.append((time.perf_counter() - w0, time.process_time() - c0, children_cpu() - k0, r.rows))
            wall, cpu, kids, got = min(runs)
            assert got == rows
            results[n] = {"wall_s": wall, "cpu_s": cpu, "workers_cpu_s": kids, "vehicle_frames_per_s": rows / wall,
                          "load": load()}
            print(f"end to end, --workers {n}: {rows / wall:.1f} vehicle-frames/s ({wall:.1f} s wall; CPU {cpu:.1f} s "
                  f"here + {kids:.1f} s in workers); load average {load()}", flush=True)
        if len(results) > 1:
            base = results[min(results)]["vehicle_frames_per_s"]
            for n, r in results.items():
                print(f"--workers {n}: {r['vehicle_frames_per_s'] / base:.2f}x --workers {min(results)}")
        out["end_to_end"] = results
    print(json.dumps(out, indent=1, default=str))
    if a.json:
        Path(a.json).write_text(json.dumps(out, indent=1, default=str) + "\n")


if __name__ == "__main__":
    main()
