"""Distributed builds and shared datasets: what Ray costs on one machine, and reading from S3.

1. Builds the same synthetic set (``--drives`` drives of ``--frames`` frames at 1920x600, written
   with benchmarks/longdrive.py) with the local engine (1 and 2 processes) and with Ray at 1 and 2
   workers (a local Ray started for each, its start-up timed apart), and checks that every build's
   files are byte-identical.
2. Pushes the result to a moto S3 server on 127.0.0.1 and reads every sample of the dataset through
   ``lcprep.format.dataset.open_dataset`` (fetch + sha256 + safe tar reading) from S3 and from local disk.

    python benchmarks/bench_distributed.py [--drives 4 --frames 400 --repeat 2] [--json OUT.json]

Prints a Markdown table (the one in docs/performance.md) and the raw figures as JSON.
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

from longdrive import write_long_drive  # noqa: E402
from servers import moto_s3  # noqa: E402

from lcprep.build import build  # noqa: E402
from lcprep.config import BuildConfig  # noqa: E402
from lcprep.engine.local import InProcessEngine, ProcessEngine  # noqa: E402

CONFIG = BuildConfig(scales=(3,), ttes=(20,), horizon=16, nlc_stride=16, size=112, min_shards=2)


def tree_digest(out: Path) -> str:
    h = hashlib.sha256()
    for p in sorted(out.rglob("*")):
        if p.is_file():
            h.update(p.relative_to(out).as_posix().encode())
            h.update(hashlib.sha256(p.read_bytes()).digest())
    return h.hexdigest()


def timed_build(src: Path, out: Path, engine, chunk_frames: int) -> dict:
    t0 = time.perf_counter()
    report = build([src], out, CONFIG, engine=engine, chunk_frames=chunk_frames)
    seconds = time.perf_counter() - t0
    samples = sum(d.manifest.total_samples for d in report.datasets)
    return {"seconds": seconds, "samples": samples, "units": report.units,
            "frames": report.frames_decoded, "digest": tree_digest(out)}


def bench_builds(src: Path, work: Path, chunk_frames: int, repeat: int) -> list[dict]:
    # Untimed warm-up: imports, OpenCV's first use and the page cache would all go to the first row.
    timed_build(src, work / "warmup", InProcessEngine(), chunk_frames)
    import ray

    from lcprep.engine.ray import RayEngine

    best: dict[str, dict] = {}

    def keep(name: str, row: dict) -> None:
        if name not in best or row["seconds"] < best[name]["seconds"]:
            best[name] = {"engine": name, **row}

    # Rounds interleave the engines, and the best round counts: on a shared machine the load
    # of other work drifts over minutes, and would otherwise favour whichever engine ran last.
    for round_ in range(repeat):
        for name, make in (("local, in-process (1 process)", lambda: InProcessEngine()),
                           ("local, 1 worker process", lambda: ProcessEngine(1)),
                           ("local, 2 worker processes", lambda: ProcessEngine(2))):
            r = timed_build(src, work / f"{len(best)}-{round_}-{name[:12].replace(' ', '_')}", make(), chunk_frames)
            keep(name, {"startup_s": 0.0, **r})
        for n in (1, 2):
            t0 = time.perf_counter()
            ray.init(num_cpus=n, include_dashboard=False, log_to_driver=False)
            engine = RayEngine(workers=n)
            startup = time.perf_counter() - t0
            r = timed_build(src, work / f"ray{n}-{round_}", engine, chunk_frames)
            ray.shutdown()
            keep(f"Ray, {n} worker{'s' if n > 1 else ''}", {"startup_s": startup, **r})
    return list(best.values())


def read_all(url: str, cache: Path | None) -> dict:
    from lcprep.format.dataset import open_dataset
    from lcprep.format.sample import decode_sample

    t0 = time.perf_counter()
    n = 0
    nbytes = 0
    with open_dataset(url, cache=cache) as ds:
        nbytes = sum(s.bytes for s in ds.shards())
        for raw in ds.samples():
            decode_sample(raw)
            n += 1
    seconds = time.perf_counter() - t0
    return {"seconds": seconds, "samples": n, "bytes": nbytes}


def bench_reads(dataset: Path, work: Path) -> list[dict]:
    from lcprep.datasets.share import push

    s3 = contextlib.ExitStack()
    s3.enter_context(moto_s3())  # the tests' S3 set-up (tests/support/servers.py)
    try:
        import s3fs

        s3fs.S3FileSystem().mkdir("bench")
        t0 = time.perf_counter()
        push(dataset, "s3://bench/ds", progress=False)
        push_s = time.perf_counter() - t0
        rows = [
            {"source": "local disk (verified in place)", **read_all(str(dataset), None)},
            {"source": "S3 on loopback (moto), cold cache", **read_all("s3://bench/ds", work / "cache")},
            {"source": "S3 on loopback (moto), warm cache", **read_all("s3://bench/ds", work / "cache")},
        ]
        rows.append({"source": "lcprep push to S3 on loopback", "seconds": push_s, "samples": rows[0]["samples"],
                     "bytes": rows[0]["bytes"]})
        return rows
    finally:
        s3.close()


def markdown(builds: list[dict], reads: list[dict]) -> str:
    base = builds[0]["seconds"]
    lines = [
        "| engine | engine start-up (s) | build (s) | samples/s | frames decoded/s | vs in-process | output |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in builds:
        same = "identical" if r["digest"] == builds[0]["digest"] else "DIFFERENT"
        lines.append(
            f"| {r['engine']} | {r['startup_s']:.1f} | {r['seconds']:.1f} | {r['samples'] / r['seconds']:.1f} | "
            f"{r['frames'] / r['seconds']:.0f} | {base / r['seconds']:.2f}x | {same} |"
        )
    lines += ["", "| read every sample (fetch, sha256, decode) | s | samples/s | MB/s |", "|---|---|---|---|"]
    for r in reads:
        lines.append(f"| {r['source']} | {r['seconds']:.2f} | {r['samples'] / r['seconds']:.0f} | "
                     f"{r['bytes'] / r['seconds'] / 1e6:.1f} |")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--drives", type=int, default=4)
    ap.add_argument("--frames", type=int, default=400)
    ap.add_argument("--chunk-frames", type=int, default=200, help="frames per work unit")
    ap.add_argument("--repeat", type=int, default=2, help="rounds over all engines; the best counts")
    ap.add_argument("--json", type=Path, help="also write the raw figures here")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="lcprep-bench-dist-") as tmp:
        work = Path(tmp)
        for d in range(1, args.drives + 1):
            write_long_drive(work / "src", args.frames, record=1, drive=d, seed=d)
        builds = bench_builds(work / "src", work / "out", args.chunk_frames, args.repeat)
        dataset = work / "out" / "warmup" / "roi-x3" / "tte-20"
        reads = bench_reads(dataset, work)
    result = {
        "machine": f"{platform.machine()}, {os.cpu_count()} CPUs, Python {platform.python_version()}",
        "args": vars(args) | {"json": str(args.json) if args.json else None},
        "builds": builds,
        "reads": reads,
    }
    print(markdown(builds, reads))
    print(json.dumps(result, indent=2, default=str))
    if args.json:
        args.json.write_text(json.dumps(result, indent=2, default=str))


if __name__ == "__main__":
    main()
