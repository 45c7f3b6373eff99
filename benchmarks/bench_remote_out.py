"""Building straight to S3 (lcprep build --out s3://...) against a local folder and build-then-push.

Writes ``--drives`` drives of ``--frames`` frames at 1920x600 (benchmarks/longdrive.py) and times,
best of ``--repeat`` interleaved rounds, with the in-process engine:

- a build into a local folder;
- a build with ``--out s3://...`` on a moto S3 server on 127.0.0.1 (units uploaded to
  OUT/.work/units, read back by the packer, shards and manifests uploaded; nothing kept locally);
- the old way, ``--staging DIR``: a local build, then ``lcprep push`` of it (lcprep.datasets.share.publish);
- ``--resume`` of a finished build at the URL (what a rerun pays to find it complete).

Every URL's objects are checked byte-identical to the local build's files.

    python benchmarks/bench_remote_out.py [--drives 2 --frames 300 --repeat 2] [--json OUT.json]
"""

from __future__ import annotations

import argparse
import contextlib
import hashlib
import json
import os
import platform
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
from lcprep.datasets.share import publish  # noqa: E402
from lcprep.engine.local import InProcessEngine  # noqa: E402

CONFIG = BuildConfig(scales=(3,), ttes=(20,), horizon=16, nlc_stride=16, size=112, min_shards=2)
CHUNK = 150  # a few units per drive, as a real build has many


def url_digest(url: str) -> str:
    """tree_digest of the objects under ``url`` (same key order and hashing as for a folder)."""
    import s3fs

    fs = s3fs.S3FileSystem()
    fs.invalidate_cache()
    root = url[len("s3://"):]
    h = hashlib.sha256()
    for key in sorted(fs.find(root)):
        h.update(key[len(root) + 1:].encode())
        h.update(hashlib.sha256(fs.cat_file(key)).digest())
    return h.hexdigest()


def timed(name: str, fn) -> dict:
    t0 = time.perf_counter()
    report = fn()
    return {"case": name, "seconds": time.perf_counter() - t0,
            "samples": sum(d.manifest.total_samples for d in report.datasets)}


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

    def keep(row: dict, digest: str | None = None) -> None:
        row["output"] = "" if digest is None else ("identical" if digest == ref else "DIFFERENT")
        if row["case"] not in best or row["seconds"] < best[row["case"]]["seconds"]:
            best[row["case"]] = row

    try:
        import s3fs

        s3fs.S3FileSystem().mkdir("bench")
        with tempfile.TemporaryDirectory(prefix="lcprep-bench-out-") as tmp:
            work = Path(tmp)
            src = work / "src"
            for d in range(1, args.drives + 1):
                write_long_drive(src, args.frames, record=1, drive=d, seed=d)
            build([src], work / "warmup", CONFIG, engine=InProcessEngine(), chunk_frames=CHUNK)
            ref = tree_digest(work / "warmup")
            for r in range(args.repeat):
                keep(timed("local folder", lambda r=r: build([src], work / f"local{r}", CONFIG,
                                                             engine=InProcessEngine(), chunk_frames=CHUNK)),
                     tree_digest(work / f"local{r}"))
                url = f"s3://bench/direct{r}"
                keep(timed("--out s3:// (direct)", lambda url=url: build([src], url, CONFIG, engine=InProcessEngine(),
                                                                         chunk_frames=CHUNK)), url_digest(url))
                keep(timed("--resume of the finished build at the URL",
                           lambda url=url: build([src], url, CONFIG, engine=InProcessEngine(), chunk_frames=CHUNK,
                                                 resume=True)))
                staged, url = work / f"stage{r}", f"s3://bench/staged{r}"

                def staged_build(staged=staged, url=url):
                    report = build([src], staged, CONFIG, engine=InProcessEngine(), chunk_frames=CHUNK)
                    publish(staged, url, remove_after=False, progress=False)
                    return report

                keep(timed("--out s3:// --staging DIR (build, then push)", staged_build), url_digest(url))
    finally:
        s3.close()
    rows = list(best.values())
    base = best["local folder"]["seconds"]
    print("| case | s | vs local folder | samples | output |")
    print("|---|---|---|---|---|")
    for row in rows:
        print(f"| {row['case']} | {row['seconds']:.2f} | {row['seconds'] / base:.2f}x | {row['samples']} | "
              f"{row['output']} |")
    result = {"machine": f"{platform.machine()}, {os.cpu_count()} CPUs, Python {platform.python_version()}",
              "args": vars(args) | {"json": str(args.json) if args.json else None}, "rows": rows}
    print(json.dumps(result, indent=2, default=str))
    if args.json:
        args.json.write_text(json.dumps(result, indent=2, default=str))


if __name__ == "__main__":
    main()
