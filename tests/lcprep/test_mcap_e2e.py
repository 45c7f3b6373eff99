"""End to end on a real (tiny) drive on disk: mp4 decoded by the reader, a real build, the CLI."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from lcprep.mcap.readback import read_mcap

# write_mini_drive paints vehicle tid as BGR (40 * tid, 200, 255 - 60 * tid).
PAINT = {tid: (40 * tid, 200, 255 - 60 * tid) for tid in (1, 2, 3)}


def run_cli(args: list[str], capsys) -> tuple[int, str, str]:
    from lcprep.cli import main

    try:
        main([str(a) for a in args])
        code = 0
    except SystemExit as exc:
        code = int(exc.code or 0)
    out = capsys.readouterr()
    return code, out.out, out.err


@pytest.fixture(scope="module")
def drive_dir(mini_root: Path) -> Path:
    return mini_root / "RECORD1" / "DRIVE1"  # 120 frames of 320 x 200 (tests/support/minidrive.py)


def test_drive_export_from_video(drive_dir: Path, tmp_path: Path, capsys) -> None:
    out = tmp_path / "drive.mcap"
    code, stdout, err = run_cli(["export-mcap", drive_dir, "--out", out, "--start", 45,
                                 "--end", 74, "--roi", "x2", "--quiet"], capsys)
    assert code == 0, err
    assert "r1d1 frames 45..74, 30 images, 3 event marks" in stdout
    c = read_mcap(out)
    assert c.counts == {"/camera/image": 30, "/camera/annotations": 30, "/events": 3,
                        "/events/lane_change": 3}
    images = c.by_time("/camera/image")
    assert sorted(images) == [f * 100_000_000 for f in range(45, 75)]
    for ann in c.topic("/camera/annotations"):
        img = cv2.imdecode(np.frombuffer(images[ann.log_time].value.data, np.uint8), cv2.IMREAD_COLOR)
        assert img.shape == (200, 320, 3)
        for p in ann.value.points:
            m = {kv.key: kv.value for kv in p.metadata}
            if m["role"] != "box":
                continue
            xs, ys = [q.x for q in p.points], [q.y for q in p.points]
            x0, x1, y0, y1 = int(min(xs)), int(max(xs)), int(min(ys)), int(max(ys))
            inside = img[y0 + 3:y1 - 3, x0 + 3:x1 - 3].reshape(-1, 3).mean(0)
            assert np.abs(inside - PAINT[int(m["track_id"])]).max() < 40
    md = dict(c.metadata)["lcprep.drive"]
    assert json.loads(md["source_files"])["video"]["path"] == "RECORD1/DRIVE1/video_camera1.mp4"
    assert md["roi_scale"] == "2" and md["clock"].startswith("frame index at 10 Hz")
    # Same input, same bytes.
    again = tmp_path / "again.mcap"
    run_cli(["export-mcap", drive_dir, "--out", again, "--start", 45, "--end", 74, "--roi", "x2",
             "--quiet"], capsys)
    assert again.read_bytes() == out.read_bytes()


def test_drive_frame_preview(drive_dir: Path, tmp_path: Path, capsys) -> None:
    png = tmp_path / "frame.png"
    code, stdout, err = run_cli(["preview", drive_dir, "--frame", 60, "--out", png], capsys)
    assert code == 0, err
    img = cv2.imread(str(png))
    assert img.shape == (200, 320, 3)


@pytest.mark.parametrize("args,message", [
    (["export-mcap", "{drive}", "--out", "{out}", "--start", "150"], "empty frame range 150..119"),
    (["export-mcap", "{drive}", "--out", "{out}", "--start", "50", "--end", "40"],
     "empty frame range 50..40"),
    (["export-mcap", "{tmp}/no-drive", "--out", "{out}"], "not found"),
    (["export-mcap", "{drive}", "--out", "{out}", "--limit", "2"], "apply to datasets"),
    (["export-mcap", "{drive}", "--out", "{out}", "--roi", "x0"], "--roi"),
    (["preview", "{drive}", "--frame", "120", "--out", "{out}"], "empty frame range 120..120"),
    (["preview", "{drive}", "--out", "{out}"], "give --frame"),
])
def test_drive_errors_are_one_line(drive_dir: Path, tmp_path: Path, capsys, args, message) -> None:
    out = tmp_path / "x.out"
    code, _, err = run_cli([a.format(drive=drive_dir, out=out, tmp=tmp_path) for a in args], capsys)
    assert code == 2 and message in err and err.count("\n") == 1
    assert not out.exists()


def test_dataset_export_and_preview(built_dataset: Path, tmp_path: Path, capsys) -> None:
    """On the shared synthetic build (conftest: x3, TTE 20, horizon 16)."""
    root = built_dataset / "roi-x3" / "tte-20"
    rows = [json.loads(line) for line in (root / "samples.jsonl").read_text().splitlines()]
    written = [r for r in rows if r["status"] == "written"]
    llc = [r["key"] for r in written if r["label"] == 1]
    assert llc, "the synthetic build has left lane changes"
    out = tmp_path / "samples.mcap"
    code, stdout, err = run_cli(["export-mcap", built_dataset, "--out", out, "--limit", 4,
                                 "--quiet"], capsys)
    assert code == 0, err
    c = read_mcap(out)
    assert c.counts["/sample/rgb"] == 16 * 4 and c.counts["/sample/flow"] == 15 * 4
    keys = sorted({m.value["key"] for m in c.topic("/sample/label")})
    assert len(keys) == 4 and set(keys) <= {r["key"] for r in written}
    code, _, err = run_cli(["export-mcap", root, "--out", out, "--keys", ",".join(llc[:2]),
                            "--quiet"], capsys)
    assert code == 0, err
    c = read_mcap(out)
    last = {m.value["key"]: m.value for m in c.topic("/sample/label")}  # last step per sample
    assert sorted(last) == sorted(llc[:2])
    for key in llc[:2]:
        assert last[key]["class_name"] == "LLC" and last[key]["frames_to_event"] == 20
        assert last[key]["frames_to_event_here"] == 20
    # The vehicle box, mapped into the crop, is centred: an x3 ROI puts it in the middle third.
    for ann in c.topic("/sample/annotations"):
        (box,) = ann.value.points
        xs, ys = [p.x for p in box.points], [p.y for p in box.points]
        assert abs((min(xs) + max(xs)) / 2 - 56) < 2 and abs((min(ys) + max(ys)) / 2 - 56) < 2
        assert max(max(xs) - min(xs), max(ys) - min(ys)) == pytest.approx(112 / 3, abs=1.5)
    png = tmp_path / "sheet.png"
    code, stdout, err = run_cli(["preview", root, llc[0], "--out", png], capsys)
    assert code == 0, err
    sheet = cv2.imread(str(png))
    assert sheet.shape[1] == 10 * 112 + 9 * 4  # rows of 10 tiles of 112 px, 4 px apart


def test_synthetic_drive_uses_its_camera_log(synth_root: Path, tmp_path: Path, capsys) -> None:
    drive = synth_root / "RECORD1" / "DRIVE1"
    log = drive / "processed_data" / "logs" / "log_camera1.txt"
    t0 = {int(f): int(t) for f, t in (line.split()[1:3] for line in log.read_text().splitlines())}
    out = tmp_path / "drive.mcap"
    code, _, err = run_cli(["export-mcap", drive, "--out", out, "--start", 10, "--end", 19,
                            "--quiet"], capsys)
    assert code == 0, err
    c = read_mcap(out)
    # The log's t_0 is in microseconds (100 ms apart): log times are those instants in ns.
    assert [m.log_time for m in c.topic("/camera/image")] == [t0[f] * 1000 for f in range(10, 20)]
    assert "camera log t_0 in us" in dict(c.metadata)["lcprep.drive"]["clock"]
    code, _, err = run_cli(["export-mcap", drive, "--out", out, "--start", 10, "--end", 19,
                            "--clock", "frames", "--quiet"], capsys)
    assert [m.log_time for m in read_mcap(out).topic("/camera/image")] == [
        f * 100_000_000 for f in range(10, 20)]


def test_export_and_preview_never_import_torch(drive_dir: Path, tmp_path: Path) -> None:
    import subprocess
    import sys

    code = f"""
import sys
sys.modules["torch"] = None  # any import of torch now raises ImportError
from lcprep.cli import main
main(["export-mcap", {str(drive_dir)!r}, "--out", {str(tmp_path / "d.mcap")!r}, "--end", "5", "--quiet"])
main(["preview", {str(drive_dir)!r}, "--frame", "3", "--out", {str(tmp_path / "f.png")!r}])
import lcprep.mcap.samples, lcprep.mcap.readback, lcprep.datasets.preview
assert "torch" not in [m for m in sys.modules if sys.modules[m] is not None]
"""
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    assert (tmp_path / "d.mcap").is_file() and (tmp_path / "f.png").is_file()
