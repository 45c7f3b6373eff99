"""lctrain on a real tiny `lcprep build` (the shared session fixture), end to end through the CLI."""

from __future__ import annotations

import json

import pytest

from lctrain.cli import main
from lctrain.manifest import load_manifest

pytestmark = [pytest.mark.torch, pytest.mark.slow]


def test_fit_and_eval_on_built_shards(built_dataset, tmp_path, capsys):
    ds = built_dataset / "roi-x3" / "tte-20"
    info = load_manifest(ds)
    out = tmp_path / "run"
    main(["fit", str(ds), "--model", "disjoint", "--horizon", str(info.horizon), "--epochs", "1",
          "--width", "0.125", "--batch-size", "4", "--workers", "1", "--quiet", "--out", str(out)])
    assert "majority (NLC)" in capsys.readouterr().out
    history = [json.loads(x) for x in (out / "metrics.jsonl").read_text().splitlines()]
    assert history[0]["train"]["samples"] == info.split_samples("train")
    rep = json.loads((out / "report.json").read_text())
    assert rep["manifest_sha256"] == info.sha256
    assert rep["metrics"]["samples"] == info.split_samples("val" if info.has_split("val") else "train")
    main(["eval", str(out / "best.pt"), str(ds), "--split", "train", "--out", str(tmp_path / "ev"), "--quiet"])
    ev = json.loads((tmp_path / "ev" / "report.json").read_text())
    assert ev["metrics"]["samples"] == info.split_samples("train")
    assert sum(map(sum, ev["metrics"]["confusion_matrix"])) == info.split_samples("train")
