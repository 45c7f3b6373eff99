"""Peak memory of `lcprep verify` and `lctrain fit` on each bomb of issue 12, with a manifest that
vouches for every shard (sizes and sha256 match), so only the content checks stand in the way.

Each command runs in its own process, started by a small launcher; its peak resident set size is
what ``os.wait4`` reports for it (ru_maxrss: the largest of the process and of the children it
waited for). ``fit`` runs with
``--workers 0`` so the whole reader is that one process. A bomb must be refused (non-zero exit,
one error line, or a verify finding) with a peak under 1.5 GB. The clean dataset is measured
too, as the baseline.

Run:  .venv/bin/python benchmarks/bench_bombs.py [--out /tmp/bombs] [--big]
      (--big adds a real 3 GiB member; the shard is a sparse file on disk, the sha256 pass over it
      takes a while)
Prints a markdown table (docs/reliability.md).
"""

from __future__ import annotations

import argparse
import os
import platform
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests" / "support"))

from hostile import (  # noqa: E402
    deep_json,
    jpeg_claiming,
    npy_claiming,
    pickled_npy,
    png_claiming,
    rewrite_shard,
    sparse_member,
    vouch,
    with_json,
)
from lctrain_fixtures import write_dataset  # noqa: E402

LIMIT = 1.5e9
BIN = Path(sys.executable).parent


def first(change):
    """Apply ``change`` to the first sample of the shard only."""
    done = []

    def f(key, m):
        if done:
            return None
        done.append(key)
        return change(m)

    return f


def _png_rgb(m, w, h):
    out = {k: v for k, v in m.items() if k != "rgb.jpg"}
    out["rgb.png"] = png_claiming(w, h, real=True)
    return out


BOMBS = {
    "clean (baseline)": None,
    "JPEG header 32000x32000 (100 KB)": lambda m: {**m, "rgb.jpg": jpeg_claiming(m["rgb.jpg"], 32000, 32000)},
    "PNG 30000x30000 (real zlib bomb)": lambda m: _png_rgb(m, 30000, 30000),
    "7 sparse members of 250 MiB": "sparse",
    "npy header 10^12 elements": lambda m: {**m, "flow.npy": npy_claiming((10**12,))},
    "pickled npy": lambda m: {**m, "flow.npy": pickled_npy()},
    "json n_frames 1e9": lambda m: with_json(m, n_frames=10**9),
    "json 200,000 deep": lambda m: {**m, "json": deep_json(200_000)},
    "cls 7": lambda m: {**m, "cls": b"7"},
    "cls abc": lambda m: {**m, "cls": b"abc"},
    "cls -1": lambda m: {**m, "cls": b"-1"},
}


def make(base: Path, name: str, bomb) -> Path:
    ds = base / name.split(" (")[0].replace(" ", "_").replace(",", "").replace("^", "")
    shutil.copytree(base / "_clean", ds)
    if bomb is None:
        return ds
    if bomb == "sparse":
        extra = b"".join(sparse_member(f"r1d1-v00099{i}-en-f000100.flow.npy", 250 << 20) for i in range(7))
        rewrite_shard(ds, "train-000000.tar", lambda k, m: None, extra=extra)
    elif bomb == "big":
        import tarfile

        from hostile import read_samples, tar_of

        big = ds / "train-000000.tar"
        data = tar_of(read_samples(big))[:-1024]  # the shard without its end-of-archive blocks
        info = tarfile.TarInfo("r1d1-v000999-en-f000100.flow.npy")
        info.size, info.mode, info.mtime = 3 << 30, 0o444, 0
        with open(big, "wb") as f:
            f.write(data + info.tobuf(format=tarfile.GNU_FORMAT))
            f.seek(3 << 30, 1)  # a hole: reads as zeros, uses no disk
            f.write(b"\0" * 1024)
        vouch(ds)
    else:
        rewrite_shard(ds, "train-000000.tar", first(bomb))
    return ds


