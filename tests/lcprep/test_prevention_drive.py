"""Finding drives on disk and opening them: layouts, overrides, consistency problems."""

from __future__ import annotations

import dataclasses

import pytest

from lcprep.errors import ConfigError, FormatError, MissingInputError
from lcprep.prevention import find_drives, open_drive
from tests.lcprep.test_prevention_util import (
    H,
    W,
    default_detections,
    det_line,
    intrinsics_text,
    lc_line,
    make_drive,
    square,
)


def _codes(drive) -> dict[str, tuple[str, int]]:
    return {p.code: (p.level, p.count) for p in drive.problems}


def test_web_layout_drive(tmp_path):
    d = make_drive(tmp_path, 4, 3, camera_log=True, labels="1 2 3 4 5 6 7 8\n")
    (files,) = find_drives(d)
    assert (files.name, files.record, files.drive, files.layout) == ("r4d3", 4, 3, "web")
    assert files.video == d / "video_camera1.mp4" and files.video_kind == "mp4"
    det_dir = d / "processed_data" / "detection_camera1"
    assert files.detections_tracked == det_dir / "detections_tracked.txt"
    assert files.lane_changes == det_dir / "lane_changes.txt"
    assert files.labels == det_dir / "labels.txt"
    assert files.camera_log == d / "processed_data" / "logs" / "log_camera1.txt"
    assert files.intrinsics is None


def test_toolkit_layout_finds_calibration_in_record(tmp_path):
    d = make_drive(tmp_path, 2, 1, layout="toolkit")
    (files,) = find_drives(d)
    assert files.layout == "toolkit" and files.video_kind == "raw"
    assert files.detections_tracked == d / "detection_camera1" / "detections_tracked.txt"
    assert files.intrinsics == tmp_path / "RECORD2" / "camera1_intrinsic_calibration.dat"
    assert files.extrinsics == tmp_path / "RECORD2" / "camera1_extrinsic_calibration.dat"


def test_calibration_in_drive_folder_wins_over_record(tmp_path):
    d = make_drive(tmp_path, 2, 1, layout="toolkit")
    (d / "processed_data").mkdir()
    (d / "processed_data" / "camera1_intrinsic_calibration.dat").write_text(intrinsics_text())
    assert (
        find_drives(d)[0].intrinsics == d / "processed_data" / "camera1_intrinsic_calibration.dat"
    )


def test_record_and_root_list_drives_sorted(tmp_path):
    make_drive(tmp_path, 10, 1)
    make_drive(tmp_path, 2, 2, layout="toolkit")
    make_drive(tmp_path, 2, 1)
    names = [f.name for f in find_drives(tmp_path)]
    assert names == ["r2d1", "r2d2", "r10d1"]  # numeric, not lexical, order
    assert [f.name for f in find_drives(tmp_path / "RECORD2")] == ["r2d1", "r2d2"]


def test_overrides_replace_paths(tmp_path):
    d = make_drive(tmp_path)
    other = tmp_path / "my_lc.txt"
    other.write_text(lc_line(-1, 5, 4, 2, 3, 4, 0))
    (files,) = find_drives(d, lane_changes=other, record=9, drive=8)
    assert files.lane_changes == other and files.name == "r9d8"
    drive = open_drive(files)
    assert [(e.type, e.fe) for e in drive.events] == [(4, 3)]
    with pytest.raises(MissingInputError, match="labels override"):
        find_drives(d, labels=tmp_path / "none.txt")
    with pytest.raises(ConfigError, match="unknown"):
        find_drives(d, lanes=other)


def test_overrides_need_a_single_drive(tmp_path):
    make_drive(tmp_path, 1, 1)
    make_drive(tmp_path, 1, 2)
    with pytest.raises(ConfigError, match="2 drives"):
        find_drives(tmp_path, video=tmp_path / "RECORD1" / "DRIVE1" / "video_camera1.mp4")
    with pytest.raises(ConfigError, match="open one"):
        open_drive(tmp_path)


def test_missing_required_files_are_named(tmp_path):
    d = make_drive(tmp_path)
    (d / "video_camera1.mp4").unlink()
    (d / "processed_data" / "detection_camera1" / "lane_changes.txt").unlink()
    with pytest.raises(MissingInputError) as exc:
        find_drives(d)
    assert "video" in str(exc.value) and "lane_changes" in str(exc.value)
    (tmp_path / "empty").mkdir()
    with pytest.raises(MissingInputError, match="no PREVENTION drive"):
        find_drives(tmp_path / "empty")
    # Pointing at processed_data/ means its drive.
    with pytest.raises(MissingInputError, match="video"):
        find_drives(d / "processed_data")
    with pytest.raises(MissingInputError, match="not found"):
        find_drives(tmp_path / "absent")


