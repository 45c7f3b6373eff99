"""lctrain on a real tiny `lcprep build` (the shared session fixture), end to end through the CLI:
`python -m lctrain fit` in a subprocess (the form torchrun uses), then `lctrain eval` with no --out."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from lctrain.cli import main
from lctrain.data.manifest import load_manifest

pytestmark = [pytest.mark.torch, pytest.mark.slow]


def test_python_m_lctrain_fit_and_eval_on_built_shards(built_dataset, tmp_path, capsys):
    ds = built_dataset / "roi-x3" / "tte-20"
    info = load_manifest(ds)
    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "lctrain", "fit", str(ds), "--model", "disjoint", "--horizon", str(info.horizon),
           "--epochs", "1", "--width", "0.125", "--batch-size", "4", "--workers", "1", "--quiet", "--out", str(out),
           "--tensorboard"]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300,
                          env=os.environ | {"CUDA_VISIBLE_DEVICES": ""})
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "majority (NLC)" in proc.stdout and "epoch 1: train loss" in proc.stderr
    history = [json.loads(x) for x in (out / "metrics.jsonl").read_text().splitlines()]
    assert history[0]["train"]["samples"] == info.split_samples("train")
    assert history[0]["val"]["loss"] > 0  # validation loss beside the training loss
    assert list((out / "tensorboard").glob("events.out.tfevents.*"))
    rep = json.loads((out / "report.json").read_text())
    assert rep["manifest_sha256"] == info.sha256
    assert rep["metrics"]["samples"] == info.split_samples("val" if info.has_split("val") else "train")
    # No --out: the report is printed and written beside the checkpoint's run.
    main(["eval", str(out / "best.pt"), str(ds), "--split", "train", "--quiet"])
    printed = capsys.readouterr()
    assert "majority (NLC)" in printed.out
    ev_dir = out / "eval-roi-x3-tte-20-train"
    assert str(ev_dir) in printed.err
    ev = json.loads((ev_dir / "report.json").read_text())
    assert ev["metrics"]["samples"] == info.split_samples("train")
    assert sum(map(sum, ev["metrics"]["confusion_matrix"])) == info.split_samples("train")
    assert (ev_dir / "confusion.png").stat().st_size > 0
