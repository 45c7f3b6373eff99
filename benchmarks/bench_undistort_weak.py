"""Why ``--undistort auto`` does not use the contour points the lens moves by 0.3-3 px (issue 22, item 4).

Below 3 px the edge score's 3x3 maximum hides the shift, so these points need a test of their own.
This script measures the fairest one found: on the sharp edge map (no 3x3 maximum), each point is
scored at offsets of -2.5..2.5 px (step 0.05) along its outward contour normal, with the edge where
the frame as decoded has it (the point itself) and where the lens puts it (the point plus its
shift); each geometry takes its best offset (one for the drive), so a contour drawn a pixel inside
or outside the silhouette is forgiven equally under both. Its score is the relative difference of
the two best sums (> 0: the lens), its standard error a jackknife over 10 blocks of consecutive
frames. For comparison, the same without the fitted offset (offset 0 under both).

Cases: ``--cases bench`` are bench_undistort_auto.py's records (``--mode``, ``--seed``); ``--cases
plain`` one default synthetic drive per seed, written once through the lens and once undistorted,
its detections cut to those whose every contour point the lens moves by under 3 px. For each mp4 drive with at least 60
such points on 6 frames: its score and z under each test, and whether ``auto`` (the edge score,
alone) decided it. Figures: how far to the wrong side of 0 the z of each test goes, and what a rule
"decide at z >= Z and |score| >= 2 %" would make of the drives ``auto`` leaves undecided.

    python benchmarks/bench_undistort_weak.py --cases bench --mode single --seed 1
    python benchmarks/bench_undistort_weak.py --cases plain --seeds 4-19
"""

from __future__ import annotations

import argparse
import os
import resource
import tempfile
from dataclasses import replace
from pathlib import Path

import numpy as np
from bench_undistort_auto import hard_record

from lcprep import prevention
from lcprep.prevention import undistort as und
from lcprep.synth import SynthConfig, generate

WEAK_MIN_SHIFT = 0.3
OFFSETS = np.arange(-50, 51) * 0.05
GAP = 6  # px kept from the image's edges: every offset samples inside it
BLOCKS = 10
MIN_FRAMES = 6


