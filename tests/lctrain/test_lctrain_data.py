"""Streaming: every sample exactly once per epoch across ranks and workers; seeded order; errors."""

from __future__ import annotations

import json

import numpy as np
import pytest
from lctrain_fixtures import write_dataset
from servers import http_server  # noqa: F401  (fixture)
from torch.utils.data import DataLoader

from lcprep.errors import ConfigError, FormatError, MissingInputError
from lctrain.data.manifest import load_manifest
from lctrain.data.stream import ShardStream, make_loader
from lctrain.data.transforms import take_horizon


def _label_only(sample, rng):
    return {"label": sample.label}


@pytest.fixture(scope="module")
def ds(tmp_path_factory):
    return write_dataset(tmp_path_factory.mktemp("ds") / "roi-x3" / "tte-20", n_train=30, n_val=6,
                         train_shards=5, val_shards=1, horizon=12, size=32)


def _keys(info, rank, world, workers, epoch, seed=0):
    st = ShardStream(info, "train", _label_only, seed=seed, rank=rank, world_size=world, shuffle_buffer=8)
    st.set_epoch(epoch)
    keys = []
    for batch in make_loader(st, 4, workers):
        keys += list(batch["key"])
    return keys, st.rank_samples(workers)


def test_two_workers_two_ranks_see_every_sample_once(ds):
    info = load_manifest(ds)
    everything = sorted(f"r1d1-v{i:06d}" for i in range(30))
    for world, workers in ((1, 2), (2, 1), (2, 2)):
        seen = []
        for rank in range(world):
            keys, expected = _keys(info, rank, world, workers, epoch=3)
            assert len(keys) == expected  # the manifest-derived count matches what is read
            seen += keys
        assert len(seen) == len(set(seen)), f"duplicates with world={world} workers={workers}"
        assert sorted(k.split("-e")[0] for k in seen) == everything, f"lost samples, world={world} workers={workers}"


def test_order_is_seeded_and_changes_with_epoch(ds):
    info = load_manifest(ds)
    a, _ = _keys(info, 0, 1, 0, epoch=0)
    b, _ = _keys(info, 0, 1, 0, epoch=0)
    c, _ = _keys(info, 0, 1, 0, epoch=1)
    d, _ = _keys(info, 0, 1, 0, epoch=0, seed=1)
    assert a == b
    assert a != c and sorted(a) == sorted(c)
    assert a != d


def test_fewer_shards_than_readers_is_a_clear_error(ds):
    info = load_manifest(ds)
    st = ShardStream(info, "train", _label_only, rank=0, world_size=2)
    with pytest.raises(ConfigError, match=r"5 shard\(s\) but 6 readers"):
        make_loader(st, 4, 3)
    # Also when the DataLoader is built by hand, inside the worker.
    with pytest.raises(Exception, match="readers"):
        next(iter(DataLoader(ShardStream(info, "val", _label_only), batch_size=2, num_workers=2)))


def test_horizon_takes_the_last_frames():
    rgb = np.arange(40, dtype=np.uint8)[:, None, None, None] * np.ones((1, 4, 4, 3), np.uint8)
    flow = np.arange(39, dtype=np.float32)[:, None, None, None] * np.ones((1, 4, 4, 2), np.float32)
    r, f = take_horizon(rgb, flow, 20)
    assert r[:, 0, 0, 0].tolist() == list(range(20, 40))
    assert f[:, 0, 0, 0].tolist() == list(range(20, 39))  # the 19 fields between those frames
    with pytest.raises(ConfigError):
        take_horizon(rgb, flow, 41)


def test_manifest_errors_name_file_and_line(tmp_path):
    with pytest.raises(MissingInputError, match="manifest.json"):
        load_manifest(tmp_path)
    (tmp_path / "manifest.json").write_text('{\n "format": "lcprep-dataset",\n "horizon": 40,,\n}')
    with pytest.raises(FormatError, match=r"manifest.json:3: expected JSON"):
        load_manifest(tmp_path)
    (tmp_path / "manifest.json").write_text(json.dumps({"format": "other"}))
    with pytest.raises(FormatError, match="lcprep manifest"):
        load_manifest(tmp_path)


def test_manifest_gives_counts_and_urls(ds):
    info = load_manifest(ds)
    assert info.split_samples("train") == 30 and info.split_samples("val") == 6
    assert info.counts("train") == [10, 10, 10]
    assert [s.file for s in info.split_shards("train")] == [f"train-{i:06d}.tar" for i in range(5)]
    assert len(info.sha256) == 64


def test_streams_from_an_http_url(http_server):  # noqa: F811 (pytest fixture by name)
    write_dataset(http_server.root / "ds", n_train=6, n_val=2, train_shards=2, val_shards=1, horizon=6, size=16)
    info = load_manifest(f"{http_server.url}/ds")
    assert info.shards[0].url.startswith("http://127.0.0.1")
    keys, _ = _keys(info, 0, 1, 2, epoch=0)
    assert len(set(keys)) == 6
