"""A tiny hand-made drive in the PREVENTION web layout, for build tests that need exact control
(an unreadable frame, a known number of windows). The demo-like drives come from lcprep.synth."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np


def write_mini_drive(
    root: Path,
    record: int = 1,
    drive: int = 1,
    n_frames: int = 120,
    width: int = 320,
    height: int = 200,
    seed: int = 0,
) -> Path:
    """Three vehicles crossing a textured scene; vehicle 1 changes lane left at frame 60, vehicle 2
    right at frame 90. Returns the drive folder."""
    d = root / f"RECORD{record}" / f"DRIVE{drive}"
    det_dir = d / "processed_data" / "detection_camera1"
    det_dir.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    scene = cv2.resize(rng.integers(0, 255, (height // 8, (width + n_frames) // 8, 3), dtype=np.uint8),
                       (width + n_frames, height))
    writer = cv2.VideoWriter(str(d / "video_camera1.mp4"), cv2.VideoWriter_fourcc(*"mp4v"), 10.0, (width, height))
    lines = []
    for f in range(n_frames):
        frame = np.ascontiguousarray(scene[:, n_frames - f : n_frames - f + width])
        for tid, (x, y, w, h, vx, vy) in {1: (40, 80, 40, 30, 1.0, -0.2), 2: (150, 90, 50, 36, 0.5, 0.2),
                                          3: (250, 60, 30, 24, 0.3, 0.0)}.items():
            x0, y0 = int(x + vx * f), int(y + vy * f)
            x1, y1 = min(x0 + w, width - 1), min(y0 + h, height - 1)
            cv2.rectangle(frame, (x0, y0), (x1, y1), (40 * tid, 200, 255 - 60 * tid), -1)
            pts = [(x0, y0), (x1, y0), (x1, y1), (x0, y1)]
            flat = " ".join(f"{px} {py}" for px, py in pts)
            lines.append(f"{f} {tid} 3 {x0}.00 {y0}.00 {x1}.00 {y1}.00 0.99 4 {flat}")
        writer.write(frame)
    writer.release()
    (det_dir / "detections_tracked.txt").write_text("\n".join(lines) + "\n")
    events = [(-1, 1, 3, 50, 60, 70, 1), (-1, 2, 4, 80, 90, 100, 0)]
    (det_dir / "lane_changes.txt").write_text("".join(" ".join(f"{v:06d}" for v in e) + "\n" for e in events))
    return d