def test_open_drive_web(tmp_path):
    d = make_drive(tmp_path, 3, 2, camera_log=True, labels="1 2 3 4 5 6 7 8\n")
    drive = open_drive(d)
    assert drive.name == "r3d2"
    assert (drive.n_frames, drive.fps, drive.width, drive.height) == (20, 10.0, W, H)
    assert sorted(drive.tracks) == [5, 7]  # the person (id 9) is not a vehicle
    assert drive.tracks[7].category == 8 and drive.tracks[7].frames.tolist() == list(range(3, 16))
    assert [(e.id_d, e.type) for e in drive.events] == [(5, 3), (7, 4)]
    assert drive.skipped_events == 1
    assert drive.n_detections == 20 + 13 + 1
    assert len(drive.camera_log) == 20 and len(drive.labels) == 1
    assert drive.problems == []


def test_open_drive_toolkit_raw_and_categories(tmp_path):
    d = make_drive(tmp_path, 1, 1, layout="toolkit")
    drive = open_drive(d, categories=None)
    assert drive.n_frames == 20 and drive.n_frames_exact
    assert drive.intrinsics.width == W and drive.extrinsics.translation.tolist() == [0.1, 0.2, 0.3]
    assert sorted(drive.tracks) == [5, 7, 9]
    assert sorted(open_drive(d, categories=[8]).tracks) == [7]


def test_open_drive_accepts_drivefiles_with_overrides(tmp_path):
    d = make_drive(tmp_path)
    files = find_drives(d)[0]
    det = tmp_path / "det.txt"
    det.write_text(det_line(0, 5, 3, square(1, 1)))
    drive = open_drive(files, detections_tracked=det)
    assert drive.tracks[5].frames.tolist() == [0]


def test_consistency_problems_are_counted(tmp_path):
    dets = (
        default_detections(20)
        + det_line(25, 5, 3, square(2, 4))  # past the 20-frame video
        + det_line(3, 5, 3, square(2, 4))  # repeats (3, 5)
        + det_line(4, 11, 3, [(60, 30), (70, 40)])  # outside the 64x32 image
        + det_line(4, -7, 8, square(40, 10))  # folds onto 7 at a frame 7 already has
        + det_line(4, 12, 3, [], box=(1, 1, 3, 3))  # empty contour
    )
    lcs = (
        lc_line(-1, 5, 3, 4, 8, 12, 1)
        + lc_line(-1, 404, 3, 4, 8, 12, 1)  # unknown track
        + lc_line(-1, 7, 4, 1, 9, 14, 0)  # f0 before track 7 starts (frame 3)
        + lc_line(-1, 5, 4, 10, 18, 22, 0)  # ff past the video end
        + lc_line(-1, 5, 4, 10, 9, 12, 0)  # fe < f0
        + lc_line(-1, 9, 3, 2, 2, 2, 0)  # track 9 is a person
    )
    d = make_drive(tmp_path, detections=dets, lane_changes=lcs)
    drive = open_drive(d)
    assert _codes(drive) == {
        "event-frames-unordered": ("error", 1),
        "event-unknown-track": ("error", 1),
        "event-track-filtered": ("warning", 1),
        "event-outside-track": ("warning", 1),  # track 7 starts at frame 3
        "event-outside-video": ("warning", 1),
        "detection-outside-video": ("warning", 1),
        "contour-outside-image": ("warning", 1),
        "empty-contour": ("warning", 1),
        "duplicate-detection": ("warning", 2),
        "negative-ids": ("warning", 1),
        "id-collision": ("warning", 1),
    }
    msg = {p.code: p.message for p in drive.problems}
    assert "id 404 (line 2)" in msg["event-unknown-track"]
    assert "line 37" in msg["contour-outside-image"]  # 34 default lines + 3
    # With the video not probed, nothing is checked against its end.
    codes = _codes(open_drive(d, probe_video=False))
    assert "event-outside-video" not in codes and "detection-outside-video" not in codes
    # Dropping negative ids removes the collision and its duplicate.
    codes = _codes(open_drive(d, negative_ids="drop"))
    assert "id-collision" not in codes and codes["duplicate-detection"] == ("warning", 1)


