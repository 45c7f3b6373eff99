"""Hostile and broken drives at build time: far-away contour points, oversized ROIs, drives whose
problems ``lcprep info`` calls errors, a 1x1 "video", damaged frames, a full disk."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
from minidrive import write_mini_drive

from lcprep.build import build
from lcprep.config import BuildConfig, FlowConfig
from lcprep.errors import DriveError
from lcprep.pipeline import extract as extract_mod
from lcprep.pipeline.extract import Failed, extract, max_roi_side
from lcprep.pipeline.flow import flow_function
from lcprep.pipeline.windows import Window

CFG = BuildConfig(scales=(1, 3), ttes=(10,), horizon=10, nlc_stride=10, size=32)
ARGS = ["--roi", "x1,x3", "--tte", "10", "--horizon", "10", "--nlc-stride", "10", "--size", "32",
        "--workers", "1", "-q"]
DET = Path("processed_data/detection_camera1")


def cli(*argv: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "lcprep", *argv], capture_output=True, text=True, timeout=300)


def rows(out: Path, name: str = "roi-x3/tte-10") -> list[dict]:
    return [json.loads(line) for line in (out / name / "samples.jsonl").read_text().splitlines()]


def shards(out: Path) -> dict[str, bytes]:
    return {p.relative_to(out).as_posix(): p.read_bytes() for p in sorted(out.rglob("*.tar"))}


@pytest.fixture(scope="module")
def clean(tmp_path_factory) -> tuple[Path, Path]:
    """(drive root, its build) of one mini drive."""
    root = tmp_path_factory.mktemp("clean") / "src"
    write_mini_drive(root, 1, 1, seed=0)
    out = root.parent / "out"
    build([root], out, CFG, workers=1)
    return root, out


def _copy(root: Path, tmp_path: Path) -> tuple[Path, Path]:
    src = tmp_path / "src"
    shutil.copytree(root, src)
    return src, src / "RECORD1" / "DRIVE1"


# ------------------------------------------------------------------------------ item 3


def test_a_contour_point_far_outside_the_image_is_left_out_of_the_box(clean, tmp_path):
    root, ref = clean
    src, drive = _copy(root, tmp_path)
    det = drive / DET / "detections_tracked.txt"
    lines = det.read_text().splitlines()

    def add_point(i: int, x: int, y: int) -> None:
        parts = lines[i].split()
        parts[8] = str(int(parts[8]) + 1)  # nPoints
        lines[i] = " ".join([*parts, str(x), str(y)])

    add_point(5, 99999, 100)  # one point of vehicle 3 at frame 1, 99,679 px right of the image
    add_point(7, 12000, -50000)
    det.write_text("\n".join(lines) + "\n")
    out = tmp_path / "out"
    r = cli("build", str(src), "--out", str(out), *ARGS)
    assert r.returncode == 0, r.stderr
    assert "Traceback" not in r.stderr
    warning = [line for line in r.stderr.splitlines() if "contour-outside-image" in line]
    assert len(warning) == 1 and warning[0].startswith("lcprep: warning: r1d1: ") and "left out" in warning[0]
    assert shards(out) == shards(ref)  # the points changed no box, so no pixel
    for row in rows(out):
        assert row["status"] == "written" or row["reason"] != "roi-too-large"


def test_an_roi_over_the_bound_is_skipped_before_any_pixel_is_cut(monkeypatch):
    frames = [(f, np.zeros((200, 320, 3), np.uint8)) for f in range(4)]
    huge = np.array([[0, 0, 60000, 50]] * 4, np.float32)  # as a hostile box would make it
    small = np.array([[10, 10, 40, 40]] * 4, np.float32)
    windows = [Window(f"r1d1-v{i:06d}-en-f000003", "r1d1", i, 3, 0, 0, 0, 3, b, (), "train")
               for i, b in ((1, huge), (2, small))]
    cut = []
    real_crop = extract_mod.crop
    monkeypatch.setattr(extract_mod, "crop",
                        lambda frame, roi, size: cut.append(roi.side) or real_crop(frame, roi, size))
    got = list(extract(frames, windows, (3,), 16, flow_function(FlowConfig()), 20.0, max_side=max_roi_side(320, 200)))
    failed = [g for g in got if isinstance(g, Failed)]
    assert [(f.window.track_id, f.reason) for f in failed] == [(1, "roi-too-large")]
    assert "180003 px at frame 0" in failed[0].detail and "1280 px bound" in failed[0].detail
    assert max(cut) <= 1280 and len(got) == 2


def test_roi_too_large_is_recorded_in_samples_jsonl(clean, tmp_path, monkeypatch):
    root, ref = clean
    monkeypatch.setattr(extract_mod, "MAX_ROI_FACTOR", 0.25)  # 80 px for 320x200: x3 ROIs exceed it
    out = tmp_path / "out"
    build([root], out, CFG, workers=1)
    x3 = [r for r in rows(out) if r["status"] != "written"]
    assert x3 and {r["reason"] for r in x3} >= {"roi-too-large"}
    assert not [r for r in rows(out) if r["status"] == "written"]
    assert shards(out)  # x1's ROIs are under the bound: written as before
    x1 = {k: v for k, v in shards(out).items() if k.startswith("roi-x1/")}
    assert x1 == {k: v for k, v in shards(ref).items() if k.startswith("roi-x1/")}


# ------------------------------------------------------------------------------ item 9


def test_a_drive_with_info_errors_is_refused_in_one_line(clean, tmp_path):
    root, _ = clean
    src, drive = _copy(root, tmp_path)
    lc = drive / DET / "lane_changes.txt"
    lc.write_text(lc.read_text() + "-00001 000404 000003 000050 000060 000070 000001\n")  # no track 404
    out = tmp_path / "out"
    r = cli("build", str(src), "--out", str(out), *ARGS)
    assert r.returncode == 2 and r.stderr.count("\n") == 1, r.stderr
    assert "event-unknown-track" in r.stderr and "id 404 (line 3)" in r.stderr and str(drive) in r.stderr
    assert not out.exists()
    with pytest.raises(DriveError):
        build([src], out, CFG, workers=1)
    # --keep-going builds the others and names this one.
    write_mini_drive(src, 1, 2, seed=1)
    r = cli("build", str(src), "--out", str(out), *ARGS, "--keep-going")
    assert r.returncode == 3 and "failed drive r1d1" in r.stderr and "event-unknown-track" in r.stderr, r.stderr
    assert [f["drive"] for f in json.loads((out / "build.json").read_text())["failed_inputs"]] == ["r1d1"]


def test_unordered_event_frames_are_refused_and_events_outside_the_video_warned(clean, tmp_path):
    root, _ = clean
    src, drive = _copy(root, tmp_path)
    lc = drive / DET / "lane_changes.txt"
    good = lc.read_text()
    lc.write_text(good + "-00001 000002 000004 000095 000090 000100 000000\n")  # fe < f0
    r = cli("build", str(src), "--out", str(tmp_path / "out"), *ARGS)
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "event-frames-unordered" in r.stderr, r.stderr
    # An event past the video end (info: a warning): built, its windows skipped, the warning printed.
    lc.write_text(good + "-00001 000003 000003 000100 000110 000130 000000\n")
    r = cli("build", str(src), "--out", str(tmp_path / "out2"), *ARGS)
    assert r.returncode == 0, r.stderr
    warned = [line for line in r.stderr.splitlines() if "event-outside-video" in line]
    assert warned[0].startswith("lcprep: warning: r1d1")


def test_a_one_pixel_image_named_as_the_video_is_a_clear_error(clean, tmp_path):
    root, _ = clean
    src, drive = _copy(root, tmp_path)
    ok, png = cv2.imencode(".png", np.zeros((1, 1, 3), np.uint8))
    (drive / "video_camera1.mp4").write_bytes(png.tobytes())
    out = tmp_path / "out"
    r = cli("build", str(src), "--out", str(out), *ARGS)
    assert r.returncode == 2 and r.stderr.count("\n") == 1, r.stderr
    assert "video-too-small" in r.stderr and "1x1 with 1 frame(s)" in r.stderr
    assert not out.exists()


def test_damaged_frames_are_unreadable_not_past_the_video_end(clean, tmp_path):
    root, ref = clean
    src, drive = _copy(root, tmp_path)
    video = drive / "video_camera1.mp4"
    data = bytearray(video.read_bytes())
    a, n = len(data) // 2, len(data) * 2 // 5  # zeroes: about 45 frames in a row cannot be decoded
    data[a : a + n] = bytes(n)
    video.write_bytes(bytes(data))
    out = tmp_path / "out"
    build([src], out, CFG, workers=1)
    reasons = [r.get("reason") for r in rows(out) if r["status"] != "written"]
    ref_reasons = [r.get("reason") for r in rows(ref) if r["status"] != "written"]
    assert reasons.count("unreadable-frame") > 0
    assert reasons.count("past-video-end") == ref_reasons.count("past-video-end")


@pytest.fixture
def small_disk(tmp_path) -> Path:
    """A 1.5 MiB tmpfs (root only; else skipped): room for the inputs' cache, not for the build."""
    mnt = tmp_path / "small"
    mnt.mkdir()
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=1536k", "tmpfs", str(mnt)], capture_output=True, text=True)
    if r.returncode != 0:
        pytest.skip(f"cannot mount a small tmpfs here ({r.stderr.strip() or 'mount failed'})")
    try:
        yield mnt
    finally:
        subprocess.run(["umount", "-l", str(mnt)], check=False)


def test_a_full_disk_is_one_line_naming_the_file(clean, small_disk, tmp_path):
    root, _ = clean
    out = small_disk / "out"
    r = cli("build", str(root), "--out", str(out), *ARGS[:-3], "--rgb-codec", "png", "--workers", "1", "-q")
    assert r.returncode == 2, r.stderr
    assert r.stderr.count("\n") == 1 and "Traceback" not in r.stderr, r.stderr
    assert f"{out}/" in r.stderr and "No space left on device" in r.stderr and "bytes free" in r.stderr
    assert not list(out.rglob("manifest.json")) and not (out / "build.json").exists()
    assert not list(out.rglob("*.tmp"))  # the half-written temp file went too
