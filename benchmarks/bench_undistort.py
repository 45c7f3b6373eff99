"""Lens undistortion: the build's CPU with --undistort on against off, and where regions stop paying.

    python benchmarks/bench_undistort.py [--frames 200] [--repeat 3] [--densities 8,24]
                                         [--crossover] [--decode] [--auto] [--interp] [--opencv DIR]

Default (build): for each traffic density (``SynthConfig.vehicles``: 8 is the synth default, 24
dense traffic), one synthetic raw drive (toolkit layout, raw Bayer video only) is built at x3,
TTE 20, one worker, OpenCV on one thread, each build in a fresh child process that reports the CPU
seconds of ``lcprep.build.local.build`` alone (``time.process_time``); best of ``--repeat``. Three
builds per density: ``off``; ``on`` (the extractor undistorts the ROIs' image parts, falling back
to the whole frame above ``FULL_FRAME_SHARE``); and ``on, whole frame`` (FULL_FRAME_SHARE = 0: the
whole frame of every decoded frame, as before regions). The shards of the two ``on`` builds must
be byte-identical (checked: sha256 of every shard).

``--crossover``: on one 1920x600 frame with the synthetic lens, CPU ms of the whole-frame remap
against the regions' remaps for regions covering a growing share of the frame (8 ROI-like squares,
overlapping, then a whole-height band), so FULL_FRAME_SHARE comes from a measurement.
``--decode``: decode against decode + whole-frame undistort per frame (``iter_frames``).
``--auto``: the ``--undistort auto`` decision of a raw, an undistorted mp4 and a distorted mp4.
``--interp``: crops of ``--undistort-interp linear`` against cubic on lossless filmstrips (x1..x4,
PSNR median / p5 / worst per scale); with ``--opencv DIR`` also against the cubic crops of DIR's
OpenCV (a 4.x: the toolkit's pixels); and, for scale, the default rgb.jpg (q90) against lossless.
The default build table has an ``on, cubic`` build too.
``--opencv DIR``: whole-frame undistortion of 10 frames of a synthetic raw drive with this OpenCV
and with the one installed in DIR (``pip install --target DIR opencv-python-headless==4.14.0.94``),
per kernel, with lcprep's fixed-point maps and with the toolkit's float maps: CPU ms per frame of
each, and how their frames differ (max |d|, share of equal values, PSNR).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT)]

CHILD = r"""
import json, sys, time
import cv2
cv2.setNumThreads(1)
from lcprep.build.local import build
from lcprep.config import BuildConfig
import lcprep.prevention.undistort as u
src, out, mode, share, interp, codec, scales = sys.argv[1:8]
if share != "-":
    u.FULL_FRAME_SHARE = float(share)
cfg = BuildConfig(scales=tuple(int(k) for k in scales.split(",")), ttes=(20,), undistort=mode,
                  undistort_interp=interp, rgb_codec=codec)
