"""Time parsing a full-size PREVENTION drive's labels: read_detections + build_tracks.

Generates (in a temp dir, with numpy only) a detections_tracked.txt of --frames frames with
--vehicles vehicles per frame and ~--points contour points each, plus a lane_changes.txt, then
parses them in a fresh child process (so peak memory is the parser's own) and prints a markdown
table row.

    .venv/bin/python benchmarks/bench_parse.py                 # full size: 30,000 frames
    .venv/bin/python benchmarks/bench_parse.py --frames 3000   # quick
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

W, H = 1920, 600


def generate(
    out: Path, frames: int, vehicles: int, points: int, seed: int = 0
) -> tuple[Path, Path]:
    """Realistic shape: each vehicle slot holds a track for a while, then a new id takes over
    (ids grow with time, as in the dataset); contours are ~points integer pairs inside the
    image around a moving box; box and conf written with %.2f / %.4f."""
    rng = np.random.default_rng(seed)
    det_path, lc_path = out / "detections_tracked.txt", out / "lane_changes.txt"
    next_id = 1
    slot_id = np.zeros(vehicles, dtype=np.int64)
    slot_end = np.zeros(vehicles, dtype=np.int64)
    events = []
    with open(det_path, "w") as fh:
        for f in range(frames):
            expired = slot_end <= f
            for s in np.flatnonzero(expired):
                slot_id[s] = next_id
                next_id += 1
                # Mostly short tracks (ids grow about one per two frames, as in the dataset),
                # some long ones that carry the lane changes.
                long_track = rng.random() < 0.05
                slot_end[s] = f + (rng.integers(100, 400) if long_track else rng.integers(3, 30))
                if long_track and rng.random() < 0.5:
                    f0 = f + 20
                    events.append((slot_id[s], int(rng.integers(3, 5)), f0, f0 + 27, f0 + 54))
            n_pts = rng.integers(points - 10, points + 11, size=vehicles)
            cx = rng.integers(200, W - 200, size=vehicles)
            cy = rng.integers(150, H - 150, size=vehicles)
            half = rng.integers(20, 140, size=vehicles)
            lines = []
            for s in range(vehicles):
                ang = np.linspace(0, 2 * np.pi, n_pts[s], endpoint=False)
                xs = np.clip(cx[s] + half[s] * np.cos(ang), 1, W - 1).astype(int)
                ys = np.clip(cy[s] + half[s] * 0.6 * np.sin(ang), 1, H - 1).astype(int)
                pts = " ".join(f"{x} {y}" for x, y in zip(xs.tolist(), ys.tolist(), strict=True))
                lines.append(
                    f"{f} {slot_id[s]} 3 {xs.min():.2f} {ys.min():.2f} {xs.max():.2f} {ys.max():.2f} "
                    f"{rng.random():.4f} {n_pts[s]} {pts}\n"
                )
            fh.write("".join(lines))
    events.sort(key=lambda e: e[2])
    lc_path.write_text(
        "".join(
            f"{-1:06d} {i:06d} {t:06d} {a:06d} {b:06d} {c:06d} {1:06d}\n"
            for i, t, a, b, c in events
        )
    )
    return det_path, lc_path


def parse(out: Path, repeat: int) -> dict:
    """Run in the child: time each stage ``repeat`` times (CPU and wall), report peak RSS.

    CPU time of this single-threaded process is the one-core figure; wall time also counts
    waiting for a core, which on a shared machine can be several times more.
    """
    from lcprep.prevention import build_tracks, read_detections, read_lane_changes

    times: dict[str, list[tuple[float, float]]] = {"det": [], "trk": [], "lc": []}

    def clock() -> tuple[float, float]:
        return time.process_time(), time.perf_counter()

    for _ in range(repeat):
        c0 = clock()
        det = read_detections(out / "detections_tracked.txt")
        c1 = clock()
        tracks = build_tracks(det)
        c2 = clock()
        events, _ = read_lane_changes(out / "lane_changes.txt")
        c3 = clock()
        for key, (a, b) in (("det", (c0, c1)), ("trk", (c1, c2)), ("lc", (c2, c3))):
            times[key].append((b[0] - a[0], b[1] - a[1]))
        sizes = (len(det), int(det.points.shape[0]), len(tracks), len(events))
        del det, tracks  # so the next repeat's peak memory is its own
    return {
        "lines": sizes[0],
        "points": sizes[1],
        "tracks": sizes[2],
        "events": sizes[3],
        "times": times,
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
    }


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--frames", type=int, default=30_000)
    ap.add_argument("--vehicles", type=int, default=10)
    ap.add_argument("--points", type=int, default=40)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--parse", type=Path, help=argparse.SUPPRESS)  # child mode
    args = ap.parse_args()
    if args.parse:
        print(json.dumps(parse(args.parse, args.repeat)))
        return
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        det_path, _ = generate(Path(tmp), args.frames, args.vehicles, args.points)
        gen_s = time.perf_counter() - t0
        size_mb = det_path.stat().st_size / 1e6
        child = subprocess.run(
            [sys.executable, __file__, "--parse", tmp, "--repeat", str(args.repeat)],
            check=True,
            capture_output=True,
            text=True,
        )
    r = json.loads(child.stdout)
    t = r["times"]

    def med(key: str, which: int) -> float:
        return statistics.median(x[which] for x in t[key])

    both_cpu = min(a[0] + b[0] for a, b in zip(t["det"], t["trk"], strict=True))
    load = os.getloadavg()[0]
    print(
        f"generated {size_mb:.1f} MB in {gen_s:.1f} s; {platform.machine()}, "
        f"{os.cpu_count()} cores, load average {load:.1f}",
        file=sys.stderr,
        flush=True,
    )
    print(
        "| frames | lines | MB | contour points | tracks | read_detections CPU s | build_tracks CPU s "
        "| both CPU s (best) | both wall s (median) | lane_changes CPU s | peak RSS MB |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    print(
        f"| {args.frames:,} | {r['lines']:,} | {size_mb:.1f} | {r['points']:,} | {r['tracks']:,} | "
        f"{med('det', 0):.2f} | {med('trk', 0):.2f} | {both_cpu:.2f} | "
        f"{med('det', 1) + med('trk', 1):.2f} | {med('lc', 0):.4f} | {r['peak_rss_mb']:.0f} |"
    )


if __name__ == "__main__":
    main()
