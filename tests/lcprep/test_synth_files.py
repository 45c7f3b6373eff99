"""lcprep synth on disk: layout, byte formats, determinism, raw video, the reader round trip."""

from __future__ import annotations

import hashlib
import re
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from lcprep.cli import main
from lcprep.errors import ConfigError
from lcprep.prevention import iter_frames, open_drive
from lcprep.synth import generate
from lcprep.synth.writers import bayer_bg

FRAMES = 160
LC_LINE = re.compile(r"^(?:-\d{5}|\d{6})(?: (?:-\d{5}|\d{6})){6}\n$")
DET_HEAD = re.compile(r"^\d+ \d+ \d+ \d+\.\d\d \d+\.\d\d \d+\.\d\d \d+\.\d\d \d\.\d{4} \d+$")
SCI = re.compile(r"^-?\d\.\d{7}e[+-]\d\d$")


@pytest.fixture(scope="module")
def synth(tmp_path_factory):
    root = tmp_path_factory.mktemp("synth") / "drives"
    return root, generate(root, records=1, drives=2, frames=FRAMES, seed=0)


def _det_dir(drive: Path) -> Path:
    return drive / "processed_data" / "detection_camera1"


def _digest(root: Path) -> dict[str, str]:
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file()}


def test_web_layout(synth):
    root, drives = synth
    rec = root / "RECORD1"
    for name in ("camera1_intrinsic_calibration.dat", "camera1_extrinsic_calibration.dat",
                 "velodyne_extrinsic_calibration.dat", "radar1_extrinsic_calibration.dat",
                 "radar2_extrinsic_calibration.dat", "radar3_extrinsic_calibration.dat"):
        assert (rec / name).is_file()
    for d in drives:
        assert d.path == rec / f"DRIVE{d.drive}"
        assert (d.path / "video_camera1.mp4").is_file()
        for name in ("detections_tracked.txt", "lane_changes.txt", "labels.txt"):
            assert (_det_dir(d.path) / name).is_file()
        assert (d.path / "processed_data" / "logs" / "log_camera1.txt").is_file()
        assert not (d.path / "video_camera1.raw").exists()
    assert not any(p.name.endswith(".partial") or ".partial." in p.name for p in root.rglob("*"))
    assert not (root / ".synth-partial").exists()


def test_lane_changes_byte_format(synth):
    _, drives = synth
    id_l = set()
    for d in drives:
        data = (_det_dir(d.path) / "lane_changes.txt").read_bytes()
        lines = data.decode("ascii").splitlines(keepends=True)
        assert len(lines) == len(d.events) > 0
        assert len(data) == 49 * len(lines)
        rows = []
        for line in lines:
            assert LC_LINE.match(line), line
            rows.append([int(x) for x in line.split()])
        assert [r[3] for r in rows] == sorted(r[3] for r in rows)  # sorted by f0
        for r, e in zip(rows, d.events, strict=True):
            assert r == [e.id_l, e.id_d, e.type, e.f0, e.fe, e.ff, e.blinker]
            assert r[2] in (3, 4) and r[3] < r[4] < r[5] and r[6] in (0, 1)
        id_l |= {r[0] for r in rows}
        if -1 in {r[0] for r in rows}:
            assert b"-00001 " in data
    assert -1 in id_l


def test_detections_byte_format(synth):
    _, drives = synth
    for d in drives:
        text = (_det_dir(d.path) / "detections_tracked.txt").read_text("ascii")
        assert text.endswith("\n")
        prev = (-1, -1)
        for line in text.splitlines():
            assert line == line.strip() and "  " not in line
            tok = line.split(" ")
            assert DET_HEAD.match(" ".join(tok[:9])), line[:80]
            n = int(tok[8])
            assert len(tok) == 9 + 2 * n
            pts = np.array([int(t) for t in tok[9:]]).reshape(n, 2)  # S4: int() on every token
            assert (pts[:, 0] >= 1).all() and (pts[:, 0] <= 1919).all()
            assert (pts[:, 1] >= 1).all() and (pts[:, 1] <= 599).all()
            box = [float(t) for t in tok[3:7]]
            assert box == [pts[:, 0].min(), pts[:, 1].min(), pts[:, 0].max(), pts[:, 1].max()]
            key = (int(tok[0]), int(tok[1]))
            assert key > prev  # grouped by frame ascending, then id
            prev = key
            assert int(tok[2]) in (3, 8) and 0 < float(tok[7]) < 1


def test_labels_log_and_calibration_formats(synth):
    root, drives = synth
    for d in drives:
        lines = (_det_dir(d.path) / "labels.txt").read_text("ascii").splitlines()
        assert len(lines) == len(d.labels)
        for line in lines:
            tok = line.split(" ")
            assert len(tok) == 8 and all(SCI.match(t) for t in tok), line
        log = (d.path / "processed_data" / "logs" / "log_camera1.txt").read_text().splitlines()
        assert len(log) == FRAMES
        rows = np.array([[int(t) for t in line.split(" ")] for line in log])
        assert (rows[:, 1] == np.arange(FRAMES)).all() and (np.diff(rows[:, 2]) > 0).all()
        assert (rows[:, 3] > rows[:, 2]).all()
    intr = (root / "RECORD1" / "camera1_intrinsic_calibration.dat").read_text().splitlines()
    assert intr[0] == "ImageSize 1920 600"
    assert intr[1].startswith("IntrinsicParams ") and len(intr[1].split()) == 6
    assert intr[2].startswith("DistortionCoefficients ") and len(intr[2].split()) == 6
    ext = (root / "RECORD1" / "camera1_extrinsic_calibration.dat").read_text().splitlines()
    assert ext[0].startswith("R ") and len(ext[0].split()) == 10
    assert ext[1].startswith("t ") and len(ext[1].split()) == 4
    velo = (root / "RECORD1" / "velodyne_extrinsic_calibration.dat").read_text()
    assert velo.count("\n") == 1 and len(velo.split()) == 16 and "-0.000000" not in velo


