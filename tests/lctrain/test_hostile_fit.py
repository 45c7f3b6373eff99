"""lctrain fit on hostile samples that the manifest vouches for: it stops with one line naming
shard and key (from a DataLoader worker too), or with --skip-bad-samples skips and counts them."""

from __future__ import annotations

import json

import pytest
from hostile import jpeg_claiming, rewrite_shard
from lctrain_fixtures import write_dataset

from lctrain.cli import main

pytestmark = pytest.mark.torch

ARGS = ["--model", "temporal", "--epochs", "1", "--width", "0.125", "--batch-size", "4", "--horizon", "8",
        "--flow-fields", "4", "--quiet"]


@pytest.fixture(scope="module")
def hostile_ds(tmp_path_factory):
    ds = write_dataset(tmp_path_factory.mktemp("hf") / "ds", n_train=8, n_val=2, train_shards=2, val_shards=1,
                       horizon=8, size=48)
    bad = {}

    def change(key, m):
        if not bad:
            bad[key] = "cls"
            return {**m, "cls": b"-1"}  # through the flip table this would train as LLC
        if len(bad) == 1:
            bad[key] = "jpg"
            return {**m, "rgb.jpg": jpeg_claiming(m["rgb.jpg"], 32000, 32000)}
        return None

    rewrite_shard(ds, "train-000001.tar", change)
    return ds, bad


def test_fit_stops_at_a_bad_sample_with_one_line_from_a_worker(hostile_ds, tmp_path, capsys):
    ds, bad = hostile_ds
    with pytest.raises(SystemExit) as exc:
        main(["fit", str(ds), "--out", str(tmp_path / "run"), "--workers", "2", *ARGS])
    err = capsys.readouterr().err
    assert exc.value.code == 2 and len(err.strip().splitlines()) == 1 and "Traceback" not in err, err
    assert "train-000001.tar: sample 'r1d1-v" in err
    assert "cls member is b'-1'" in err or "image header says 32000x32000" in err, err


@pytest.mark.parametrize("cache", [False, True], ids=["shards", "decoded-cache"])
def test_fit_skips_and_counts_bad_samples_when_asked(hostile_ds, tmp_path, capsys, cache):
    ds, bad = hostile_ds
    out = tmp_path / "run"
    more = ["--decoded-cache", str(tmp_path / "cache")] if cache else []
    main(["fit", str(ds), "--out", str(out), "--workers", "0", "--skip-bad-samples", *more, *ARGS])
    err = capsys.readouterr().err
    record = json.loads((out / "metrics.jsonl").read_text().splitlines()[0])
    assert record["train"]["skipped_bad_samples"] == 2 and record["train"]["samples"] == 6
    assert record["val"]["skipped_bad_samples"] == 0
    skipped = [ln for ln in err.splitlines() if ln.startswith("lctrain: skipping bad sample")]
    assert len(skipped) == 2 and all(any(k in ln for k in bad) for ln in skipped), err
    assert "skipped 2 bad sample(s)" in err
