"""lcprep push / pull against real loopback servers: round trips, resume, checksums, manifest last."""

# ruff: noqa: F811  (the loopback server fixtures are imported, then requested by name)

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
from servers import http_server, s3_bucket, s3_server, tree_bytes, write_tiny_dataset  # noqa: F401

from lcprep.cli import main
from lcprep.datasets import share
from lcprep.errors import ConfigError, IntegrityError, MissingInputError


@pytest.fixture
def build(tmp_path: Path) -> Path:
    out = tmp_path / "out"
    write_tiny_dataset(out)
    return out


def _s3():
    import s3fs

    return s3fs.S3FileSystem()


def test_push_pull_round_trip_through_s3_is_byte_identical(build: Path, s3_bucket: str, tmp_path: Path):
    url = f"{s3_bucket}/team/lc"
    pushed = share.push(build, url, progress=False)
    assert len(pushed.copied) == 4 + 1 + 1 + 1  # shards, samples.jsonl, manifest, build.json
    assert pushed.copied[-1].endswith("/build.json") and pushed.copied[-2].endswith("/manifest.json")
    pulled = share.pull(url, tmp_path / "back", progress=False)
    assert not pulled.skipped
    assert tree_bytes(tmp_path / "back") == tree_bytes(build)


def test_pull_one_dataset_from_a_plain_web_server(build: Path, http_server, tmp_path: Path):
    shutil.copytree(build, http_server.root / "lc")
    share.pull(f"{http_server.url}/lc/roi-x3/tte-20", tmp_path / "ds", progress=False)
    assert tree_bytes(tmp_path / "ds") == tree_bytes(build / "roi-x3" / "tte-20")
    again = share.pull(f"{http_server.url}/lc/roi-x3/tte-20", tmp_path / "ds", progress=False)
    assert again.copied == [] and len(again.skipped) == 6  # resumable: nothing moved twice


def test_pull_a_whole_build_root_from_http(build: Path, http_server, tmp_path: Path):
    shutil.copytree(build, http_server.root / "lc")
    share.pull(f"{http_server.url}/lc", tmp_path / "all", progress=False)
    assert tree_bytes(tmp_path / "all") == tree_bytes(build)


def test_push_resumes_after_a_cut_and_the_manifest_comes_last(build: Path, s3_bucket: str, monkeypatch):
    url = f"{s3_bucket}/resume"
    real_put = share.put_file
    calls = []

    def flaky(local, target, storage_options=None):
        if len(calls) == 3:
            raise OSError("connection reset by peer")
        calls.append(target)
        real_put(local, target, storage_options)

    monkeypatch.setattr(share, "put_file", flaky)
    with pytest.raises(OSError, match="reset"):
        share.push(build, url, progress=False)
    fs = _s3()
    fs.invalidate_cache()
    assert not fs.exists(f"{url}/roi-x3/tte-20/manifest.json"[5:])  # incomplete => no manifest
    assert not fs.exists(f"{url}/build.json"[5:])
    monkeypatch.setattr(share, "put_file", real_put)

    report = share.push(build, url, progress=False)
    assert sorted(report.skipped) == sorted(calls)  # the three files that made it are not re-sent
    assert len(report.copied) == 7 - 3


def test_push_replaces_a_damaged_remote_shard_and_retires_a_stale_manifest(build: Path, s3_bucket: str, tmp_path: Path):
    url = f"{s3_bucket}/repair"
    share.push(build, url, progress=False)
    fs = _s3()
    fs.pipe(f"{url}/roi-x3/tte-20/train-000000.tar"[5:], b"bit rot")
    report = share.push(build, url, progress=False)
    assert report.copied == [f"{url}/roi-x3/tte-20/train-000000.tar"]

    # A different local build over the same URL: the old manifest goes first, the new one last.
    shutil.rmtree(build)
    write_tiny_dataset(build, counts={"train": 3, "val": 1})
    share.push(build, url, progress=False)
    share.pull(url, tmp_path / "back", progress=False)
    assert tree_bytes(tmp_path / "back") == tree_bytes(build)


