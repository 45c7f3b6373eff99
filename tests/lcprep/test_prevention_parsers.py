"""The PREVENTION text parsers: what they accept, what they return, how they reject bad lines."""

from __future__ import annotations

import numpy as np
import pytest

from lcprep.errors import ConfigError, FormatError, MissingInputError
from lcprep.prevention import (
    LaneChange,
    build_tracks,
    format_lane_changes,
    read_camera_log,
    read_detections,
    read_extrinsics,
    read_intrinsics,
    read_labels,
    read_lane_changes,
    read_transform,
)
from tests.lcprep.test_prevention_util import det_line, lc_line, square

# First three lines of the real RECORD4/DRIVE3 lane_changes.txt (reference, section 2.1).
REAL_LC = (
    "-00001 000882 000003 000962 000991 001007 000001\n"
    "-00001 000934 000004 001006 001039 001059 000001\n"
    "-00001 001277 000004 001255 001272 001301 000001\n"
)


def _write(tmp_path, name, text):
    p = tmp_path / name
    p.write_bytes(text.encode() if isinstance(text, str) else text)
    return p


def _format_error(fn, *args, **kw) -> FormatError:
    with pytest.raises(FormatError) as exc:
        fn(*args, **kw)
    return exc.value


# ---------------------------------------------------------------- lane_changes.txt


def test_lane_changes_exact_dataset_form(tmp_path):
    events, skipped = read_lane_changes(_write(tmp_path, "lc.txt", REAL_LC))
    assert skipped == 0
    assert events[0] == LaneChange(-1, 882, 3, 962, 991, 1007, 1, line=1)
    assert [e.label for e in events] == [1, 2, 2]  # LLC, RLC, RLC
    assert events[2].line == 3
    assert format_lane_changes(events) == REAL_LC  # byte-exact round trip


def test_lane_changes_plain_integers_blank_lines_and_skipped_rows(tmp_path):
    text = "-1 5 3 4 8 12 1\n\n  7   7 4 -1 9 14 0 \n2 9 1 20 25 30 0"  # no final newline
    events, skipped = read_lane_changes(_write(tmp_path, "lc.txt", text))
    assert skipped == 1
    assert [(e.id_d, e.type, e.line) for e in events] == [(5, 3, 1), (9, 1, 4)]
    assert events[1].type_name == "cut-in" and events[1].label is None


def test_lane_changes_odd_type_and_blinker_are_kept_never_positive(tmp_path):
    # The toolkit reads any int ("unknown"); lcprep keeps the row, marks it odd, no positive.
    text = REAL_LC + "-1 5 7 4 8 12 1\n-1 6 3 4 8 12 2\n-1 8 0 4 8 12 -1\n"
    events, _ = read_lane_changes(_write(tmp_path, "lc.txt", text))
    odd = events[3:]
    assert [(e.type, e.blinker, e.line) for e in odd] == [(7, 1, 4), (3, 2, 5), (0, -1, 6)]
    assert [e.label for e in odd] == [None, None, None]  # type 3 with blinker 2: not LLC
    assert odd[0].odd == "event type 7 outside 1..6" and odd[0].type_name == "unknown"
    assert odd[1].odd == "blinker 2 outside {0, 1}"
    assert odd[2].odd == "event type 0 outside 1..6; blinker -1 outside {0, 1}"
    assert [e.odd for e in events[:3]] == ["", "", ""]


def test_lane_changes_empty_file_means_no_events(tmp_path):
    assert read_lane_changes(_write(tmp_path, "lc.txt", "")) == ([], 0)


@pytest.mark.parametrize(
    "bad, expected",
    [
        ("-00001 000882 000003 000962 000991 001007", "7 integers"),  # truncated line
        ("-1 5 3 4 8 12 1 0", "7 integers"),  # too many fields
        ("-1 5 3 4 8.5 12 1", "integer fe"),  # non-integer
        ("-1 5 3 4 8 x 1", "integer ff"),  # non-numeric
        ("-1 5 3 4 8 2147483648 1", "32 bits"),  # the toolkit's %d would wrap it
    ],
)
def test_lane_changes_bad_lines_name_file_line_and_text(tmp_path, bad, expected):
    path = _write(tmp_path, "lane_changes.txt", REAL_LC + bad + "\n")
    err = _format_error(read_lane_changes, path)
    assert err.path == str(path) and err.line == 4 and err.text == bad
    assert expected in err.expected
    assert f"{path}:4" in str(err)


def test_missing_files_raise_missing_input(tmp_path):
    for fn in (read_lane_changes, read_detections, read_labels, read_intrinsics, read_camera_log):
        with pytest.raises(MissingInputError, match="not found"):
            fn(tmp_path / "nope.txt")