def normals(contour: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Outward unit normals of a closed contour (chord between neighbours, turned by the area's sign)."""
    c = np.asarray(contour, dtype=np.float64).reshape(-1, 2)
    t = np.roll(c, -1, axis=0) - np.roll(c, 1, axis=0)
    area2 = float(np.sum(c[:, 0] * np.roll(c[:, 1], -1) - np.roll(c[:, 0], -1) * c[:, 1]))
    n = np.column_stack([t[:, 1], -t[:, 0]]) * (1.0 if area2 >= 0 else -1.0)
    length = np.hypot(n[:, 0], n[:, 1])
    ok = length > 0
    n[ok] /= length[ok, None]
    return n, ok


def weak_points(drive, contours) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    p = np.concatenate([np.asarray(c, dtype=np.float64).reshape(-1, 2)[normals(c)[1]] for c in contours])
    n = np.concatenate([normals(c)[0][normals(c)[1]] for c in contours])
    d = und.distort_points(drive.intrinsics, p) - p
    s = np.hypot(d[:, 0], d[:, 1])
    keep = ((s >= WEAK_MIN_SHIFT) & (s < und.MIN_SHIFT) & (p[:, 0] >= GAP) & (p[:, 0] < drive.width - GAP)
            & (p[:, 1] >= GAP) & (p[:, 1] < drive.height - GAP))
    return p[keep], n[keep], d[keep]


def bilinear(img: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    x0, y0 = np.floor(x).astype(np.int64), np.floor(y).astype(np.int64)
    fx, fy = x - x0, y - y0
    top = img[y0, x0] * (1 - fx) + img[y0, x0 + 1] * fx
    bottom = img[y0 + 1, x0] * (1 - fx) + img[y0 + 1, x0 + 1] * fx
    return top * (1 - fy) + bottom * fy


def sharp_edges(frame: np.ndarray) -> np.ndarray:
    import cv2

    grey = cv2.GaussianBlur(cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY).astype(np.float32), (0, 0), 1.0)
    mag = cv2.magnitude(cv2.Sobel(grey, cv2.CV_32F, 1, 0, ksize=3), cv2.Sobel(grey, cv2.CV_32F, 0, 1, ksize=3))
    return (mag / max(float(mag.mean()), 1e-6)).astype(np.float64)


def profiles(edges, p, n, d) -> np.ndarray:
    """(2, len(OFFSETS)): row 0 the edge as decoded, row 1 where the lens puts it."""
    out = np.zeros((2, len(OFFSETS)))
    for row in (0, 1):
        q = (p + row * d)[None] + OFFSETS[:, None, None] * n[None]
        out[row] = bilinear(edges, q[..., 0], q[..., 1]).sum(axis=1)
    return out


def peak(v: np.ndarray) -> float:
    k = int(np.argmax(v))
    if 0 < k < len(v) - 1:
        den = v[k - 1] - 2 * v[k] + v[k + 1]
        if den < 0:
            return float(v[k] - 0.125 * (v[k - 1] - v[k + 1]) ** 2 / den)
    return float(v[k])


def rel(total: np.ndarray, fitted: bool) -> float:
    zero = len(OFFSETS) // 2
    lens, decoded = (peak(total[1]), peak(total[0])) if fitted else (total[1, zero], total[0, zero])
    return (lens - decoded) / max(lens, decoded, 1e-9)


def jackknife(s: np.ndarray, fitted: bool) -> tuple[float, float]:
    total = s.sum(axis=0)
    blocks = np.array_split(np.arange(len(s)), min(len(s), BLOCKS))
    js = np.array([rel(total - s[b].sum(axis=0), fitted) for b in blocks])
    return rel(total, fitted), float(np.sqrt((len(blocks) - 1) / len(blocks) * np.sum((js - js.mean()) ** 2)))


def measure(drive) -> dict | None:
    pts = und._frame_points(drive)
    found = {f: weak_points(drive, cs) for f, cs in pts.items()}
    frames = [f for f in sorted(found) if len(found[f][0])][: und.MAX_SCORED_FRAMES]
    if not frames:
        return None
    s, n = [], 0
    for f, img in prevention.iter_frames(drive, frames[0], frames[-1] + 1):
        if f in found and len(found[f][0]) and img is not None:
            s.append(profiles(sharp_edges(img), *found[f]))
            n += len(found[f][0])
    if n < und.MIN_POINTS or len(s) < MIN_FRAMES:
        return None
    s = np.asarray(s)
    fit, fit_se = jackknife(s, True)
    raw, raw_se = jackknife(s, False)
    total = s.sum(axis=0)
    return dict(points=n, frames=len(s), fit=fit, fit_z=fit / fit_se if fit_se else 0.0, raw=raw,
                raw_z=raw / raw_se if raw_se else 0.0,
                best=(float(OFFSETS[int(np.argmax(total[0]))]), float(OFFSETS[int(np.argmax(total[1]))])))


def cut_to_centre(root: Path) -> None:
    """Keep the detections whose every contour point the lens moves by under 3 px."""
    drive = prevention.open_drive(prevention.find_drives(root)[0])
    det = drive.files.drive_dir / "processed_data" / "detection_camera1" / "detections_tracked.txt"
    keep = []
    for ln in det.read_text().splitlines():
        p = ln.split()
        if not p:
            continue
        a = np.asarray([(float(p[9 + 2 * i]), float(p[10 + 2 * i])) for i in range(int(p[8]))]).reshape(-1, 2)
        if not len(a) or np.hypot(*(und.distort_points(drive.intrinsics, a) - a).T).max() < und.MIN_SHIFT:
            keep.append(ln + "\n")
    det.write_text("".join(keep))


def cases(args, root: Path):
    """(label, through the lens?, drive) of every mp4 drive to measure."""
    if args.cases == "bench":
        for i in range(args.records):
            truth, _, files = hard_record(root, args.seed, i, args.mode)
            for f in files:
                yield f"case{i:03d}", truth, prevention.open_drive(f)
        return
    lo, hi = (int(v) for v in args.seeds.split("-"))
    for seed in range(lo, hi + 1):
        for lens in (True, False):
            out = root / f"seed{seed}-{'lens' if lens else 'undistorted'}"
            generate(out, drives=1, frames=40, seed=seed, config=replace(SynthConfig(), mp4_distorted=lens))
            cut_to_centre(out)
            yield f"seed{seed}", lens, prevention.open_drive(prevention.find_drives(out)[0])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", choices=("bench", "plain"), default="bench")
    ap.add_argument("--mode", choices=("mixed", "single"), default="single")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--records", type=int, default=24)
    ap.add_argument("--seeds", default="4-19", help="plain cases: first-last seed")
    args = ap.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for label, truth, drive in cases(args, Path(tmp)):
            m = measure(drive)
            if m is None:
                continue
            decided = prevention.decide_undistort(drive, "auto").decided
            rows.append((label, drive.name, truth, decided, m))
    what = (f"bench cases, mode {args.mode}, seed {args.seed}, {args.records} records" if args.cases == "bench"
            else f"plain drives, seeds {args.seeds}, detections cut to those moved by < 3 px")
    print(f"{what}: {len(rows)} mp4 drives with >= {und.MIN_POINTS} points moved by {WEAK_MIN_SHIFT:g}-"
          f"{und.MIN_SHIFT:g} px on >= {MIN_FRAMES} frames; load {os.getloadavg()[0]:.2f}")
    print("| case | drive | mp4 | auto alone | points | frames | fitted: score | z | best offset (decoded, lens) px "
          "| offset 0: score | z |")
    print("|---|---|---|---|---:|---:|---:|---:|---|---:|---:|")
    for label, name, truth, decided, m in rows:
        print(f"| {label} | {name} | {'lens' if truth else 'undistorted'} | {'decided' if decided else 'undecided'} "
              f"| {m['points']} | {m['frames']} | {m['fit']:+.1%} | {m['fit_z']:+.1f} | {m['best'][0]:+.2f}, "
              f"{m['best'][1]:+.2f} | {m['raw']:+.1%} | {m['raw_z']:+.1f} |")
    print("\n| test | drives | largest z on the wrong side (lens drives: most negative; undistorted: most positive) |")
    print("|---|---:|---|")
    for key, name in (("fit", "fitted offset"), ("raw", "offset 0")):
        wrong = [(-m[key + "_z"] if t else m[key + "_z"], label, dn) for label, dn, t, _, m in rows]
        worst = max(wrong) if wrong else (0.0, "-", "-")
        print(f"| {name} | {len(rows)} | {worst[0]:.1f} ({worst[1]} {worst[2]}) |")
    print("\n| rule on the drives auto leaves undecided | right | wrong | still undecided |")
    print("|---|---:|---:|---:|")
    undecided = [(t, m) for *_, t, d, m in rows if not d]
    for key, name in (("fit", "fitted offset"), ("raw", "offset 0")):
        for z in (3.0, 4.0, 5.0):
            told = [(t, m[key] > 0) for t, m in undecided if abs(m[key + "_z"]) >= z and abs(m[key]) >= 0.02]
            right = sum(t == u for t, u in told)
            print(f"| {name}, z >= {z:g} | {right} | {len(told) - right} | {len(undecided) - len(told)} |")
    use = resource.getrusage(resource.RUSAGE_SELF)
    print(f"\nwhole script {use.ru_utime + use.ru_stime:.0f} s CPU")


if __name__ == "__main__":
    main()
