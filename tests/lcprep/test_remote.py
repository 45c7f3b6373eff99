"""lcprep.format.dataset: datasets at s3:// and http:// URLs (real loopback servers) and local paths,
verified against their manifest, and read safely whatever a stranger put in the tars."""

# ruff: noqa: F811  (the loopback server fixtures are imported, then requested by name)

from __future__ import annotations

import io
import json
import shutil
import tarfile
from pathlib import Path

import pytest
from servers import http_server, s3_bucket, s3_server, tar_bytes, write_tiny_dataset  # noqa: F401

import lcprep.format as remote
from lcprep.datasets.share import push
from lcprep.errors import FormatError, IntegrityError, MissingInputError
from lcprep.format.sample import decode_sample


@pytest.fixture
def dataset(tmp_path: Path) -> Path:
    return write_tiny_dataset(tmp_path / "out")


def _tamper(path: Path) -> None:
    data = bytearray(path.read_bytes())
    data[600] ^= 0xFF  # inside the first member's data, so the tar still parses
    path.write_bytes(bytes(data))


def test_local_dataset_is_verified_in_place_and_decodes(dataset: Path):
    ds = remote.open_dataset(dataset)
    paths = ds.shard_paths("train")
    assert [p.name for p in paths] == ["train-000000.tar", "train-000001.tar", "train-000002.tar"]
    assert all(p.parent == dataset for p in paths)  # not copied anywhere
    samples = [decode_sample(raw) for raw in ds.samples("train")]
    assert len(samples) == ds.num_samples("train") == 5
    assert samples[0].rgb.shape == (3, 8, 8, 3) and samples[0].flow.shape == (2, 8, 8, 2)
    assert ds.splits == ["train", "val"]


def test_local_tampered_shard_is_an_error_naming_it(dataset: Path):
    _tamper(dataset / "val-000000.tar")
    ds = remote.open_dataset(dataset)
    ds.shard_paths("train")  # other shards are fine
    with pytest.raises(IntegrityError, match=r"val-000000\.tar.*sha256"):
        ds.shard_paths("val")


def test_s3_dataset_is_fetched_into_the_cache_and_reused(dataset: Path, s3_bucket: str, tmp_path: Path):
    url = f"{s3_bucket}/lc"
    push(dataset.parent.parent, url, progress=False)
    cache = tmp_path / "cache"
    ds = remote.open_dataset(f"{url}/roi-x3/tte-20", cache=cache)
    assert ds.manifest.dataset == "roi-x3/tte-20"
    assert not list(cache.rglob("*.tar"))  # lazy: nothing fetched before it is asked for
    paths = ds.shard_paths()
    assert all(p.read_bytes() == (dataset / p.name).read_bytes() for p in paths)
    stamps = {p: p.stat().st_mtime_ns for p in paths}

    again = remote.open_dataset(f"{url}/roi-x3/tte-20", cache=cache)
    assert again.shard_paths() == paths
    assert {p: p.stat().st_mtime_ns for p in paths} == stamps  # re-hashed, not fetched again
    assert sum(1 for _ in again.samples("val")) == 2


def test_materialise_makes_a_local_dataset_folder_of_a_remote_one(dataset: Path, http_server, tmp_path: Path):
    shutil.copytree(dataset, http_server.root / "ds")
    ds = remote.open_dataset(f"{http_server.url}/ds", cache=tmp_path / "cache")
    folder = ds.materialise()
    assert folder.parent == tmp_path / "cache"
    assert {p.name: p.read_bytes() for p in folder.iterdir()} == {p.name: p.read_bytes() for p in dataset.iterdir()}
    assert remote.open_dataset(dataset).materialise() == dataset  # a local dataset stays where it is


def test_s3_tampered_shard_is_an_error_naming_it_and_never_cached(dataset: Path, s3_bucket: str, tmp_path: Path):
    import s3fs

    url = f"{s3_bucket}/one"
    push(dataset, url, progress=False)
    bad = bytearray((dataset / "train-000001.tar").read_bytes())
    bad[600] ^= 0xFF
    s3fs.S3FileSystem().pipe(f"{url}/train-000001.tar"[5:], bytes(bad))
    cache = tmp_path / "cache"
    ds = remote.open_dataset(url, cache=cache)
    with pytest.raises(IntegrityError, match=r"train-000001\.tar: sha256 .* does not match"):
        list(ds.samples("train"))
    assert not any(p.name.startswith("train-000001") for p in cache.rglob("*"))


