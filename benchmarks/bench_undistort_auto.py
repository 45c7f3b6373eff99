"""``--undistort auto`` on hard mp4 drives: how many it decides right, leaves undecided, or gets wrong.

The hard cases (issue 22, item 4) are those an outside stress test found undecided, for one or
more of four causes: traffic near the image centre, where the lens moves contour points by under
3 px; one track in the drive; drives of 10-20 frames; scores a few percent apart. This script
generates records with ``lcprep synth`` (its default density, 40-100 frames, 2-4 drives of one
camera and intrinsics file) and gives each record, in the harsh ``--mode mixed`` (the default), a
random non-empty set of those causes, each drawn with probability 1/2 (seeded), or, in ``--mode
single``, one cause, in turn:

* ``centre``: only tracks whose median lens shift is under 3 px are kept;
* ``one-track``: one track is kept (of those spanning at least half the longest: in mixed mode
  under ``centre`` too, the one nearest the image centre, else one drawn at random);
* ``short``: 10-20 frames;
* ``weak-lens``: the lens's coefficients scaled by 0.3-0.5, so the scores end closer together;

and no lane changes are kept (they do not matter here). Three records in four have an mp4 written
through the lens (right answer: undistort), one in four an undistorted mp4 (right: as decoded).

Each drive is decided alone (``decide_undistort``) and, where this lcprep has it, with its
record's pooled evidence (``pool_by_record``, what ``lcprep build`` does). Counts per
drive: right (decided, and right), undecided (then used as decoded), wrong (decided, and wrong: a
confident mistake). Run it on an older checkout (PYTHONPATH) to compare: without pooling the
second table is left out. Each drive's row gives the most the lens moves any of its contour
points: a drive left undecided whose contours it moves by a few tenths of a pixel is out of any
contour test's reach (bench_undistort_weak.py); where the contours left it undecided, its
plumb-line score (the scene's straight edges: > 0 through the lens, < 0 undistorted), standard
error and voting segments.

    python benchmarks/bench_undistort_auto.py [--records 24] [--seed 0] [--mode mixed|single] [--keep DIR]
"""

from __future__ import annotations

import argparse
import os
import resource
import tempfile
import time
from collections import Counter
from dataclasses import replace
from pathlib import Path

import numpy as np

from lcprep import prevention
from lcprep.prevention import undistort
from lcprep.prevention.undistort import distort_points
from lcprep.synth import SynthConfig, generate


def _shifts(intrinsics, line_groups: list[str]) -> np.ndarray:
    pts = []
    for ln in line_groups:
        p = ln.split()
        n = int(p[8])
        pts += [(float(p[9 + 2 * i]), float(p[10 + 2 * i])) for i in range(n)]
    a = np.asarray(pts, dtype=np.float64).reshape(-1, 2)
    return np.hypot(*(distort_points(intrinsics, a) - a).T)


def keep_tracks(drive_dir: Path, intrinsics, causes: frozenset[str], rng: np.random.Generator,
                mode: str = "mixed") -> int:
    """Cut the drive's detections as ``causes`` say (``centre``, ``one-track``) and drop its lane
    changes; returns the number of tracks kept. ``single`` mode: ``centre`` keeps every track
    whose median shift is under 3 px, ``one-track`` a random one of the long tracks."""
    det = drive_dir / "processed_data" / "detection_camera1"
    by: dict[int, list[str]] = {}
    for ln in (det / "detections_tracked.txt").read_text().splitlines():
        if ln.strip():
            by.setdefault(int(ln.split()[1]), []).append(ln)
    median = {t: float(np.median(_shifts(intrinsics, v))) for t, v in by.items()}
    keep = sorted(by)
    if "centre" in causes:
        keep = [t for t in keep if median[t] < 3.0] or [min(keep, key=lambda t: (median[t], t))]
    if "one-track" in causes:
        longest = max(len(by[t]) for t in keep)
        candidates = [t for t in keep if len(by[t]) * 2 >= longest]
        keep = [min(candidates, key=lambda t: (median[t], t)) if "centre" in causes and mode == "mixed"
                else candidates[int(rng.integers(len(candidates)))]]
    (det / "detections_tracked.txt").write_text("".join(ln + "\n" for t in keep for ln in by[t]))
    (det / "lane_changes.txt").write_text("")
    return len(keep)