def test_frame_offset_moves_the_video_window(tmp_path):
    d = make_drive(tmp_path, lane_changes=lc_line(-1, 5, 3, 0, 8, 12, 1))
    assert "event-outside-video" not in _codes(open_drive(d))
    late = open_drive(d, frame_offset=-1)  # label frame 0 would be video frame -1
    assert _codes(late)["event-outside-video"] == ("warning", 1)
    assert _codes(late)["detection-outside-video"] == ("warning", 1)


def test_parse_errors_surface_through_open_drive(tmp_path):
    d = make_drive(tmp_path, lane_changes=lc_line(-1, 5, 3, 0, 8, 12, 1) + "1 2 3\n")
    with pytest.raises(FormatError) as exc:
        open_drive(d)
    assert exc.value.line == 2 and exc.value.path.endswith("lane_changes.txt")


def test_drivefiles_is_plain_data(tmp_path):
    files = find_drives(make_drive(tmp_path))[0]
    assert dataclasses.asdict(files)["name"] == "r1d1"


def test_zero_padded_folder_names_and_missing_numbers(tmp_path):
    d = make_drive(tmp_path)
    padded = tmp_path / "recording_04" / "drive_03"
    padded.parent.mkdir()
    d.rename(padded)
    assert find_drives(padded)[0].name == "r4d3"
    odd = tmp_path / "somewhere" / "mydrive"
    odd.parent.mkdir()
    padded.rename(odd)
    with pytest.raises(ConfigError, match="record= and drive="):
        find_drives(odd)
    assert find_drives(odd, record=4, drive=3)[0].name == "r4d3"


def test_size_mismatch_and_no_tracks(tmp_path):
    d = make_drive(
        tmp_path,
        detections=det_line(0, 9, 1, square(1, 1)),  # only a person
        lane_changes="",
        intrinsics=intrinsics_text(w=1920, h=600),
    )
    codes = _codes(open_drive(d))
    assert codes == {"size-mismatch": ("warning", 1), "no-tracks": ("warning", 1)}


def test_labels_only_drive_without_video(tmp_path):
    d = make_drive(tmp_path)
    (d / "video_camera1.mp4").unlink()
    with pytest.raises(MissingInputError, match="video"):
        open_drive(d)
    drive = open_drive(d, probe_video=False)
    assert drive.files.video is None and drive.n_frames == 0 and sorted(drive.tracks) == [5, 7]
    assert find_drives(d, require_video=False)[0].video is None


def test_odd_rows_and_ids_le_0_are_counted_not_refused(tmp_path):
    dets = (
        default_detections(20)
        + det_line(4, 0, 3, square(20, 4))  # id 0: never a track
        + det_line(5, 0, 3, square(20, 4))
        + det_line(6, -12, 3, square(50, 4))  # negative: folded to 12 under abs
        + det_line(-2, 5, 3, square(2, 4))  # before the video: read, counted
    )
    lcs = (
        lc_line(-1, 5, 3, 4, 8, 12, 1)
        + lc_line(-1, 5, 9, 13, 14, 15, 1)  # type 9: unknown
        + lc_line(-1, 7, 4, 4, 8, 12, 2)  # blinker 2
    )
    d = make_drive(tmp_path, detections=dets, lane_changes=lcs)
    drive = open_drive(d)
    codes = _codes(drive)
    assert codes["event-unknown-type"] == ("warning", 1)
    assert codes["event-odd-blinker"] == ("warning", 1)
    assert codes["zero-ids"] == ("warning", 2)
    assert codes["negative-ids"] == ("warning", 1)
    assert codes["detection-outside-video"] == ("warning", 1)
    assert 0 not in drive.tracks and 12 in drive.tracks
    assert (drive.negative_id_rows, drive.zero_id_rows) == (1, 2)
    assert [e.label for e in drive.events] == [1, None, None]
    # Under "drop" the negative rows are gone but still counted and warned.
    dropped = open_drive(d, negative_ids="drop")
    assert 12 not in dropped.tracks and dropped.negative_id_rows == 1
    assert "dropped" in {p.code: p.message for p in dropped.problems}["negative-ids"]
    # An event naming id 0 names no track: an error, not a silent track 0.
    (tmp_path / "b").mkdir()
    d0 = make_drive(tmp_path / "b", detections=dets, lane_changes=lc_line(-1, 0, 3, 4, 4, 5, 1))
    assert _codes(open_drive(d0))["event-unknown-track"] == ("error", 1)
