"""The demo path on synthetic drives: lcprep synth -> build --roi x3 --tte 20 -> verify, stats,
and a stranger's stock WebDataset (no lcprep import) reading every sample."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from lcprep.format.schemas_io import MANIFEST_SCHEMA, schema_errors

pytestmark = pytest.mark.slow


def test_manifest_validates_and_counts_agree(built_dataset):
    ds = built_dataset / "roi-x3" / "tte-20"
    manifest = json.loads((ds / "manifest.json").read_text())
    assert schema_errors(manifest, MANIFEST_SCHEMA) == []
    assert manifest["total_samples"] > 0 and manifest["splits"]["train"]["samples"] > 0
    assert sum(manifest["splits"]["train"]["classes"][c] for c in ("LLC", "RLC")) > 0
    assert manifest["codecs"]["rgb"]["lossy"] is True
    rows = [json.loads(x) for x in (ds / "samples.jsonl").read_text().splitlines()]
    assert sum(r["status"] == "written" for r in rows) == manifest["total_samples"]


def test_verify_and_stats_pass(built_dataset):
    v = subprocess.run([sys.executable, "-m", "lcprep", "verify", str(built_dataset)], capture_output=True, text=True)
    assert v.returncode == 0, v.stdout + v.stderr
    s = subprocess.run([sys.executable, "-m", "lcprep", "stats", str(built_dataset)], capture_output=True, text=True)
    assert s.returncode == 0 and "roi-x3/tte-20" in s.stdout
    manifest = json.loads((built_dataset / "roi-x3" / "tte-20" / "manifest.json").read_text())
    for split, info in manifest["splits"].items():
        assert f"{split}: {info['pattern']}" in s.stdout  # the brace pattern, printed as pasted


def test_each_split_has_the_brace_pattern_of_its_shards(built_dataset):
    from braceexpand import braceexpand

    manifest = json.loads((built_dataset / "roi-x3" / "tte-20" / "manifest.json").read_text())
    for split, info in manifest["splits"].items():
        files = [s["file"] for s in manifest["shards"] if s["split"] == split]
        assert list(braceexpand(info["pattern"])) == files and len(files) == info["shards"] > 1


def test_stock_webdataset_reads_every_sample(built_dataset):
    ds = built_dataset / "roi-x3" / "tte-20"
    manifest = json.loads((ds / "manifest.json").read_text())
    urls = [str(ds / s["file"]) for s in manifest["shards"]]
    code = (
        "import sys, webdataset as wds\n"
        "n = 0\n"
        "for s in wds.WebDataset(sys.argv[1:], shardshuffle=False).decode('rgb8'):\n"
        "    m = s['json']\n"
        "    assert s['rgb.jpg'].shape == (m['n_frames'] * m['size'], m['size'], 3)\n"
        "    assert s['cls'] == m['label'] and m['key'] == s['__key__']\n"
        "    n += 1\n"
        "assert not any(k.startswith('lcprep') for k in sys.modules)\n"
        "print(n)\n"
    )
    r = subprocess.run([sys.executable, "-c", code, *urls], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert int(r.stdout) == manifest["total_samples"]