def index(ds: Path) -> None:
    """samples.jsonl for a lctrain fixture dataset, so that verify passes on the clean copy."""
    import hashlib
    import json

    from hostile import read_samples

    m = json.loads((ds / "manifest.json").read_text())
    rows = []
    for sh in m["shards"]:
        for key, members in read_samples(ds / sh["file"]):
            label = json.loads(dict(members)["json"])["label"]
            rows.append({"key": key, "label": label, "shard": sh["file"], "split": sh["split"], "status": "written"})
    rows.sort(key=lambda r: r["key"])
    data = "".join(json.dumps(r, sort_keys=True, separators=(",", ":")) + "\n" for r in rows).encode()
    (ds / "samples.jsonl").write_bytes(data)
    m["samples_index"] = {"file": "samples.jsonl", "bytes": len(data), "sha256": hashlib.sha256(data).hexdigest()}
    (ds / "manifest.json").write_text(json.dumps(m, indent=1, sort_keys=True))


# The command runs under a fresh, small launcher: Linux carries a parent's RSS high-water mark
# into the child it forks, so measured straight from this (numpy, cv2 loaded) process every
# figure would be at least this process's own peak.
LAUNCH = ("import os, subprocess, sys\n"
          "p = subprocess.Popen(sys.argv[1:], stdout=subprocess.DEVNULL)\n"
          "_, status, ru = os.wait4(p.pid, 0)\n"
          "print(os.waitstatus_to_exitcode(status), ru.ru_maxrss * 1024)\n")


def peak(cmd: list[str]) -> tuple[int, float, str]:
    """(exit code, peak RSS in bytes, last stderr line) of one command in its own process."""
    with tempfile.TemporaryFile() as err:
        out = subprocess.run([sys.executable, "-c", LAUNCH, *cmd], stdout=subprocess.PIPE, stderr=err,
                             check=True, text=True).stdout.split()
        err.seek(0)
        lines = [ln for ln in err.read().decode(errors="replace").splitlines() if ln.strip()]
    return int(out[0]), float(out[1]), (lines[-1] if lines else "")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default=None, help="work folder (default: a temporary one, removed)")
    ap.add_argument("--big", action="store_true", help="add the 3 GiB member case")
    args = ap.parse_args()
    work = Path(args.out or tempfile.mkdtemp(prefix="lcprep-bombs-"))
    work.mkdir(parents=True, exist_ok=True)
    shutil.rmtree(work / "_clean", ignore_errors=True)
    write_dataset(work / "_clean", n_train=8, n_val=4, train_shards=2, val_shards=1, horizon=20, size=112)
    index(work / "_clean")
    bombs = dict(BOMBS)
    if args.big:
        bombs["3 GiB member"] = "big"
    print(f"machine: {platform.machine()}, {os.cpu_count()} CPUs, Python {platform.python_version()}; "
          f"dataset: 8 train + 4 val samples, horizon 20, 112 px, jpg/npy")
    print("| bomb (first sample of train-000000.tar) | verify peak | verify exit | fit peak | fit exit | fit says |")
    print("|---|---|---|---|---|---|")
    worst = 0.0
    for name, bomb in bombs.items():
        ds = make(work, name, bomb)
        v_rc, v_peak, _ = peak([str(BIN / "lcprep"), "verify", str(ds)])
        f_rc, f_peak, f_err = peak([str(BIN / "lctrain"), "fit", str(ds), "--out", str(ds) + "-run",
                                    "--model", "temporal",
                                    "--epochs", "1", "--width", "0.125", "--batch-size", "4", "--workers", "0",
                                    "--quiet"])
        worst = max(worst, v_peak, f_peak) if bomb is not None else worst
        said = f_err.replace("|", "\\|")[:110] if f_rc else "trained"
        print(f"| {name} | {v_peak / 2**20:.0f} MiB | {v_rc} | {f_peak / 2**20:.0f} MiB | {f_rc} | {said} |",
              flush=True)
        shutil.rmtree(ds, ignore_errors=True)
        shutil.rmtree(str(ds) + "-run", ignore_errors=True)
    print(f"worst peak over the bombs: {worst / 2**20:.0f} MiB (limit {LIMIT / 1e9:.1f} GB): "
          f"{'OK' if worst < LIMIT else 'OVER'}")
    if not args.out:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
