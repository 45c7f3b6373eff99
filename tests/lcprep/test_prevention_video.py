"""Frame decoding: mp4 and raw Bayer, sequential order, offsets, unreadable frames, bad videos."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

import lcprep.prevention.video as video
from lcprep.errors import ConfigError, VideoError
from lcprep.prevention import iter_frames, open_drive, probe_video, read_frame
from tests.lcprep.test_prevention_util import (
    H,
    W,
    frame_value,
    intrinsics_text,
    make_drive,
    write_raw,
)


def _values(frames) -> list[tuple[int, int | None]]:
    """(index, the painted frame number nearest to the frame's grey level) per yielded frame."""
    table = np.array([frame_value(i) for i in range(26)])
    out = []
    for index, img in frames:
        out.append((index, None if img is None else int(np.argmin(abs(table - img.mean())))))
    return out


@pytest.fixture
def web(tmp_path):
    return open_drive(make_drive(tmp_path, n_frames=20))


def test_mp4_decodes_every_frame_in_order(web):
    frames = list(iter_frames(web))
    assert [i for i, _ in frames] == list(range(20))
    assert all(f.shape == (H, W, 3) and f.dtype == np.uint8 for _, f in frames)
    assert _values(frames) == [(i, i) for i in range(20)]


def test_mp4_start_stop_seek_once(web, monkeypatch):
    seeks = []
    real = video.cv2.VideoCapture

    class Spy:
        def __init__(self, *a):
            self._cap = real(*a)

        def set(self, prop, value):
            seeks.append((prop, value))
            return self._cap.set(prop, value)

        def __getattr__(self, name):
            return getattr(self._cap, name)

    monkeypatch.setattr(video.cv2, "VideoCapture", Spy)
    assert _values(iter_frames(web, 5, 9)) == [(5, 5), (6, 6), (7, 7), (8, 8)]
    assert seeks == [(cv2.CAP_PROP_POS_FRAMES, 5)]
    seeks.clear()
    assert len(list(iter_frames(web, 0, 3))) == 3 and seeks == []
    assert list(iter_frames(web, 4, 4)) == []


def test_video_that_ends_early_just_stops(web):
    assert [i for i, _ in iter_frames(web, 17, 40)] == [17, 18, 19]


@pytest.mark.parametrize("offset", [2, -1])
def test_frame_offset_maps_label_to_video_frames(tmp_path, offset):
    drive = open_drive(make_drive(tmp_path, n_frames=20), frame_offset=offset)
    got = _values(iter_frames(drive))
    first = max(0, -offset)
    assert got[0] == (first, first + offset)
    assert got[-1] == (19 - offset, 19)
    assert all(v == i + offset for i, v in got)
    assert _values([(7, read_frame(drive, 7))]) == [(7, 7 + offset)]


def test_read_frame_out_of_range(web):
    assert _values([(3, read_frame(web, 3))]) == [(3, 3)]
    with pytest.raises(VideoError, match="label frame 25"):
        read_frame(web, 25)


def test_count_frames_decodes_the_mp4(tmp_path):
    d = make_drive(tmp_path, n_frames=13)
    drive = open_drive(d, count_frames=True)
    assert drive.n_frames == 13 and drive.n_frames_exact
    assert not open_drive(d).n_frames_exact


def test_raw_bayer_read_by_offset_and_debayered(tmp_path):
    d = make_drive(tmp_path, layout="toolkit", n_frames=6)
    rng = np.random.default_rng(1)
    mosaics = rng.integers(0, 256, size=(6, H, W), dtype=np.uint8)
    (d / "video_camera1.raw").write_bytes(mosaics.tobytes())
    drive = open_drive(d)
    assert drive.n_frames == 6 and (drive.width, drive.height) == (W, H)
    frames = list(iter_frames(drive, 2))
    assert [i for i, _ in frames] == [2, 3, 4, 5]
    for i, img in frames:
        np.testing.assert_array_equal(img, cv2.cvtColor(mosaics[i], cv2.COLOR_BayerBG2BGR))
    np.testing.assert_array_equal(read_frame(drive, 4), frames[2][1])


def test_raw_undistortion_uses_the_intrinsics(tmp_path):
    d = make_drive(
        tmp_path,
        layout="toolkit",
        n_frames=2,
        intrinsics=intrinsics_text(dist=(-0.4, 0.1, 0, 0, 0)),
    )
    rng = np.random.default_rng(2)
    mosaic = rng.integers(0, 256, size=(H, W), dtype=np.uint8)
    (d / "video_camera1.raw").write_bytes(mosaic.tobytes() * 2)
    drive = open_drive(d)
    plain = read_frame(drive, 1)
    fixed = read_frame(drive, 1, undistort=True)
    k, dist = drive.intrinsics.camera_matrix, drive.intrinsics.dist_coeffs
    m1, m2 = cv2.initUndistortRectifyMap(k, dist, None, k, (W, H), cv2.CV_32FC1)
    np.testing.assert_array_equal(fixed, cv2.remap(plain, *cv2.convertMaps(m1, m2, cv2.CV_16SC2), cv2.INTER_CUBIC))
    assert not np.array_equal(fixed, plain)
    web = open_drive(make_drive(tmp_path / "w", n_frames=2))
    with pytest.raises(ConfigError, match="intrinsic"):
        next(iter_frames(web, undistort=True))


def test_raw_without_intrinsics_defaults_to_1920x600(tmp_path):
    path = write_raw(tmp_path / "v.raw", 0)
    path.write_bytes(bytes(1920 * 600 * 2))
    info = probe_video(path, "raw")
    assert (info.n_frames, info.width, info.height, info.fps) == (2, 1920, 600, 10.0)


@pytest.mark.parametrize("damage", ["truncate", "garbage", "empty"])
def test_bad_mp4_is_a_video_error_naming_the_file(tmp_path, damage):
    d = make_drive(tmp_path)
    mp4 = d / "video_camera1.mp4"
    data = mp4.read_bytes()
    mp4.write_bytes(
        {"truncate": data[: len(data) // 2], "garbage": b"not a video" * 50, "empty": b""}[damage]
    )
    with pytest.raises(VideoError) as exc:
        open_drive(d)
    assert str(mp4) in str(exc.value)
    assert open_drive(d, probe_video=False).n_frames == 0  # the labels can still be read


@pytest.mark.parametrize("size", [0, W * H - 1])
def test_raw_without_one_whole_frame_is_a_video_error(tmp_path, size):
    d = make_drive(tmp_path, layout="toolkit")
    raw = d / "video_camera1.raw"
    raw.write_bytes(bytes(size))
    with pytest.raises(VideoError, match="no whole"):
        open_drive(d)


def test_raw_with_a_cut_off_last_frame_uses_the_whole_frames(tmp_path):
    # As the toolkit: n_frames = floor(size / frame size); the partial frame is counted, warned.
    d = make_drive(tmp_path, layout="toolkit")
    raw = d / "video_camera1.raw"
    data = raw.read_bytes()
    n = len(data) // (W * H)
    raw.write_bytes(data[: (n - 1) * W * H + 100])
    drive = open_drive(d)
    assert drive.n_frames == n - 1 and drive.partial_frame_bytes == 100
    (p,) = [p for p in drive.problems if p.code == "raw-partial-frame"]
    assert p.level == "warning" and "100 bytes" in p.message
    frames = [i for i, f in iter_frames(drive) if f is not None]
    assert frames == list(range(n - 1))


class _FakeCapture:
    """A capture whose reads fail on chosen frames; frame k is an array filled with k."""

    def __init__(self, n, bad):
        self.n, self.bad, self.pos = n, set(bad), 0

    def grab(self):
        ok = self.pos < self.n and self.pos not in self.bad
        self.pos += 1
        self._last = self.pos - 1
        return ok

    def retrieve(self):
        return True, np.full((2, 2, 3), self._last, np.uint8)


def test_unreadable_frames_are_reported_not_shifted():
    got = [
        (i, None if f is None else int(f[0, 0, 0]))
        for i, f in video._read_mp4(_FakeCapture(8, {2, 3, 6}), 0, 8)
    ]
    assert got == [(0, 0), (1, 1), (2, None), (3, None), (4, 4), (5, 5), (6, None), (7, 7)]
    # Failures at the end are the end of the video, not unreadable frames, unless the container
    # declares more frames: frames it declares and that fail are damaged (unreadable-frame).
    got = [i for i, _ in video._read_mp4(_FakeCapture(5, {3, 4}), 0, 10)]
    assert got == [0, 1, 2]
    got = [(i, f is None) for i, f in video._read_mp4(_FakeCapture(5, {3, 4}), 0, 5, declared=True)]
    assert got == [(0, False), (1, False), (2, False), (3, True), (4, True)]
    # More than MAX_CONSECUTIVE_FAILURES damaged frames in a row are still damaged frames, and
    # the good frames after them are read.
    bad = set(range(10, 10 + video.MAX_CONSECUTIVE_FAILURES + 5))
    got = [(i, f is None) for i, f in video._read_mp4(_FakeCapture(60, bad), 0, 60, declared=True)]
    assert [i for i, _ in got] == list(range(60))
    assert {i for i, none in got if none} == bad


@pytest.fixture(scope="module")
def damaged_drive(tmp_path_factory):
    """A synthetic drive whose mp4 has a damaged stretch (bytes flipped a third of the way in):
    libav conceals it and every frame still decodes."""
    from lcprep.cli import main

    root = tmp_path_factory.mktemp("damaged") / "drives"
    main(["synth", str(root), "--records", "1", "--drives", "1", "--frames", "60"])
    mp4 = root / "RECORD1" / "DRIVE1" / "video_camera1.mp4"
    data = bytearray(mp4.read_bytes())
    for i in range(len(data) // 3, len(data) // 3 + 2000, 37):
        data[i] ^= 0x55
    mp4.write_bytes(bytes(data))
    return root


def test_decoder_errors_are_counted_and_libavs_lines_kept_off_the_terminal(damaged_drive, capfd):
    from lcprep.cli import main

    drive = damaged_drive / "RECORD1" / "DRIVE1"
    capfd.readouterr()
    info = probe_video(drive / "video_camera1.mp4", "mp4", count=True)
    assert info.n_frames == 60 and info.decoder_errors > 0
    frames = list(iter_frames(open_drive(drive)))
    assert len(frames) == 60 and all(f is not None for _, f in frames)  # concealed: it "decodes"
    main(["info", str(drive), "--count-frames"])
    out, err = capfd.readouterr()
    assert f"mp4-decoder-errors ({info.decoder_errors})" in out
    assert " @ 0x" not in out + err and "Error at MB" not in out + err  # libav's own lines: not shown
    main(["build", str(damaged_drive), "--out", str(damaged_drive.parent / "out"), "--roi", "x3", "--tte", "0",
          "--horizon", "8", "--workers", "1", "-q"])  # returns: exit 0
    out, err = capfd.readouterr()
    line = [ln for ln in out.splitlines() if "mp4 decoder errors" in ln]
    assert len(line) == 1 and line[0].rstrip().endswith("r1d1 " + line[0].rsplit(" ", 1)[-1]), out
    assert int(line[0].rsplit(" ", 1)[-1]) > 0 and " @ 0x" not in err and "Error at MB" not in err


def test_another_threads_stderr_line_passes_while_libav_is_caught(capfd):
    import os

    from lcprep.prevention.avlog import AvLog

    log = AvLog("x")
    log.call(lambda: os.write(2, b"[h264 @ 0x55d0] Error at MB: 7\nsomeone else's line\n[h264 @ 0x55d0] partial"))
    log.close()
    err = capfd.readouterr().err
    assert log.errors == 2 and log.first == "[h264 @ 0x55d0] Error at MB: 7"
    assert err == "someone else's line\n"