def test_push_refuses_a_local_dataset_that_does_not_match_its_manifest(build: Path, s3_bucket: str):
    shard = build / "roi-x3" / "tte-20" / "val-000000.tar"
    shard.write_bytes(shard.read_bytes()[:-512])
    with pytest.raises(IntegrityError, match=r"val-000000\.tar.*refusing to push"):
        share.push(build, f"{s3_bucket}/bad", progress=False)
    assert _s3().ls(s3_bucket[5:]) == []  # nothing was sent


def test_pull_of_a_tampered_shard_names_it_and_leaves_no_manifest(build: Path, http_server, tmp_path: Path):
    shutil.copytree(build, http_server.root / "lc")
    shard = http_server.root / "lc" / "roi-x3" / "tte-20" / "train-000001.tar"
    data = bytearray(shard.read_bytes())
    data[700] ^= 1
    shard.write_bytes(bytes(data))
    with pytest.raises(IntegrityError, match=r"train-000001\.tar: sha256"):
        share.pull(f"{http_server.url}/lc", tmp_path / "back", progress=False)
    assert not (tmp_path / "back" / "roi-x3" / "tte-20" / "manifest.json").exists()
    assert not (tmp_path / "back" / "roi-x3" / "tte-20" / "train-000001.tar").exists()


def test_push_to_a_web_server_or_from_a_non_dataset_is_refused(build: Path, http_server, tmp_path: Path):
    with pytest.raises(ConfigError, match="read-only"):
        share.push(build, f"{http_server.url}/x", progress=False)
    with pytest.raises(MissingInputError, match="neither a dataset folder"):
        share.push(tmp_path, f"{tmp_path}/dest", progress=False)


def test_push_to_a_local_folder_then_pull_with_file_urls(build: Path, tmp_path: Path):
    share.push(build, str(tmp_path / "mirror"), progress=False)
    assert tree_bytes(tmp_path / "mirror") == tree_bytes(build)
    share.pull(f"file://{tmp_path / 'mirror'}", tmp_path / "back", progress=False)
    assert tree_bytes(tmp_path / "back") == tree_bytes(build)


def test_cli_push_pull_and_a_one_line_error(build: Path, s3_bucket: str, http_server, tmp_path: Path, capsys):
    main(["push", str(build), f"{s3_bucket}/cli"])
    assert "pushed 7 files" in capsys.readouterr().out
    main(["pull", "-q", f"{s3_bucket}/cli", str(tmp_path / "back")])
    assert tree_bytes(tmp_path / "back") == tree_bytes(build)

    with pytest.raises(SystemExit) as exc:
        main(["pull", f"{http_server.url}/missing", str(tmp_path / "x")])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("lcprep: error: ") and "missing" in err and "\n" not in err


def test_cli_help_has_examples():
    from click.testing import CliRunner

    from lcprep.cli import cli

    for name in ("push", "pull"):
        result = CliRunner().invoke(cli, [name, "--help"])
        assert result.exit_code == 0 and f"lcprep {name} " in result.output


def test_build_with_out_on_s3_and_staging_builds_locally_then_pushes(mini_root: Path, s3_bucket: str, tmp_path: Path,
                                                                     capsys):
    args = ["--roi", "x2", "--tte", "10", "--horizon", "8", "--nlc-stride", "12", "--size", "32", "--min-shards", "2",
            "--workers", "1", "-q"]
    main(["build", str(mini_root), "--out", str(tmp_path / "local"), *args])
    main(["build", str(mini_root), "--out", f"{s3_bucket}/built", "--staging", str(tmp_path / "stage"), *args])
    assert "pushed to s3://" in capsys.readouterr().out
    assert tree_bytes(tmp_path / "stage") == tree_bytes(tmp_path / "local")  # --staging is kept
    share.pull(f"{s3_bucket}/built", tmp_path / "back", progress=False)
    assert tree_bytes(tmp_path / "back") == tree_bytes(tmp_path / "local")

    # Without --staging the build is written to the URL directly (tests/lcprep/test_build_remote_out.py).
    main(["build", str(mini_root), "--out", f"{s3_bucket}/built", *args])
    assert "pushed to" not in capsys.readouterr().out
    staged, _ = share.staging_for(f"{s3_bucket}/built")
    assert not staged.exists()
    share.pull(f"{s3_bucket}/built", tmp_path / "direct", progress=False)
    assert tree_bytes(tmp_path / "direct") == tree_bytes(tmp_path / "local")