CAUSES = ("centre", "one-track", "short", "weak-lens")


def hard_record(root: Path, seed: int, index: int, mode: str = "mixed") -> tuple[bool, frozenset[str], list]:
    """One record under ``root``: (frames through the lens?, its causes, its drive files). ``mixed``:
    a random non-empty set of causes; ``single``: one cause, the record's index modulo 4."""
    rng = np.random.default_rng([seed, index])
    through_lens = bool(rng.random() < 0.75)
    if mode == "single":
        causes = frozenset([CAUSES[index % len(CAUSES)]])
    else:
        causes = frozenset(c for c in CAUSES if rng.random() < 0.5) or frozenset([CAUSES[int(rng.integers(4))]])
    drives = int(rng.integers(2, 5))
    frames = int(rng.integers(10, 21)) if "short" in causes else int(rng.integers(40, 101))
    lens = SynthConfig().distortion
    if "weak-lens" in causes:
        lens = tuple(c * float(rng.uniform(0.3, 0.5)) for c in lens)
    cfg = replace(SynthConfig(), distortion=lens, mp4_distorted=through_lens)
    out = root / f"case{index:03d}"
    generate(out, records=1, drives=drives, frames=frames, seed=seed * 1000 + index, config=cfg)
    files = prevention.find_drives(out)
    for f in files:
        keep_tracks(f.drive_dir, prevention.open_drive(f).intrinsics, causes, rng, mode)
    return through_lens, causes, files


def largest_shift(drive) -> float:
    """The most the lens moves any contour point of the drive (px); ``undistort.largest_shift``
    where this lcprep has it (an older checkout, run through PYTHONPATH, may not)."""
    if hasattr(undistort, "largest_shift"):
        return undistort.largest_shift(drive)
    pts = [c for t in drive.tracks.values() for c in t.contours if len(c)]
    if not pts:
        return 0.0
    a = np.concatenate(pts).astype(np.float64)
    return float(np.hypot(*(distort_points(drive.intrinsics, a) - a).T).max())


def roi_shift(drive, scale: float = 3.0) -> float:
    """The most the lens moves any pixel of the drive's x``scale`` ROI squares (clipped to the
    frame), px: how far from right an undecided drive's crops (cut as decoded) can be. The lens
    displacement grows with the radius here, so each square's largest is on its border (sampled
    every 4 px and at the corners)."""
    import cv2

    from lcprep.pipeline.roi import square_rois

    k = drive.intrinsics.camera_matrix  # the float maps (lcprep keeps them fixed-point, to 1/32 px)
    m1, m2 = cv2.initUndistortRectifyMap(k, drive.intrinsics.dist_coeffs, None, k, (drive.width, drive.height),
                                         cv2.CV_32FC1)
    grid_u, grid_v = np.meshgrid(np.arange(drive.width), np.arange(drive.height))
    disp = np.hypot(m1 - grid_u, m2 - grid_v)
    best = 0.0
    for t in drive.tracks.values():
        for r in square_rois(t.box, scale):
            x0, y0 = max(r.x, 0), max(r.y, 0)
            x1, y1 = min(r.x + r.side, drive.width) - 1, min(r.y + r.side, drive.height) - 1
            if x1 < x0 or y1 < y0:
                continue
            xs = np.unique(np.r_[np.arange(x0, x1 + 1, 4), x1])
            ys = np.unique(np.r_[np.arange(y0, y1 + 1, 4), y1])
            best = max(best, float(disp[[y0, y1]][:, xs].max()), float(disp[ys][:, [x0, x1]].max()))
    return best


def _plumb(decision) -> str:
    """The drive's plumb-line evidence, where the contours left it undecided (this lcprep has it)."""
    ev = getattr(decision, "plumb", None)
    if ev is None:
        return "-"
    return f"{ev.score:+.3f} ({ev.se:.3f}, {ev.segments})"


