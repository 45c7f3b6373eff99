"""Builders of small PREVENTION drives on disk, written by hand (no lcprep.synth).

Not a test module: the test_prevention_* and test_cli_info tests import these helpers.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

W, H = 64, 32  # tiny frames keep the video tests fast


def det_line(frame, ident, cat, contour, box=None, conf=0.9) -> str:
    """One detections_tracked.txt line in the dataset's writer format."""
    contour = [tuple(p) for p in contour]
    if box is None:
        xs, ys = [p[0] for p in contour], [p[1] for p in contour]
        box = (min(xs), min(ys), max(xs), max(ys))
    pts = "".join(f" {x} {y}" for x, y in contour)
    return f"{frame} {ident} {cat} {box[0]:.2f} {box[1]:.2f} {box[2]:.2f} {box[3]:.2f} {conf:.4f} {len(contour)}{pts}\n"


def square(x: int, y: int, s: int = 6) -> list[tuple[int, int]]:
    return [(x, y), (x + s, y), (x + s, y + s), (x, y + s)]


def lc_line(*values: int) -> str:
    return " ".join(f"{v:06d}" for v in values) + "\n"


def frame_value(index: int) -> int:
    """Grey level painted on video frame ``index`` so tests can tell frames apart after mp4v."""
    return (index * 9 + 20) % 240


def write_mp4(path: Path, n: int, w: int = W, h: int = H, fps: float = 10.0) -> Path:
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), fps, (w, h))
    assert writer.isOpened()
    for i in range(n):
        writer.write(np.full((h, w, 3), frame_value(i), dtype=np.uint8))
    writer.release()
    return path


def write_raw(path: Path, n: int, w: int = W, h: int = H) -> Path:
    """Uniform grey frames as Bayer BG mosaics (every photosite the same value)."""
    with open(path, "wb") as fh:
        for i in range(n):
            fh.write(np.full((h, w), frame_value(i), dtype=np.uint8).tobytes())
    return path


def intrinsics_text(w: int = W, h: int = H, dist=(0.0, 0.0, 0.0, 0.0, 0.0)) -> str:
    k1, k2, k3, p1, p2 = dist
    return (
        f"ImageSize {w} {h}\n"
        f"IntrinsicParams {w * 0.9:.6f} 0.000000 {w / 2:.6f} {w * 0.9:.6f} {h / 2:.6f}\n"
        f"DistortionCoefficients {k1:.6f} {k2:.6f} {k3:.6f} {p1:.6f} {p2:.6f}\n"
    )


def default_detections(n_frames: int = 20) -> str:
    """Car 5 on every frame, truck 7 on frames 3..15, a person (category 1) id 9 on frame 2."""
    out = []
    for f in range(n_frames):
        out.append(det_line(f, 5, 3, square(2 + f, 4)))
        if 3 <= f <= 15:
            out.append(det_line(f, 7, 8, square(40, 10 + f % 3, 8)))
        if f == 2:
            out.append(det_line(f, 9, 1, square(30, 20)))
    return "".join(out)


def default_lane_changes() -> str:
    return (
        lc_line(-1, 5, 3, 4, 8, 12, 1)
        + lc_line(-1, 7, 4, 5, 9, 14, 0)
        + lc_line(-1, 7, 3, -1, 11, 13, 1)  # f0 == -1: skipped
    )


def make_drive(
    root: Path,
    record: int = 1,
    drive: int = 1,
    *,
    layout: str = "web",
    n_frames: int = 20,
    detections: str | None = None,
    lane_changes: str | None = None,
    labels: str | None = None,
    camera_log: bool = False,
    intrinsics: str | None = None,
) -> Path:
    """RECORDr/DRIVEd in the web layout (mp4, processed_data/) or the toolkit layout (raw video,
    detection_camera1/, calibration in RECORDr/). Returns the drive folder."""
    record_dir = root / f"RECORD{record}"
    drive_dir = record_dir / f"DRIVE{drive}"
    base = drive_dir / "processed_data" if layout == "web" else drive_dir
    det_dir = base / "detection_camera1"
    det_dir.mkdir(parents=True)
    (det_dir / "detections_tracked.txt").write_text(
        default_detections(n_frames) if detections is None else detections
    )
    (det_dir / "lane_changes.txt").write_text(
        default_lane_changes() if lane_changes is None else lane_changes
    )
    if labels is not None:
        (det_dir / "labels.txt").write_text(labels)
    if camera_log:
        (base / "logs").mkdir()
        (base / "logs" / "log_camera1.txt").write_text(
            "".join(f"{i} {i} {1000 + 100 * i} {1050 + 100 * i}\n" for i in range(n_frames))
        )
    if layout == "web":
        write_mp4(drive_dir / "video_camera1.mp4", n_frames)
        if intrinsics is not None:
            (drive_dir / "camera1_intrinsic_calibration.dat").write_text(intrinsics)
    else:
        write_raw(drive_dir / "video_camera1.raw", n_frames)
        (record_dir / "camera1_intrinsic_calibration.dat").write_text(
            intrinsics_text() if intrinsics is None else intrinsics
        )
        (record_dir / "camera1_extrinsic_calibration.dat").write_text(
            "R 1 0 0 0 1 0 0 0 1\nt 0.1 0.2 0.3\n"
        )
    return drive_dir
