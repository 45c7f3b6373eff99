"""Motion in the context: mean optical-flow magnitude around the vehicles, flat vs textured world.

The paper's motion stream reads the flow of the context around a vehicle (the crop follows the
vehicle, so the road streaming past is what moves). A flat grey road gives Farneback nothing to
track. This writes the same synthetic scenes twice (``SynthConfig(texture=False)`` and the default
textured road, verges and guard rails), builds each with ``lcprep.build.local`` (x3, TTE 20, horizon 16,
lossless npy members) and, over every stored sample, averages the flow magnitude (pixels per frame
at the stored 112 px) on the context pixels: those of the ROI square outside the vehicle's box (the
box of the sample json, mapped into the crop), and inside the image (not the zero padding).

    python benchmarks/bench_context_flow.py [--frames 200] [--drives 2] [--seed 0]
"""

from __future__ import annotations

import argparse
import platform
import tempfile
from dataclasses import replace
from pathlib import Path

import numpy as np

from lcprep.build import build
from lcprep.config import BuildConfig
from lcprep.format.sample import decode_sample
from lcprep.format.tar import iter_tar_samples
from lcprep.synth import SynthConfig, generate

W, H = 1920, 600


def context_masks(meta: dict) -> np.ndarray:
    """(N-1, S, S) bool: context pixels of the flow fields (frames 1..N-1 of the window)."""
    s = int(meta["size"])
    out = []
    for box, roi in list(zip(meta["boxes"], meta["roi_boxes"], strict=True))[1:]:
        rx0, ry0, rx1, _ = roi
        side = rx1 - rx0 + 1
        k = s / side
        u = rx0 + (np.arange(s) + 0.5) / k  # image x of each crop column centre
        v = ry0 + (np.arange(s) + 0.5) / k
        inside_img = ((u >= 0) & (u < W))[None, :] & ((v >= 0) & (v < H))[:, None]
        in_box = ((u >= box[0]) & (u < box[2] + 1))[None, :] & ((v >= box[1]) & (v < box[3] + 1))[:, None]
        out.append(inside_img & ~in_box)
    return np.stack(out)


def measure(root: Path, out: Path) -> tuple[float, float, int]:
    cfg = BuildConfig(ttes=(20,), horizon=16, nlc_stride=16, rgb_codec="npy", flow_codec="npy")
    build([root], out, cfg, workers=1)
    mags, box_mags, n = [], [], 0
    for shard in sorted((out / "roi-x3" / "tte-20").glob("*.tar")):
        for raw in iter_tar_samples(shard):
            s = decode_sample(raw)
            mag = np.hypot(s.flow[..., 0], s.flow[..., 1])
            ctx = context_masks(s.meta)
            mags.append(mag[ctx])
            box_mags.append(mag[~ctx])
            n += 1
    return float(np.concatenate(mags).mean()), float(np.concatenate(box_mags).mean()), n


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=200)
    ap.add_argument("--drives", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    print(f"machine: {platform.machine()} python {platform.python_version()}")
    print(f"{args.drives} drives x {args.frames} frames, seed {args.seed}; x3, TTE 20, horizon 16, 112 px, "
          "Farneback defaults")
    print("| world | samples | mean flow on context pixels (px/frame) | mean flow on other crop pixels |")
    print("|---|---:|---:|---:|")
    with tempfile.TemporaryDirectory() as tmp:
        for name, texture in (("flat (before)", False), ("textured (after)", True)):
            root = Path(tmp) / name.split()[0]
            generate(root / "drives", drives=args.drives, frames=args.frames, seed=args.seed,
                     config=replace(SynthConfig(), texture=texture))
            ctx, rest, n = measure(root / "drives", root / "out")
            print(f"| {name} | {n} | {ctx:.3f} | {rest:.3f} |")


if __name__ == "__main__":
    main()
