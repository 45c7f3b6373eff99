"""The naive per-window extractor, as published PREVENTION preprocessing scripts do it.

For every dataset (scale, TTE) and every planned window: seek the video to the window's first
frame, decode its N frames, crop each at the scale, compute the N-1 flow fields, encode the sample
and append it to the dataset's tar. Nothing is shared between windows, scales or TTEs. It uses the
same planner, ROI, flow and sample encoding as ``lcprep build``, so the only difference measured
is the one-pass extraction. (The published scripts also reopen the video per clip; this keeps one
capture open per drive, which favours the naive side.)

    python benchmarks/naive_extractor.py DRIVE_ROOT OUT --roi 1,2,3,4 --tte 0,10,20 --horizon 40
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import cv2
import numpy as np

from lcprep.build import load_drives
from lcprep.config import BuildConfig
from lcprep.format.names import dataset_name
from lcprep.format.sample import encode_sample
from lcprep.pipeline.extract import Extracted
from lcprep.pipeline.flow import flow_function, quantise
from lcprep.pipeline.meta import sample_meta
from lcprep.pipeline.pack import write_tar
from lcprep.pipeline.plan import plan_drives
from lcprep.pipeline.roi import crop, square_roi
from lcprep.pipeline.units import UnitSpec


def naive_build(sources: list[Path], out: Path, config: BuildConfig) -> dict:
    drives = load_drives(sources, config)
    plans, _ = plan_drives([s.drive for s in drives], config)
    flow_fn = flow_function(config.flow)
    stats = {"windows": 0, "frames_decoded": 0, "flows": 0, "seeks": 0}
    t0 = time.perf_counter()
    for scale in config.scales:
        for tte in config.ttes:
            folder = out / dataset_name(scale, tte)
            folder.mkdir(parents=True, exist_ok=True)
            samples = []
            for s in drives:
                drive = s.drive
                spec = UnitSpec("naive", drive, 0, 0, (), config, tuple(
                    (e.id_d, e.fe, e.type, e.id_l) for e in drive.events), str(out))
                cap = cv2.VideoCapture(str(drive.files.video))
                for w in plans[drive.name][tte].windows:
                    cap.set(cv2.CAP_PROP_POS_FRAMES, w.first + drive.frame_offset)
                    stats["seeks"] += 1
                    bgr, rois, pads = [], [], []
                    for i in range(len(w.frames)):
                        ok, frame = cap.read()
                        if not ok:
                            raise RuntimeError(f"{drive.files.video}: cannot read frame {w.first + i}")
                        stats["frames_decoded"] += 1
                        r = square_roi(w.boxes[i], scale)
                        bgr.append(crop(frame, r, config.size))
                        rois.append(r)
                        pads.append(r.padding_fraction(frame.shape[1], frame.shape[0]))
                    grey = [cv2.cvtColor(b, cv2.COLOR_BGR2GRAY) for b in bgr]
                    fields = [quantise(flow_fn(a, b), config.flow.bound)
                              for a, b in zip(grey[:-1], grey[1:], strict=True)]
                    stats["flows"] += len(fields)
                    ex = Extracted(w, scale, np.ascontiguousarray(np.stack(bgr)[..., ::-1]),
                                   np.stack([q for q, _ in fields]), sum(c for _, c in fields), rois, pads)
                    n_values = (len(w.frames) - 1) * 2 * config.size**2
                    meta = sample_meta(ex, spec.config, spec.drive.files, spec.event_ids, ex.clipped / n_values)
                    enc = encode_sample(w.key, ex.rgb, ex.flow_codes, w.label, meta,
                                        config.rgb_codec, config.flow_codec, config.jpeg_quality)
                    samples.append((w.key, [(k, v) for k, v in enc.items() if k != "__key__"]))
                    stats["windows"] += 1
                cap.release()
            with open(folder / "all.tar", "wb") as f:
                write_tar(f, samples)
    stats["seconds"] = time.perf_counter() - t0
    return stats


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("src", type=Path)
    ap.add_argument("out", type=Path)
    ap.add_argument("--roi", default="1,2,3,4")
    ap.add_argument("--tte", default="0,10,20")
    ap.add_argument("--horizon", type=int, default=40)
    a = ap.parse_args()
    cv2.setNumThreads(1)
    cfg = BuildConfig(scales=tuple(int(x) for x in a.roi.split(",")), ttes=tuple(int(x) for x in a.tte.split(",")),
                      horizon=a.horizon)
    print(naive_build([a.src], a.out, cfg))


if __name__ == "__main__":
    main()
