"""Why default training barely fitted, and whether the defaults now learn: `lctrain fit` with its
own defaults, and with single factors switched back to the former ones, on shards built from
synthetic drives.

SYNTHETIC NUMBERS ARE NOT THE PAPER'S. They show whether a configuration fits and generalises on
rendered highway video (lcprep synth -> lcprep build), nothing about real lane changes.

Every run is `lctrain.fit.train.fit` with the defaults of `lctrain fit` except the options a variant
names (and --width, --epochs, --workers, --horizon, --seed given here). Variants:

    before          the former defaults: PyTorch's default CNN-M init, crop scale 0.66 placed
                    anywhere in the ROI (--max-shift 10000), dropout 0.5, SGD lr 1e-2
    before+kaiming  the former defaults with Kaiming-normal CNN-M init only
    before+centred  the former defaults with the centred crop only (scale 0.8, shift <= 4 px)
    after           the current defaults (Kaiming-normal, centred crop, dropout 0.5, AdamW lr 1e-3)
    after-sgd       the current defaults with SGD (momentum 0.9) at lr 1e-3 (the default until AdamW)
    sgd-lr1e-2      the current defaults with SGD at lr 1e-2 (the "after-lr1e-2" runs of the session
                    before, when SGD was the default)
    after-dropout0  the current defaults without dropout
    after-noaug     the current defaults without augmentation
    after-noflip    the current defaults without the horizontal flip (the centred crop kept)

The former LRN constant (alpha 5x weaker) is not among the variants: at these activation scales
the LRN denominator is k = 2 plus ~1e-3 either way (the script prints the measured term).

A finished run (its report.json exists under --runs) is read back, not trained again, so an
interrupted study continues where it stopped. Commands are in docs/training.md.

    nice -n 10 .venv/bin/python benchmarks/defaults_study.py --dataset DATASET --runs /tmp/study/runs \\
        --models temporal,spatial --variants before,after --epochs 8 --width 0.25 --out /tmp/study/defaults.md
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

from lctrain.fit.config import FitConfig
from lctrain.fit.options import FitOptions
from lctrain.fit.train import fit

BEFORE = {"cnn_init": "pytorch", "crop_scale_min": 0.66, "max_shift": 10_000, "dropout": 0.5, "lr": 1e-2,
          "optimizer": "sgd"}
VARIANTS: dict[str, dict] = {
    "before": BEFORE,
    "before+kaiming": BEFORE | {"cnn_init": "kaiming"},
    "before+centred": BEFORE | {"crop_scale_min": 0.8, "max_shift": 4},
    "after": {},
    "after-sgd": {"optimizer": "sgd"},
    "sgd-lr1e-2": {"optimizer": "sgd", "lr": 1e-2},
    "after-dropout0": {"dropout": 0.0},
    "after-noaug": {"augment": False},
    "after-noflip": {"flip": False},
}


def lrn_term(dataset: str, width: float) -> float:
    """Largest alpha * (sum of squares over 5 channels) at conv1's LRN of a fresh spatial CNN-M on
    a few samples, i.e. how far the LRN denominator moves from k = 2."""
    import numpy as np
    import torch

    from lcprep.format.sample import decode_sample
    from lcprep.format.tar import safe_tarfile_to_samples
    from lctrain.data.manifest import load_manifest
    from lctrain.data.transforms import InputSpec, ModelInputs
    from lctrain.models import spatial_stream

    info = load_manifest(dataset)
    mi = ModelInputs(InputSpec("spatial", horizon=info.horizon))
    xs = []
    for raw in safe_tarfile_to_samples({"url": s.url} for s in info.split_shards("train")[:1]):
        xs.append(mi(decode_sample(raw), np.random.default_rng(0))["spatial"])
        if len(xs) == 16:
            break
    torch.manual_seed(0)
    net = spatial_stream(width=width)
    with torch.no_grad():
        a = net.features[1](net.features[0](torch.stack(xs)))  # conv1 + ReLU, the first LRN's input
        sq = torch.nn.functional.pad(a**2, (0, 0, 0, 0, 2, 2))
        window = sum(sq[:, i : i + a.shape[1]] for i in range(5))
    return float(1e-4 * window.max())


def init_scales(width: float, size: int = 112) -> dict[str, dict]:
    """RMS of every weight layer's output of a fresh spatial CNN-M on N(0, 1) images (16 of them),
    and conv1's gradient norm relative to its weight norm after one cross-entropy backward pass."""
    import torch
    from torch import nn

    from lctrain.models import spatial_stream

    torch.manual_seed(0)
    x = torch.randn(16, 3, size, size)
    out = {}
    for init in ("pytorch", "kaiming"):
        net = spatial_stream(width=width, dropout=0.0, input_size=size, init=init)
        h, rms = x, []
        for m in [*net.features, *net.classifier]:
            h = m(h)
            if isinstance(m, (nn.Conv2d, nn.Linear)):
                rms.append(float(h.detach().pow(2).mean().sqrt()))
        nn.functional.cross_entropy(net(x), torch.zeros(16, dtype=torch.long)).backward()
        w = net.features[0].weight
        out[init] = {"rms": rms, "conv1_rel_grad": float(w.grad.norm() / w.detach().norm())}
    return out


