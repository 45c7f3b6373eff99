"""verify, push and pull of a valid dataset under an address-space cap (``ulimit -v``), as clusters
and batch schedulers set it: no reader may allocate ahead of the bytes it reads (a 16 GiB
``f.read(cap)`` of samples.jsonl was a MemoryError there)."""

from __future__ import annotations

import os
import resource
import subprocess
import sys
from pathlib import Path

CAP_BYTES = 6_000_000 * 1024  # ulimit -v 6000000 (KiB)


def _capped() -> None:
    resource.setrlimit(resource.RLIMIT_AS, (CAP_BYTES, CAP_BYTES))


# The child reports its own high-water mark (VmHWM of /proc/self/status) as it exits: wait4's
# ru_maxrss would include the forked copy of pytest that preexec_fn runs in before the exec.
LAUNCH = (
    "import atexit, os, sys\n"
    "def peak():\n"
    "    hwm = [x for x in open('/proc/self/status') if x.startswith('VmHWM:')][0].split()[1]\n"
    "    open(os.environ['LCPREP_TEST_PEAK'], 'w').write(hwm)\n"
    "atexit.register(peak)\n"
    "from lcprep.cli import main\n"
    "main(sys.argv[1:])\n"
)


def run_capped(tmp: Path, *args: str) -> tuple[int, str, int]:
    """(exit status, stderr, peak RSS in KiB) of ``lcprep ARGS`` under the cap."""
    env = {**os.environ, "LCPREP_TEST_PEAK": str(tmp / "peak.txt")}
    proc = subprocess.run([sys.executable, "-c", LAUNCH, *args], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                          text=True, env=env, preexec_fn=_capped, timeout=300)
    return proc.returncode, proc.stderr, int((tmp / "peak.txt").read_text())


def test_verify_push_and_pull_succeed_under_a_6_gb_address_space_cap(built_dataset: Path, tmp_path: Path):
    mirror, back = tmp_path / "mirror", tmp_path / "back"
    peaks = {}
    for name, args in {
        "verify": ["verify", str(built_dataset)],
        "push": ["push", "-q", str(built_dataset), f"file://{mirror}"],
        "pull": ["pull", "-q", f"file://{mirror}", str(back)],
        "verify pulled": ["verify", str(back)],
    }.items():
        rc, err, peaks[name] = run_capped(tmp_path, *args)
        assert rc == 0, f"{name} under ulimit -v {CAP_BYTES // 1024}: rc {rc}: {err.strip()[-400:]}"
    print("peak RSS (KiB):", peaks)
    assert max(peaks.values()) < 1024 * 1024  # a few hundred MB at most: nothing is read whole
    assert os.path.getsize(back / "build.json") == os.path.getsize(built_dataset / "build.json")
