"""Bytes and decode time per sample of the candidate member codecs, on real crops of a drive.

Builds one lossless dataset (rgb.npy, flow.npy) of a synthetic drive with ``lcprep.build.local``, decodes
its samples back to arrays, then re-encodes each sample with every candidate and times decoding
it back to arrays the way a trainer does (``lcprep.format.sample``, OpenCV):

    rgb:  npy | per-frame JPEG (measured only: N members) | JPEG filmstrip | PNG filmstrip
    flow: npy (uint8 codes) | PNG filmstrip (uint8 codes)

    python benchmarks/bench_codecs.py [DRIVE_ROOT] [--limit 64] [--write-docs]

Without DRIVE_ROOT a 1,500-frame 1920x600 drive is written with benchmarks/longdrive.py.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import tarfile
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from longdrive import write_long_drive  # noqa: E402

from lcprep.build import build  # noqa: E402
from lcprep.config import BuildConfig  # noqa: E402
from lcprep.format.sample import (
    decode_flow_codes,
    decode_rgb,
    decode_sample,
    encode_flow_codes,
    encode_rgb,
)


def load_samples(root: Path, limit: int, work: Path) -> list:
    cfg = BuildConfig(scales=(3,), ttes=(20,), horizon=40, rgb_codec="npy", flow_codec="npy", min_shards=1)
    out = work / "lossless"
    build([root], out, cfg, workers=1)
    samples = []
    for shard in sorted((out / "roi-x3" / "tte-20").glob("*.tar")):
        with tarfile.open(shard) as tar:
            raw: dict = {}
            for m in tar:
                key, member = m.name.split(".", 1)
                if raw and raw["__key__"] != key:
                    samples.append(decode_sample(raw))
                    raw = {}
                raw["__key__"] = key
                raw[member] = tar.extractfile(m).read()
            if raw:
                samples.append(decode_sample(raw))
    return samples[:limit]


def per_frame_jpeg(rgb: np.ndarray, quality: int) -> list[bytes]:
    return [cv2.imencode(".jpg", f[..., ::-1], [cv2.IMWRITE_JPEG_QUALITY, quality])[1].tobytes() for f in rgb]


def psnr(a: np.ndarray, b: np.ndarray) -> float:
    mse = float(np.mean((a.astype(np.float64) - b.astype(np.float64)) ** 2))
    return float("inf") if mse == 0 else 10 * np.log10(255.0**2 / mse)


def timed(fn, reps: int = 3) -> float:
    best = float("inf")
    for _ in range(reps):
        t = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t)
    return best


def measure(samples: list, quality: int) -> list[dict]:
    rows = []
    n = len(samples)
    codes = [
        np.clip(np.rint(s.flow * (127 / s.meta["flow"]["bound"])) + 128, 1, 255).astype(np.uint8) for s in samples
    ]

    def rgb_row(name, enc, dec, lossy):
        blobs = [enc(s.rgb) for s in samples]
        size = sum(sum(len(b) for b in x) if isinstance(x, list) else len(x) for x in blobs) / n
        sec = timed(lambda: [dec(b, s.rgb.shape[0]) for b, s in zip(blobs, samples, strict=True)])
        back = [dec(b, s.rgb.shape[0]) for b, s in zip(blobs, samples, strict=True)]
        q = np.mean([psnr(s.rgb, x) for s, x in zip(samples, back, strict=True)]) if lossy else None
        rows.append({"stream": "rgb", "candidate": name, "bytes": size, "ms": 1000 * sec / n,
                     "lossy": lossy, "psnr": q})

    rgb_row("npy (N,S,S,3) uint8", lambda r: encode_rgb(r, "npy")[1], lambda b, n_: decode_rgb("npy", b, n_), False)
    rgb_row(
        f"per-frame JPEG q{quality} (N members)",
        lambda r: per_frame_jpeg(r, quality),
        lambda bs, n_: np.stack([cv2.imdecode(np.frombuffer(b, np.uint8), cv2.IMREAD_COLOR)[..., ::-1] for b in bs]),
        True,
    )
    rgb_row(
        f"JPEG filmstrip q{quality}",
        lambda r: encode_rgb(r, "jpg", quality)[1],
        lambda b, n_: decode_rgb("jpg", b, n_),
        True,
    )
    rgb_row("PNG filmstrip", lambda r: encode_rgb(r, "png")[1], lambda b, n_: decode_rgb("png", b, n_), False)
    for name, codec in (("npy (N-1,S,S,2) uint8", "npy"), ("PNG filmstrip (uint8 codes)", "png")):
        blobs = [encode_flow_codes(c, codec)[1] for c in codes]
        size = sum(len(b) for b in blobs) / n
        sec = timed(lambda blobs=blobs, codec=codec: [decode_flow_codes(codec, b, c.shape[0])
                                                      for b, c in zip(blobs, codes, strict=True)])
        rows.append({"stream": "flow", "candidate": name, "bytes": size, "ms": 1000 * sec / n, "lossy": False,
                     "psnr": None})
    return rows


def table(rows: list[dict]) -> str:
    out = [
        "| stream | candidate | bytes/sample | decode ms/sample | lossless | PSNR dB |",
        "|---|---|---:|---:|---|---:|",
    ]
    for r in rows:
        p = "" if r["psnr"] is None else f"{r['psnr']:.1f}"
        out.append(
            f"| {r['stream']} | {r['candidate']} | {r['bytes'] / 1024:,.1f} KiB | {r['ms']:.2f} | "
            f"{'no' if r['lossy'] else 'yes'} | {p} |"
        )
    return "\n".join(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("root", nargs="?", type=Path)
    ap.add_argument("--limit", type=int, default=64)
    ap.add_argument("--quality", type=int, default=90)
    ap.add_argument("--json", type=Path, help="also write the rows as JSON here")
    a = ap.parse_args()
    cv2.setNumThreads(1)
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        root = a.root or write_long_drive(work / "drive", 1500, track_frames=150, overlap=3).parents[1]
        samples = load_samples(root, a.limit, work)
    shape = samples[0].rgb.shape
    rows = measure(samples, a.quality)
    print(f"{len(samples)} samples of {shape[0]} frames at {shape[1]}x{shape[2]} (ROI x3, TTE 20); "
          f"{platform.machine()}, Python {platform.python_version()}, OpenCV {cv2.__version__}, 1 thread")
    print(table(rows))
    if a.json:
        a.json.write_text(json.dumps(rows, indent=2))


if __name__ == "__main__":
    main()