def run(dataset: str, runs: Path, model: str, variant: str, a: argparse.Namespace) -> dict:
    out = runs / f"{model}-{variant}"
    rep_file = out / "report.json"
    if not rep_file.exists() and not a.report_only:
        t = time.perf_counter()
        fit(FitConfig(model=model, horizon=a.horizon, epochs=a.epochs, width=a.width, seed=a.seed,
                      **VARIANTS[variant]),
            FitOptions(dataset, str(out), workers=a.workers, progress=False, decoded_cache=a.decoded_cache))
        (out / "wall_s.txt").write_text(f"{time.perf_counter() - t:.0f}\n")
    hist = [json.loads(x) for x in (out / "metrics.jsonl").read_text().splitlines()]
    wall = (out / "wall_s.txt").read_text().strip() if (out / "wall_s.txt").exists() else "?"
    res = {"model": model, "variant": variant, "loss": [h["train"]["loss"] for h in hist],
           "val_macro_f1": [h["val"]["macro_f1"] for h in hist], "wall_s": wall, "finished": rep_file.exists()}
    if rep_file.exists():
        rep = json.loads(rep_file.read_text())
        return res | {"best_epoch": rep["epoch"], "metrics": rep["metrics"], "majority": rep["majority_baseline"]}
    # --report-only on a run still going (or stopped): its best epoch so far, from metrics.jsonl.
    best = max(hist, key=lambda h: h["val"]["macro_f1"])
    return res | {"best_epoch": best["epoch"], "metrics": best["val"], "majority": None}


def majority(counts: list[int], cm: list[list[int]]) -> dict:
    """Always the training split's most frequent class, scored on the evaluated split."""
    import numpy as np

    from lctrain.fit.metrics import majority_baseline

    return majority_baseline(counts, np.array(cm), ["NLC", "LLC", "RLC"])


def row(r: dict) -> str:
    m, b, loss = r["metrics"], r["majority"], r["loss"]
    stopped = "" if r["finished"] else f" (stopped after epoch {len(loss)})"
    curve = " ".join(f"{x * 100:.0f}" for x in r["val_macro_f1"])
    return (f"| {r['model']} | {r['variant']}{stopped} | {loss[0]:.3f} → {loss[-1]:.3f} (min {min(loss):.3f}) | "
            f"{curve} | {r['best_epoch']} | {m['macro_f1'] * 100:.1f} | {m['balanced_accuracy'] * 100:.1f} | "
            f"{m['accuracy'] * 100:.1f} | {b['macro_f1'] * 100:.1f} / {b['accuracy'] * 100:.1f} | {r['wall_s']} |")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--dataset", required=True, help="a dataset folder from lcprep build (roi-x*/tte-*)")
    ap.add_argument("--runs", required=True, help="folder for the run folders (kept: finished runs are reused)")
    ap.add_argument("--models", default="temporal,spatial")
    ap.add_argument("--variants", default="before,after", help=f"comma-separated, from {', '.join(VARIANTS)}")
    ap.add_argument("--epochs", type=int, default=8)
    ap.add_argument("--width", type=float, default=0.25)
    ap.add_argument("--horizon", type=int, default=20)
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--decoded-cache", default=None, help="lctrain fit's --decoded-cache folder (same results, faster)")
    ap.add_argument("--out", help="write the markdown table here (and the numbers as .json beside it)")
    ap.add_argument("--report-only", action="store_true",
                    help="train nothing: tabulate the runs under --runs as they are (unfinished ones marked)")
    a = ap.parse_args()
    unknown = sorted(set(a.variants.split(",")) - set(VARIANTS))
    if unknown:
        ap.error(f"unknown variants {unknown}; choose from {', '.join(VARIANTS)}")
    runs = Path(a.runs)
    results = []
    from lctrain.data.manifest import load_manifest

    counts = load_manifest(a.dataset).counts("train")
    for model in a.models.split(","):
        for variant in a.variants.split(","):
            if a.report_only and not (runs / f"{model}-{variant}" / "metrics.jsonl").exists():
                continue
            r = run(a.dataset, runs, model, variant, a)
            if r["majority"] is None:
                r["majority"] = majority(counts, r["metrics"]["confusion_matrix"])
            results.append(r)
            print(row(r), flush=True)
    term = lrn_term(a.dataset, a.width)
    scales = init_scales(a.width)
    text = "\n".join([
        "**Synthetic drives, not the paper's numbers.**",
        "",
        f"Dataset {a.dataset}; {a.epochs} epochs, width {a.width}, horizon {a.horizon}, seed {a.seed}, every other "
        f"option at `lctrain fit`'s default unless the variant says otherwise. ln 3 = {math.log(3):.3f}.",
        "",
        "| model | variant | training loss, epoch 1 → last (min) | val macro-F1 % per epoch | best epoch | "
        "macro-F1 % | balanced acc. % | accuracy % | majority macro-F1 / acc. % | wall s |",
        "|---|---|---|---|---|---|---|---|---|---|",
        *(row(r) for r in results),
        "",
        f"Largest alpha x (sum of squares) at conv1's LRN on 16 training samples at init: {term:.2e} (k = 2).",
        "",
        f"Fresh spatial CNN-M (width {a.width}, 112 x 112 N(0, 1) input): RMS of each weight layer's output, "
        "conv1 .. conv5, full6, full7, fc8, and conv1's relative gradient after one backward pass:",
        "",
        *(f"- {k}: {', '.join(f'{v:.3g}' for v in d['rms'])}; conv1 |grad| / |w| = {d['conv1_rel_grad']:.2e}"
          for k, d in scales.items()),
    ])
    print(text)
    if a.out:
        Path(a.out).write_text(text + "\n")
        Path(a.out).with_suffix(".json").write_text(json.dumps(results, indent=1, sort_keys=True) + "\n")


if __name__ == "__main__":
    main()
