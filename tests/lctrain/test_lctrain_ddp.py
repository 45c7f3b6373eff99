"""Two CPU ranks under torchrun (gloo): uneven shards per rank, every training sample used once."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest
from lctrain_fixtures import write_dataset

from lctrain.fit import checkpoint

pytestmark = [pytest.mark.torch, pytest.mark.slow]


def test_two_cpu_ranks_train_and_report(tmp_path):
    # 25 samples in 3 shards (9/8/8): the ranks get different numbers of samples and batches.
    ds = write_dataset(tmp_path / "ds", n_train=25, n_val=6, train_shards=3, val_shards=1, horizon=12, size=48)
    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc-per-node", "2",
           "-m", "lctrain", "fit", str(ds), "--model", "disjoint", "--width", "0.125", "--horizon", "12",
           "--flow-fields", "4", "--epochs", "2", "--batch-size", "4", "--workers", "1", "--quiet", "--out", str(out)]
    env = dict(os.environ, OMP_NUM_THREADS="1")
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=240, env=env)
    assert proc.returncode == 0, proc.stderr[-3000:]
    history = [json.loads(x) for x in (out / "metrics.jsonl").read_text().splitlines()]
    assert [h["train"]["samples"] for h in history] == [25, 25]  # summed over ranks: none lost, none twice
    assert history[-1]["val"]["samples"] == 6  # one val shard: rank 0 evaluates it alone
    assert json.loads((out / "report.json").read_text())["metrics"]["samples"] == 6
    assert proc.stdout.count("macro-F1") == 1  # only rank 0 prints the report
    state = checkpoint.load(out / "last.pt")
    assert state["epoch"] == 2 and set(state["parts"]) == {"spatial", "temporal"}
    assert not any(k.startswith("module.") for k in state["parts"]["spatial"])  # unwrapped weights
