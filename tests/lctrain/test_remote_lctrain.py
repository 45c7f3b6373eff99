"""lctrain on a dataset URL: shards fetched from the loopback S3 / HTTP servers, verified before a
sample of them is used, and read with the safe tar reader."""

# ruff: noqa: F811  (the loopback server fixtures are imported, then requested by name)

from __future__ import annotations

import hashlib
import json
import shutil
import tarfile
from pathlib import Path

import pytest

pytest.importorskip("torch")

from lctrain_fixtures import write_dataset  # noqa: E402
from servers import http_server, s3_bucket, s3_server, tar_bytes  # noqa: E402, F401

from lcprep.errors import IntegrityError  # noqa: E402
from lctrain.data.manifest import load_verified  # noqa: E402
from lctrain.data.stream import ShardStream  # noqa: E402
from lctrain.fit.train import fit  # noqa: E402

pytestmark = pytest.mark.torch

FAST = dict(model="disjoint", horizon=12, epochs=1, width=0.125, batch_size=8)
RUN = dict(workers=0, progress=False)


@pytest.fixture(scope="module")
def ds(tmp_path_factory) -> Path:
    return write_dataset(tmp_path_factory.mktemp("lct") / "roi-x3" / "tte-20", n_train=12, n_val=6,
                         train_shards=2, val_shards=1, horizon=12, size=64)


def _upload(ds: Path, url: str) -> None:
    import s3fs

    fs = s3fs.S3FileSystem()
    for p in ds.iterdir():
        fs.put_file(str(p), f"{url[5:]}/{p.name}")


def test_fit_reads_an_s3_dataset_through_the_cache(ds: Path, s3_bucket: str, tmp_path: Path):
    from lctrain.fit.config import FitConfig
    from lctrain.fit.options import FitOptions

    url = f"{s3_bucket}/lc/roi-x3/tte-20"
    _upload(ds, url)
    cache = tmp_path / "cache"
    info = load_verified(url, cache)
    assert info.root == url and info.split_samples("train") == 12
    assert all(Path(s.url).is_file() and cache in Path(s.url).parents for s in info.shards)
    rep = fit(FitConfig(**FAST), FitOptions(url, str(tmp_path / "run"), cache=str(cache), **RUN))
    assert rep["dataset_root"] == url


def test_a_tampered_remote_shard_stops_training_naming_it(ds: Path, http_server, tmp_path: Path):
    from lctrain.fit.config import FitConfig
    from lctrain.fit.options import FitOptions

    shutil.copytree(ds, http_server.root / "ds")
    shard = http_server.root / "ds" / "train-000001.tar"
    data = bytearray(shard.read_bytes())
    data[2000] ^= 0xFF
    shard.write_bytes(bytes(data))
    with pytest.raises(IntegrityError, match=r"train-000001\.tar: sha256"):
        fit(FitConfig(**FAST), FitOptions(f"{http_server.url}/ds", str(tmp_path / "run"), **RUN))
    assert not (tmp_path / "run" / "last.pt").exists()  # never trained on


def test_a_local_shard_that_does_not_match_its_manifest_is_refused(ds: Path, tmp_path: Path):
    copy = tmp_path / "copy"
    shutil.copytree(ds, copy)
    shard = copy / "val-000000.tar"
    shard.write_bytes(shard.read_bytes()[:-1024])
    with pytest.raises(IntegrityError, match=r"val-000000\.tar: .* refusing to use it"):
        load_verified(copy)


def test_the_training_stream_refuses_pickle_members(ds: Path, tmp_path: Path):
    copy = tmp_path / "evil"
    shutil.copytree(ds, copy)
    shard = copy / "train-000000.tar"
    with tarfile.open(shard) as tf:
        members = [(m.name, tf.extractfile(m).read()) for m in tf.getmembers()]
    payload = b"cos\nsystem\n(S'echo pwned'\ntR."  # a pickle that would run a command
    data = tar_bytes([*members, ("r1d1-v999999-en-f000001.pyd", payload)])
    shard.write_bytes(data)
    manifest = json.loads((copy / "manifest.json").read_text())
    for s in manifest["shards"]:
        if s["file"] == shard.name:  # a stranger's manifest vouches for its own shards
            s["bytes"], s["sha256"] = len(data), hashlib.sha256(data).hexdigest()
    (copy / "manifest.json").write_text(json.dumps(manifest))
    info = load_verified(copy)
    stream = ShardStream(info, "train", lambda sample, rng: {"label": sample.label}, shuffle=False)
    with pytest.raises(IntegrityError, match="never decodes"):
        list(stream)
