"""Hugging Face `datasets` loads every split of a synthetic build with its stock "webdataset"
builder and no features= argument (offline, local files only), because every sample json field
keeps one JSON type in every sample (no null events, no empty lists); the schema says so too."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from lcprep.format.schemas_io import SAMPLE_SCHEMA, load_schema

pytestmark = pytest.mark.slow

LOAD = r"""
import glob, json, sys
from datasets import load_dataset

root, cache = sys.argv[1], sys.argv[2]
manifest = json.load(open(f"{root}/manifest.json"))
out = {}
for split, info in manifest["splits"].items():
    files = sorted(glob.glob(f"{root}/{split}-*.tar"))
    ds = load_dataset("webdataset", data_files={split: files}, split=split, cache_dir=cache)
    rows = [ds[i] for i in range(len(ds))]
    assert all(r["json"]["key"] == r["__key__"] and r["cls"] == r["json"]["label"] for r in rows)
    nlc = [r for r in rows if r["cls"] == 0]
    assert all(r["json"]["event"]["type"] == 0 and r["json"]["frames_to_event"] == -1 for r in nlc)
    lc = [r for r in rows if r["cls"] != 0]
    assert all(r["json"]["event"]["type"] in (3, 4) and r["json"]["frames_to_event"] >= 0 for r in lc)
    img = rows[0]["rgb.jpg"]  # decoded by datasets' Image feature (PIL)
    m = rows[0]["json"]
    assert img.size == (m["size"], m["size"] * m["n_frames"])
    assert all(len(r["json"]["interpolated"]) == r["json"]["n_frames"] for r in rows)
    out[split] = {"samples": len(ds), "classes": sorted({r["json"]["class_name"] for r in rows}),
                  "columns": sorted(ds.column_names)}
# Both splits in one call: the builder infers one schema (from one split) for both.
both = load_dataset("webdataset", data_files={s: sorted(glob.glob(f"{root}/{s}-*.tar")) for s in manifest["splits"]},
                    cache_dir=cache)
out["both"] = {s: len(both[s]) for s in both}
print(json.dumps(out))
"""


def test_every_split_loads_with_hugging_face_datasets(built_dataset, tmp_path):
    ds = built_dataset / "roi-x3" / "tte-20"
    manifest = json.loads((ds / "manifest.json").read_text())
    env = os.environ | {"HF_DATASETS_OFFLINE": "1", "HF_HUB_OFFLINE": "1", "HF_HOME": str(tmp_path / "hf"),
                        "HF_HUB_DISABLE_TELEMETRY": "1"}
    r = subprocess.run([sys.executable, "-c", LOAD, str(ds), str(tmp_path / "cache")], capture_output=True,
                       text=True, timeout=300, env=env)
    assert r.returncode == 0, r.stderr[-4000:]
    got = json.loads(r.stdout.strip().splitlines()[-1])
    assert set(manifest["splits"]) == {"train", "val"}
    for split, info in manifest["splits"].items():
        assert got[split]["samples"] == info["samples"]
        assert got[split]["classes"] == sorted(c for c, n in info["classes"].items() if n)
        assert {"json", "cls", "rgb.jpg", "flow.png", "__key__"} <= set(got[split]["columns"])
        assert got["both"][split] == info["samples"]


def _walk(node, path="$"):
    if isinstance(node, dict):
        yield path, node
        for k, v in node.items():
            yield from _walk(v, f"{path}.{k}")
    elif isinstance(node, list):
        for i, v in enumerate(node):
            yield from _walk(v, f"{path}[{i}]")


def test_sample_schema_allows_no_type_changing_values():
    """What the builder's type inference needs, for fields added later too: no null, no union
    of types, no array that may be empty."""
    problems = []
    for path, node in _walk(load_schema(SAMPLE_SCHEMA)):
        t = node.get("type")
        if t == "null" or (isinstance(t, list) and len(t) > 1 and set(t) != {"number", "integer"}):
            problems.append(f"{path}: type {t}")
        if any(k in node for k in ("oneOf", "anyOf")):
            problems.append(f"{path}: a union of types")
        if t == "array" and node.get("minItems", 0) < 1:
            problems.append(f"{path}: an array that may be empty (its element type cannot be inferred)")
    assert not problems, problems
