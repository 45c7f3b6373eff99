"""Time the planner on a full-length drive, and `lcprep verify` on a dataset of full-size samples.

Planner input: a hand-made Drive (no files) of --frames frames with about --vehicles vehicles in
view per frame, tracks of 20..600 frames with random 1..6-frame detection gaps, and one lane change
per --event-every frames; planned for TTE 0, 10, 20 with the default config.

Verify input: --samples samples of N=40 frames at S=112 (random pixels: JPEG q90 filmstrip +
uint8 flow npy, ~ the real member sizes), in shards of 64, with a manifest and samples.jsonl.
Figures: verify wall time, samples/s, MB/s, against the floor of hashing the same bytes and of
decoding the same samples (decode_sample) alone.

    .venv/bin/python benchmarks/bench_plan_verify.py                  # full size
    .venv/bin/python benchmarks/bench_plan_verify.py --frames 3000 --samples 64   # quick
"""

from __future__ import annotations

import argparse
import hashlib
import io
import os
import platform
import sys
import tarfile
import tempfile
import time
import tracemalloc
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from lcprep.config import BuildConfig  # noqa: E402
from lcprep.datasets.verify import verify  # noqa: E402
from lcprep.format.manifest import ShardEntry
from lcprep.format.names import shard_name
from lcprep.format.records import codecs_record, written_row
from lcprep.format.sample import NO_EVENT, decode_sample, encode_sample, quantise_flow  # noqa: E402
from lcprep.format.store import write_manifest
from lcprep.io import atomic_write_bytes  # noqa: E402
from lcprep.pipeline.plan import plan_drive  # noqa: E402
from lcprep.pipeline.windows import sample_key  # noqa: E402
from lcprep.prevention.model import CLASS_NAMES, Drive, DriveFiles, LaneChange, Track  # noqa: E402


