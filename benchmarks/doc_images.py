"""Regenerate every picture in docs/img/ from synthetic drives, with the project's own commands.

    .venv/bin/python benchmarks/doc_images.py            # writes docs/img/*.png (a few minutes on 2 cores)
    .venv/bin/python benchmarks/doc_images.py --work /tmp/docimg --keep

Pictures (all from `lcprep synth` drives, seed 0; not PREVENTION data, not the paper's numbers):

- sample-preview.png: `lcprep preview` of one LLC sample (docs/inspect.md);
- drive-frame.png:    `lcprep preview DRIVE --frame F` of a synthetic drive frame (docs/inspect.md);
- curves.png:         `lctrain fit`'s training curves of a short quarter-width disjoint run (docs/training.md);
- confusion.png:      that run's confusion matrix on the validation split (docs/training.md).

With ``--from-run RUN`` the last two are copied from an existing run folder instead (docs/img's
come from a cell of the synthetic grid in docs/training.md, a run that learns), and no training
runs here.

Each step runs the CLI in a subprocess exactly as a user would (`python -m lcprep`, `python -m
lctrain`), so the pictures show what the commands write. Same code and versions: same bytes
(the builds, the previews and matplotlib's PNGs are deterministic; training on the CPU is).
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
IMG = REPO / "docs" / "img"
DRIVE_FRAME = 140


def first_llc(dataset: Path) -> str:
    """The key of the first written LLC sample of samples.jsonl (the sample docs/inspect.md shows)."""
    for line in (dataset / "samples.jsonl").read_text().splitlines():
        row = json.loads(line)
        if row.get("status") == "written" and row.get("label") == 1:
            return row["key"]
    raise SystemExit(f"{dataset}: no LLC sample written")


def run(*argv: str) -> None:
    t = time.perf_counter()
    print("$", " ".join(argv[1:]), flush=True)
    subprocess.run([sys.executable, *argv], check=True, cwd=REPO)
    print(f"  ({time.perf_counter() - t:.1f} s)", flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--work", type=Path, default=None, help="Scratch folder (default: a temp folder).")
    ap.add_argument("--keep", action="store_true", help="Keep the scratch folder.")
    ap.add_argument("--out", type=Path, default=IMG, help="Where the PNGs go (default: docs/img).")
    ap.add_argument("--epochs", type=int, default=8, help="Epochs of the example run.")
    ap.add_argument("--from-run", type=Path, default=None,
                    help="Take curves.png and confusion.png from this lctrain run folder instead of training one.")
    args = ap.parse_args()
    if args.from_run is not None and not all((args.from_run / n).is_file() for n in ("curves.png", "confusion.png")):
        ap.error(f"--from-run {args.from_run}: no curves.png and confusion.png there (a finished lctrain run folder)")
    work = args.work or Path(tempfile.mkdtemp(prefix="lcprep-docimg-"))
    for sub in ("one", "many", "run"):  # a rerun with the same --work starts from scratch
        shutil.rmtree(work / sub, ignore_errors=True)
    work.mkdir(parents=True, exist_ok=True)
    args.out.mkdir(parents=True, exist_ok=True)
    try:
        # The preview's drive: one drive, 300 frames (the documented sample lives there).
        one = work / "one"
        run("-m", "lcprep", "synth", str(one / "drives"), "--records", "1", "--drives", "1", "--frames", "300",
            "--seed", "0")
        run("-m", "lcprep", "build", str(one / "drives"), "--out", str(one / "shards"), "--roi", "x3", "--tte", "20",
            "--horizon", "20", "-q")
        key = first_llc(one / "shards" / "roi-x3" / "tte-20")
        run("-m", "lcprep", "preview", str(one / "shards" / "roi-x3" / "tte-20"), key,
            "--out", str(args.out / "sample-preview.png"), "--tile", "56")
        run("-m", "lcprep", "preview", str(one / "drives" / "RECORD1" / "DRIVE1"), "--frame", str(DRIVE_FRAME),
            "--roi", "x3", "--out", str(args.out / "drive-frame.png"))
        if args.from_run is not None:
            for name in ("curves.png", "confusion.png"):
                shutil.copyfile(args.from_run / name, args.out / name)
            print("wrote previews; curves.png and confusion.png from", args.from_run)
            return
        # The example run: more drives so that both splits hold lane changes.
        many = work / "many"
        run("-m", "lcprep", "synth", str(many / "drives"), "--records", "2", "--drives", "2", "--frames", "400",
            "--seed", "0")
        run("-m", "lcprep", "build", str(many / "drives"), "--out", str(many / "shards"), "--roi", "x3", "--tte", "20",
            "--horizon", "20", "-q")
        runs = work / "run"
        run("-m", "lctrain", "fit", str(many / "shards" / "roi-x3" / "tte-20"), "--model", "disjoint",
            "--width", "0.25", "--epochs", str(args.epochs), "--device", "cpu", "--workers", "2", "--quiet",
            "--out", str(runs))
        for name in ("curves.png", "confusion.png"):
            shutil.copyfile(runs / name, args.out / name)
        print("wrote", ", ".join(str(args.out / n) for n in
                                 ("sample-preview.png", "drive-frame.png", "curves.png", "confusion.png")))
    finally:
        if not args.keep and args.work is None:
            shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