# ---------------------------------------------------------------- detections_tracked.txt


def test_detections_columns_and_contours(tmp_path):
    text = det_line(0, 5, 3, square(2, 4), box=(1, 2, 9, 11), conf=0.75) + det_line(
        1, -7, 8, [(10, 11), (12, 13), (14, 9)]
    )
    det = read_detections(_write(tmp_path, "d.txt", text))
    assert len(det) == 2
    assert det.frame.tolist() == [0, 1] and det.line.tolist() == [1, 2]
    assert det.raw_id.tolist() == [5, -7] and det.track_id.tolist() == [5, 7]
    assert det.category.tolist() == [3, 8]
    np.testing.assert_allclose(det.box[0], [1, 2, 9, 11])
    assert det.conf[0] == pytest.approx(0.75)
    assert det.offsets.tolist() == [0, 4, 7]
    assert det.points[4:7].tolist() == [[10, 11], [12, 13], [14, 9]]
    assert det.points.dtype == np.int32 and det.frame.dtype == np.int32


def test_detections_negative_id_policies(tmp_path):
    text = (
        det_line(0, 5, 3, square(1, 1))
        + det_line(0, -6, 3, [(1, 2)])
        + det_line(1, 6, 3, square(3, 3))
    )
    path = _write(tmp_path, "d.txt", text)
    assert read_detections(path).track_id.tolist() == [5, 6, 6]
    assert read_detections(path, negative_ids="keep").track_id.tolist() == [5, -6, 6]
    dropped = read_detections(path, negative_ids="drop")
    assert dropped.track_id.tolist() == [5, 6] and dropped.line.tolist() == [1, 3]
    assert dropped.offsets.tolist() == [0, 4, 8]
    assert dropped.points[4:].tolist() == [[3, 3], [9, 3], [9, 9], [3, 9]]
    with pytest.raises(ConfigError):
        read_detections(path, negative_ids="flip")


def test_detections_tolerates_crlf_tabs_and_blank_lines(tmp_path):
    text = "0 5 3 1 1 7 7 0.9 2 1 1 7 7\r\n\r\n1\t5  3 1 1 7 7 0.9 1 2 2 \n"
    det = read_detections(_write(tmp_path, "d.txt", text))
    assert det.line.tolist() == [1, 3]
    assert det.points.tolist() == [[1, 1], [7, 7], [2, 2]]


@pytest.mark.parametrize(
    "bad, expected",
    [
        ("3 5 3 1.00 2.00", "truncated"),  # truncated line
        ("3 5 3 1.00 2.00 3.00 4.00 0.9 2 1 1 2", "nPoints=2"),  # odd: 3 ints for 2 points
        ("3 5 3 1.00 2.00 3.00 4.00 0.9 3 1 1 2 2", "nPoints=3"),  # too few pairs
        ("3 5 3 1.00 2.00 3.00 4.00 0.9 1 1 1 2 2", "nPoints=1"),  # too many pairs
        ("3 five 3 1.00 2.00 3.00 4.00 0.9 1 1 1", "integer id"),
        ("3 5 3 1.00 abc 3.00 4.00 0.9 1 1 1", "number for y0"),
        ("3 5 3 1.00 2.00 3.00 4.00 nan 1 1 1", "number for conf"),
        ("3 5 3 1.00 2.00 3.00 4.00 0.9 1 1.5 1", "integer contour"),
        ("3 5 3 1.00 2.00 3.00 4.00 0.9 -1", "nPoints >= 0"),
        ("4294967296 5 3 1.00 2.00 3.00 4.00 0.9 1 1 1", "fits in 32 bits"),
        ("3 5 40000 1.00 2.00 3.00 4.00 0.9 1 1 1", "category (16 bits)"),
    ],
)
def test_detections_bad_lines_name_file_line_and_text(tmp_path, bad, expected):
    good = det_line(0, 5, 3, square(1, 1)) + det_line(1, 5, 3, square(2, 2))
    path = _write(tmp_path, "detections_tracked.txt", good + "\n" + bad + "\n" + good)
    err = _format_error(read_detections, path)
    assert (err.path, err.line, err.text) == (str(path), 4, bad)
    assert expected in err.expected


def test_detections_truncated_last_line_without_newline(tmp_path):
    good = det_line(0, 5, 3, square(1, 1))
    path = _write(tmp_path, "d.txt", good + good[:-4])  # cut mid-contour
    err = _format_error(read_detections, path)
    assert err.line == 2 and "nPoints=4" in err.expected