def make_drive(n_frames: int, vehicles: int, event_every: int, seed: int = 0) -> Drive:
    rng = np.random.default_rng(seed)
    tracks: dict[int, Track] = {}
    # New tracks arrive so that about `vehicles` are in view: mean life 300 frames.
    starts = np.sort(rng.integers(0, n_frames, size=max(1, vehicles * n_frames // 300)))
    for tid, start in enumerate(starts, start=1):
        life = int(rng.integers(20, 600))
        frames = np.arange(start, min(n_frames, start + life), dtype=np.int32)
        keep = np.ones(len(frames), bool)
        for g in rng.integers(0, len(frames), size=max(0, len(frames) // 80)):
            keep[g : g + int(rng.integers(1, 7))] = False
        keep[0] = keep[-1] = True
        frames = frames[keep]
        box = np.stack([frames * 0.5, frames * 0 + 300.0, frames * 0.5 + 80, frames * 0 + 360.0], 1)
        box = box.astype(np.float32)
        tracks[tid] = Track(tid, 3, frames, box, box, np.ones(len(frames), np.float32), [])
    events = []
    spans = [(t, tr.first, tr.last) for t, tr in tracks.items()]
    for i, fe in enumerate(range(200, n_frames - 100, event_every)):
        alive = [t for t, a, b in spans if a + 60 <= fe <= b - 30]
        if alive:
            t = alive[int(rng.integers(0, len(alive)))]
            events.append(LaneChange(-1, t, 3 + i % 2, fe - 27, fe, fe + 27, 1, i + 1))
    files = DriveFiles("r1d1", 1, 1, Path("/bench/RECORD1/DRIVE1"), "web", None, None, None, None)
    return Drive(files, tracks, events, n_frames, 10.0, 1920, 600)


def bench_plan(args) -> dict:
    drive = make_drive(args.frames, args.vehicles, args.event_every)
    cfg = BuildConfig(ttes=(0, 10, 20))
    t0 = time.perf_counter()
    plan = plan_drive(drive, cfg)
    wall = time.perf_counter() - t0
    tracemalloc.start()
    plan_drive(drive, cfg)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    windows = sum(len(p.windows) for p in plan.values())
    skipped = sum(len(p.skipped) for p in plan.values())
    return {"tracks": len(drive.tracks), "events": len(drive.events), "windows": windows,
            "skipped": skipped, "wall_s": wall, "peak_mb": peak / 2**20}


def write_dataset(d: Path, n: int, per_shard: int = 64) -> None:
    cfg = BuildConfig()
    rng = np.random.default_rng(0)
    N, S = cfg.horizon, cfg.size
    rows, shards = [], []
    for si in range(0, n, per_shard):
        name = shard_name("train", si // per_shard)
        buf = io.BytesIO()
        with tarfile.open(fileobj=buf, mode="w", format=tarfile.USTAR_FORMAT) as tar:
            for i in range(si, min(n, si + per_shard)):
                # Smooth random frames compress like camera crops, not like noise.
                small = rng.integers(0, 256, (N, S // 8, S // 8, 3), dtype=np.uint8)
                rgb = np.repeat(np.repeat(small, 8, 1), 8, 2)
                flow = quantise_flow(rng.normal(0, 2, (N - 1, S, S, 2)).astype(np.float32), 20.0)
                key = sample_key(1, 1, i, None, 100 + i)
                meta = {
                    "key": key, "lcprep_version": "0.1.0",
                    "source": {"drive": "r1d1", "record": 1, "drive_index": 1, "video": "v.mp4"},
                    "track_id": i, "category": 3, "label": 0, "class_name": CLASS_NAMES[0], "tte": 20,
                    "horizon": N, "first_frame": 100 + i - N + 1, "last_frame": 100 + i,
                    "frames_to_event": -1, "event": dict(NO_EVENT), "split": "train", "roi_scale": 3, "size": S,
                    "boxes": [[1.0, 2.0, 3.0, 4.0]] * N, "roi_boxes": [[0.0, 0.0, 9.0, 9.0]] * N,
                    "padding_fraction": [0.0] * N, "interpolated": [False] * N, "n_frames": N,
                    "flow": {"algorithm": "farneback", "params": dict(cfg.flow.params), "bound": 20.0,
                             "clipped_fraction": 0.0},
                    "codecs": codecs_record(cfg), "jitter": 0,
                }
                members = encode_sample(key, rgb, flow, 0, meta, cfg.rgb_codec, cfg.flow_codec, cfg.jpeg_quality)
                for ext in sorted(k for k in members if k != "__key__"):
                    data = members[ext]
                    info = tarfile.TarInfo(f"{key}.{ext}")
                    info.size, info.mtime, info.mode = len(data), 0, 0o444
                    tar.addfile(info, io.BytesIO(data))
                rows.append(written_row(key, "train", 0, name))
        atomic_write_bytes(d / name, buf.getvalue())
        shards.append(ShardEntry.of_file(d / name, "train", min(n, si + per_shard) - si))
    write_manifest(d, config=cfg, scale=3, tte=20, inputs=[], shards=shards, rows=rows)


def bench_verify(args) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp) / "roi-x3" / "tte-20"
        d.mkdir(parents=True)
        write_dataset(d, args.samples)
        tars = sorted(d.glob("*.tar"))
        total = sum(p.stat().st_size for p in tars)
        t0 = time.perf_counter()
        for p in tars:
            hashlib.sha256(p.read_bytes()).hexdigest()
        t_hash = time.perf_counter() - t0
        t0 = time.perf_counter()
        for p in tars:
            with tarfile.open(p) as tar:
                group: dict[str, dict] = {}
                for info in tar:
                    k, ext = info.name.split(".", 1)
                    group.setdefault(k, {"__key__": k})[ext] = tar.extractfile(info).read()
            for raw in group.values():
                decode_sample(raw)
        t_decode = time.perf_counter() - t0
        t0 = time.perf_counter()
        report = verify(Path(tmp))
        t_verify = time.perf_counter() - t0
        assert report.ok, [str(f) for f in report.findings[:5]]
    return {"samples": args.samples, "mb": total / 2**20, "hash_s": t_hash, "decode_s": t_decode,
            "verify_s": t_verify}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=30000)
    ap.add_argument("--vehicles", type=int, default=8)
    ap.add_argument("--event-every", type=int, default=150)
    ap.add_argument("--samples", type=int, default=256)
    args = ap.parse_args()
    print(f"machine: {platform.machine()} {os.cpu_count()} cores, Python {platform.python_version()}")
    p = bench_plan(args)
    print("| drive frames | tracks | events | windows (3 TTEs) | skipped | plan wall | peak (tracemalloc) |")
    print("|---|---|---|---|---|---|---|")
    print(f"| {args.frames} | {p['tracks']} | {p['events']} | {p['windows']} | {p['skipped']} | "
          f"{p['wall_s']:.2f} s | {p['peak_mb']:.0f} MB |")
    v = bench_verify(args)
    print()
    print("| samples | shard MB | sha256 only | decode_sample only | lcprep verify | verify samples/s | verify MB/s |")
    print("|---|---|---|---|---|---|---|")
    print(f"| {v['samples']} | {v['mb']:.1f} | {v['hash_s']:.2f} s | {v['decode_s']:.2f} s | "
          f"{v['verify_s']:.2f} s | {v['samples'] / v['verify_s']:.0f} | {v['mb'] / v['verify_s']:.0f} |")


if __name__ == "__main__":
    main()
