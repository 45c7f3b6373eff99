"""The decoded cache on a hostile sample that the manifest vouches for and that is consistent in
itself (json and image headers agree, it decodes), but whose size or frame count is not the
manifest's: refused from its headers before anything is decoded, allocated or written, with the
streaming reader's one line; --skip-bad-samples skips it exactly as the streaming reader does."""

from __future__ import annotations

import tracemalloc
from pathlib import Path

import numpy as np
import pytest
import torch
from hostile import rewrite_shard
from lctrain_fixtures import sample_meta, write_dataset

from lcprep.errors import IntegrityError
from lcprep.format.sample import SampleError, encode_sample, quantise_flow
from lctrain.data.decoded_cache import FOLDER
from lctrain.data.manifest import load_manifest
from lctrain.data.stream import ShardStream
from lctrain.data.transforms import InputSpec, ModelInputs

pytestmark = pytest.mark.torch

HORIZON, SIZE = 2, 112
CASES = {  # what the json (and, consistently, the members) say instead of the manifest's 2 x 112 px
    "size": (HORIZON, 2000, "json size 2000, expected 112 (the manifest's size)"),  # 24 MB of frames
    "n_frames": (400, SIZE, "json n_frames 400, expected 2 (the manifest's horizon)"),  # 200 x the frames
}
SMALL = 1024 * 1024  # the whole good entry is 4 x 2 x 112 x 112 x 5 bytes (0.5 MB); a bomb's 32 MB / 25 MB


def _consistent(key: str, n_frames: int, size: int) -> dict[str, bytes]:
    """Members of a valid sample of n_frames x size px (json, cls, JPEG strip and flow PNG agree),
    each under the reader's member cap for the manifest's 2 x 112 px (140 KB): the header checks,
    not the cap, must stop it (4:2:0 keeps the flat 2000 x 4000 px strip at 126 KB)."""
    rgb = np.full((n_frames, size, size, 3), 90, np.uint8)
    flow = np.zeros((n_frames - 1, size, size, 2), np.float32)
    meta = sample_meta(key, 1, "train", n_frames, size, 1000, flow_codec="png")
    m = encode_sample(key, rgb, quantise_flow(flow, 20.0), 1, meta, flow_codec="png", jpeg_sampling="420")
    return {k: v for k, v in m.items() if k != "__key__"}


@pytest.fixture(params=sorted(CASES))
def hostile(request, tmp_path: Path):
    n_frames, size, why = CASES[request.param]
    ds = write_dataset(tmp_path / "ds", n_train=4, n_val=2, train_shards=1, val_shards=1, horizon=HORIZON,
                       size=SIZE, flow_codec="png")
    seen: list[str] = []

    def second_sample(key, m):  # the bomb is the shard's 2nd sample: good ones before and after
        seen.append(key)
        return _consistent(key, n_frames, size) if len(seen) == 2 else None

    rewrite_shard(ds, "train-000000.tar", second_sample)
    return ds, seen[1], why


def _stream(ds, cache, skip_bad=False):
    tf = ModelInputs(InputSpec("disjoint", horizon=HORIZON, flow_fields=1, augment=True))
    return ShardStream(load_manifest(ds), "train", tf, seed=1, shuffle_buffer=3, decoded_cache=cache,
                       skip_bad=skip_bad)


def _cache_bytes(cache: Path) -> int:
    return sum(p.stat().st_size for p in cache.rglob("*") if p.is_file())


def test_the_cache_refuses_a_sample_the_manifest_does_not_vouch_for(hostile, tmp_path: Path):
    ds, key, why = hostile
    with pytest.raises(SampleError) as streaming:
        list(_stream(ds, None))
    assert streaming.value.key == key and why in str(streaming.value)
    cache = tmp_path / "cache"
    tracemalloc.start()
    try:
        with pytest.raises(SampleError) as cached:
            list(_stream(ds, str(cache)))
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert str(cached.value) == str(streaming.value)  # the same one line: shard, key, what was expected
    assert "\n" not in str(cached.value)
    # nothing of the bomb's size was decoded or written
    assert peak < 4 * SMALL, peak
    assert _cache_bytes(cache) < SMALL
    # the entry was written (the bad sample is a record in it), and a second reader meets the same line
    assert len(list((cache / FOLDER).iterdir())) >= 1
    with pytest.raises(SampleError) as again:
        list(_stream(ds, str(cache)))
    assert str(again.value) == str(streaming.value)


