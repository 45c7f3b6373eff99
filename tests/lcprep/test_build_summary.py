"""What `lcprep build` tells the user: warnings for empty datasets and splits without lane
changes, exit 4 for an empty dataset (unless --allow-empty), and progress: one overall bar over
every unit then one packing bar, on a terminal only."""

from __future__ import annotations

import io
import sys

import pytest

from lcprep.cli import main

pytestmark = pytest.mark.slow

FAST = ["--roi", "x3", "--horizon", "8", "--nlc-stride", "16", "--size", "32", "--workers", "1"]


def _run(argv: list[str]) -> int:
    try:
        main(argv)
    except SystemExit as exc:
        return int(exc.code or 0)
    return 0


def test_empty_dataset_warns_and_exits_4_unless_allowed(mini_root, tmp_path, capsys):
    argv = ["build", str(mini_root), "--out", str(tmp_path / "e"), "--roi", "x3", "--tte", "0", "--horizon", "500",
            "--workers", "1", "-q"]
    assert _run(argv) == 4
    got = capsys.readouterr()
    assert "warning: roi-x3/tte-0: no samples written" in got.out
    assert got.err.startswith("lcprep: error: roi-x3/tte-0: no samples written") and "--allow-empty" in got.err
    assert len(got.err.strip().splitlines()) == 1
    assert _run([*argv[:3], str(tmp_path / "e2"), *argv[4:], "--allow-empty"]) == 0
    assert "warning: roi-x3/tte-0: no samples written" in capsys.readouterr().out


def test_split_without_lane_changes_is_a_warning(mini_root, tmp_path, capsys):
    # TTE 100 puts every positive window before the drive starts: NLC only, still a dataset.
    assert _run(["build", str(mini_root), "--out", str(tmp_path / "o"), "--tte", "0,100", *FAST, "-q"]) == 0
    out = capsys.readouterr().out
    assert "warning: roi-x3/tte-100: the train split has no lane changes (NLC only)" in out
    assert "warning: roi-x3/tte-0" not in out


class _Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_one_overall_bar_then_a_packing_bar_and_none_off_a_terminal(mini_root, tmp_path, capsys, monkeypatch):
    assert _run(["build", str(mini_root), "--out", str(tmp_path / "a"), "--tte", "0", *FAST]) == 0
    err = capsys.readouterr().err
    assert "build (" not in err and "pack (" not in err  # stderr is not a terminal: no bars
    term = _Terminal()
    monkeypatch.setattr(sys, "stderr", term)
    assert _run(["build", str(mini_root), "--out", str(tmp_path / "b"), "--tte", "0", *FAST]) == 0
    shown = term.getvalue()
    assert "build (2 drive(s)" in shown and "pack (1 dataset(s))" in shown
    assert shown.index("build (") < shown.index("pack (")
    assert "r1d1" not in shown and "r1d2" not in shown  # no bar per drive
