"""The stock-reader recipes of docs/dataset-format.md, run as written, without lcprep: WebDataset
with the "l8" decoder for flow.png, and wids' random access from the manifest's sample counts.
Both give the frames and flow that lcprep.format.decode_sample gives."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from lcprep.format import decode_sample, safe_tarfile_to_samples

WDS = """
import sys
import numpy as np
import webdataset as wds

l8 = wds.imagehandler("l8")
ds = wds.WebDataset(sys.argv[1], shardshuffle=False).decode(
    lambda key, data: l8(key, data) if key.endswith("flow.png") else None,
    "rgb8")
out = {}
for smp in ds:
    meta = smp["json"]
    n, s = meta["n_frames"], meta["size"]
    rgb = smp["rgb.jpg"].reshape(n, s, s, 3)
    g = smp["flow.png"].reshape(n - 1, s, 2 * s)
    flow = (np.stack([g[..., :s], g[..., s:]], axis=-1).astype(np.float32) - 128.0) * (meta["flow"]["bound"] / 127.0)
    out[smp["__key__"] + ".rgb"], out[smp["__key__"] + ".flow"] = rgb, flow
assert "lcprep" not in sys.modules
np.savez(sys.argv[2], **out)
"""

WIDS = """
import io, json, sys
import numpy as np
from PIL import Image
import wids

def image(data):
    return np.asarray(Image.open(io.BytesIO(data)))

root = sys.argv[1]
m = json.load(open(f"{root}/manifest.json"))
train = [{"url": f"{root}/{s['file']}", "nsamples": s["samples"]} for s in m["shards"] if s["split"] == "train"]
ds = wids.ShardListDataset(train, transformations=[])
out = {}
for i in (len(ds) - 1, 0, len(ds) // 2):                  # out of order: random access
    smp = ds[i]
    meta = json.loads(smp[".json"].read())
    n, s = meta["n_frames"], meta["size"]
    out[smp["__key__"] + ".rgb"] = image(smp[".rgb.jpg"].read()).reshape(n, s, s, 3)
sampler = wids.ChunkedSampler(ds, chunksize=4, shuffle=True)
assert sorted(sampler) == list(range(len(ds)))
assert "lcprep" not in sys.modules
np.savez(sys.argv[2], **out)
"""


def _decoded(ds_dir) -> dict:
    import json

    m = json.loads((ds_dir / "manifest.json").read_text())
    shards = [{"url": str(ds_dir / s["file"])} for s in m["shards"]]
    return {s.key: s for s in map(decode_sample, safe_tarfile_to_samples(shards))}


@pytest.fixture(scope="module")
def dataset(built_dataset):
    return built_dataset / "roi-x3" / "tte-20"


def test_webdataset_l8_recipe_gives_lcprep_frames_and_flow(dataset, tmp_path):
    urls = " ".join(str(p) for p in sorted(dataset.glob("train-*.tar")))
    out = tmp_path / "wds.npz"
    r = subprocess.run([sys.executable, "-c", WDS, f"pipe:cat {urls}", str(out)], capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 0, r.stderr
    got, ref = np.load(out), _decoded(dataset)
    keys = {k.rsplit(".", 1)[0] for k in got.files}
    assert keys and keys <= set(ref)
    for k in keys:
        assert np.array_equal(got[k + ".flow"], ref[k].flow), k
        assert np.abs(got[k + ".rgb"].astype(int) - ref[k].rgb.astype(int)).max() <= 1, k  # JPEG decoders


def test_wids_recipe_reads_samples_at_random(dataset, tmp_path):
    pytest.importorskip("wids", reason="wids is in the [dev] extra")
    out = tmp_path / "wids.npz"
    r = subprocess.run([sys.executable, "-c", WIDS, str(dataset), str(out)], capture_output=True, text=True,
                       timeout=300, cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    got, ref = np.load(out), _decoded(dataset)
    assert len(got.files) == 3
    for k in got.files:
        key = k.rsplit(".", 1)[0]
        assert np.abs(got[k].astype(int) - ref[key].rgb.astype(int)).max() <= 1, key
