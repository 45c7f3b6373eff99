"""Peak memory (max RSS) of ``lcprep build`` for drives of two lengths at 1920x600.

Each build runs in a fresh child process (``--workers 1``: everything in that process), which
reports its own peak RSS (``resource.getrusage(RUSAGE_SELF).ru_maxrss``). Drives come from
benchmarks/longdrive.py; writing the 30,000-frame video takes a few minutes, so pass folders
written earlier to reuse them.

    python benchmarks/bench_memory.py [--short DIR] [--long DIR] [--short-frames 3000 --long-frames 30000]
"""

from __future__ import annotations

import argparse
import json
import platform
import subprocess
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from longdrive import write_long_drive  # noqa: E402

CHILD = r"""
import json, resource, sys, time
import cv2
cv2.setNumThreads(1)
from lcprep.build import build
from lcprep.config import BuildConfig
t = time.perf_counter()
rep = build([sys.argv[1]], sys.argv[2], BuildConfig(scales=(3,), ttes=(20,)), workers=1)
print(json.dumps({
    "seconds": time.perf_counter() - t,
    "max_rss_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
    "frames_decoded": rep.frames_decoded,
    "samples": sum(d.manifest.total_samples for d in rep.datasets),
    "flows": rep.flows,
}))
"""


def measure(root: Path, out: Path) -> dict:
    r = subprocess.run([sys.executable, "-c", CHILD, str(root), str(out)], capture_output=True, text=True, check=True)
    return json.loads(r.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--short", type=Path, help="an existing drive root of --short-frames frames")
    ap.add_argument("--long", type=Path, help="an existing drive root of --long-frames frames")
    ap.add_argument("--short-frames", type=int, default=3000)
    ap.add_argument("--long-frames", type=int, default=30000)
    a = ap.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        for frames, given in ((a.short_frames, a.short), (a.long_frames, a.long)):
            root = given or write_long_drive(work / f"d{frames}", frames).parents[1]
            res = measure(root, work / f"out{frames}")
            rows.append((frames, res))
            print(frames, res, flush=True)
    print(f"\nMachine: {platform.machine()}, Python {platform.python_version()}; --roi x3 --tte 20 --workers 1")
    print("| drive frames (1920x600) | frames decoded | samples | flow fields | build s | peak RSS MiB |")
    print("|---:|---:|---:|---:|---:|---:|")
    for frames, r in rows:
        print(f"| {frames:,} | {r['frames_decoded']:,} | {r['samples']:,} | {r['flows']:,} | {r['seconds']:.0f} | "
              f"{r['max_rss_mib']:.0f} |")


if __name__ == "__main__":
    main()
