"""Training-step throughput per model (forward + backward + optimiser step), synthetic tensors.

    .venv/bin/python benchmarks/bench_train_step.py --device cpu --steps 3
    .venv/bin/python benchmarks/bench_train_step.py --models framepool,r2plus1d,fused --width 0.25 --threads 1
    python benchmarks/bench_train_step.py --device cuda --amp --steps 20     # on a GPU

Inputs are 112 x 112, L = 10 flow fields (20 channels), T frames for the multiplier; models are
the paper's full-size ones unless --width is given; the clip models (framepool, r2plus1d, fused)
read --clip-frames RGB frames (fused also a 20-step box trajectory). Prints a markdown table of
samples/s (wall) and CPU seconds per step (this process's user + system time).
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from contextlib import nullcontext

import torch

from lctrain.models.bundle import ModelConfig, build_parts, part_logits, part_loss

CLIP_MODELS = ("framepool", "r2plus1d", "fused")


def batch_for(model: str, b: int, frames: int, device, clip_frames: int = 8) -> dict:
    if model in CLIP_MODELS:
        return {"spatial": torch.randn(b, clip_frames, 3, 112, 112, device=device),
                "trajectory": torch.rand(b, 20, 4, device=device) + 0.5,
                "label": torch.randint(0, 3, (b,), device=device)}
    if model == "multiplier":
        return {"spatial": torch.randn(b, frames, 3, 112, 112, device=device),
                "temporal": torch.randn(b, frames, 20, 112, 112, device=device),
                "label": torch.randint(0, 3, (b,), device=device)}
    return {"spatial": torch.randn(b, 3, 112, 112, device=device),
            "temporal": torch.randn(b, 20, 112, 112, device=device), "label": torch.randint(0, 3, (b,), device=device)}


def bench(model: str, b: int, steps: int, warmup: int, device, amp: bool, frames: int, width: float,
          clip_frames: int = 8) -> tuple[float, float]:
    """(samples per wall second, CPU seconds per step)."""
    torch.manual_seed(0)
    parts = {n: m.to(device).train() for n, m in build_parts(ModelConfig(model, width=width)).items()}
    opts = {n: torch.optim.SGD(m.parameters(), lr=1e-3, momentum=0.9) for n, m in parts.items()}
    scaler = torch.amp.GradScaler("cuda", enabled=amp and device.type == "cuda")
    batch = batch_for(model, b, frames, device, clip_frames)
    ctx = (lambda: torch.autocast("cuda", dtype=torch.float16)) if amp and device.type == "cuda" else nullcontext

    def step():
        for n, m in parts.items():
            with ctx():
                logits = part_logits(n, m, batch)
            loss = part_loss(n, logits, batch["label"], None)
            opts[n].zero_grad(set_to_none=True)
            scaler.scale(loss).backward()
            scaler.step(opts[n])
            scaler.update()
            assert torch.isfinite(loss), f"{model}: loss is not finite"

    for _ in range(warmup):
        step()
    if device.type == "cuda":
        torch.cuda.synchronize()
    t, c = time.perf_counter(), time.process_time()
    for _ in range(steps):
        step()
    if device.type == "cuda":
        torch.cuda.synchronize()
    return b * steps / (time.perf_counter() - t), (time.process_time() - c) / steps


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--amp", action="store_true", help="float16 autocast + GradScaler (CUDA only)")
    ap.add_argument("--steps", type=int, default=3)
    ap.add_argument("--warmup", type=int, default=1)
    ap.add_argument("--models", default="spatial,temporal,disjoint,multiplier")
    ap.add_argument("--batch", type=int, default=8, help="batch for the CNN-M models")
    ap.add_argument("--batch-multiplier", type=int, default=2)
    ap.add_argument("--frames", type=int, default=5, help="T for the multiplier")
    ap.add_argument("--clip-frames", type=int, default=8, help="T for framepool, r2plus1d and fused")
    ap.add_argument("--width", type=float, default=1.0)
    ap.add_argument("--threads", type=int, default=0, help="torch threads (0: torch's default)")
    a = ap.parse_args()
    if a.threads:
        torch.set_num_threads(a.threads)
    device = torch.device(a.device)
    name = torch.cuda.get_device_name(device) if device.type == "cuda" else platform.processor() or platform.machine()
    print(f"# {name}; {os.cpu_count()} cores, torch {torch.__version__}, {torch.get_num_threads()} threads, "
          f"amp={a.amp and device.type == 'cuda'}, width {a.width}, python {sys.version.split()[0]}, "
          f"load average {os.getloadavg()[0]:.1f}")
    print("| model | batch | input | train samples/s | s per step | CPU s per step |")
    print("|---|---|---|---|---|---|")
    for model in a.models.split(","):
        b = a.batch_multiplier if model == "multiplier" else a.batch
        shapes = {"spatial": "3 x 112^2", "temporal": "20 x 112^2", "disjoint": "3 + 20 x 112^2",
                  "multiplier": f"T={a.frames} x (3+20) x 112^2", "framepool": f"T={a.clip_frames} x 3 x 112^2",
                  "r2plus1d": f"T={a.clip_frames} x 3 x 112^2", "fused": f"T={a.clip_frames} x 3 x 112^2 + 20 x 4"}
        rate, cpu = bench(model, b, a.steps, a.warmup, device, a.amp, a.frames, a.width, a.clip_frames)
        print(f"| {model} | {b} | {shapes[model]} | {rate:.3g} | {b / rate:.2f} | {cpu:.2f} |", flush=True)


if __name__ == "__main__":
    main()
