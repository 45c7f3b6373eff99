"""A short prepared GPU check for lctrain (about 2-3 minutes on one H100): run it where a GPU is lent.

    python benchmarks/gpu_check.py [--out DIR]        # DIR defaults to $OUT or .
    python benchmarks/gpu_check.py --study full --seed 31   # + the anticipation study on the GPU

1. training-step throughput of every model at the paper's sizes, float32 and AMP (float16 autocast
   + GradScaler), with peak GPU memory;
2. an end-to-end `lctrain fit` on a tiny synthetic dataset with --device cuda (AMP path, checkpoint,
   report), for the disjoint and a small multiplier net;
3. `lctrain predict` throughput (vehicle-frames/s) on one 1600-frame synthetic drive at stride 1,
   for the disjoint and the multiplier nets at full width with batches on the GPU, with the
   extractor in cores - 1 worker processes (--workers) and in-process, beside the extractor +
   inputs alone on one core (benchmarks/bench_predict.py's stages);
4. with ``--study full`` (or ``quick``), then benchmarks/anticipation_study.py at that budget with
   ``--device cuda`` into DIR/study (issue 20; the full budget's synth and build run on the CPUs
   and take most of its time: give it a session of its own).

Needs torch with CUDA plus lcprep's dependencies (numpy, opencv-python-headless, webdataset, click,
tqdm) importable; nothing is downloaded. Writes gpu_check.json and prints a markdown table.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT), str(ROOT / "tests" / "support"), str(ROOT / "benchmarks")]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default=os.environ.get("OUT", "."))
    ap.add_argument("--steps", type=int, default=10)
    ap.add_argument("--cpu-smoke", action="store_true",
                    help="run the same script on CPU with tiny models (checks the script, measures nothing)")
    ap.add_argument("--study", choices=("quick", "full"), default=None,
                    help="then run benchmarks/anticipation_study.py at this budget on the device into OUT/study")
    ap.add_argument("--seed", type=int, default=31, help="the study's seed")
    a = ap.parse_args()
    missing = []
    for mod in ("torch", "numpy", "cv2", "webdataset", "click", "tqdm"):
        try:
            __import__(mod)
        except ImportError:
            missing.append(mod)
    if missing:
        sys.exit(f"gpu_check: missing modules {missing}; install lcprep's dependencies and a CUDA torch first")
    import torch

    if not torch.cuda.is_available() and not a.cpu_smoke:
        sys.exit("gpu_check: torch.cuda.is_available() is False (CPU build of torch, or no GPU)")
    from bench_train_step import bench

    dev = torch.device("cpu" if a.cpu_smoke else "cuda")
    width, big, small, steps = (0.125, 2, 1, 1) if a.cpu_smoke else (1.0, 128, 16, a.steps)
    name = "cpu (smoke test)" if a.cpu_smoke else torch.cuda.get_device_name(0)
    result = {"device": name, "torch": torch.__version__, "cuda": torch.version.cuda, "steps": [], "fit": []}
    print(f"# {result['device']}, torch {result['torch']}, CUDA {result['cuda']}")
    print("| model | batch | amp | train samples/s | peak GiB |")
    print("|---|---|---|---|---|")
    for model, b in (("spatial", big), ("temporal", big), ("disjoint", big), ("multiplier", small), ("framepool", big),
                     ("r2plus1d", small), ("fused", big)):
        for amp in (False, True):
            if dev.type == "cuda":
                torch.cuda.reset_peak_memory_stats()
            rate, _ = bench(model, b, steps, 1 if a.cpu_smoke else 3, dev, amp, frames=5, width=width)
            peak = torch.cuda.max_memory_allocated() / 2**30 if dev.type == "cuda" else 0.0
            result["steps"].append({"model": model, "batch": b, "amp": amp, "samples_per_s": rate, "peak_gib": peak})
            print(f"| {model} | {b} | {amp} | {rate:.1f} | {peak:.2f} |", flush=True)
            if dev.type == "cuda":
                torch.cuda.empty_cache()

    from lctrain_fixtures import write_dataset

    from lctrain.fit.config import FitConfig
    from lctrain.fit.options import FitOptions
    from lctrain.fit.train import fit

    with tempfile.TemporaryDirectory() as tmp:
        n = 16 if a.cpu_smoke else 64
        ds = write_dataset(Path(tmp) / "ds", n_train=n, n_val=n // 4, train_shards=4, val_shards=2, horizon=20)
        for model, extra in (("disjoint", {"width": width}),
                             ("multiplier", {"width": 0.25 * width, "resnet_layers": (2, 2, 2, 2)})):
            t = time.perf_counter()
            rep = fit(FitConfig(model=model, epochs=2, batch_size=16, **extra),
                      FitOptions(str(ds), f"{tmp}/run-{model}", workers=2, device=dev.type, progress=False))
            dt = time.perf_counter() - t
            result["fit"].append({"model": model, "seconds": dt, "val_accuracy": rep["metrics"]["accuracy"],
                                  "val_macro_f1": rep["metrics"]["macro_f1"]})
            print(f"fit {model} on {dev.type} (AMP on CUDA): 2 epochs in {dt:.1f} s, val macro-F1 "
                  f"{rep['metrics']['macro_f1']:.3f}")
    result["predict"] = predict_check(dev, a.cpu_smoke)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "gpu_check.json").write_text(json.dumps(result, indent=2))
    print(f"wrote {out / 'gpu_check.json'}")
    if a.study:
        import subprocess

        cmd = [sys.executable, str(ROOT / "benchmarks" / "anticipation_study.py"), "--seed", str(a.seed), "--budget",
               a.study, "--out", str(out / "study"), "--device", dev.type, "--jobs", "1" if dev.type == "cuda" else "2"]
        print(" ".join(cmd), flush=True)
        subprocess.run(cmd, check=True)


def predict_check(dev, smoke: bool) -> dict:
    """Vehicle-frames/s of predict end to end on the device: the extractor and input making in
    cores - 1 DataLoader worker processes (``--workers``), the model on the GPU in this one; beside
    it the in-process rate (``--workers 1``) and the extractor + inputs alone on one core."""
    import torch
    from bench_predict import recipe, setup

    import lctrain.predict.sweep as sweep
    from lctrain.fit.config import FitConfig
    from lctrain.models.bundle import build_parts
    from lctrain.predict.sweep import Model, predict_drive, sweep_inputs

    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    workers = max(1, cores - 1)
    # Units of 100 frames so a 1600-frame drive gives every worker one (the 19 frames of overlap
    # per unit cost ~19 % more extractor work than predict's default of 400 frames).
    frames, width, batch = (60, 0.125, 8) if smoke else (1600, 1.0, 64)
    sweep.CHUNK_FRAMES = 30 if smoke else 100
    rec = recipe()
    res: dict = {"frames": frames, "width": width, "batch_size": batch, "cores": cores, "workers": workers,
                 "chunk_frames": sweep.CHUNK_FRAMES}
    print(f"| predict ({frames} frames, units of {sweep.CHUNK_FRAMES}) | workers | vehicle-frames | s | "
          "vehicle-frames/s |")
    print("|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as tmp:
        drive = setup(frames, Path(tmp))
        spec = FitConfig().input_spec(train=False)
        t = time.perf_counter()
        rows = sum(1 for _ in sweep_inputs(rec, spec, drive)[1])
        dt = time.perf_counter() - t
        res["extractor+inputs"] = {"rows": rows, "seconds": dt}
        print(f"| extractor + inputs alone (CPU, one core) | 1 | {rows} | {dt:.1f} | {rows / dt:.1f} |", flush=True)
        for model in ("disjoint", "multiplier"):
            cfg = FitConfig(model=model, width=width, batch_size=batch)
            parts = build_parts(cfg.model_config(3, rec.build.size))
            for m in parts.values():
                m.to(dev).eval()
            mdl = Model(cfg, parts, rec, dev, "", 0)
            for n_workers in sorted({1, workers}):
                t = time.perf_counter()
                n = predict_drive(mdl, drive, 1, batch, workers=n_workers).rows
                if dev.type == "cuda":
                    torch.cuda.synchronize()
                dt = time.perf_counter() - t
                res[f"{model} workers {n_workers}"] = {"rows": n, "seconds": dt}
                print(f"| {model} (width {width:g}, AMP on CUDA) | {n_workers} | {n} | {dt:.1f} | {n / dt:.1f} |",
                      flush=True)
    return res

if __name__ == "__main__":
    main()
