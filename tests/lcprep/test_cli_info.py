"""`lcprep info`: the summary a user reads, the JSON a script reads, one-line errors."""

from __future__ import annotations

import json
import subprocess
import sys

from click.testing import CliRunner

from lcprep.cli import cli
from tests.lcprep.test_prevention_util import lc_line, make_drive


def _run(*args: str):
    return CliRunner().invoke(cli, list(args))


def test_info_text(tmp_path):
    d = make_drive(tmp_path, 4, 3, camera_log=True)
    res = _run("info", str(d))
    assert res.exit_code == 0, res.output
    out = res.stdout
    assert out.startswith(f"r4d3  {d}  (web layout)")
    assert "20 frames (container count), 2.0 s at 10 fps, 64x32" in out
    assert "tracks      2 (car 1, truck 1)" in out
    assert "events      2: left-lc 1, right-lc 1" in out
    assert "blinker     1/2 events" in out
    assert "skipped     1 lane_changes rows" in out
    assert "camera log  20 entries" in out
    assert "problems    none" in out


def test_info_json_is_stable_and_complete(tmp_path):
    d = make_drive(
        tmp_path, lane_changes=lc_line(-1, 5, 3, 4, 8, 12, 1) + lc_line(-1, 77, 4, 1, 2, 3, 0)
    )
    first = _run("info", str(d), "--json")
    assert first.exit_code == 0, first.output
    assert first.stdout == _run("info", str(d), "--json").stdout
    (s,) = json.loads(first.stdout)["drives"]
    assert s["name"] == "r1d1" and s["layout"] == "web"
    assert s["video"] == {
        "path": str(d / "video_camera1.mp4"),
        "kind": "mp4",
        "frames": 20,
        "frames_exact": False,
        "fps": 10.0,
        "duration_s": 2.0,
        "width": 64,
        "height": 32,
        "partial_frame_bytes": 0,
    }
    assert s["ids"] == {"negative_rows": 0, "zero_rows": 0}
    assert s["undistort"]["mode"] == "auto" and s["undistort"]["apply"] is False
    assert (s["tracks"], s["detections"], s["track_detections"]) == (2, 34, 33)
    assert s["events"]["by_type"] == {
        "cut-in": 0,
        "cut-out": 0,
        "left-lc": 1,
        "right-lc": 1,
        "hazardous": 0,
        "pedestrian": 0,
        "unknown": 0,
    }
    assert s["events"]["odd_rows"] == 0
    assert s["events"]["blinker"] == 1 and s["events"]["skipped_rows"] == 0
    assert [(p["code"], p["count"]) for p in s["problems"]] == [("event-unknown-track", 1)]
    assert s["errors"] == 1 and s["warnings"] == 0


def test_info_on_a_root_prints_one_block_per_drive(tmp_path):
    make_drive(tmp_path, 1, 1)
    make_drive(tmp_path, 1, 2, layout="toolkit")
    res = _run("info", str(tmp_path), "--json", "--count-frames")
    assert [s["name"] for s in json.loads(res.stdout)["drives"]] == ["r1d1", "r1d2"]
    assert all(s["video"]["frames_exact"] for s in json.loads(res.stdout)["drives"])
    text = _run("info", str(tmp_path / "RECORD1")).stdout
    assert "r1d1  " in text and "r1d2  " in text and "(toolkit layout)" in text


def test_info_options(tmp_path):
    d = make_drive(tmp_path)
    s = json.loads(
        _run("info", str(d), "--json", "--all-categories", "--frame-offset", "-1").stdout
    )
    (s,) = s["drives"]
    assert (
        s["tracks_by_category"] == {"car": 1, "person": 1, "truck": 1} and s["frame_offset"] == -1
    )
    (d / "video_camera1.mp4").unlink()
    (s,) = json.loads(_run("info", str(d), "--json", "--no-video").stdout)["drives"]
    assert s["video"]["frames"] == 0 and s["video"]["path"] is None
    assert "not probed" in _run("info", str(d), "--no-video").stdout


def test_info_bad_input_is_one_line_and_exit_2(tmp_path):
    d = make_drive(tmp_path, lane_changes="-00001 000882 000003 000962\n")
    res = subprocess.run(
        [sys.executable, "-m", "lcprep", "info", str(d)], capture_output=True, text=True
    )
    assert res.returncode == 2
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and "lane_changes.txt:1" in lines[0] and "7 integers" in lines[0]
    res = subprocess.run(
        [sys.executable, "-m", "lcprep", "info", str(tmp_path / "nowhere")],
        capture_output=True,
        text=True,
    )
    assert res.returncode == 2 and len(res.stderr.strip().splitlines()) == 1


def test_info_help_has_an_example():
    res = _run("info", "--help")
    assert res.exit_code == 0 and "Example:" in res.output and "lcprep info" in res.output


def test_info_reports_odd_rows_ids_and_partial_frames(tmp_path):
    from tests.lcprep.test_prevention_drive import default_detections
    from tests.lcprep.test_prevention_util import H, W, det_line, square

    dets = default_detections(20) + det_line(3, 0, 3, square(20, 4)) + det_line(4, -5, 3, square(2, 4))
    lcs = lc_line(-1, 5, 3, 4, 8, 12, 1) + lc_line(-1, 5, 8, 13, 14, 15, 3)
    d = make_drive(tmp_path, detections=dets, lane_changes=lcs, layout="toolkit")
    raw = d / "video_camera1.raw"
    raw.write_bytes(raw.read_bytes()[: 19 * W * H + 7])
    (s,) = json.loads(_run("info", str(d), "--json").stdout)["drives"]
    assert s["ids"] == {"negative_rows": 1, "zero_rows": 1}
    assert s["events"]["by_type"]["unknown"] == 1 and s["events"]["odd_rows"] == 1
    assert s["video"]["frames"] == 19 and s["video"]["partial_frame_bytes"] == 7
    text = _run("info", str(d)).stdout
    assert "ids <= 0    1 rows with a negative id, 1 with id 0 (never a track)" in text
    assert "odd rows    1 events" in text
    assert "partial     7 bytes of a cut-off last frame ignored" in text
    assert "undistort   frames used as decoded (auto: distortion coefficients are all 0)" in text