t = time.process_time()
w = time.perf_counter()
build([src], out, cfg, workers=1, progress=False)
print(json.dumps({"cpu": time.process_time() - t, "wall": time.perf_counter() - w}))
"""


def load() -> str:
    return " ".join(f"{v:.1f}" for v in os.getloadavg())


def shard_digests(out: Path) -> dict[str, str]:
    return {p.relative_to(out).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(out.rglob("*.tar"))}


def child_build(src: Path, out: Path, mode: str, share: str, interp: str = "linear", codec: str = "jpg",
                scales: str = "3", opencv: str | None = None) -> dict:
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(p for p in (opencv, str(ROOT)) if p)) if opencv else None
    res = subprocess.run([sys.executable, "-c", CHILD, str(src), str(out), mode, share, interp, codec, scales],
                         check=True, capture_output=True, text=True, cwd=ROOT, env=env)
    return json.loads(res.stdout.strip().splitlines()[-1])


def raw_drive(root: Path, frames: int, vehicles: float, seed: int) -> Path:
    from lcprep.synth import SynthConfig, generate

    (d,) = generate(root, drives=1, frames=frames, seed=seed, raw=True,
                    config=replace(SynthConfig(), vehicles=vehicles))
    (d.path / "video_camera1.mp4").unlink()  # raw only: the build reads the Bayer video
    return d.path


def coverage(src: Path) -> tuple[float, int]:
    """Mean share of the frame the x3 ROIs' image parts cover on frames with any, and such frames."""
    from lcprep.config import BuildConfig
    from lcprep.pipeline.plan import plan_drive
    from lcprep.pipeline.roi import square_rois
    from lcprep.prevention import open_drive
    from lcprep.prevention.undistort import disjoint_rects

    drive = open_drive(src)
    rects: dict[int, set] = {}
    for w in plan_drive(drive, BuildConfig(scales=(3,), ttes=(20,)))[20].windows:
        for f, r in zip(w.frames, square_rois(w.boxes, 3), strict=True):
            x0, y0 = max(r.x, 0), max(r.y, 0)
            x1, y1 = min(r.x + r.side, drive.width), min(r.y + r.side, drive.height)
            if x1 > x0 and y1 > y0:
                rects.setdefault(f, set()).add((x0, y0, x1, y1))
    shares = [sum((c - a) * (d - b) for a, b, c, d in disjoint_rects(sorted(rs))) / (drive.width * drive.height)
              for rs in rects.values()]
    return (sum(shares) / len(shares) if shares else 0.0), len(shares)


def bench_build(args) -> None:
    print(f"build: {args.frames}-frame raw drive, x3, TTE 20, 1 worker, OpenCV 1 thread, best of {args.repeat}")
    print(f"load average at start: {load()}")
    print("| traffic (vehicles) | frames with ROIs | mean share undistorted | off CPU s | on CPU s | "
          "on, whole frame CPU s | on, cubic CPU s | on / off | whole frame / off | cubic / off | shards equal |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|")
    with tempfile.TemporaryDirectory() as tmp:
        for vehicles in (float(v) for v in args.densities.split(",")):
            src = raw_drive(Path(tmp) / f"v{vehicles:g}", args.frames, vehicles, args.seed)
            share, n_frames = coverage(src)
            best: dict[str, float] = {}
            digests: dict[str, dict[str, str]] = {}
            for rep in range(args.repeat):
                for name, mode, full, interp in (("off", "off", "-", "linear"), ("on", "on", "-", "linear"),
                                                 ("whole", "on", "0", "linear"), ("cubic", "on", "-", "cubic")):
                    out = Path(tmp) / f"out-{vehicles:g}-{name}-{rep}"
                    r = child_build(src, out, mode, full, interp)
                    best[name] = min(best.get(name, float("inf")), r["cpu"])
                    digests.setdefault(name, shard_digests(out))
            same = digests["on"] == digests["whole"] and bool(digests["on"])
            print(f"| {vehicles:g} | {n_frames} | {share:.1%} | {best['off']:.2f} | {best['on']:.2f} | "
                  f"{best['whole']:.2f} | {best['cubic']:.2f} | **{best['on'] / best['off']:.2f}** | "
                  f"{best['whole'] / best['off']:.2f} | {best['cubic'] / best['off']:.2f} | "
                  f"{'yes' if same else 'NO'} |", flush=True)
    print(f"load average at end: {load()}")


