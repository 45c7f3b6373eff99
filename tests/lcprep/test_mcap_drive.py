"""Drive export to MCAP on a hand-made drive and hand-painted frames: read back with CRCs on."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from lcprep.errors import ConfigError, LcprepError
from lcprep.mcap.drive import export_drive
from lcprep.mcap.readback import read_mcap
from lcprep.mcap.schemas import EVENT_SCHEMA
from lcprep.mcap.timeline import choose_clock
from lcprep.pipeline.roi import square_roi
from lcprep.prevention.model import CameraLogEntry, Drive, DriveFiles, LaneChange, Track

W, H, N = 160, 96, 20
BACKGROUND = (80, 80, 80)  # BGR
PAINT = {1: (0, 0, 255), 2: (255, 0, 0)}  # track id -> BGR


def box_of(tid: int, f: int) -> tuple[int, int, int, int]:
    if tid == 1:
        x0 = 10 + 2 * f
        return (x0, 30, x0 + 19, 49)
    return (100, 20, 129, 39)


def make_drive(tmp: Path, camera_log: list[CameraLogEntry] | None = None) -> Drive:
    ddir = tmp / "RECORD1" / "DRIVE1"
    (ddir / "processed_data" / "detection_camera1").mkdir(parents=True)
    lc = ddir / "processed_data" / "detection_camera1" / "lane_changes.txt"
    lc.write_text("-1 1 3 4 8 12 1\n")
    video = ddir / "video_camera1.mp4"
    video.write_bytes(b"not decoded in these tests")
    files = DriveFiles("r1d1", 1, 1, ddir, "web", video, "mp4", None, lc)
    tracks = {}
    for tid, frames in ((1, range(0, N)), (2, range(5, 15))):
        boxes = np.array([box_of(tid, f) for f in frames], dtype=np.float32)
        contours = [np.array([[b[0], b[1]], [b[2], b[1]], [b[2], b[3]], [b[0], b[3]]], np.int32)
                    for b in boxes.astype(int)]
        tracks[tid] = Track(tid, 3, np.array(list(frames), np.int32), boxes, boxes.copy(),
                            np.ones(len(frames), np.float32), contours)
    events = [LaneChange(id_l=-1, id_d=1, type=3, f0=4, fe=8, ff=12, blinker=1, line=1)]
    return Drive(files, tracks, events, n_frames=N, fps=10.0, width=W, height=H,
                 camera_log=camera_log)


def paint(drive: Drive, f: int) -> np.ndarray:
    img = np.zeros((H, W, 3), np.uint8)
    img[:] = BACKGROUND
    for tid, track in drive.tracks.items():
        if f in track.frames:
            x0, y0, x1, y1 = box_of(tid, f)
            img[y0:y1 + 1, x0:x1 + 1] = PAINT[tid]
    return img


def frames_of(drive: Drive, unreadable: tuple[int, ...] = ()):
    for f in range(N):
        yield f, None if f in unreadable else paint(drive, f)


@pytest.fixture
def drive(tmp_path: Path) -> Drive:
    return make_drive(tmp_path / "src")


def ns(ts) -> int:
    return ts.seconds * 1_000_000_000 + ts.nanos


def meta(annotation) -> dict[str, str]:
    return {kv.key: kv.value for kv in annotation.metadata}


def test_topics_counts_and_timestamps(drive: Drive, tmp_path: Path) -> None:
    out = tmp_path / "drive.mcap"
    res = export_drive(drive, out, start=2, end=15, frames=frames_of(drive))
    assert (res.first, res.last, res.images, res.events) == (2, 15, 14, 3)
    c = read_mcap(out)
    assert c.compression == {"zstd"}
    assert c.counts == {"/camera/image": 14, "/camera/annotations": 14, "/events": 3,
                        "/events/lane_change": 3}
    assert c.schemas["/camera/image"] == ("foxglove.CompressedImage", "protobuf")
    assert c.schemas["/camera/annotations"] == ("foxglove.ImageAnnotations", "protobuf")
    assert c.schemas["/events"] == ("foxglove.Log", "protobuf")
    assert c.schemas["/events/lane_change"] == ("lcprep.LaneChangeEvent", "jsonschema")
    images = c.by_time("/camera/image")
    # 10 Hz from the label frame index, in ns.
    assert sorted(images) == [f * 100_000_000 for f in range(2, 16)]
    for t, img in images.items():
        assert ns(img.value.timestamp) == t and img.publish_time == t and img.value.format == "jpeg"
    for ann in c.topic("/camera/annotations"):
        image_stamp = ns(images[ann.log_time].value.timestamp)
        assert ns(ann.value.timestamp) == image_stamp == ann.log_time
        assert ann.value.points and ann.value.texts
        assert all(ns(p.timestamp) == image_stamp for p in ann.value.points)
        assert all(ns(t.timestamp) == image_stamp for t in ann.value.texts)


def test_decoded_box_lands_on_the_vehicle(drive: Drive, tmp_path: Path) -> None:
    out = tmp_path / "drive.mcap"
    export_drive(drive, out, frames=frames_of(drive))
    c = read_mcap(out)
    images = c.by_time("/camera/image")
    checked = 0
    for ann in c.topic("/camera/annotations"):
        img = cv2.imdecode(np.frombuffer(images[ann.log_time].value.data, np.uint8), cv2.IMREAD_COLOR)
        assert img.shape == (H, W, 3)
        for p in ann.value.points:
            m = meta(p)
            if m["role"] != "box":
                continue
            xs = [q.x for q in p.points]
            ys = [q.y for q in p.points]
            x0, x1, y0, y1 = int(min(xs)), int(max(xs)), int(min(ys)), int(max(ys))
            inside = img[y0 + 2:y1 - 2, x0 + 2:x1 - 2].reshape(-1, 3).mean(axis=0)
            assert np.abs(inside - PAINT[int(m["track_id"])]).max() < 25
            ring = np.concatenate([img[y0 - 3, x0:x1], img[y1 + 2, x0:x1],
                                   img[y0:y1, x0 - 3], img[y0:y1, x1 + 2]])
            assert np.abs(ring.mean(axis=0) - BACKGROUND).max() < 25
            checked += 1
    assert checked == N + 10  # every detection of both tracks


def test_lane_change_drawn_differently_between_f0_and_ff(drive: Drive, tmp_path: Path) -> None:
    out = tmp_path / "drive.mcap"
    export_drive(drive, out, frames=frames_of(drive))
    c = read_mcap(out)
    for ann in c.topic("/camera/annotations"):
        f = ann.log_time // 100_000_000
        box = next(p for p in ann.value.points if meta(p) == {"track_id": "1", "role": "box"})
        text = next(t for t in ann.value.texts if meta(t)["track_id"] == "1").text
        assert text.startswith("#1 car")
        if 4 <= f <= 12:
            assert box.thickness == 4 and "LLC left-lc" in text and f"fe{f - 8:+d}" in text
            assert (box.outline_color.r, box.outline_color.g) == pytest.approx((1.0, 0.55))
        else:
            assert box.thickness == 2 and "LLC" not in text
            assert box.outline_color.g == pytest.approx(0.95)


@pytest.mark.parametrize("scale", [1, 2, 3])
def test_roi_square_is_the_builds_roi(drive: Drive, tmp_path: Path, scale: int) -> None:
    out = tmp_path / "drive.mcap"
    export_drive(drive, out, start=6, end=6, roi_scale=scale, frames=frames_of(drive))
    ann = read_mcap(out).topic("/camera/annotations")[0].value
    rois = {meta(p)["track_id"]: p for p in ann.points if meta(p)["role"] == "roi"}
    assert set(rois) == {"1", "2"}
    for tid, p in rois.items():
        r = square_roi(box_of(int(tid), 6), scale)
        assert [(q.x, q.y) for q in p.points] == [(r.x, r.y), (r.x + r.side, r.y),
                                                  (r.x + r.side, r.y + r.side), (r.x, r.y + r.side)]


def test_events_at_f0_fe_ff(drive: Drive, tmp_path: Path) -> None:
    out = tmp_path / "drive.mcap"
    export_drive(drive, out, frames=frames_of(drive))
    c = read_mcap(out)
    logs = c.topic("/events")
    assert [m.log_time for m in logs] == [400_000_000, 800_000_000, 1_200_000_000]
    assert all("track 1: left-lc (LLC)" in m.value.message for m in logs)
    assert logs[0].value.file == "lane_changes.txt" and logs[0].value.line == 1
    rows = [m.value for m in c.topic("/events/lane_change")]
    assert [(r["phase"], r["frame"], r["class_name"]) for r in rows] == [
        ("f0", 4, "LLC"), ("fe", 8, "LLC"), ("ff", 12, "LLC")]
    assert rows[1]["time"] == {"sec": 0, "nsec": 800_000_000}
    assert all(set(r) <= set(EVENT_SCHEMA["properties"]) for r in rows)
    # A range that cuts the manoeuvre keeps only the marks inside it.
    export_drive(drive, out, start=6, end=10, frames=frames_of(drive))
    assert [m.value["phase"] for m in read_mcap(out).topic("/events/lane_change")] == ["fe"]


def test_file_metadata_and_deterministic_bytes(drive: Drive, tmp_path: Path) -> None:
    a, b = tmp_path / "a.mcap", tmp_path / "sub" / "b.mcap"
    export_drive(drive, a, frames=frames_of(drive))
    export_drive(make_drive(tmp_path / "elsewhere"), b, frames=frames_of(drive))
    assert a.read_bytes() == b.read_bytes()  # same input, other folder: same bytes
    c = read_mcap(a)
    assert c.library.startswith("lcprep ")
    md = dict(c.metadata)
    assert md["lcprep.drive"]["drive"] == "r1d1"
    assert md["lcprep.drive"]["lcprep_version"]
    assert '"RECORD1/DRIVE1/video_camera1.mp4"' in md["lcprep.drive"]["source_files"]
    assert '"/camera/image":20' in md["lcprep.export"]["message_counts"]


def test_unreadable_frames_are_skipped_and_listed(drive: Drive, tmp_path: Path) -> None:
    out = tmp_path / "drive.mcap"
    res = export_drive(drive, out, frames=frames_of(drive, unreadable=(3, 7)))
    assert res.unreadable == [3, 7] and res.images == N - 2
    c = read_mcap(out)
    assert 300_000_000 not in c.by_time("/camera/image")
    assert c.counts["/camera/annotations"] == N - 2
    assert dict(c.metadata)["lcprep.export"]["unreadable_frames"] == "[3,7]"


@pytest.mark.parametrize("start,end", [(15, 10), (25, 30), (-10, -1)])
def test_empty_range_is_a_clear_error(drive: Drive, tmp_path: Path, start: int, end: int) -> None:
    out = tmp_path / "drive.mcap"
    with pytest.raises(ConfigError, match=r"empty frame range .* drive r1d1 .*0\.\.19"):
        export_drive(drive, out, start=start, end=end, frames=frames_of(drive))
    assert not out.exists()


def test_failed_export_leaves_no_file(drive: Drive, tmp_path: Path) -> None:
    def broken():
        yield 0, paint(drive, 0)
        raise LcprepError("decoder died at frame 1")

    out = tmp_path / "out" / "drive.mcap"
    with pytest.raises(LcprepError, match="decoder died"):
        export_drive(drive, out, frames=broken())
    assert list(out.parent.iterdir()) == []  # neither the file nor its partial


def test_camera_log_clock_in_microseconds(tmp_path: Path) -> None:
    t0 = 1_500_000_000_000_000  # us since the epoch, 100 ms apart
    log = [CameraLogEntry(cloud=f, frame=f, t0=t0 + f * 100_000 + (7 if f % 2 else 0), t1=0)
           for f in range(N)]
    drive = make_drive(tmp_path / "src", camera_log=log)
    out = tmp_path / "drive.mcap"
    res = export_drive(drive, out, start=0, end=4, frames=frames_of(drive))
    assert "camera log t_0 in us" in res.clock
    images = read_mcap(out).topic("/camera/image")
    assert [m.log_time for m in images] == [(t0 + f * 100_000 + (7 if f % 2 else 0)) * 1000
                                            for f in range(5)]


def test_camera_log_that_cannot_be_a_clock(tmp_path: Path) -> None:
    log = [CameraLogEntry(f, f, 1000 + f * 7, 0) for f in range(N)]  # 7 units per frame: no unit fits
    with pytest.raises(ConfigError, match="fits none of ns/us/ms"):
        choose_clock("camera-log", log, range(0, 5))
    clock = choose_clock("auto", log, range(0, 5))
    assert clock.kind == "frames" and "camera log not used" in clock.description
    short = [CameraLogEntry(f, f, f * 100_000_000, 0) for f in range(3)]
    assert choose_clock("auto", short, range(0, 5)).kind == "frames"  # log misses frames 3, 4
    assert choose_clock("auto", short, range(0, 3)).kind == "camera-log"


def test_summary_text_lists_topics_and_metadata(drive: Drive, tmp_path: Path) -> None:
    from lcprep.mcap.readback import summary_text

    out = tmp_path / "drive.mcap"
    export_drive(drive, out, start=0, end=9, frames=frames_of(drive))
    text = summary_text(out)
    assert "chunks ['zstd']" in text and "0.9 s" in text
    assert "/camera/image" in text and "10  foxglove.CompressedImage [protobuf]" in text
    assert "metadata lcprep.drive:" in text and "drive=r1d1" in text


def test_no_decodable_frame_is_an_error_and_decoding_stops_at_the_range(drive: Drive,
                                                                         tmp_path: Path) -> None:
    from lcprep.errors import VideoError

    out = tmp_path / "drive.mcap"
    with pytest.raises(VideoError, match=r"r1d1: no decodable frame in 2\.\.4"):
        export_drive(drive, out, start=2, end=4, frames=frames_of(drive, unreadable=(2, 3, 4)))
    assert not out.exists()
    pulled = []

    def counting():
        for f, img in frames_of(drive):
            pulled.append(f)
            yield f, img

    export_drive(drive, out, start=0, end=4, frames=counting())
    assert pulled == [0, 1, 2, 3, 4, 5]  # the first frame past the range ends the decode
