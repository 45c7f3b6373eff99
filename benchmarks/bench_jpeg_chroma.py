"""rgb.jpg chroma subsampling: 4:2:0 (libjpeg's default) against 4:4:4, on the turn indicators.

The amber turn indicator is the appearance cue of a lane change, and 4:2:0 halves the colour
resolution of a 112 px crop. For every lane change with blinker = 1 of a synthetic drive this
renders the ideal frames (no video codec in between), cuts the vehicle's x3 ROI exactly as the
build does (``lcprep.roi``), and encodes the window (16 frames ending at fe) as the build's JPEG
filmstrip with each sampling. It reports bytes per sample and the PSNR of the decoded crops against
the uncompressed ones on the indicator regions (the lamps' boxes mapped into the crop, lit frames
only), over all channels and on the chroma (Cr, Cb) alone, plus the PSNR of the whole crop.

    python benchmarks/bench_jpeg_chroma.py [--frames 400] [--seed 0] [--quality 90]
"""

from __future__ import annotations

import argparse
import platform

import cv2
import numpy as np

from lcprep.pipeline.roi import crop, square_roi
from lcprep.synth import SynthConfig
from lcprep.synth.detect import detect
from lcprep.synth.render import Renderer, lamp_boxes
from lcprep.synth.scenario import plan_drive

SAMPLING = {"4:2:0": cv2.IMWRITE_JPEG_SAMPLING_FACTOR_420, "4:4:4": cv2.IMWRITE_JPEG_SAMPLING_FACTOR_444}
SIZE, SCALE, HORIZON = 112, 3, 16


def psnr(a: np.ndarray, b: np.ndarray) -> float:
    mse = float(np.mean((a.astype(np.float64) - b.astype(np.float64)) ** 2))
    return 99.0 if mse == 0 else 10 * np.log10(255.0**2 / mse)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=400)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--drives", type=int, default=2)
    ap.add_argument("--quality", type=int, default=90)
    args = ap.parse_args()

    sizes = {k: 0 for k in SAMPLING}
    ind: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {k: [] for k in SAMPLING}
    whole = {k: [] for k in SAMPLING}
    samples = 0
    for d in range(1, args.drives + 1):
        scn = plan_drive(args.seed, 1, d, SynthConfig(frames=args.frames))
        truth = detect(scn)
        r = Renderer(scn)
        by_index = {v.index: v for v in scn.vehicles}
        for e in truth.events:
            if not e.blinker:
                continue
            t = truth.tracks[e.id_d]
            v = by_index[truth.track_vehicle[e.id_d]]
            frames = [f for f in range(e.fe - HORIZON + 1, e.fe + 1) if f in set(t.frames.tolist())]
            if len(frames) < HORIZON:
                continue
            crops, masks = [], []
            left, right = v.indicators(np.array(frames), scn.fps)
            for k, f in enumerate(frames):
                box = t.box[t.frames.tolist().index(f)]
                roi = square_roi(box, SCALE)
                crops.append(crop(r.frame(f), roi, SIZE))
                mask = np.zeros((SIZE, SIZE), bool)
                s = SIZE / roi.side
                for name, lit in (("ind_l", left[k]), ("ind_r", right[k])):
                    lb = lamp_boxes(scn, v, f).get(name)
                    if lit and lb is not None:
                        u0, v0, u1, v1 = ((lb[0] - roi.x) * s, (lb[1] - roi.y) * s,
                                          (lb[2] - roi.x) * s, (lb[3] - roi.y) * s)
                        mask[max(0, int(np.floor(v0))):int(np.ceil(v1)),
                             max(0, int(np.floor(u0))):int(np.ceil(u1))] = True
                masks.append(mask)
            strip = np.concatenate(crops, axis=0)
            mstrip = np.concatenate(masks, axis=0)
            if not mstrip.any():
                continue
            samples += 1
            for name, flag in SAMPLING.items():
                ok, buf = cv2.imencode(".jpg", strip, [cv2.IMWRITE_JPEG_QUALITY, args.quality,
                                                       cv2.IMWRITE_JPEG_SAMPLING_FACTOR, flag])
                assert ok
                sizes[name] += len(buf)
                dec = cv2.imdecode(buf, cv2.IMREAD_COLOR)
                ind[name].append((strip[mstrip], dec[mstrip]))
                whole[name].append(psnr(strip, dec))

    print(f"machine: {platform.machine()} {platform.processor() or ''} python {platform.python_version()} "
          f"opencv {cv2.__version__}")
    print(f"{samples} samples (lane changes with blinker = 1, {HORIZON} frames ending at fe, x{SCALE}, "
          f"{SIZE} px, JPEG q{args.quality}); {args.drives} drives x {args.frames} frames, seed {args.seed}")
    print("| sampling | bytes/sample | PSNR indicator (BGR) dB | PSNR indicator (Cr, Cb) dB | PSNR whole crop dB |")
    print("|---|---:|---:|---:|---:|")
    for name in SAMPLING:
        ref = np.concatenate([a for a, _ in ind[name]])
        got = np.concatenate([b for _, b in ind[name]])
        ycc_r = cv2.cvtColor(ref.reshape(-1, 1, 3), cv2.COLOR_BGR2YCrCb)[..., 1:]
        ycc_g = cv2.cvtColor(got.reshape(-1, 1, 3), cv2.COLOR_BGR2YCrCb)[..., 1:]
        print(f"| {name} | {sizes[name] / max(samples, 1):,.0f} | {psnr(ref, got):.2f} | "
              f"{psnr(ycc_r, ycc_g):.2f} | {np.mean(whole[name]):.2f} |")


if __name__ == "__main__":
    main()
