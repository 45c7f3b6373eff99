"""Session-scoped fixtures shared by end-to-end tests (build, verify, MCAP, lctrain).

* ``mini_root``: two hand-made drives (tests/support/minidrive.py), 120 frames of 320x200: fast, exact.
* ``synth_root``: ``lcprep synth`` drives (1 record, 2 drives, 160 frames): the demo's input.
* ``built_dataset``: ``lcprep build synth_root --roi x3 --tte 20 --horizon 16``; the folder of the
  build (``built_dataset / "roi-x3/tte-20"`` is the dataset).

Everything is built once per test session; tests must not modify these folders.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import pytest

# The tests' helpers (drives, hostile files, servers, fixtures, the reference transform) live in
# tests/support/ and are imported by their module names. The tests themselves sit in one folder per
# package they test (tests/lcprep, tests/lctrain; tests/project for both at once), each a package of
# `tests` (so one test module reuses another's builders as `tests.lcprep.test_plan`); tests/ itself
# must stay off sys.path, where its lcprep/ and lctrain/ folders would hide the real packages.
sys.path.insert(0, str(Path(__file__).parent / "support"))

# A lease on an object store is read back after a settle delay (lcprep.io.lock, 2 s by default);
# the suite's loopback stores answer in milliseconds. Tests of the delay itself pass it explicitly.
os.environ.setdefault("LCPREP_LEASE_SETTLE", "0.05")

from minidrive import write_mini_drive  # noqa: E402

BUILT_ARGS = ["--roi", "x3", "--tte", "20", "--horizon", "16", "--nlc-stride", "16", "--workers", "1", "-q"]


@pytest.fixture(scope="session")
def mini_root(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("mini")
    write_mini_drive(root, 1, 1, seed=0)
    write_mini_drive(root, 1, 2, seed=1)
    return root


@pytest.fixture(scope="session")
def synth_root(tmp_path_factory) -> Path:
    from lcprep.cli import main

    root = tmp_path_factory.mktemp("synth") / "drives"
    _run_cli(main, ["synth", str(root), "--records", "1", "--drives", "2", "--frames", "160", "--seed", "0"])
    return root


@pytest.fixture(scope="session")
def built_dataset(synth_root, tmp_path_factory) -> Path:
    from lcprep.cli import main

    out = tmp_path_factory.mktemp("built") / "shards"
    _run_cli(main, ["build", str(synth_root), "--out", str(out), *BUILT_ARGS])
    return out


def _run_cli(main, argv: list[str]) -> None:
    try:
        main(argv)
    except SystemExit as exc:  # main() exits non-zero only on errors
        if exc.code:
            raise RuntimeError(f"lcprep {' '.join(argv)} failed with exit {exc.code}") from None