def test_stale_cache_entry_is_fetched_again(dataset: Path, s3_bucket: str, tmp_path: Path):
    url = f"{s3_bucket}/stale"
    push(dataset, url, progress=False)
    cache = tmp_path / "cache"
    first = remote.open_dataset(url, cache=cache).local_path("val-000000.tar")
    first.write_bytes(b"damaged on the local disk")
    again = remote.open_dataset(url, cache=cache).local_path("val-000000.tar")
    assert again.read_bytes() == (dataset / "val-000000.tar").read_bytes()


def test_http_dataset_streams_without_cache_and_cleans_up(dataset: Path, http_server):
    shutil.copytree(dataset, http_server.root / "ds")
    ds = remote.open_dataset(f"{http_server.url}/ds")
    paths = ds.shard_paths()
    assert len(paths) == 4 and all(p.is_file() for p in paths)
    tmp = ds.cache_dir
    ds.close()
    assert not tmp.exists()


def test_http_tampered_shard_is_an_error_naming_it(dataset: Path, http_server):
    shutil.copytree(dataset, http_server.root / "ds")
    _tamper(http_server.root / "ds" / "train-000002.tar")
    with remote.open_dataset(f"{http_server.url}/ds") as ds, pytest.raises(IntegrityError, match="train-000002.tar"):
        ds.shard_paths()


def test_missing_dataset_is_a_clear_error(http_server, s3_bucket: str):
    with pytest.raises(MissingInputError, match=r"nothing-here/manifest\.json: not found"):
        remote.open_dataset(f"{http_server.url}/nothing-here")
    with pytest.raises(MissingInputError, match="not found"):
        remote.open_dataset(f"{s3_bucket}/nothing-here")


