"""build.json pins each dataset manifest (size, sha256); verify, push and pull check the pins, and
push refuses a dataset whose manifest verify would reject."""

# ruff: noqa: F811  (the loopback server fixtures are imported, then requested by name)

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import pytest
from servers import s3_bucket, s3_server, write_tiny_dataset  # noqa: F401

from lcprep.datasets import share
from lcprep.datasets.verify import verify
from lcprep.errors import IntegrityError
from lcprep.format.names import BUILD_JSON, MANIFEST
from lcprep.format.records import manifest_pin
from lcprep.io.jsonio import json_bytes

NAME = "roi-x3/tte-20"


@pytest.fixture
def out(tmp_path: Path) -> Path:
    root = tmp_path / "out"
    write_tiny_dataset(root)
    return root


def _resign(out: Path, name: str = NAME) -> None:
    """Change a manifest so that it stays valid on its own: only build.json can tell."""
    path = out / name / MANIFEST
    manifest = json.loads(path.read_text())
    manifest["versions"]["lcprep"] = "9.9.9"
    path.write_bytes(json_bytes(manifest))


def test_build_json_pins_every_manifest(out):
    build = json.loads((out / BUILD_JSON).read_text())
    data = (out / NAME / MANIFEST).read_bytes()
    assert build["manifests"] == {NAME: {"bytes": len(data), "sha256": hashlib.sha256(data).hexdigest()}}


def test_a_build_pins_its_manifests(built_dataset):
    build = json.loads((built_dataset / BUILD_JSON).read_text())
    assert sorted(build["manifests"]) == build["datasets"]
    for name, pin in build["manifests"].items():
        assert pin == manifest_pin((built_dataset / name / MANIFEST).read_bytes())
    assert verify(built_dataset).ok


def test_verify_catches_a_resigned_manifest_at_the_root(built_dataset, tmp_path):
    import shutil

    out = tmp_path / "copy"
    shutil.copytree(built_dataset, out)
    _resign(out, "roi-x3/tte-20")
    report = verify(out)
    assert [f.message for f in report.findings] == [
        m for m in (f.message for f in report.findings) if "the manifest changed after the build" in m
    ] and len(report.findings) == 1
    assert verify(out / "roi-x3/tte-20").ok  # the dataset alone cannot tell: only the root's pin does


def test_push_refuses_a_resigned_manifest_and_a_manifest_verify_rejects(out, s3_bucket):
    _resign(out)
    with pytest.raises(IntegrityError, match="pins"):
        share.push(out, f"{s3_bucket}/a", progress=False)
    write_tiny_dataset(out)  # back to a good build
    path = out / NAME / MANIFEST
    manifest = json.loads(path.read_text())
    manifest["total_samples"] += 1  # the manifest disagrees with its own shard list
    path.write_bytes(json_bytes(manifest))
    for src in (out / NAME, out):
        with pytest.raises(IntegrityError, match="total_samples.*verify would reject"):
            share.push(src, f"{s3_bucket}/b", progress=False)
    import s3fs

    assert not s3fs.S3FileSystem().ls(s3_bucket)  # nothing uploaded


def test_pull_refuses_a_manifest_the_root_does_not_pin(out, s3_bucket, tmp_path):
    url = f"{s3_bucket}/lc"
    share.push(out, url, progress=False)
    _resign(out)
    share.push(out / NAME, f"{url}/{NAME}", progress=False)  # someone replaces the dataset alone
    with pytest.raises(IntegrityError, match="pins"):
        share.pull(url, tmp_path / "back", progress=False)
    assert not (tmp_path / "back" / NAME / MANIFEST).exists()
