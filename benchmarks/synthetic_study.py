"""Train every model on one synthetic dataset and tabulate accuracy / macro-F1 against the
majority-class baseline.

SYNTHETIC NUMBERS ARE NOT THE PAPER'S. They show that the pipeline learns a planted signal under
PREVENTION's class balance; they say nothing about lane-change prediction on real video.

By default the data is generated here (tests/support/lctrain_fixtures.py): NLC/LLC/RLC in the paper's
proportions (80 / 9 / 11 %), a faint vehicle-position cue in RGB and a faint flow cue, both under
heavy noise, and a quarter of the lane changes without any cue, so the best possible scores are
about 95 % accuracy, 83 % balanced accuracy and 0.89 macro-F1 (cue-less lane changes look NLC).
Pass --dataset to use shards from `lcprep build` (e.g. of `lcprep synth` drives).

    .venv/bin/python benchmarks/synthetic_study.py --train 400 --val 100 --epochs 4 --width 0.25 \
        --out docs/synthetic_study.md
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "support"))

from lctrain.data.manifest import load_manifest  # noqa: E402
from lctrain.fit.config import FitConfig  # noqa: E402
from lctrain.fit.options import FitOptions  # noqa: E402
from lctrain.fit.train import fit  # noqa: E402

# Faint cues under heavy noise; 25 % of lane changes carry no cue at all (look like NLC).
PATTERN = {"noise": 40.0, "bar": 140.0, "v": 0.6, "flow_noise": 1.0, "cue_prob": 0.75}
PAPER_MIX = [0] * 80 + [1] * 9 + [2] * 11  # NLC 80 %, LLC 9 %, RLC 11 % (3110 / 342 / 438)


def interleaved_mix() -> list[int]:
    # Spread the positives through the cycle so every shard gets some.
    order = sorted(range(len(PAPER_MIX)), key=lambda i: (i * 37) % len(PAPER_MIX))
    return [PAPER_MIX[i] for i in order]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--dataset", help="existing dataset folder (default: generate one)")
    ap.add_argument("--train", type=int, default=400)
    ap.add_argument("--val", type=int, default=100)
    ap.add_argument("--horizon", type=int, default=20)
    ap.add_argument("--models", default="spatial,temporal,disjoint,multiplier")
    ap.add_argument("--epochs", type=int, default=4)
    ap.add_argument("--batch-size", type=int, default=16)
    ap.add_argument("--width", type=float, default=0.25)
    ap.add_argument("--resnet-layers", default="2,2,2,2")
    ap.add_argument("--frames", type=int, default=3)
    ap.add_argument("--lr", type=float, default=1e-3)
    ap.add_argument("--optimizer", default="adamw")
    ap.add_argument("--class-weights", default="auto")
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", help="write the markdown table here too")
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        if a.dataset:
            ds = Path(a.dataset)
        else:
            from lctrain_fixtures import write_dataset

            ds = write_dataset(Path(tmp) / "synthetic", n_train=a.train, n_val=a.val, train_shards=8, val_shards=2,
                               horizon=a.horizon, labels=interleaved_mix(), seed=a.seed,
                               pattern_kw=PATTERN)
        info = load_manifest(ds)
        rows, reports = [], {}
        for model in a.models.split(","):
            t = time.perf_counter()
            rep = fit(FitConfig(
                model=model, horizon=a.horizon, epochs=a.epochs, batch_size=a.batch_size, lr=a.lr,
                optimizer=a.optimizer, class_weights=a.class_weights, width=a.width,
                resnet_layers=tuple(int(x) for x in a.resnet_layers.split(",")), frames=a.frames, seed=a.seed,
            ), FitOptions(str(ds), f"{tmp}/run-{model}", workers=a.workers, progress=False))
            m, b = rep["metrics"], rep["majority_baseline"]
            reports[model] = rep
            rows.append(f"| {model} | {m['accuracy'] * 100:.1f} | {m['balanced_accuracy'] * 100:.1f} | "
                        f"{m['macro_f1'] * 100:.1f} | {b['accuracy'] * 100:.1f} | {b['macro_f1'] * 100:.1f} | "
                        f"{time.perf_counter() - t:.0f} |")
            print(rows[-1], flush=True)
    src = a.dataset or (f"generated: {a.train} train / {a.val} val samples, horizon {a.horizon}, 112x112, paper class "
                        "mix, faint planted cues, 25 % of lane changes cue-less (ceiling ~95 % accuracy, ~83 % "
                        "balanced accuracy, ~89 % macro-F1)")
    text = "\n".join([
        "**Synthetic numbers, not the paper's.** They show the pipeline learns a planted signal under "
        "PREVENTION's class balance, nothing about real lane changes.",
        "",
        f"Data: {src}; validation split {info.counts('val')} (NLC/LLC/RLC). Training: {a.epochs} epochs, "
        f"{a.optimizer} lr {a.lr}, batch {a.batch_size}, class weights {a.class_weights}, width {a.width}, "
        f"ResNet layers {a.resnet_layers}, T={a.frames}, seed {a.seed}. Best epoch by validation macro-F1.",
        "",
        "| model | accuracy % | balanced acc. % | macro-F1 % | majority acc. % | majority macro-F1 % | wall s |",
        "|---|---|---|---|---|---|---|",
        *rows,
    ])
    print(text)
    if a.out:
        Path(a.out).write_text(text + "\n")
        Path(a.out).with_suffix(".json").write_text(json.dumps(
            {k: {"metrics": v["metrics"], "majority_baseline": v["majority_baseline"]} for k, v in reports.items()},
            indent=1, sort_keys=True))


if __name__ == "__main__":
    main()
