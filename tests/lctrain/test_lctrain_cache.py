"""The decoded cache (identical results with and without it, written once, never stale) and the
trajectory baseline's inputs."""

from __future__ import annotations

import json
import threading
from pathlib import Path

import numpy as np
import pytest
import torch
from lctrain_fixtures import pattern, write_dataset

from lcprep.errors import IntegrityError
from lcprep.format.sample import CodedSample, Sample, dequantise_flow, quantise_flow
from lctrain.data.decoded_cache import FOLDER, DecodedCache
from lctrain.data.manifest import load_manifest
from lctrain.data.stream import ShardStream
from lctrain.data.transforms import InputSpec, ModelInputs, box_trajectory
from lctrain.fit.config import FitConfig
from lctrain.fit.options import FitOptions

pytestmark = pytest.mark.torch


@pytest.mark.parametrize("model", ["disjoint", "multiplier"])
def test_coded_and_decoded_samples_give_the_same_tensors(model):
    rgb, flow = pattern(1, 20, 32, np.random.default_rng(0), flow_noise=0.5)
    codes = quantise_flow(flow, 20.0)
    plain = Sample("k", rgb, dequantise_flow(codes, 20.0), 1, {})
    coded = CodedSample("k", rgb, codes, 20.0, 1, {})
    spec = InputSpec(model, horizon=16, flow_fields=5, frames=2, augment=True, spatial_frame="random")
    for seed in range(4):  # crops, flips and frame draws alike
        a = ModelInputs(spec)(plain, np.random.default_rng(seed))
        b = ModelInputs(spec)(coded, np.random.default_rng(seed))
        assert a.keys() == b.keys() and a["label"] == b["label"]
        for k in ("spatial", "temporal"):
            assert torch.equal(a[k], b[k])


def _stream_items(info, cache, transform):
    st = ShardStream(info, "train", transform, seed=3, shuffle_buffer=5, decoded_cache=cache)
    st.set_epoch(1)
    return list(st)


def test_a_stream_from_the_cache_equals_the_stream_from_the_shards(tmp_path: Path, monkeypatch):
    ds = write_dataset(tmp_path / "ds", n_train=14, n_val=4, train_shards=3, horizon=12, size=32)
    info = load_manifest(ds)
    tf = ModelInputs(InputSpec("disjoint", horizon=10, flow_fields=4, augment=True))
    plain = _stream_items(info, None, tf)
    cached = _stream_items(info, str(tmp_path / "cache"), tf)  # fills the cache
    import lctrain.data.stream

    def no_decoding(*a, **k):
        raise AssertionError("decoded a shard although the cache holds it")

    monkeypatch.setattr(lctrain.data.stream, "decode_coded", no_decoding)
    again = _stream_items(info, str(tmp_path / "cache"), tf)  # served from the cache alone
    assert [x["key"] for x in plain] == [x["key"] for x in cached] == [x["key"] for x in again]
    for a, b, c in zip(plain, cached, again, strict=True):
        for k in ("spatial", "temporal"):
            assert torch.equal(a[k], b[k]) and torch.equal(a[k], c[k])
        assert a["label"] == b["label"] == c["label"]
    entries = sorted(p.name for p in (tmp_path / "cache" / FOLDER).iterdir() if p.is_dir())
    assert entries == sorted(s.sha256 for s in info.split_shards("train"))


def test_fit_gives_the_same_weights_and_report_with_and_without_the_cache(tmp_path: Path):
    from lctrain.fit.train import fit

    ds = write_dataset(tmp_path / "ds", n_train=12, n_val=6, train_shards=2, val_shards=1, horizon=12, size=48)
    cfg = FitConfig(model="temporal", horizon=10, flow_fields=4, epochs=1, width=0.125, batch_size=6)
    base = dict(dataset=str(ds), workers=0, progress=False)
    ra = fit(cfg, FitOptions(out=str(tmp_path / "a"), **base))
    rb = fit(cfg, FitOptions(out=str(tmp_path / "b"), decoded_cache=str(tmp_path / "cache"), **base))
    assert ra["metrics"] == rb["metrics"]
    from lctrain.fit import checkpoint

    wa, wb = (checkpoint.load(tmp_path / r / "last.pt")["parts"]["temporal"] for r in "ab")
    assert all(torch.equal(wa[k], wb[k]) for k in wa)


