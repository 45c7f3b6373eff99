"""Tiny lcprep-format datasets for lctrain tests, written with lcprep.format.sample.encode_sample.

Classes carry a visible, flip-consistent signal, so a model can learn them and a horizontal flip
of an LLC sample is exactly an RLC sample:

- RGB: a bright vertical bar at the centre (NLC), in the left quarter (LLC) or the mirrored
  position in the right quarter (RLC), over a grey noisy background;
- flow: x = +v in the bar's columns (LLC), x = -v in the mirrored columns (RLC), nothing (NLC),
  plus noise.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

import numpy as np
import webdataset as wds

from lcprep.format.sample import NO_EVENT, encode_sample, quantise_flow

CLASSES = ["NLC", "LLC", "RLC"]
BOUND = 20.0


def pattern(label: int, n_frames: int, size: int, rng: np.random.Generator, noise: float = 8.0,
            v: float = 2.0, flow_noise: float = 0.1, bar: float = 230.0,
            cue_prob: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """rgb (N, S, S, 3) uint8 and flow (N-1, S, S, 2) float32 pixels for one sample of ``label``.

    With probability 1 - cue_prob a lane-change sample carries the NLC pattern (no cue at all),
    which caps what any model can reach: a known ceiling for studies.
    """
    rgb = np.clip(rng.normal(96, noise, size=(n_frames, size, size, 3)), 0, 255).astype(np.float32)
    cue = label if cue_prob >= 1.0 or rng.random() < cue_prob else 0
    q = size // 8
    x0, x1 = {0: (size // 2 - q // 2, size // 2 - q // 2 + q), 1: (q, 2 * q), 2: (size - 2 * q, size - q)}[cue]
    rgb[:, :, x0:x1, :] = np.clip(rgb[:, :, x0:x1, :] + (bar - 96), 0, 255) if bar < 230 else bar
    flow = rng.normal(0, flow_noise, size=(n_frames - 1, size, size, 2)).astype(np.float32)
    # Flow x moves in the bar's columns: +v for LLC, -v (mirrored columns) for RLC. A half-image
    # step would not do: after per-field mean subtraction +v left and -v right look the same.
    if cue == 1:
        flow[:, :, x0:x1, 0] += v
    elif cue == 2:
        flow[:, :, x0:x1, 0] -= v
    return rgb.astype(np.uint8), flow


def codecs_meta(rgb_codec: str = "jpg", flow_codec: str = "npy") -> dict:
    """The sample json's ``codecs`` block, as the build writes it (schemas/sample.schema.json)."""
    return {"rgb": {"member": f"rgb.{rgb_codec}", "codec": rgb_codec, "layout": rgb_codec, "lossy": rgb_codec == "jpg"},
            "flow": {"member": f"flow.{flow_codec}", "codec": flow_codec, "layout": flow_codec, "lossy": False}}


def sample_meta(key: str, label: int, split: str, n_frames: int, size: int, last: int, tte: int = 20,
                rgb_codec: str = "jpg", flow_codec: str = "npy") -> dict:
    first = last - n_frames + 1
    box = [40.0, 40.0, 80.0, 80.0]
    event = NO_EVENT if label == 0 else {"type": 2 + label, "type_name": CLASSES[label], "f0": last, "fe": last + tte,
                                     "ff": last + tte + 10, "blinker": 0, "id_l": 0}
    return {
        "key": key, "lcprep_version": "test", "source": {"drive": "r1d1", "record": 1, "drive_index": 1,
                                                         "video": "video_camera1.mp4"},
        "track_id": int(key.split("-v")[1][:6]), "category": 3, "label": label, "class_name": CLASSES[label],
        "tte": tte, "horizon": n_frames, "first_frame": first, "last_frame": last,
        "frames_to_event": -1 if label == 0 else tte, "event": event, "split": split, "roi_scale": 3,
        "size": size, "boxes": [box] * n_frames, "roi_boxes": [[0.0, 0.0, 120.0, 120.0]] * n_frames,
        "padding_fraction": [0.0] * n_frames, "interpolated": [False] * n_frames, "n_frames": n_frames,
        "flow": {"algorithm": "farneback", "params": {}, "bound": BOUND, "clipped_fraction": 0.0},
        "codecs": codecs_meta(rgb_codec, flow_codec), "jitter": 0, "other_events": [0] * n_frames,
        "other_event_types": [0] * n_frames,  # informational only
    }


def write_dataset(
    root: str | Path,
    n_train: int = 24,
    n_val: int = 12,
    train_shards: int = 4,
    val_shards: int = 2,
    horizon: int = 20,
    size: int = 112,
    seed: int = 0,
    labels: list[int] | None = None,
    rgb_codec: str = "jpg",
    flow_codec: str = "npy",
    pattern_kw: dict | None = None,
) -> Path:
    """Write ROOT/{train,val}-NNNNNN.tar + manifest.json; labels cycle 0,1,2 unless given."""
    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    shards, splits = [], {}
    track = 0
    for split, n, k in (("train", n_train, train_shards), ("val", n_val, val_shards)):
        counts = dict.fromkeys(CLASSES, 0)
        per = [n // k + (1 if i < n % k else 0) for i in range(k)] if k else []
        for s, count in enumerate(per):
            name = f"{split}-{s:06d}.tar"
            path = root / name
            with open(path, "wb") as f, wds.TarWriter(f, mtime=0) as w:
                for _ in range(count):
                    label = labels[track % len(labels)] if labels else track % 3
                    key = f"r1d1-v{track:06d}-e{'n' if label == 0 else f'{track + 100:06d}'}-f{track + 50:06d}"
                    rgb, flow = pattern(label, horizon, size, rng, **(pattern_kw or {}))
                    meta = sample_meta(key, label, split, horizon, size, track + 50, rgb_codec=rgb_codec,
                                       flow_codec=flow_codec)
                    w.write(encode_sample(key, rgb, quantise_flow(flow, BOUND), label, meta, rgb_codec=rgb_codec,
                                         flow_codec=flow_codec))
                    counts[CLASSES[label]] += 1
                    track += 1
            data = path.read_bytes()
            shards.append({"file": name, "split": split, "samples": count, "bytes": len(data),
                           "sha256": hashlib.sha256(data).hexdigest()})
        splits[split] = {"samples": n, "shards": k, "classes": counts}
    manifest = {
        "format": "lcprep-dataset", "format_version": 1, "dataset": "roi-x3/tte-20", "roi_scale": 3, "tte": 20,
        "horizon": horizon, "size": size, "classes": CLASSES,
        "config": {"scales": [3], "ttes": [20], "horizon": horizon, "size": size, "split_by": "track",
                   "val_fraction": 0.3, "seed": seed, "flow": {}},
        "config_fingerprint": "0" * 64,
        "versions": {"lcprep": "test", "python": "3", "numpy": "2", "opencv": "4", "webdataset": "0"},
        "inputs": [],
        "flow": {"algorithm": "farneback", "params": {}, "bound": BOUND, "dtype": "uint8",
                 "quantisation": "q = clip(round(v / bound * 127) + 128, 1, 255)",
                 "computed_at": "size x size grey crops", "lossy": True},
        "codecs": codecs_meta(rgb_codec, flow_codec),
        "splits": splits, "shards": shards, "skipped": {},
        "samples_index": {"file": "samples.jsonl", "bytes": 0, "sha256": hashlib.sha256(b"").hexdigest()},
        "total_samples": n_train + n_val,
    }
    tmp = root / "manifest.json.tmp"
    tmp.write_text(json.dumps(manifest, indent=1, sort_keys=True))
    os.replace(tmp, root / "manifest.json")
    return root