def test_skip_bad_samples_skips_it_from_the_cache_as_from_the_shards(hostile, tmp_path: Path, capsys):
    ds, key, why = hostile
    plain = list(_stream(ds, None, skip_bad=True))
    err_plain = capsys.readouterr().err
    cached = list(_stream(ds, str(tmp_path / "cache"), skip_bad=True))
    err_cached = capsys.readouterr().err
    assert err_cached == err_plain and key in err_plain and why in err_plain
    assert [x["key"] for x in plain] == [x["key"] for x in cached] and len(plain) == 3
    for a, b in zip(plain, cached, strict=True):
        assert a["label"] == b["label"]
        for k in ("spatial", "temporal"):
            assert torch.equal(a[k], b[k])
    assert _cache_bytes(tmp_path / "cache") < SMALL


def _flip_every_7th(path: Path) -> None:
    data = np.fromfile(path, dtype=np.uint8)
    data[::7] ^= 0xFF
    data.tofile(path)


def _zero(path: Path) -> None:
    path.write_bytes(bytes(path.stat().st_size))


DAMAGE = {
    "rgb.u8 every 7th byte flipped": ("rgb.u8", _flip_every_7th),
    "flow.u8 every 7th byte flipped": ("flow.u8", _flip_every_7th),
    "rgb.u8 zeroed": ("rgb.u8", _zero),
}


@pytest.mark.parametrize("damage", sorted(DAMAGE))
def test_a_damaged_entry_is_refused_in_one_line_naming_it_never_served(damage, tmp_path: Path, capsys):
    from lctrain.cli import main

    name, damage_it = DAMAGE[damage]
    ds = write_dataset(tmp_path / "ds", n_train=4, n_val=2, train_shards=2, val_shards=1, horizon=3, size=SIZE)
    cache = tmp_path / "cache"
    args = ["fit", str(ds), "--model", "disjoint", "--horizon", "3", "--flow-fields", "2", "--epochs", "1",
            "--width", "0.25", "--batch-size", "2", "--workers", "0", "--quiet", "--decoded-cache", str(cache)]
    main([*args, "--out", str(tmp_path / "run1")])  # fills the cache
    plain = [x["key"] for x in _stream(ds, None)]
    entry = sorted(p for p in (cache / FOLDER).iterdir() if p.is_dir())[0]
    damage_it(entry / name)
    capsys.readouterr()
    with pytest.raises(SystemExit) as exc:
        main([*args, "--out", str(tmp_path / "run2"), "--skip-bad-samples"])  # damage is not a bad sample
    err = capsys.readouterr().err
    assert exc.value.code == 2 and len(err.strip().splitlines()) == 1, err
    assert f"{entry / name}: sample " in err and "does not match its digest" in err and f"delete {entry}" in err
    assert not (tmp_path / "run2" / "best.pt").exists()
    # deleted as the line says: the next reader rebuilds it from the shard, the same samples come out
    import shutil

    shutil.rmtree(entry)
    assert [x["key"] for x in _stream(ds, str(cache))] == plain


def test_only_the_frames_and_fields_a_model_reads_are_checked_and_all_of_them(tmp_path: Path):
    from lctrain.data.decoded_cache import DecodedCache

    ds = write_dataset(tmp_path / "ds", n_train=2, n_val=2, train_shards=1, val_shards=1, horizon=6, size=32)
    shard = load_manifest(ds).split_shards("train")[0]
    tf = ModelInputs(InputSpec("disjoint", horizon=6, flow_fields=3))
    frames, fields = tf.reads(6)
    assert frames == [5] and len(fields) == 3 and set(fields) <= set(range(5))  # L fields spread over the window
    assert ModelInputs(InputSpec("disjoint", horizon=4, flow_fields=3, augment=True,
                                 spatial_frame="random")).reads(6)[0] \
        == [2, 3, 4, 5]  # any frame of the horizon may be drawn
    entry = DecodedCache(tmp_path / "cache").open(shard, size=32, n_frames=6)
    rgb = np.fromfile(entry.folder / "rgb.u8", dtype=np.uint8).reshape(2, 6, 32, 32, 3)
    for frame in range(6):  # one byte of one frame of sample 1 damaged at a time
        damaged = rgb.copy()
        damaged[1, frame, 7, 7, 1] ^= 1
        damaged.tofile(entry.folder / "rgb.u8")
        entry = DecodedCache(tmp_path / "cache").open(shard, size=32, n_frames=6)
        entry.sample(0, frames, fields)  # the other sample is served
        if frame in frames:
            with pytest.raises(IntegrityError, match=f"sample {entry.keys[1]} frame {frame} does not match"):
                entry.sample(1, frames, fields)
        else:
            entry.sample(1, frames, fields)  # a frame the model never reads: not its concern
        with pytest.raises(IntegrityError, match="frame"):
            entry.sample(1)  # all frames: the default
