"""MCAP export and preview speed: frames/s for a drive, samples/s for a dataset, sheets/s.

Usage (defaults make their own synthetic input under a temp folder)::

    python benchmarks/bench_mcap.py                          # lcprep synth 1 drive x 300 frames, build x3 tte 20,
                                                             # horizon 40
    python benchmarks/bench_mcap.py --drive D --dataset S    # measure on existing data

Each figure is the best of ``--repeat`` runs (wall clock, one process). The drive figure is
end to end (decode + JPEG + annotations + zstd write); ``decode only`` is the floor the video
decoder sets, measured on the same frames.
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import tempfile
import time
from pathlib import Path


def best(fn, repeat: int) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def png_level_costs(samples, repeat: int) -> list[tuple[int, float, int]]:
    """(deflate level, ms per flow image, bytes per image after zstd) for the flow PNGs."""
    import cv2
    import zstandard

    from lcprep.mcap.flowviz import flow_to_rgb

    imgs = [flow_to_rgb(f) for s in samples for f in s.flow]
    out = []
    for level in (0, 1, 3):
        params = [cv2.IMWRITE_PNG_COMPRESSION, level]
        t = best(lambda: [cv2.imencode(".png", i, params) for i in imgs], repeat)  # noqa: B023
        blob = b"".join(cv2.imencode(".png", i, params)[1].tobytes() for i in imgs)
        out.append((level, t / len(imgs) * 1e3, len(zstandard.compress(blob)) // len(imgs)))
    return out


def make_input(tmp: Path, frames: int) -> tuple[Path, Path]:
    from lcprep.cli import main

    def run(argv: list[str]) -> None:
        try:
            main(argv)
        except SystemExit as exc:
            if exc.code:
                raise RuntimeError(f"lcprep {' '.join(argv)} failed") from None

    drives = tmp / "drives"
    run(["synth", str(drives), "--records", "1", "--drives", "1", "--frames", str(frames), "--seed", "0"])
    out = tmp / "shards"
    run(["build", str(drives), "--out", str(out), "--roi", "x3", "--tte", "20", "--horizon", "40",
         "--workers", "1", "-q"])
    return drives / "RECORD1" / "DRIVE1", out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--drive", type=Path, help="drive folder (default: a synthetic one)")
    ap.add_argument("--dataset", type=Path, help="dataset folder or build root")
    ap.add_argument("--frames", type=int, default=300, help="synthetic drive length")
    ap.add_argument("--samples", type=int, default=50, help="samples to export (at most)")
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()

    from lcprep.datasets.preview import sample_sheet
    from lcprep.format.sample import decode_sample
    from lcprep.mcap.dataset import iter_raw, open_dataset, select
    from lcprep.mcap.drive import export_drive, resolve_range
    from lcprep.mcap.samples import export_samples
    from lcprep.prevention import iter_frames, open_drive

    with tempfile.TemporaryDirectory() as tmpdir:
        tmp = Path(tmpdir)
        if args.drive is None or args.dataset is None:
            drive_dir, dataset = make_input(tmp, args.frames)
        drive_dir = args.drive or drive_dir
        dataset = args.dataset or dataset

        drive = open_drive(drive_dir)
        span = resolve_range(drive, None, None)
        n = len(span)
        out = tmp / "drive.mcap"
        t_decode = best(lambda: sum(1 for _ in iter_frames(drive, span.start, span.stop)), args.repeat)
        t_export = best(lambda: export_drive(drive, out, roi_scale=3), args.repeat)
        drive_bytes = out.stat().st_size
        dets = sum(1 for t in drive.tracks.values() for f in t.frames.tolist() if f in span)

        ds = open_dataset(dataset)
        entries = select(ds, limit=args.samples)
        k = len(entries)
        sout = tmp / "samples.mcap"
        t_samples = best(lambda: export_samples(ds, entries, sout), args.repeat)
        samples_bytes = sout.stat().st_size
        decoded = [decode_sample(raw) for _, raw in iter_raw(ds, entries)]
        t_read = best(lambda: [decode_sample(raw) for _, raw in iter_raw(ds, entries)], args.repeat)
        png_levels = png_level_costs(decoded[:5], args.repeat)
        m = min(10, k)
        t_sheet = best(lambda: [sample_sheet(s) for s in decoded[:m]], args.repeat)

    size = f"{drive.width}x{drive.height}"
    n_frames = decoded[0].rgb.shape[0]
    side = decoded[0].rgb.shape[1]
    print(f"machine: {platform.machine()} {os.cpu_count()} cpus, Python {platform.python_version()}, "
          f"{platform.system()}")
    print(f"command: {' '.join([Path(sys.argv[0]).as_posix(), *sys.argv[1:]])}")
    print()
    print("| what | input | best time | rate | output |")
    print("|---|---|---|---|---|")
    print(f"| drive: decode only (floor) | {n} frames {size} | {t_decode:.2f} s | "
          f"{n / t_decode:.0f} frames/s | - |")
    print(f"| drive: export-mcap | {n} frames {size}, {dets} vehicle boxes | {t_export:.2f} s | "
          f"{n / t_export:.0f} frames/s | {drive_bytes / 1e6:.1f} MB ({drive_bytes / n / 1e3:.0f} kB/frame) |")
    print(f"| dataset: read + decode_sample | {k} samples of {n_frames}x{side}px | {t_read:.2f} s | "
          f"{k / t_read:.0f} samples/s | - |")
    print(f"| dataset: export-mcap | {k} samples of {n_frames}x{side}px | {t_samples:.2f} s | "
          f"{k / t_samples:.0f} samples/s | {samples_bytes / 1e6:.1f} MB ({samples_bytes / k / 1e3:.0f} kB/sample) |")
    print(f"| preview: contact sheet | {m} samples | {t_sheet:.2f} s | {m / t_sheet:.0f} sheets/s | - |")
    print()
    print(f"| flow PNG deflate level ({side}px flow images) | encode ms/image | bytes/image after zstd |")
    print("|---|---|---|")
    for level, ms, nbytes in png_levels:
        print(f"| {level}{' (used)' if level == 1 else ''} | {ms:.2f} | {nbytes} |")


if __name__ == "__main__":
    main()