def test_a_changed_shard_gets_a_new_entry_and_a_damaged_entry_is_refused(tmp_path: Path):
    ds = write_dataset(tmp_path / "ds", n_train=4, n_val=2, train_shards=1, val_shards=1, horizon=6, size=16)
    info = load_manifest(ds)
    cache = DecodedCache(tmp_path / "cache")
    shard = info.split_shards("train")[0]
    first = cache.open(shard, size=16, n_frames=6)
    assert len(first) == 4 and first.rgb.shape == (4, 6, 16, 16, 3) and first.flow.dtype == np.uint8
    # rebuilt with other content: the manifest's digest changes, so the old entry is never served
    ds2 = write_dataset(tmp_path / "ds", n_train=4, n_val=2, train_shards=1, val_shards=1, horizon=6, size=16, seed=9)
    shard2 = load_manifest(ds2).split_shards("train")[0]
    assert shard2.sha256 != shard.sha256
    second = cache.open(shard2, size=16, n_frames=6)
    assert not np.array_equal(np.asarray(second.rgb), np.asarray(first.rgb))
    rgb_file = cache.entry_dir(shard2) / "rgb.u8"
    rgb_file.write_bytes(rgb_file.read_bytes()[:-1])
    with pytest.raises(IntegrityError, match=r"rgb.u8: expected \d+ bytes .*delete"):
        cache.open(shard2, size=16, n_frames=6)
    index = cache.entry_dir(shard) / "index.json"
    doc = json.loads(index.read_text())
    doc["rgb_shape"] = [6, 10**9, 16, 3]
    index.write_text(json.dumps(doc))
    with pytest.raises(IntegrityError, match="shape"):
        cache.open(shard, size=16, n_frames=6)


def test_concurrent_readers_decode_a_shard_once(tmp_path: Path, monkeypatch):
    import lctrain.data.decoded_cache as dc

    ds = write_dataset(tmp_path / "ds", n_train=6, n_val=2, train_shards=1, val_shards=1, horizon=6, size=16)
    shard = load_manifest(ds).split_shards("train")[0]
    decoded = []
    orig = dc.decode_coded

    def counting(raw, **k):
        decoded.append(raw["__key__"])
        return orig(raw, **k)

    monkeypatch.setattr(dc, "decode_coded", counting)
    got = []
    # separate open() calls take separate flock locks, so threads exclude each other as processes do
    def open_one():
        got.append(DecodedCache(tmp_path / "c").open(shard, size=16, n_frames=6))

    threads = [threading.Thread(target=open_one) for _ in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(decoded) == 6 and len(got) == 4
    assert all(np.array_equal(np.asarray(g.flow), np.asarray(got[0].flow)) for g in got)
    assert not list((tmp_path / "c" / FOLDER).glob(".*.tmp"))


def test_box_trajectory_is_relative_to_the_last_box():
    boxes = [[0, 0, 10, 20], [10, 10, 20, 30], [20, 0, 40, 40]]
    f = box_trajectory(boxes, 2)
    # last box: centre (30, 20), size 20 x 40
    want = [[(15 - 30) / 20, (20 - 20) / 40, 10 / 20, 20 / 40], [0, 0, 1, 1]]
    assert np.allclose(f, want) and f.shape == (2, 4) and f.dtype == np.float32


def test_a_mirrored_trajectory_is_the_other_lane_change():
    meta = {"boxes": [[100 + 5 * i, 50, 140 + 5 * i, 90] for i in range(8)]}
    s = CodedSample("k", np.zeros((0, 0, 0, 0), np.uint8), np.zeros((0, 0, 0, 0), np.uint8), 20.0, 1, meta)
    spec = InputSpec("trajectory", horizon=8, augment=True)
    out = {}
    for seed in range(20):
        item = ModelInputs(spec)(s, np.random.default_rng(seed))
        out[item["label"]] = item["trajectory"]
    plain = torch.from_numpy(box_trajectory(meta["boxes"], 8))
    assert torch.equal(out[1], plain)
    assert torch.equal(out[2][:, 0], -plain[:, 0]) and torch.equal(out[2][:, 1:], plain[:, 1:])
    assert not ModelInputs(spec).needs_pixels
