"""Contact sheets and annotated drive frames, checked pixel by pixel where it matters."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from lcprep.datasets.preview import BACKGROUND, drive_frame_image, sample_sheet, write_png
from lcprep.format.sample import Sample
from lcprep.mcap.flowviz import flow_to_rgb
from lcprep.mcap.overlay import VEHICLE
from lcprep.pipeline.roi import square_roi
from lcprep.prevention.model import Drive, DriveFiles, LaneChange, Track

N, S = 5, 24


def make_sample(label: int = 1) -> Sample:
    rng = np.random.default_rng(0)
    rgb = rng.integers(0, 255, (N, S, S, 3), dtype=np.uint8)
    flow = np.zeros((N - 1, S, S, 2), np.float32)
    for j in range(N - 1):
        flow[j, ..., 0] = j + 1.0
    box = [40.0, 40.0, 47.0, 47.0]
    meta = {"key": "r1d1-v000007-e000050-f000030", "n_frames": N, "first_frame": 26,
            "last_frame": 30, "tte": 20, "frames_to_event": 20 if label else None,
            "track_id": 7, "split": "train", "roi_scale": 3,
            "source": {"drive": "r1d1"}, "boxes": [box] * N,
            "roi_boxes": [list(square_roi(box, 3).box)] * N,
            "event": {"type_name": "left-lc", "f0": 40, "fe": 50, "ff": 60} if label else None}
    return Sample(meta["key"], rgb, flow, label, meta)


def test_sheet_layout_frames_then_flow() -> None:
    s = make_sample()
    sheet = sample_sheet(s, columns=3, boxes=False)
    gap = 2
    grid_h = 2 * S + gap  # 5 tiles in rows of 3: 2 rows
    width = 3 * S + 2 * gap
    header_h = sheet.shape[0] - 2 * grid_h - 3 * gap
    assert sheet.shape[1] == width and header_h > 30
    assert sheet[:header_h].std() > 0  # the header has text on it
    tile = lambda top, i: sheet[top + (i // 3) * (S + gap): top + (i // 3) * (S + gap) + S,  # noqa: E731
                                (i % 3) * (S + gap): (i % 3) * (S + gap) + S]
    for j in range(N):
        got, want = tile(header_h, j), s.rgb[j]
        # The frame number sits in the bottom-left corner; the rest is the frame itself.
        assert np.array_equal(got[:S // 3], want[:S // 3])
    flow_top = header_h + grid_h + 3 * gap
    assert (tile(flow_top, 0) == BACKGROUND).all()  # no flow into the first frame
    for j in range(1, N):
        assert np.array_equal(tile(flow_top, j), flow_to_rgb(s.flow[j - 1]))


def test_sheet_draws_the_vehicle_box_and_scales_tiles() -> None:
    s = make_sample()
    plain = sample_sheet(s, columns=5, boxes=False)
    boxed = sample_sheet(s, columns=5, boxes=True)
    diff = np.argwhere((plain != boxed).any(axis=2))
    assert len(diff)
    # Box edges land in the middle third of each tile (x3 ROI keeps the vehicle centred).
    cols = diff[:, 1] % (S + 2)
    assert cols.min() >= S // 3 - 2 and cols.max() <= 2 * S // 3 + 2
    small = sample_sheet(s, columns=5, tile=12)
    assert small.shape[1] == 5 * 12 + 4 * 2


def test_drive_frame_image_draws_each_vehicle(tmp_path: Path) -> None:
    box = np.array([[30, 20, 49, 39]], np.float32)
    contour = [np.array([[30, 20], [49, 20], [49, 39], [30, 39]], np.int32)]
    track = Track(3, 3, np.array([5], np.int32), box, box, np.ones(1, np.float32), contour)
    other = Track(4, 3, np.array([5], np.int32), box + 60, box + 60, np.ones(1, np.float32),
                  [c + 60 for c in contour])
    files = DriveFiles("r1d1", 1, 1, tmp_path, "web", None, None, None, None)
    ev = LaneChange(-1, 4, 4, 0, 5, 9, 0)
    drive = Drive(files, {3: track, 4: other}, [ev], n_frames=10, fps=10.0, width=160, height=120)
    frame = np.zeros((120, 160, 3), np.uint8)
    img = drive_frame_image(drive, 5, frame, roi_scale=2)
    assert img.shape == (120, 160, 3)
    green = np.array([round(c * 255) for c in VEHICLE[:3]])
    # The box outline of track 3 runs along its edge pixels (rows 20..39 at column 30).
    assert np.abs(img[25:35, 30].astype(int) - green).max() < 40
    # Track 4 is in a right lane change at frame 5: drawn in another colour.
    rlc = img[85:95, 90].astype(int)
    assert np.abs(rlc - green).max() > 100 and rlc.mean() > 80
    assert img[28:32, 38:42].max() == 0  # inside the box stays untouched


def test_write_png_is_atomic_and_readable(tmp_path: Path) -> None:
    img = np.zeros((8, 10, 3), np.uint8)
    img[..., 0] = 200
    out = write_png(tmp_path / "sub" / "x.png", img)
    back = cv2.imread(str(out))[..., ::-1]
    assert np.array_equal(back, img)
    assert sorted(p.name for p in out.parent.iterdir()) == ["x.png"]


def test_nlc_sheet_has_no_event() -> None:
    sheet = sample_sheet(make_sample(label=0), columns=5)
    assert sheet.dtype == np.uint8 and sheet.ndim == 3


@pytest.mark.parametrize("columns", [1, 100])
def test_columns_are_clamped(columns: int) -> None:
    sheet = sample_sheet(make_sample(), columns=columns, boxes=False)
    assert sheet.shape[1] == min(columns, N) * S + (min(columns, N) - 1) * 2


def test_drive_frame_labels_do_not_cover_each_other() -> None:
    from lcprep.datasets.preview import _label_rect, _overlaps, place_labels
    from lcprep.mcap.overlay import Label

    # eight vehicles bunched in the distance: their labels would all sit on one line
    labels = [Label((900.0 + 12 * i, 200.0 + 2 * (i % 3)), f"#{i} car LLC left-lc fe-{i}",
                    (1.0, 1.0, 1.0, 1.0), 14.0, i)
              for i in range(8)]
    placed = place_labels(labels, 1920, 600, top=50)
    rects = [_label_rect(lab) for lab, _ in placed]
    assert not any(_overlaps(a, b) for i, a in enumerate(rects) for b in rects[i + 1:])
    assert all(r[1] >= 50 and r[3] <= 600 for r in rects)  # below the title and legend, inside the image
    assert [lab.track_id for lab, _ in placed] == list(range(8)) and any(moved for _, moved in placed)
    assert place_labels(labels, 1920, 600, top=50) == placed  # deterministic