def outcome(decision, truth: bool) -> str:
    if not decision.decided:
        return "undecided"
    return "right" if decision.apply == truth else "wrong"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--records", type=int, default=24)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--mode", choices=("mixed", "single"), default="mixed",
                    help="mixed: each record a random set of the causes (the harsh mode); single: one cause each")
    ap.add_argument("--keep", type=Path, default=None, help="write the cases here (default: a temporary folder)")
    args = ap.parse_args()
    pooling = hasattr(prevention, "pool_by_record")
    alone: Counter = Counter()
    pooled: Counter = Counter()
    rescued = Counter()  # what pooling made of the drives undecided alone
    rows = []
    cpu = 0.0
    with tempfile.TemporaryDirectory() as tmp:
        root = args.keep or Path(tmp)
        for i in range(args.records):
            truth, causes, files = hard_record(root, args.seed, i, args.mode)
            drives = [prevention.open_drive(f) for f in files]
            t0 = time.process_time()
            own = [prevention.decide_undistort(d, "auto") for d in drives]
            cpu += time.process_time() - t0
            # what decide_undistort_drives (and lcprep build) does, without deciding each drive again
            rec = (prevention.pool_by_record([(d.name, prevention.record_key(d), a)
                                              for d, a in zip(drives, own, strict=True)])
                   if pooling else own)
            for d, a, p in zip(drives, own, rec, strict=True):
                alone[outcome(a, truth)] += 1
                pooled[outcome(p, truth)] += 1
                if not a.decided:
                    rescued[outcome(p, truth)] += 1
                rows.append((f"case{i:03d}", ",".join(sorted(causes)), d.name, d.n_frames, len(d.tracks),
                             "lens" if truth else "undistorted", f"{largest_shift(d):.2f}", f"{roi_shift(d):.2f}",
                             a.points, _plumb(a),
                             outcome(a, truth), outcome(p, truth) if pooling else "-"))
    print(f"{args.records} records ({args.mode}), {len(rows)} drives, seed {args.seed}; lcprep "
          f"{prevention.__name__} from {Path(prevention.__file__).parents[1]}; load {os.getloadavg()[0]:.2f}")
    print("| case | causes | drive | frames | tracks | mp4 | largest shift px | x3 ROI shift px | points >= 3 px "
          "| plumb-line score (se, segments) | alone | with its record |")
    print("|---|---|---|---:|---:|---|---:|---:|---:|---|---|---|")
    for r in rows:
        print("| " + " | ".join(str(v) for v in r) + " |")
    print()
    print("| decision | right | undecided | wrong |")
    print("|---|---:|---:|---:|")
    print(f"| each drive alone | {alone['right']} | {alone['undecided']} | {alone['wrong']} |")
    if pooling:
        print(f"| with its record's evidence | {pooled['right']} | {pooled['undecided']} | {pooled['wrong']} |")
        print(f"| of the {sum(rescued.values())} undecided alone | {rescued['right']} | {rescued['undecided']} | "
              f"{rescued['wrong']} |")
    final = [r for r in rows if r[-1 if pooling else -2] == "undecided"]
    print(f"\nstill undecided: {len(final)}; of them, every contour point moved by the lens by < 0.3 px: "
          f"{sum(float(r[6]) < 0.3 for r in final)}, < 1 px: {sum(float(r[6]) < 1.0 for r in final)}")
    lens = [r for r in final if r[5] == "lens"]
    print(f"of them mp4s through the lens (cut as decoded: wrong pixels): {len(lens)}; the lens moves every pixel of "
          f"their x3 ROIs by < 0.5 px: {sum(float(r[7]) < 0.5 for r in lens)}, < 1 px: "
          f"{sum(float(r[7]) < 1.0 for r in lens)}, < 2 px: {sum(float(r[7]) < 2.0 for r in lens)}; "
          f"the most: {max((float(r[7]) for r in lens), default=0.0):.2f} px")
    by_cause: dict[str, Counter] = {}
    for r in rows:
        by_cause.setdefault(r[1], Counter())[r[-1 if pooling else -2]] += 1
    print("\n| causes | drives | right | undecided | wrong |")
    print("|---|---:|---:|---:|---:|")
    for c, k in sorted(by_cause.items()):
        print(f"| {c} | {sum(k.values())} | {k['right']} | {k['undecided']} | {k['wrong']} |")
    self_cpu = resource.getrusage(resource.RUSAGE_SELF)
    print(f"\nauto's CPU per drive alone: {cpu / max(1, len(rows)) * 1e3:.0f} ms (process time); "
          f"whole script {self_cpu.ru_utime + self_cpu.ru_stime:.0f} s CPU")


if __name__ == "__main__":
    main()