def test_round_trip_through_the_reader(synth):
    _, drives = synth
    for d in drives:
        drive = open_drive(d.path)
        assert drive.name == d.name and drive.files.layout == "web"
        assert (drive.n_frames, drive.fps, drive.width, drive.height) == (FRAMES, 10.0, 1920, 600)
        assert drive.events == d.events
        assert drive.skipped_events == 0
        assert list(drive.tracks) == list(d.tracks)
        for tid, want in d.tracks.items():
            got = drive.tracks[tid]
            assert got.category == want.category
            for field in ("frames", "box", "det_box", "conf"):
                np.testing.assert_array_equal(getattr(got, field), getattr(want, field))
            assert len(got.contours) == len(want.contours)
            for a, b in zip(got.contours, want.contours, strict=True):
                np.testing.assert_array_equal(a, b)
        assert drive.n_detections == sum(len(t) for t in d.tracks.values())
        assert not [p for p in drive.problems if p.level == "error"]
        assert drive.intrinsics is not None and drive.intrinsics.width == 1920


def test_same_seed_same_bytes_other_seed_other_labels(tmp_path):
    a = generate(tmp_path / "a", drives=1, frames=40, seed=5)
    generate(tmp_path / "b", drives=1, frames=40, seed=5)
    generate(tmp_path / "c", drives=1, frames=40, seed=6)
    da, db = _digest(tmp_path / "a"), _digest(tmp_path / "b")
    assert da == db  # every file, the mp4 included
    dc = _digest(tmp_path / "c")
    det = "RECORD1/DRIVE1/processed_data/detection_camera1/detections_tracked.txt"
    assert da[det] != dc[det]
    assert a[0].n_frames == 40


def test_raw_toolkit_layout_and_bayer(tmp_path):
    (d,) = generate(tmp_path, drives=1, frames=6, seed=1, raw=True)
    raw = d.path / "video_camera1.raw"
    assert raw.stat().st_size == 6 * 1920 * 600
    for name in ("detections_tracked.txt", "lane_changes.txt", "labels.txt"):
        assert (d.path / "detection_camera1" / name).read_bytes() == (
            _det_dir(d.path) / name).read_bytes()
    assert (d.path / "logs" / "log_camera1.txt").is_file()
    # The toolkit decodes with cv::cvtColor(raw, BayerBG2BGR): colours must come back.
    mosaic = np.fromfile(raw, dtype=np.uint8, count=1920 * 600, offset=3 * 1920 * 600)
    bgr = cv2.cvtColor(mosaic.reshape(600, 1920), cv2.COLOR_BayerBG2BGR)
    cap = cv2.VideoCapture(str(d.path / "video_camera1.mp4"))
    for _ in range(4):
        ok, frame = cap.read()
        assert ok
    cap.release()
    assert np.abs(bgr.astype(int) - frame.astype(int)).mean() < 8.0
    # The reader opens the toolkit video too, and it shows the same picture as the mp4.
    drive = open_drive(d.path, video=str(raw))
    assert drive.n_frames == 6 and (drive.width, drive.height) == (1920, 600)
    [(index, decoded)] = list(iter_frames(drive, 3, 4))
    assert index == 3 and np.abs(decoded.astype(int) - frame.astype(int)).mean() < 8.0
    # Exact on a flat colour patch: red stays red, blue stays blue.
    patch = np.zeros((8, 8, 3), np.uint8)
    patch[..., 2] = 200
    patch[..., 0] = 30
    back = cv2.cvtColor(bayer_bg(patch), cv2.COLOR_BayerBG2BGR)[2:6, 2:6]
    assert (back[..., 2] == 200).all() and (back[..., 0] == 30).all()


def test_drive_without_any_detection_is_refused_before_writing(tmp_path):
    with pytest.raises(ConfigError, match="no detected vehicle"):
        generate(tmp_path / "out", drives=2, frames=1)
    assert not (tmp_path / "out" / "RECORD1").exists()


def test_existing_drive_needs_overwrite(tmp_path):
    generate(tmp_path, drives=1, frames=5)
    with pytest.raises(ConfigError, match="already exists"):
        generate(tmp_path, drives=1, frames=5)
    generate(tmp_path, drives=1, frames=7, overwrite=True)
    assert len((tmp_path / "RECORD1/DRIVE1/processed_data/logs/log_camera1.txt")
               .read_text().splitlines()) == 7


def test_synth_never_imports_torch():
    code = ("import sys, lcprep.synth, lcprep.cli.synth; from lcprep.synth import generate; "
            "sys.exit(1 if 'torch' in sys.modules else 0)")
    assert subprocess.run([sys.executable, "-c", code]).returncode == 0


def test_cli_writes_drives_and_errors_in_one_line(tmp_path, capsys):
    out = tmp_path / "drives"
    main(["synth", str(out), "--drives", "1", "--frames", "30", "--quiet"])  # returns: success
    assert (out / "RECORD1" / "DRIVE1" / "video_camera1.mp4").is_file()
    capsys.readouterr()
    with pytest.raises(SystemExit) as exc:
        main(["synth", str(out), "--drives", "1", "--frames", "30"])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "already exists" in err[0]
    try:
        main(["synth", "--help"])
    except SystemExit as stop:
        assert stop.code in (0, None)
    assert "Example:" in capsys.readouterr().out
