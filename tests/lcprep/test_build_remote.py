"""lcprep build s3://... : drives read from an S3 server on loopback (moto), byte-identical to a
build of the same drives on the local disk; a resumed build fetches nothing twice."""

# ruff: noqa: F811  (the loopback server fixtures are imported, then requested by name)

from __future__ import annotations

import json
from pathlib import Path

import pytest
from servers import s3_bucket, s3_server, tree_bytes  # noqa: F401

from lcprep.build import build
from lcprep.cli import main
from lcprep.config import BuildConfig
from lcprep.errors import MissingInputError
from lcprep.pipeline.units import run_unit

CFG = BuildConfig(scales=(3,), ttes=(10,), horizon=10, nlc_stride=10, size=32)
ARGS = ["--roi", "x3", "--tte", "10", "--horizon", "10", "--nlc-stride", "10", "--size", "32", "-q"]


def _upload(root: Path, url: str) -> int:
    import s3fs

    fs = s3fs.S3FileSystem()
    n = 0
    for p in sorted(root.rglob("*")):
        if p.is_file():
            fs.put_file(str(p), f"{url[5:]}/{p.relative_to(root).as_posix()}")
            n += 1
    fs.invalidate_cache()
    return n


@pytest.fixture(scope="module")
def reference(mini_root, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("remote-ref") / "out"
    build([mini_root], out, CFG, workers=1)
    return out


@pytest.fixture
def remote_drives(mini_root, s3_bucket) -> str:
    url = f"{s3_bucket}/fleet/prevention"
    _upload(mini_root, url)
    import s3fs

    # Data the reader does not use (other sensors) sits beside the drives and must never be copied.
    s3fs.S3FileSystem().pipe(f"{url[5:]}/RECORD1/DRIVE1/lidar_scan.bin", b"\x01" * 4096)
    return url


def test_build_from_s3_is_byte_identical_to_a_local_build(remote_drives, reference, tmp_path, capsys):
    out = tmp_path / "out"
    try:
        main(["build", remote_drives, "--out", str(out), "--workers", "2", *ARGS])
    except SystemExit as exc:  # main() exits only on errors
        pytest.fail(f"exit {exc.code}: {capsys.readouterr().err}")
    # Inputs are recorded relative to SRC, so even build.json and the manifests are the same bytes.
    assert tree_bytes(out) == tree_bytes(reference)
    assert not (out / ".work").exists()  # the input cache goes with the rest of the work folder
    record = json.loads((out / "build.json").read_text())
    assert record["inputs"][0]["files"]["video"]["path"] == "RECORD1/DRIVE1/video_camera1.mp4"


def test_one_drive_folder_at_a_url(remote_drives, mini_root, tmp_path):
    report = build([f"{remote_drives}/RECORD1/DRIVE2"], tmp_path / "one", CFG, workers=1)
    assert report.videos_fetched == 1
    local = build([mini_root / "RECORD1" / "DRIVE2"], tmp_path / "local", CFG, workers=1)
    assert tree_bytes(tmp_path / "one") == tree_bytes(tmp_path / "local")
    assert report.datasets[0].manifest.total_samples == local.datasets[0].manifest.total_samples > 0


class Interrupted(Exception):
    pass


def _crash_on_second_drive(spec):
    if spec.drive.name == "r1d2":
        raise Interrupted("power cut")
    return run_unit(spec)


def test_resume_fetches_no_cached_video_again(remote_drives, reference, tmp_path):
    out = tmp_path / "out"
    with pytest.raises(Interrupted):
        build([remote_drives], out, CFG, workers=1, run=_crash_on_second_drive)
    cached = sorted((out / ".work" / "inputs").rglob("video_camera1.mp4"))
    assert len(cached) == 2  # both videos fetched (by the workers) before planning
    assert not list((out / ".work" / "inputs").rglob("lidar_scan.bin"))
    report = build([remote_drives], out, CFG, workers=1, resume=True)
    assert report.videos_fetched == 0 and report.units_resumed >= 1
    assert tree_bytes(out) == tree_bytes(reference)


def test_a_damaged_cached_video_is_fetched_again(remote_drives, reference, tmp_path):
    out = tmp_path / "out"
    with pytest.raises(Interrupted):
        build([remote_drives], out, CFG, workers=1, run=_crash_on_second_drive)
    video = next((out / ".work" / "inputs").rglob("DRIVE2/video_camera1.mp4"))
    video.write_bytes(video.read_bytes()[:100])  # a copy cut short (disk full, killed copier)
    report = build([remote_drives], out, CFG, workers=1, resume=True)
    assert report.videos_fetched == 1
    assert tree_bytes(out) == tree_bytes(reference)


def test_a_missing_remote_folder_is_one_clear_error(s3_bucket, tmp_path):
    with pytest.raises(MissingInputError, match="not found"):
        build([f"{s3_bucket}/nothing/here"], tmp_path / "out", CFG, workers=1)
    assert not (tmp_path / "out").exists()


def test_dry_run_from_a_url_writes_nothing(remote_drives, mini_root, tmp_path):
    report = build([remote_drives], tmp_path / "out", CFG, workers=1, dry_run=True)
    local = build([mini_root], tmp_path / "local", CFG, workers=1, dry_run=True)
    assert report.plan_text.startswith("plan: 2 drive(s)") and report.plan_text == local.plan_text
    assert not (tmp_path / "out").exists()


def test_static_split_from_a_url_is_refused_in_one_line(s3_bucket, tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:
        main(["build", f"{s3_bucket}/x", "--out", str(tmp_path / "out"), "--num-tasks", "2", "--task-index",
              "0", *ARGS])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--num-tasks" in err[0] and "local SRC" in err[0]