def bench_crossover(args) -> None:
    import cv2
    import numpy as np

    from lcprep.prevention.undistort import disjoint_rects, region_undistorter, undistorter

    cv2.setNumThreads(1)
    from lcprep.prevention import open_drive
    from lcprep.synth import generate

    with tempfile.TemporaryDirectory() as tmp:  # the synthetic camera's lens, as a drive records it
        (d,) = generate(Path(tmp), drives=1, frames=12, seed=args.seed)
        lens = open_drive(d.path).intrinsics
    w, h = lens.width, lens.height
    img = np.random.default_rng(0).integers(0, 256, (h, w, 3), dtype=np.uint8)
    whole, regions = undistorter(lens, w, h), region_undistorter(lens, w, h)
    import lcprep.prevention.undistort as u

    u.FULL_FRAME_SHARE = 2.0  # never fall back: time the regions at every share

    def cpu_ms(fn, reps: int = 7) -> float:
        runs = []
        for _ in range(reps):
            t = time.process_time()
            fn()
            runs.append(time.process_time() - t)
        return min(runs) * 1e3

    t_whole = cpu_ms(lambda: whole(img))
    print(f"crossover: one 1920x600 frame, OpenCV {cv2.__version__} on 1 thread, CPU ms best of 7; "
          f"load average {load()}")
    print(f"whole-frame remap: {t_whole:.2f} ms")
    print("| regions | share of the frame | regions ms | regions / whole frame |")
    print("|---|---:|---:|---:|")
    for side in (100, 200, 300, 400, 500, 600):
        # 8 squares along the frame's middle, overlapping where they are wide (like ROIs of a row of vehicles).
        xs = np.linspace(0, w - side, 8).astype(int)
        rects = [(int(x), max(0, h // 2 - side // 2), int(x) + side, min(h, h // 2 + side // 2)) for x in xs]
        share = sum((c - a) * (d - b) for a, b, c, d in disjoint_rects(rects)) / (w * h)
        t = cpu_ms(lambda rects=rects: regions(img, rects))
        print(f"| 8 squares of {side} px | {share:.1%} | {t:.2f} | {t / t_whole:.2f} |", flush=True)
    for frac in (0.5, 0.7, 0.8, 0.85, 0.9, 0.95, 1.0):
        rects = [(0, 0, int(w * frac), h)]
        t = cpu_ms(lambda rects=rects: regions(img, rects))
        print(f"| one band, full height | {frac:.0%} | {t:.2f} | {t / t_whole:.2f} |", flush=True)


def bench_decode(args) -> None:
    from lcprep.prevention import iter_frames, open_drive
    from lcprep.synth import generate

    def per_frame(drive, undistort: bool) -> float:
        best = float("inf")
        for _ in range(args.repeat):
            t = time.process_time()
            n = sum(1 for _, f in iter_frames(drive, undistort=undistort) if f is not None)
            best = min(best, (time.process_time() - t) / n)
        return best * 1e3

    with tempfile.TemporaryDirectory() as tmp:
        (d,) = generate(Path(tmp) / "a", drives=1, frames=args.frames, seed=args.seed, raw=True)
        print(f"decode: {args.frames} frames of 1920x600, CPU ms/frame, best of {args.repeat}; load {load()}")
        print("| video | decode ms/frame | decode + undistort ms/frame | undistort alone |")
        print("|---|---:|---:|---:|")
        for name, drive in (("raw (BayerBG)", open_drive(d.path, video=d.path / "video_camera1.raw")),
                            ("mp4 (mp4v)", open_drive(d.path))):
            next(iter_frames(drive, 0, 1, undistort=True))  # build the maps once (cached)
            a, b = per_frame(drive, False), per_frame(drive, True)
            print(f"| {name} | {a:.2f} | {b:.2f} | {b - a:.2f} |", flush=True)


def bench_auto(args) -> None:
    from lcprep.prevention import decide_undistort, open_drive
    from lcprep.prevention.undistort import format_decision
    from lcprep.synth import SynthConfig, generate

    with tempfile.TemporaryDirectory() as tmp:
        (d,) = generate(Path(tmp) / "a", drives=1, frames=args.frames, seed=args.seed, raw=True)
        (dd,) = generate(Path(tmp) / "b", drives=1, frames=args.frames, seed=args.seed,
                         config=replace(SynthConfig(), mp4_distorted=True))
        print("| video | auto decision |")
        print("|---|---|")
        for name, drive in (("mp4 written undistorted", open_drive(d.path)),
                            ("mp4 written distorted", open_drive(dd.path)),
                            ("raw", open_drive(d.path, video=d.path / "video_camera1.raw"))):
            print(f"| {name} | {format_decision(decide_undistort(drive, 'auto').to_dict())} |")


OTHER = r"""
import sys, time, numpy as np, cv2
cv2.setNumThreads(1)
from lcprep.prevention import iter_frames, open_drive
from lcprep.prevention.undistort import INTERPOLATIONS, _maps
d = open_drive(sys.argv[1], video=sys.argv[1] + "/video_camera1.raw")
frames = [f for _, f in iter_frames(d, 0, 10)]
kernel, maps = INTERPOLATIONS[sys.argv[3]], sys.argv[4]
k = d.intrinsics.camera_matrix
m1, m2 = (_maps(d.intrinsics, d.width, d.height) if maps == "fixed" else  # lcprep's
          cv2.initUndistortRectifyMap(k, d.intrinsics.dist_coeffs, None, k, (d.width, d.height), cv2.CV_32FC1))
cv2.remap(frames[0], m1, m2, kernel)
t = time.process_time()
out = np.stack([cv2.remap(f, m1, m2, kernel) for f in frames])
ms = (time.process_time() - t) / len(frames) * 1e3
np.save(sys.argv[2], out)
print(cv2.__version__, ms)
"""


def bench_opencv(args) -> None:
    import numpy as np

    print(f"whole-frame undistortion of 10 synthetic raw frames (1920x600), CPU ms/frame, 1 thread; load {load()}")
    print("maps: float = the toolkit's call (CV_32FC1); fixed = lcprep's (convertMaps to CV_16SC2)")
    print("| kernel | maps | OpenCV A | ms/frame | OpenCV B | ms/frame | max abs d | values equal | PSNR dB |")
    print("|---|---|---|---:|---|---:|---:|---:|---:|")
    with tempfile.TemporaryDirectory() as tmp:
        src = raw_drive(Path(tmp) / "d", 12, 8.0, args.seed)
        for kernel in ("linear", "cubic"):
            for maps in ("fixed", "float"):
                runs = []
                for path in ("", args.opencv):
                    env = dict(os.environ, PYTHONPATH=os.pathsep.join(p for p in (path, str(ROOT)) if p))
                    out = Path(tmp) / f"u{len(runs)}.npy"
                    r = subprocess.run([sys.executable, "-c", OTHER, str(src), str(out), kernel, maps], check=True,
                                       capture_output=True, text=True, env=env, cwd=ROOT)
                    version, ms = r.stdout.split()
                    runs.append((version, float(ms), np.load(out).astype(np.int16)))
                (va, ma, a), (vb, mb, b) = runs
                d = np.abs(a - b)
                mse = float((d.astype(np.float64) ** 2).mean())
                psnr = "inf" if mse == 0 else f"{10 * np.log10(255.0 ** 2 / mse):.1f}"
                print(f"| {kernel} | {maps} | {va} | {ma:.2f} | {vb} | {mb:.2f} | {int(d.max())} | "
                      f"{float((d == 0).mean()):.2%} | {psnr} |", flush=True)


def filmstrips(ds: Path) -> dict:
    """Every sample's RGB filmstrip (rgb.png, or rgb.jpg decoded) of a dataset, by key."""
    import tarfile

    import cv2
    import numpy as np

    out = {}
    for shard in sorted(ds.glob("*.tar")):
        with tarfile.open(shard) as tar:
            for m in tar:
                if m.name.endswith((".rgb.png", ".rgb.jpg")):
                    data = np.frombuffer(tar.extractfile(m).read(), np.uint8)
                    out[m.name.split(".", 1)[0]] = cv2.imdecode(data, cv2.IMREAD_UNCHANGED)
    return out


def psnr_stats(a: dict, b: dict) -> str:
    import numpy as np

    assert sorted(a) == sorted(b) and a, "the two builds hold other samples"
    db = []
    for k in a:
        mse = float(np.mean((a[k].astype(np.float64) - b[k].astype(np.float64)) ** 2))
        db.append(float("inf") if mse == 0 else 10 * np.log10(255.0 ** 2 / mse))
    v = np.array(db)
    return f"{np.median(v):.1f} / {np.percentile(v, 5):.1f} / {v.min():.1f}"


def bench_interp(args) -> None:
    """Crops of --undistort-interp linear against cubic (this OpenCV, and the toolkit's where
    --opencv DIR holds a 4.x), on lossless filmstrips (rgb.png), per ROI scale."""
    scales = "1,2,3,4"
    print(f"crops, {args.frames}-frame raw drive, TTE 20, rgb.png (lossless), PSNR dB median / p5 / worst over "
          f"samples; load {load()}")
    # The last column is the scale of it all: what the default rgb.jpg (quality 90) does to the same
    # linear crops.
    cols = ["linear vs cubic (this OpenCV)"]
    if args.opencv:
        cols += ["linear vs the toolkit's cubic (OpenCV in DIR)", "cubic vs the toolkit's cubic"]
    cols += ["rgb.jpg (q90) vs lossless, linear"]
    print("| traffic (vehicles) | ROI | samples | " + " | ".join(cols) + " |")
    print("|---|---|---:|" + "---|" * len(cols))
    with tempfile.TemporaryDirectory() as tmp:
        for vehicles in (float(v) for v in args.densities.split(",")):
            src = raw_drive(Path(tmp) / f"v{vehicles:g}", args.frames, vehicles, args.seed)
            outs = {}
            for name, interp, opencv, codec in (("cubic", "cubic", None, "png"), ("linear", "linear", None, "png"),
                                                ("toolkit", "cubic", args.opencv, "png"),
                                                ("jpg", "linear", None, "jpg")):
                if opencv is None and name == "toolkit":
                    continue
                outs[name] = Path(tmp) / f"out-{vehicles:g}-{name}"
                child_build(src, outs[name], "on", "-", interp, codec, scales, opencv)
            for k in scales.split(","):
                got = {n: filmstrips(o / f"roi-x{k}" / "tte-20") for n, o in outs.items()}
                row = [psnr_stats(got["linear"], got["cubic"])]
                if "toolkit" in got:
                    row += [psnr_stats(got["linear"], got["toolkit"]), psnr_stats(got["cubic"], got["toolkit"])]
                row += [psnr_stats(got["jpg"], got["linear"])]
                print(f"| {vehicles:g} | x{k} | {len(got['cubic'])} | " + " | ".join(row) + " |", flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=200)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--densities", default="8,24", help="SynthConfig.vehicles of each drive")
    ap.add_argument("--crossover", action="store_true")
    ap.add_argument("--decode", action="store_true")
    ap.add_argument("--auto", action="store_true")
    ap.add_argument("--opencv", metavar="DIR", help="compare with the OpenCV installed in DIR")
    ap.add_argument("--interp", action="store_true",
                    help="crops of --undistort-interp linear against cubic (and, with --opencv DIR, the toolkit's)")
    args = ap.parse_args()
    import cv2

    print(f"machine: {platform.machine()} {os.cpu_count()} cpus, python {platform.python_version()}, "
          f"opencv {cv2.__version__}")
    if args.crossover:
        bench_crossover(args)
    if args.decode:
        bench_decode(args)
    if args.auto:
        bench_auto(args)
    if args.interp:
        bench_interp(args)
    elif args.opencv:
        bench_opencv(args)
    if not (args.crossover or args.decode or args.auto or args.opencv or args.interp):
        bench_build(args)


if __name__ == "__main__":
    main()
