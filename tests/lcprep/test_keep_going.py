"""lcprep build --keep-going: a drive that fails for good is dropped, named, and recorded; the other
drives' datasets are exactly those of a build without it. Without the flag the build stays strict."""

from __future__ import annotations

import json
import os
import shutil
import signal
from pathlib import Path

import pytest

from lcprep.build import build
from lcprep.cli import main
from lcprep.config import BuildConfig
from lcprep.engine.local import ProcessEngine
from lcprep.errors import VideoError
from lcprep.format.schemas_io import MANIFEST_SCHEMA, schema_errors
from lcprep.pipeline.units import run_unit

CFG = BuildConfig(scales=(3,), ttes=(10,), horizon=10, nlc_stride=10, size=32)
ARGS = ["--roi", "x3", "--tte", "10", "--horizon", "10", "--nlc-stride", "10", "--size", "32", "--workers", "1", "-q"]
DATASET = "roi-x3/tte-10"


def _payload(out: Path) -> dict[str, bytes]:
    """Shards and samples.jsonl: the bytes a trainer reads (manifests also list the inputs)."""
    ds = out / DATASET
    return {p.name: p.read_bytes() for p in sorted(ds.iterdir()) if p.suffix == ".tar" or p.name == "samples.jsonl"}


@pytest.fixture(scope="module")
def roots(mini_root, tmp_path_factory) -> dict[str, Path]:
    base = tmp_path_factory.mktemp("keepgoing")
    broken = base / "broken"
    shutil.copytree(mini_root, broken)
    (broken / "RECORD1" / "DRIVE2" / "video_camera1.mp4").write_bytes(b"\x00\x00\x00\x18ftypmp42" + b"garbage" * 500)
    only_good = base / "good"
    shutil.copytree(mini_root / "RECORD1" / "DRIVE1", only_good / "RECORD1" / "DRIVE1")
    ref = base / "ref"
    build([only_good], ref, CFG, workers=1)
    return {"broken": broken, "ref": ref}


def _run(argv: list[str], capsys) -> tuple[int, str, str]:
    with pytest.raises(SystemExit) as exc:
        main(argv)
        raise SystemExit(0)
    captured = capsys.readouterr()
    return int(exc.value.code or 0), captured.out, captured.err


def test_without_keep_going_a_corrupt_video_stops_the_build(roots, tmp_path, capsys):
    code, _, err = _run(["build", str(roots["broken"]), "--out", str(tmp_path / "out"), *ARGS], capsys)
    assert code == 2
    assert "video_camera1.mp4" in err and "DRIVE2" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "out" / "build.json").exists()
    assert not list(tmp_path.rglob("manifest.json"))


def test_keep_going_writes_the_other_drives_and_records_the_failure(roots, tmp_path, capsys):
    out = tmp_path / "out"
    code, stdout, err = _run(["build", str(roots["broken"]), "--out", str(out), "--keep-going", *ARGS], capsys)
    assert code == 3
    assert "failed drive r1d2:" in err and "video_camera1.mp4" in err
    assert "built 1 dataset(s)" in stdout
    record = json.loads((out / "build.json").read_text())
    assert [f["drive"] for f in record["failed_inputs"]] == ["r1d2"]
    assert [i["drive"] for i in record["inputs"]] == ["r1d1", "r1d2"]  # what was tried, for a rerun to compare
    manifest = json.loads((out / DATASET / "manifest.json").read_text())
    assert schema_errors(manifest, MANIFEST_SCHEMA) == []
    assert manifest["failed_inputs"] == record["failed_inputs"]
    assert "video" in manifest["failed_inputs"][0]["error"]
    # The dataset is exactly the one a build of the good drive alone makes.
    assert any(name.endswith(".tar") for name in _payload(out))
    assert _payload(out) == _payload(roots["ref"])
    rows = [json.loads(line) for line in (out / DATASET / "samples.jsonl").read_text().splitlines()]
    assert rows and all(r["key"].startswith("r1d1-") for r in rows)

    code, _, err = _run(["verify", str(out), "--no-progress"], capsys)
    assert code == 0
    assert "warning:" in err and "r1d2" in err

    # A rerun of the same finished build says so, and still reports the dropped drive.
    code, stdout, err = _run(["build", str(roots["broken"]), "--out", str(out), "--keep-going", "--resume", *ARGS],
                             capsys)
    assert code == 3 and "already holds this build" in stdout and "r1d2" in err


def _fails_on_drive2(spec):
    if spec.drive.name == "r1d2":
        raise VideoError(f"{spec.drive.files.video}: frame 57 cannot be decoded")
    return run_unit(spec)


def test_a_unit_that_fails_drops_its_whole_drive(mini_root, roots, tmp_path):
    out = tmp_path / "out"
    report = build([mini_root], out, CFG, workers=1, keep_going=True, run=_fails_on_drive2, chunk_frames=40)
    assert [f["drive"] for f in report.failed_inputs] == ["r1d2"]
    assert report.failed_inputs[0]["error"].startswith("unit r1d2-")
    assert "frame 57" in report.failed_inputs[0]["error"]
    assert _payload(out) == _payload(roots["ref"])  # no window of r1d2, not even from its good chunks
    with pytest.raises(VideoError, match="frame 57"):
        build([mini_root], tmp_path / "strict", CFG, workers=1, run=_fails_on_drive2)
    assert not (tmp_path / "strict" / "build.json").exists()


def _dies_on_drive2(spec):
    if spec.drive.name == "r1d2":
        os.kill(os.getpid(), signal.SIGKILL)  # as the kernel's OOM killer would
    return run_unit(spec)


def _dies_once(marker: str) -> str:
    path = Path(marker)
    if not path.exists():
        path.write_text("died")
        os.kill(os.getpid(), signal.SIGKILL)
    return "survived"


def test_the_local_engine_retries_a_unit_whose_worker_died(tmp_path):
    items = [str(tmp_path / "a"), str(tmp_path / "b"), str(tmp_path / "c")]
    assert list(ProcessEngine(2).map(_dies_once, items)) == ["survived"] * 3


def test_keep_going_drops_a_drive_whose_worker_keeps_dying(mini_root, roots, tmp_path):
    out = tmp_path / "out"
    report = build([mini_root], out, CFG, engine=ProcessEngine(2, max_retries=1), keep_going=True,
                   run=_dies_on_drive2)
    assert [f["drive"] for f in report.failed_inputs] == ["r1d2"]
    assert "worker process died" in report.failed_inputs[0]["error"]
    assert _payload(out) == _payload(roots["ref"])
