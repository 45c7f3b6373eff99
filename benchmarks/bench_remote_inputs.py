"""Building from drives on S3 against building from the local disk (lcprep build s3://...).

Writes ``--drives`` drives of ``--frames`` frames at 1920x600 (benchmarks/longdrive.py), uploads
them to a moto S3 server on 127.0.0.1, and times, best of ``--repeat`` interleaved rounds:

- a build from the local folder;
- a build from the S3 URL with a cold input cache (listing, small files, videos fetched, then the
  same build), and its fetch phase on its own;
- the check of a warm input cache (what ``--resume`` pays before it goes on: no video refetched).

Every build's files are checked byte-identical to the local build's.

    python benchmarks/bench_remote_inputs.py [--drives 2 --frames 300 --repeat 2] [--json OUT.json]
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import platform
import shutil
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "support"))

from bench_distributed import tree_digest  # noqa: E402
from longdrive import write_long_drive  # noqa: E402
from servers import moto_s3  # noqa: E402

from lcprep.build import build  # noqa: E402
from lcprep.config import BuildConfig  # noqa: E402
from lcprep.engine.local import InProcessEngine  # noqa: E402
from lcprep.io import inputs  # noqa: E402

CONFIG = BuildConfig(scales=(3,), ttes=(20,), horizon=16, nlc_stride=16, size=112, min_shards=2)


def _timed_build(src: str, out: Path) -> dict:
    t0 = time.perf_counter()
    report = build([src], out, CONFIG, engine=InProcessEngine())
    seconds = time.perf_counter() - t0
    return {"seconds": seconds, "samples": sum(d.manifest.total_samples for d in report.datasets),
            "videos_fetched": report.videos_fetched, "digest": tree_digest(out)}


def _fetch(url: str, cache: Path) -> dict:
    t0 = time.perf_counter()
    source = inputs.discover(url, cache)
    inputs.fetch_small([source])
    fetched = sum(inputs.fetch_video(v)[1] for v in source.videos)
    seconds = time.perf_counter() - t0
    nbytes = sum(f.size for f in source.videos + source.small)
    return {"seconds": seconds, "bytes": nbytes, "videos_fetched": fetched}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--drives", type=int, default=2)
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--json", type=Path)
    args = ap.parse_args()
    s3 = contextlib.ExitStack()
    s3.enter_context(moto_s3())  # the tests' S3 set-up (tests/support/servers.py)
    best: dict[str, dict] = {}

    def keep(name: str, row: dict) -> None:
        if name not in best or row["seconds"] < best[name]["seconds"]:
            best[name] = {"case": name, **row}

    try:
        import s3fs

        with tempfile.TemporaryDirectory(prefix="lcprep-bench-inputs-") as tmp:
            work = Path(tmp)
            for d in range(1, args.drives + 1):
                write_long_drive(work / "src", args.frames, record=1, drive=d, seed=d)
            fs = s3fs.S3FileSystem()
            fs.mkdir("bench")
            fs.put(str(work / "src") + "/", "bench/prevention/", recursive=True)
            url = "s3://bench/prevention"
            _timed_build(str(work / "src"), work / "warmup")  # imports, OpenCV's first use, page cache
            for r in range(args.repeat):
                keep("local disk", _timed_build(str(work / "src"), work / f"local{r}"))
                keep("S3 on loopback (moto), cold input cache", _timed_build(url, work / f"s3-{r}"))
                cache = work / f"cache{r}"
                keep("fetch phase alone (list, small files, videos)", _fetch(url, cache))
                keep("warm input cache re-checked (--resume)", _fetch(url, cache))
                shutil.rmtree(cache)
    finally:
        s3.close()
    rows = list(best.values())
    ref = best["local disk"]["digest"]
    print("| case | s | inputs (MB) | fetched MB/s | videos fetched | output |")
    print("|---|---|---|---|---|---|")
    for row in rows:
        size = f"{row['bytes'] / 1e6:.1f}" if "bytes" in row else ""
        rate = f"{row['bytes'] / row['seconds'] / 1e6:.0f}" if "bytes" in row and row["videos_fetched"] else ""
        same = "" if "digest" not in row else ("identical" if row["digest"] == ref else "DIFFERENT")
        print(f"| {row['case']} | {row['seconds']:.2f} | {size} | {rate} | {row['videos_fetched']} | {same} |")
    result = {"machine": f"{platform.machine()}, {os.cpu_count()} CPUs, Python {platform.python_version()}",
              "args": vars(args) | {"json": str(args.json) if args.json else None}, "rows": rows}
    print(json.dumps(result, indent=2, default=str))
    if args.json:
        args.json.write_text(json.dumps(result, indent=2, default=str))


if __name__ == "__main__":
    main()