@pytest.mark.parametrize("name", ["../evil.tar", "/etc/passwd", "sub/../../x.tar", ".hidden.tar", "a/b.tar", ".."])
def test_manifest_file_names_cannot_leave_the_dataset_folder(dataset: Path, name: str):
    manifest = json.loads((dataset / "manifest.json").read_text())
    manifest["shards"][0]["file"] = name
    (dataset / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(FormatError, match="plain file name"):
        remote.open_dataset(dataset)


def test_manifest_with_bad_checksum_field_is_rejected(dataset: Path):
    manifest = json.loads((dataset / "manifest.json").read_text())
    manifest["shards"][1]["sha256"] = "not-hex"
    (dataset / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(FormatError, match="train-000001.tar: sha256 as 64"):
        remote.open_dataset(dataset)


def test_a_bad_samples_index_entry_stops_a_copy_but_not_a_reader_of_shards(dataset: Path, tmp_path: Path):
    manifest = json.loads((dataset / "manifest.json").read_text())
    manifest["samples_index"]["sha256"] = ""
    (dataset / "manifest.json").write_text(json.dumps(manifest))
    assert len(remote.open_dataset(dataset).shard_paths()) == 4
    with pytest.raises(FormatError, match="samples_index samples.jsonl: sha256 as 64"):
        push(dataset, str(tmp_path / "copy"), progress=False)


def test_manifest_that_is_not_json_names_file_and_line(dataset: Path):
    (dataset / "manifest.json").write_text('{\n  "format": "lcprep-dataset",\n  oops\n}\n')
    with pytest.raises(FormatError, match=r"manifest\.json:3: expected JSON"):
        remote.open_dataset(dataset)


# ----------------------------------------------------------------------------- hostile tars


GOOD = [("k1.cls", b"0"), ("k1.flow.npy", b"x"), ("k1.json", b"{}"), ("k1.rgb.png", b"y")]


def _shard(tmp_path: Path, members) -> Path:
    path = tmp_path / "shard.tar"
    path.write_bytes(tar_bytes(members))
    return path


def test_a_well_formed_tar_reads(tmp_path: Path):
    (sample,) = remote.iter_tar_samples(_shard(tmp_path, GOOD))
    assert sample["__key__"] == "k1" and sample["json"] == b"{}" and sample["rgb.png"] == b"y"


@pytest.mark.parametrize(
    "name, message",
    [
        ("../../etc/k1.json", "escapes"),
        ("/abs/k1.json", "escapes"),
        ("a/../../k1.json", "escapes"),
        ("..\\k1.json", "escapes"),
        ("dir/k1.json", "has a folder"),
        ("k1.pickle", "never decodes"),
        ("k1.pth", "never decodes"),
        ("k1.pyd", "never decodes"),
        ("k1", "not KEY.TYPE"),
    ],
)
def test_hostile_member_names_are_refused(tmp_path: Path, name: str, message: str):
    path = _shard(tmp_path, [*GOOD[:2], (name, b"payload")])
    with pytest.raises(IntegrityError, match=message):
        list(remote.iter_tar_samples(path, name="evil-000000.tar"))


def test_links_and_folders_are_refused(tmp_path: Path):
    buf = io.BytesIO()
    with tarfile.open(fileobj=buf, mode="w") as tf:
        link = tarfile.TarInfo("k1.json")
        link.type = tarfile.SYMTYPE
        link.linkname = "/etc/passwd"
        tf.addfile(link)
    path = tmp_path / "link.tar"
    path.write_bytes(buf.getvalue())
    with pytest.raises(IntegrityError, match="not a regular file"):
        list(remote.iter_tar_samples(path))


def test_oversized_member_is_refused_before_it_is_read(tmp_path: Path):
    path = _shard(tmp_path, [("k1.cls", b"0"), ("k1.flow.npy", b"z" * 5000)])
    with pytest.raises(IntegrityError, match=r"k1\.flow\.npy' is 5000 bytes, over the limit of 4096"):
        list(remote.iter_tar_samples(path, max_member_bytes=4096))


def test_malformed_tars_are_refused(tmp_path: Path):
    good = tar_bytes(GOOD + [(n.replace("k1", "k2"), d) for n, d in GOOD])
    truncated = tmp_path / "cut.tar"
    truncated.write_bytes(good[:1100])  # stops inside the second member
    with pytest.raises(IntegrityError, match="cut.tar"):
        list(remote.iter_tar_samples(truncated))
    garbage = tmp_path / "garbage.tar"
    garbage.write_bytes(b"this is not a tar file at all" * 40)
    with pytest.raises(IntegrityError, match="not a readable tar"):
        list(remote.iter_tar_samples(garbage))


def test_split_duplicated_and_incomplete_samples_are_refused(tmp_path: Path):
    k2 = [(n.replace("k1", "k2"), d) for n, d in GOOD]
    split = _shard(tmp_path, [*GOOD, *k2, ("k1.rgb.npy", b"more")])
    with pytest.raises(IntegrityError, match="not stored together"):
        list(remote.iter_tar_samples(split))
    dup = _shard(tmp_path, [*GOOD, ("k1.json", b"{}")])
    with pytest.raises(IntegrityError, match="twice"):
        list(remote.iter_tar_samples(dup))
    incomplete = _shard(tmp_path, GOOD[:2])
    with pytest.raises(IntegrityError, match="lacks member"):
        list(remote.iter_tar_samples(incomplete))


def test_pipeline_stage_reads_what_a_webdataset_pipeline_hands_it(dataset: Path):
    urls = [{"url": str(p)} for p in remote.open_dataset(dataset).shard_paths("val")]
    keys = [s["__key__"] for s in remote.safe_tarfile_to_samples(urls)]
    assert keys == ["r1d2-v000000-en-f000100", "r1d2-v000001-en-f000101"]


def test_a_shard_can_be_streamed_from_a_url_with_the_same_checks(dataset: Path, http_server):
    shutil.copytree(dataset, http_server.root / "ds")
    urls = [{"url": f"{http_server.url}/ds/train-{i:06d}.tar"} for i in range(3)]
    assert len(list(remote.safe_tarfile_to_samples(urls))) == 5
    (http_server.root / "evil.tar").write_bytes(tar_bytes([*GOOD[:3], ("k1.pickle", b"x")]))
    with pytest.raises(IntegrityError, match="never decodes"):
        list(remote.iter_tar_samples(f"{http_server.url}/evil.tar"))


def test_a_pipe_command_dataset_is_fetched_and_verified_like_any_url(dataset: Path, tmp_path: Path):
    url = f"pipe:cat {dataset}"  # WebDataset's convention: the bytes a command prints
    with remote.open_dataset(url) as ds:
        assert [p.read_bytes() for p in ds.shard_paths("val")] == [(dataset / "val-000000.tar").read_bytes()]
    _tamper(dataset / "train-000000.tar")
    with remote.open_dataset(url) as ds, pytest.raises(IntegrityError, match=r"train-000000\.tar: sha256"):
        ds.shard_paths("train")
    with pytest.raises(remote.RemoteError, match="exited with status"):
        remote.open_dataset(f"pipe:cat {tmp_path / 'nothing'}")