def test_detections_bad_last_token_of_the_file(tmp_path):
    text = det_line(0, 5, 3, square(1, 1)) + "1 5 3 1.00 1.00 7.00 7.00 0.9 1 3 4x"
    err = _format_error(read_detections, _write(tmp_path, "d.txt", text))
    assert err.line == 2 and "integer contour" in err.expected and "'4x'" in err.expected


def test_detections_empty_file_is_an_error(tmp_path):
    err = _format_error(read_detections, _write(tmp_path, "d.txt", "\n\n"))
    assert err.line == 1 and "empty" in err.expected


def test_detections_non_ascii_names_its_line(tmp_path):
    text = det_line(0, 5, 3, square(1, 1)).encode() + b"0 5 3 1 1 2 2 0.9 1 1 \xc3\xa9\n"
    err = _format_error(read_detections, _write(tmp_path, "d.txt", text))
    assert err.line == 2 and "ASCII" in err.expected


def test_fast_parse_agrees_with_a_plain_reference_parser(tmp_path):
    rng = np.random.default_rng(3)
    lines = []
    for i in range(400):
        n = int(rng.integers(0, 12))
        pts = rng.integers(-5, 2000, size=(n, 2)).tolist()
        box = rng.uniform(0, 1900, 4).round(2)
        lines.append(
            det_line(i // 4, int(rng.integers(-50, 50)), int(rng.integers(1, 9)), pts, box=box)
        )
    path = _write(tmp_path, "d.txt", "".join(lines))
    det = read_detections(path, negative_ids="keep")
    for i, line in enumerate(lines):
        tok = line.split()
        n = int(tok[8])
        assert [det.frame[i], det.raw_id[i], det.category[i]] == [int(t) for t in tok[:3]]
        np.testing.assert_allclose(det.box[i], [float(t) for t in tok[3:7]], rtol=1e-6)
        got = det.points[det.offsets[i] : det.offsets[i + 1]].ravel().tolist()
        assert got == [int(t) for t in tok[9:]] and len(got) == 2 * n


# ---------------------------------------------------------------- tracks


def test_build_tracks_groups_sorts_filters_and_uses_contour_box(tmp_path):
    text = (
        det_line(2, 5, 3, [(10, 20), (14, 22), (12, 30)], box=(0, 0, 99, 99))
        + det_line(0, 5, 3, square(1, 1))
        + det_line(1, 9, 1, square(5, 5))  # a person: filtered out
        + det_line(1, 5, 8, square(2, 2))
        + det_line(1, 5, 3, square(50, 5))  # repeats (frame 1, id 5): first line wins
        + det_line(3, 5, 3, [], box=(1, 2, 3, 4))  # no contour: detector box stands in
    )
    det = read_detections(_write(tmp_path, "d.txt", text))
    tracks = build_tracks(det)
    assert list(tracks) == [5]
    t = tracks[5]
    assert t.frames.tolist() == [0, 1, 2, 3] and (t.first, t.last, len(t)) == (0, 3, 4)
    assert t.category == 3  # most frequent among kept rows
    np.testing.assert_array_equal(t.box[2], [10, 20, 14, 30])  # contour extremes, not det box
    np.testing.assert_array_equal(t.det_box[2], [0, 0, 99, 99])
    assert t.contours[1].tolist() == [list(p) for p in square(2, 2)]  # line 4 kept over line 5
    assert t.contours[3].shape == (0, 2)
    np.testing.assert_array_equal(t.box[3], t.det_box[3])
    everything = build_tracks(det, categories=None)
    assert sorted(everything) == [5, 9] and everything[9].category == 1


# ---------------------------------------------------------------- labels, calibration, camera log


def test_labels_scientific_notation(tmp_path):
    text = "1.2000000e+01 3.0000000e+00 1.5e+02 2.0e+01 4.0e+01 3.0e+01 1.7e+02 3.5e+01\n"
    (lab,) = read_labels(_write(tmp_path, "labels.txt", text))
    assert (lab.frame, lab.id, lab.x, lab.w, lab.yc) == (12, 3, 150.0, 40.0, 35.0)
    err = _format_error(read_labels, _write(tmp_path, "l2.txt", text + "1.5e+00 1 2 3 4 5 6 7\n"))
    assert err.line == 2 and "whole number for frame" in err.expected
    err = _format_error(read_labels, _write(tmp_path, "l3.txt", text + "1 2 3 4 5 6 7\n"))
    assert err.line == 2 and "8 numbers" in err.expected


def test_intrinsics(tmp_path):
    text = (
        "ImageSize 1920 600\nIntrinsicParams 1000.5 0.1 960 1001 300\n"
        "DistortionCoefficients -0.1 0.01 0.001 0.0002 0.0003\n"
    )
    k = read_intrinsics(_write(tmp_path, "i.dat", text))
    assert (k.width, k.height, k.fx, k.sk, k.cy) == (1920, 600, 1000.5, 0.1, 300.0)
    np.testing.assert_allclose(k.dist_coeffs, [-0.1, 0.01, 0.0002, 0.0003, 0.001])  # OpenCV order
    np.testing.assert_allclose(k.camera_matrix, [[1000.5, 0.1, 960], [0, 1001, 300], [0, 0, 1]])
    for bad, line, expected in [
        (text.replace("600", "6x0"), 1, "integer in ImageSize"),
        (text.replace(" 300\n", "\n"), 2, "IntrinsicParams"),
        (text + "ImageSize 1 1\n", 4, "ImageSize once"),
        (text.replace("Distortion", "Dist"), 3, "one of"),
    ]:
        err = _format_error(read_intrinsics, _write(tmp_path, "bad.dat", bad))
        assert err.line == line and expected in err.expected, (bad, err)
    err = _format_error(read_intrinsics, _write(tmp_path, "short.dat", text.split("\n")[0] + "\n"))
    assert "missing" in err.expected


def test_extrinsics_and_transforms(tmp_path):
    ex = read_extrinsics(_write(tmp_path, "e.dat", "R 0 -1 0 1 0 0 0 0 1\nt 1.5 -2 0.25\n"))
    np.testing.assert_allclose(ex.rotation, [[0, -1, 0], [1, 0, 0], [0, 0, 1]])
    np.testing.assert_allclose(ex.translation, [1.5, -2, 0.25])
    one_line = (
        " ".join(str(v) for v in [1, 0, 0, 0.5, 0, 1, 0, 0.6, 0, 0, 1, 0.7, 0, 0, 0, 1]) + "\n"
    )
    m = read_transform(_write(tmp_path, "v.dat", one_line))
    assert m.shape == (4, 4) and m[0, 3] == 0.5 and m[2, 3] == 0.7
    assert read_extrinsics(_write(tmp_path, "v2.dat", one_line)).translation.tolist() == [
        0.5,
        0.6,
        0.7,
    ]
    err = _format_error(read_transform, _write(tmp_path, "v3.dat", "1 2 3\n"))
    assert "16 numbers" in err.expected
    err = _format_error(read_extrinsics, _write(tmp_path, "e2.dat", "R 1 0 0 0 1 0 0 0 1\nt 1 2\n"))
    assert err.line == 2


def test_camera_log(tmp_path):
    text = "0 0 1553594402123456 1553594402133456\n1 1 18446744073709551615 0\n"
    log = read_camera_log(_write(tmp_path, "log.txt", text))
    assert [(e.cloud, e.frame) for e in log] == [(0, 0), (1, 1)] and log[1].t0 == 2**64 - 1
    err = _format_error(read_camera_log, _write(tmp_path, "l2.txt", text + "2 2 -5 3\n"))
    assert err.line == 3 and "unsigned" in err.expected
    err = _format_error(read_camera_log, _write(tmp_path, "l3.txt", "1 2 3\n"))
    assert err.line == 1 and "4 integers" in err.expected


def test_lane_change_line_helper_matches_dataset_width():
    assert lc_line(-1, 882, 3, 962, 991, 1007, 1) == REAL_LC.splitlines(keepends=True)[0]


def test_detections_negative_frame_and_category_are_read_as_the_toolkit_does(tmp_path):
    # Decided on purpose: the toolkit accepts any int; such rows are read (and counted by the
    # drive's checks: a frame before the video, a category outside the vehicle filter).
    text = det_line(-3, 5, 3, square(1, 1)) + det_line(2, 6, -1, square(2, 2))
    det = read_detections(_write(tmp_path, "det.txt", text))
    assert det.frame.tolist() == [-3, 2] and det.category.tolist() == [3, -1]
    assert sorted(build_tracks(det)) == [5]  # category -1 is no vehicle


def test_id_zero_is_never_a_track_under_any_policy(tmp_path):
    text = det_line(0, 0, 3, square(1, 1)) + det_line(1, 5, 3, square(2, 2)) + det_line(2, -5, 3, square(3, 3))
    path = _write(tmp_path, "det.txt", text)
    for policy, want in (("abs", [5]), ("drop", [5]), ("keep", [-5, 5])):
        assert sorted(build_tracks(read_detections(path, negative_ids=policy))) == want, policy
