"""A cheap long drive at the real frame size (1920x600, 10 fps), written directly with OpenCV.

lcprep.synth renders realistic scenes, which is too slow for drives of 30,000 frames; the build
benchmarks only need the right frame size, a video that decodes like a real one and tracked
vehicles with lane changes. Vehicles appear one after another (``overlap`` of them on screen),
each for ``track_frames`` frames; every ``lc_every``-th vehicle changes lane (left and right in
turn) in the middle of its track.

    python benchmarks/longdrive.py OUT_ROOT --frames 30000     # writes OUT_ROOT/RECORD1/DRIVE1
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import cv2
import numpy as np

W, H = 1920, 600


def write_long_drive(
    root: Path,
    frames: int,
    track_frames: int = 150,
    overlap: int = 1,
    lc_every: int = 4,
    record: int = 1,
    drive: int = 1,
    seed: int = 0,
) -> Path:
    d = Path(root) / f"RECORD{record}" / f"DRIVE{drive}"
    det = d / "processed_data" / "detection_camera1"
    det.mkdir(parents=True, exist_ok=True)
    video = d / "video_camera1.mp4"
    rng = np.random.default_rng(seed)
    # Road-like texture that scrolls 2 px per frame, so flow has something to measure.
    tex = cv2.resize(rng.integers(0, 255, (H // 16, (W + 4096) // 16, 3), dtype=np.uint8), (W + 4096, H))
    tmp = video.with_name(".video.tmp.mp4")
    writer = cv2.VideoWriter(str(tmp), cv2.VideoWriter_fourcc(*"mp4v"), 10.0, (W, H))
    start_every = max(1, track_frames // overlap)
    tracks = []  # (id, first, last, x0, y0, w, h, vx, lane_change_frame, type)
    for i, first in enumerate(range(0, frames - track_frames + 1, start_every)):
        w = int(rng.integers(90, 220))
        h = int(w * rng.uniform(0.6, 0.9))
        x0 = float(rng.integers(200, W - 400))
        y0 = float(rng.integers(150, H - h - 60))
        lc = (i % lc_every == lc_every - 1)
        ltype = 3 if (i // lc_every) % 2 == 0 else 4
        tracks.append((i + 1, first, first + track_frames - 1, x0, y0, w, h, rng.uniform(-0.6, 0.6), lc, ltype))
    det_lines, events = [], []
    for tid, first, last, *_, lc, ltype in tracks:
        if lc:
            fe = (first + last) // 2
            events.append((-1, tid, ltype, fe - 15, fe, fe + 15, 1))
    t0 = time.perf_counter()
    for f in range(frames):
        s = (2 * f) % 4096
        frame = np.ascontiguousarray(tex[:, s : s + W])
        for tid, first, last, x0, y0, w, h, vx, lc, ltype in tracks:
            if not first <= f <= last:
                continue
            dx = vx * (f - first)
            if lc:  # lateral drift across the "marking" at fe
                dx += (1.5 if ltype == 4 else -1.5) * (f - first)
            bx0, by0 = int(x0 + dx), int(y0)
            bx1, by1 = min(bx0 + w, W - 1), min(by0 + h, H - 1)
            cv2.rectangle(frame, (bx0, by0), (bx1, by1), (30 + tid % 200, 80, 200), -1)
            pts = f"{bx0} {by0} {bx1} {by0} {bx1} {by1} {bx0} {by1}"
            det_lines.append(f"{f} {tid} 3 {bx0}.00 {by0}.00 {bx1}.00 {by1}.00 0.99 4 {pts}")
        writer.write(frame)
        if f and f % 5000 == 0:
            print(f"  {f}/{frames} frames written ({f / (time.perf_counter() - t0):.0f} fps)", file=sys.stderr)
    writer.release()
    tmp.replace(video)
    (det / "detections_tracked.txt").write_text("\n".join(det_lines) + "\n")
    (det / "lane_changes.txt").write_text("".join(" ".join(f"{v:06d}" for v in e) + "\n" for e in events))
    return d


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("root", type=Path)
    ap.add_argument("--frames", type=int, default=30000)
    ap.add_argument("--track-frames", type=int, default=150)
    ap.add_argument("--overlap", type=int, default=1)
    a = ap.parse_args()
    d = write_long_drive(a.root, a.frames, a.track_frames, a.overlap)
    print(d)


if __name__ == "__main__":
    main()
