"""lcprep verify URL: a real build pushed to the loopback S3 and HTTP servers, checked from there."""

# ruff: noqa: F811  (the loopback server fixtures are imported, then requested by name)

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
from servers import http_server, s3_bucket, s3_server  # noqa: F401

import lcprep.format as remote
from lcprep.build import build
from lcprep.cli import main
from lcprep.config import BuildConfig
from lcprep.datasets.share import push
from lcprep.datasets.verify import verify
from lcprep.engine.local import InProcessEngine
from lcprep.format.sample import decode_sample

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def built_dataset(mini_root: Path, tmp_path_factory) -> Path:
    """A real (tiny) build of the hand-made drives: what a user would push."""
    out = tmp_path_factory.mktemp("built") / "shards"
    config = BuildConfig(scales=(3,), ttes=(20,), horizon=8, nlc_stride=12, size=32, min_shards=2)
    build([mini_root], out, config, engine=InProcessEngine())
    return out


def test_verify_a_build_on_s3_and_keep_the_copy_in_the_cache(built_dataset: Path, s3_bucket: str, tmp_path: Path):
    url = f"{s3_bucket}/lc"
    push(built_dataset, url, progress=False)
    report = verify(url, cache=tmp_path / "cache")
    assert report.ok, [str(f) for f in report.findings]
    assert report.root == url and report.datasets == ["roi-x3/tte-20"] and report.samples > 0
    assert list((tmp_path / "cache").rglob("*.tar"))  # the copy stays for the next run


def test_verify_url_reports_a_tampered_shard_by_name(built_dataset: Path, http_server, tmp_path: Path, capsys):
    shutil.copytree(built_dataset, http_server.root / "lc")
    shard = sorted((http_server.root / "lc" / "roi-x3" / "tte-20").glob("train-*.tar"))[1]
    data = bytearray(shard.read_bytes())
    data[len(data) // 2] ^= 0x55
    shard.write_bytes(bytes(data))
    report = verify(f"{http_server.url}/lc/roi-x3/tte-20")
    assert not report.ok
    assert any(f.file == shard.name and "sha256" in str(f) for f in report.findings)

    with pytest.raises(SystemExit) as exc:
        main(["verify", "--no-progress", f"{http_server.url}/lc", "--cache", str(tmp_path / "c")])
    assert exc.value.code == 2
    captured = capsys.readouterr()
    assert shard.name in captured.out and "problem(s)" in captured.err


def test_open_dataset_serves_decodable_samples_of_a_real_build(built_dataset: Path, s3_bucket: str, tmp_path: Path):
    url = f"{s3_bucket}/real/roi-x3/tte-20"
    push(built_dataset / "roi-x3" / "tte-20", url, progress=False)
    with remote.open_dataset(url, cache=tmp_path / "cache") as ds:
        samples = [decode_sample(raw) for raw in ds.samples("train")]
        assert len(samples) == ds.manifest.split_entries["train"].samples > 0
        assert samples[0].rgb.shape[1:] == (ds.manifest.size, ds.manifest.size, 3)
