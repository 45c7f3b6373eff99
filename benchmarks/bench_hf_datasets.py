"""Hugging Face `datasets` on a synthetic build: which sample-json form loads with the stock
"webdataset" builder and no features= argument, and what it costs.

    .venv/bin/python benchmarks/bench_hf_datasets.py            # about a minute on 2 cores

Three forms of the same shards (docs/dataset-format.md, "Loading with Hugging Face datasets"):

- typed:   what lcprep writes (every json field one JSON type in every sample);
- nulls:   the same samples rewritten to the earlier form (event null and frames_to_event null for
           NLC, interpolated_frames possibly empty) -- what the builder fails on;
- card:    the nulls form plus a dataset card (README.md with dataset_info.features and the
           splits' data_files) beside the shards -- read only when loading the folder.

For each it tries load_dataset("webdataset", data_files={split: shards}) per split, and
load_dataset(FOLDER); it prints OK or the error, the time, and the json member sizes. Offline:
HF_DATASETS_OFFLINE / HF_HUB_OFFLINE are set and the cache is a temp folder.
"""

from __future__ import annotations

import argparse
import glob
import io
import json
import os
import shutil
import subprocess
import sys
import tarfile
import tempfile
import time
from pathlib import Path

os.environ.setdefault("HF_DATASETS_OFFLINE", "1")
os.environ.setdefault("HF_HUB_OFFLINE", "1")


def untyped(meta: dict) -> dict:
    """The earlier json form: nulls for NLC, a list of interpolated frame numbers."""
    m = dict(meta)
    if m["event"]["type"] == 0:
        m["event"], m["frames_to_event"] = None, None
    first = m["first_frame"]
    m["interpolated_frames"] = [first + i for i, v in enumerate(m.pop("interpolated")) if v]
    return m


def rewrite(src: Path, dst: Path, fn) -> list[int]:
    """Copy the shards of ``src`` to ``dst`` with every json member passed through ``fn``."""
    dst.mkdir(parents=True)
    sizes = []
    for f in sorted(src.glob("*.tar")):
        with tarfile.open(f) as tin, tarfile.open(dst / f.name, "w", format=tarfile.USTAR_FORMAT) as tout:
            for m in tin.getmembers():
                data = tin.extractfile(m).read()
                if m.name.endswith(".json"):
                    data = json.dumps(fn(json.loads(data)), sort_keys=True, separators=(",", ":")).encode()
                    m.size = len(data)
                    sizes.append(len(data))
                tout.addfile(m, io.BytesIO(data))
    return sizes


def json_sizes(root: Path) -> list[int]:
    out = []
    for f in sorted(root.glob("*.tar")):
        with tarfile.open(f) as t:
            out += [m.size for m in t.getmembers() if m.name.endswith(".json")]
    return out


def write_card(root: Path, typed_root: Path, cache: str) -> None:
    import yaml
    from datasets import load_dataset
    from datasets.info import DatasetInfo

    features = load_dataset("webdataset", data_files={"train": sorted(glob.glob(f"{typed_root}/train-*.tar"))},
                            split="train", cache_dir=cache).features
    card = {"dataset_info": DatasetInfo(features=features)._to_yaml_dict(),
            "configs": [{"config_name": "default",
                         "data_files": [{"split": s, "path": f"{s}-*.tar"} for s in ("train", "val")]}]}
    (root / "README.md").write_text("---\n" + yaml.safe_dump(card, sort_keys=False) + "---\n")


def attempt(label: str, fn) -> str:
    t = time.perf_counter()
    try:
        n = fn()
        return f"{label}: OK {n} ({time.perf_counter() - t:.2f} s)"
    except Exception as exc:  # the point is to report what datasets says
        cause = exc.__cause__ or exc
        return f"{label}: FAILS ({type(cause).__name__}: {str(cause).splitlines()[0][:110]})"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--work", type=Path, default=None)
    args = ap.parse_args()
    work = args.work or Path(tempfile.mkdtemp(prefix="lcprep-hf-"))
    shutil.rmtree(work / "drives", ignore_errors=True)
    shutil.rmtree(work / "shards", ignore_errors=True)
    py = sys.executable
    subprocess.run([py, "-m", "lcprep", "synth", str(work / "drives"), "--records", "1", "--drives", "2", "--frames",
                    "160", "--seed", "0"], check=True, capture_output=True)
    subprocess.run([py, "-m", "lcprep", "build", str(work / "drives"), "--out", str(work / "shards"), "--roi", "x3",
                    "--tte", "20", "--horizon", "16", "--nlc-stride", "16", "--workers", "1", "-q"], check=True,
                   capture_output=True)
    from datasets import load_dataset

    typed = work / "shards" / "roi-x3" / "tte-20"
    forms = {"typed": typed, "nulls": work / "nulls", "card": work / "card"}
    for name in ("nulls", "card"):
        shutil.rmtree(forms[name], ignore_errors=True)
        rewrite(typed, forms[name], untyped)
    write_card(forms["card"], typed, str(work / "cache-card"))
    manifest = json.loads((typed / "manifest.json").read_text())
    print(f"dataset: {manifest['total_samples']} samples, splits "
          + ", ".join(f"{s} {v['samples']}" for s, v in manifest["splits"].items()))
    for name, root in forms.items():
        sizes = json_sizes(root)
        print(f"\n{name}: json member mean {sum(sizes) / len(sizes):.0f} B "
              f"(min {min(sizes)}, max {max(sizes)}); shards {sum(f.stat().st_size for f in root.glob('*.tar'))} B")
        for split in manifest["splits"]:
            cache = str(work / f"cache-{name}-{split}")
            shutil.rmtree(cache, ignore_errors=True)
            files = sorted(glob.glob(f"{root}/{split}-*.tar"))
            print("  " + attempt(
                f'load_dataset("webdataset", data_files={{"{split}": ...}})',
                lambda files=files, split=split, cache=cache: len(
                    load_dataset("webdataset", data_files={split: files}, split=split, cache_dir=cache))))
        cache = str(work / f"cache-{name}-folder")
        shutil.rmtree(cache, ignore_errors=True)
        print("  " + attempt("load_dataset(FOLDER)", lambda root=root, cache=cache: {
            k: len(v) for k, v in load_dataset(str(root), cache_dir=cache).items()}))
    if args.work is None:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
